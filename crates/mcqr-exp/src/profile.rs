//! Profiles: the paper as written, or the authors' code as run.
//!
//! A profile is one config key (`profile = "paper"`, the default, or `"authors"`) that gives
//! a value to every *factor*: each setting in which the authors' published code may differ
//! from the paper's text. It sits on top of any scale preset; the scale (tasks, rows, epochs,
//! seeds, episodes) is the preset's.
//!
//! | factor (config key) | `paper` | `authors` |
//! |---|---|---|
//! | `data.collection_penalty` | the env's 300 | 1100 (their `Online/utils.py`; evaluation stays at 300) |
//! | `data.window` | `authors` (their rows 22,000–28,000 of 30,000) | `authors` |
//! | `data.fading` | `none` | `none` (their env has no fading) |
//! | `learner.convention` | `paper` | `authors` (½·QR, τ over j′, conservative term summed over j) |
//! | `learner.alpha` | 1 | 1 |
//! | `learner.td_loss` | `squared` | `squared` |
//! | `meta.budget` | `whole-set` | `whole-set` (their dataloader loops, one outer step) |
//! | `meta.outer_loss` | `adapted` (θ′, MAML) | `initial` (θ: a multi-task initialisation) |
//! | `meta_test.acting` | `mean` | `mean` |
//! | `meta_test.finetune_optimiser` | `one` | `per-minibatch-ctde` (their CTDE fine-tunes build Adam inside the batch loop; their independent ones do not) |
//! | `meta_test.finetune_target` | `copy` | `independent` |
//! | `meta_test.finetune_rows` | `support-query` | `support` |
//!
//! Batch sizes (64 offline, 32 online) and the 100 evaluation episodes are already the
//! authors' published values, so neither profile changes them; no other difference of their
//! batch sizes or episode counts is documented.
//!
//! **Precedence.** In a config file, `profile` fills every factor key the file does not set;
//! a key the file sets wins. `--profile` on the command line (`reproduce`, `plan`,
//! `ablation`) is stronger: it sets the profile *and* every factor over the preset or file,
//! as `--seeds` overrides `meta_test.seeds`. The resolved config (`--print-config`, and
//! `config.toml` of a run) writes every factor out, so to change one factor of a profile,
//! print the profile's config, edit that key and run it with `--config`.

use cqr_learn::loss::{LossConvention, LossSettings};
use cqr_learn::maml::{MetaBudget, OuterLoss};
use serde::{Deserialize, Serialize};
use uav_env::Fading;

use crate::collect::DataWindow;
use crate::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};

/// The paper as written, or the authors' code as run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// The paper's text where it is precise, the authors' published values where it is
    /// silent (default).
    #[default]
    Paper,
    /// Every factor as the authors' code ran it.
    Authors,
}

/// The value of every factor under one profile (see the module's table).
#[derive(Debug, Clone, PartialEq)]
pub struct Factors {
    /// Collection-time penalty (`None`: the env's).
    pub collection_penalty: Option<f64>,
    /// Rows kept of the online DQN's experience.
    pub window: DataWindow,
    /// Fading of the env.
    pub fading: Fading,
    /// The loss: quantile convention, conservative weight α and TD loss of DQN / CQL.
    pub loss: LossSettings,
    /// Data of one meta-epoch.
    pub budget: MetaBudget,
    /// Where the meta-training's query loss is taken.
    pub outer_loss: OuterLoss,
    /// Acting rule of the main rows.
    pub acting: &'static str,
    /// The fine-tune's Adam.
    pub finetune_optimiser: FinetuneOptimiser,
    /// The fine-tune's target network at step 0.
    pub finetune_target: FinetuneTarget,
    /// The fine-tune's rows.
    pub finetune_rows: FinetuneRows,
}

impl Profile {
    /// Both profiles.
    pub const ALL: [Profile; 2] = [Profile::Paper, Profile::Authors];

    /// The config name: `paper` or `authors`.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Paper => "paper",
            Profile::Authors => "authors",
        }
    }

    /// Its factors.
    pub fn factors(self) -> Factors {
        let paper = Factors {
            collection_penalty: None,
            window: DataWindow::Authors,
            fading: Fading::None,
            loss: LossSettings::default(),
            budget: MetaBudget::WholeSet,
            outer_loss: OuterLoss::Adapted,
            acting: "mean",
            finetune_optimiser: FinetuneOptimiser::One,
            finetune_target: FinetuneTarget::Copy,
            finetune_rows: FinetuneRows::SupportQuery,
        };
        match self {
            Profile::Paper => paper,
            Profile::Authors => Factors {
                collection_penalty: Some(1100.0),
                loss: LossSettings {
                    convention: LossConvention::Authors,
                    ..paper.loss
                },
                outer_loss: OuterLoss::Initial,
                finetune_optimiser: FinetuneOptimiser::PerMinibatchCtde,
                finetune_target: FinetuneTarget::Independent,
                finetune_rows: FinetuneRows::Support,
                ..paper
            },
        }
    }
}

crate::finetune::by_name!(Profile: "profile");
