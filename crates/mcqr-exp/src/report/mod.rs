//! The outputs of a reproduction: the per-cell rows ([`rows`]), Table I ([`table`]), the
//! figures ([`figures`]) and `report.md`, which judges every claim of the paper on our
//! numbers ([`claims`], [`curves`]).
//!
//! One aggregation rule ([`crate::stats`]): a cell is one (test task, seed) evaluation;
//! an algorithm's mean and 95% interval come from the crossed two-way random-effects model
//! over its cells; two algorithms are compared on their paired differences over the cells
//! they share, by the same rule. Everything but the rows is computed from the rows alone
//! ([`write_all`] writes them, reads them back and renders from what it read; [`rebuild`]
//! renders a finished run's rows again).

pub mod analysis;
mod cells;
pub mod claims;
pub mod curves;
pub mod did;
pub mod figures;
pub mod forest;
pub mod job;
pub mod plot;
mod render;
mod results;
pub mod rows;
pub mod table;

pub use cells::{META_PAIRS, SWEEP_PAIR, agg, find, is_meta_label, rows_at, units_of, value};
pub use job::ReportJob;
pub use render::{read_run, rebuild, rebuild_with, render, render_with, write_all};
pub use results::{Results, check_extra_rows, extra_rows, is_builtin_row, read_extra_rows};
