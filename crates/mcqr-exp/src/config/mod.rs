//! The settings of a reproduction, as a TOML file ([`ExperimentConfig`]).
//!
//! The named presets are such files, embedded in the binary (`presets/*.toml`): `tiny` (CI
//! smoke test, seconds; cheap `eps-det` data), `quick` (the default: the paper's experiment
//! at reduced scale), `medium` (the paper's data sizes, episodes and seeds on 10 test tasks)
//! and `paper` (design §5). `reproduce --config FILE.toml` reads any of their fields; a key
//! that does not exist, a value of the wrong type or out of range is an error naming the key
//! and what is allowed. Every deviation from the paper is one of these named settings, and
//! the run directory keeps the resolved file (`config.toml`). The settings in which the
//! authors' code differs from the paper (the *factors*) also come as a whole: `profile =
//! "authors"` gives each factor key the file does not set the authors' value
//! ([`crate::profile`]); [`FACTORS`] is the one table of them.

mod experiment;
mod sections;

pub use experiment::{Change, EVALUATED, ExperimentConfig, FACTORS, Factor, PRESETS, preset_names};
pub use sections::{
    DataConfig, FigureSettings, LearnerSettings, MetaSettings, MetaTestSettings, TrainTaskDraw,
};
