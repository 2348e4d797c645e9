//! Designs that decide (design §5.4): from the variance components of a finished run's
//! paired differences and the calibrated cost model, each candidate design's expected
//! interval, power and probability of equivalence per claim, and its CPU and wall time.
//!
//! **Components.** Each claim is one paired comparison a − b per (test task, seed) cell,
//! modelled as in [`crate::stats`]: d_ts = μ + a_t + b_s + e_ts. From the run's two-way mean
//! squares (MS_T, MS_S, MS_E on T − 1, S − 1 and (T − 1)(S − 1) degrees of freedom):
//! σ̂²_task = max(MS_T − MS_E, 0)/S, σ̂²_res = MS_E, and for the seeds — whose component
//! with 3 seeds is barely identified — not the point estimate but the **upper 95%
//! confidence bound** from MS_S's χ²_{S−1} distribution,
//!
//! ```text
//! σ²_seed,upper = max(((S − 1)·MS_S / χ²_{S−1, 0.025} − MS_E) / T, 0)
//! ```
//!
//! **Prediction** for T′ tasks × S′ seeds × e′ episodes: the expected mean squares
//! E\[MS_T\] = σ²_res + S′σ²_task, E\[MS_S\] = σ²_res + T′σ²_seed, E\[MS_E\] = σ²_res, put into the
//! analysis plan's interval rule (its `rule`, by default Banerjee's; with the t quantiles of T′ − 1 and S′ − 1
//! degrees of freedom), give the expected 95% half-width. Power and equivalence come from
//! the sampling distribution of the rule's interval under the normal model, by simulation
//! (the grand mean and the three mean squares are independent: x̄ ~ N(μ, σ²_task/T′ +
//! σ²_seed/S′ + σ²_res/(T′S′)), MS ~ E\[MS\]·χ²_ν/ν): **power** is the chance the 95%
//! interval excludes 0 the claimed way when the true effect is δ (or the paper's size),
//! **equivalence** the chance the 90% interval lies inside ±δ (TOST at 5%) when it is 0.
//! A claim is *decided* by a design when its power at δ or its probability of equivalence
//! is at least 0.8.
//!
//! **Episodes.** A cell's residual holds its episodes' noise, which the rows do not
//! separate from the rest (a cell's rows are its episodes' means). The prediction is
//! therefore conservative both ways: with fewer episodes than the pilot's e₀ the whole
//! residual is scaled by e₀/e′ (as if it all were episode noise), with more it is kept (as
//! if none were).
//!
//! **Cost.** Each candidate is the base configuration with its tasks, seeds, episodes and
//! evaluated curve epochs set (no Fig. 2 sweeps), planned as `reproduce` would
//! ([`Plan::build`](crate::plan::Plan::build)); its jobs' seconds come from the cost model calibrated on a run's job
//! profiles ([`Calibration`](crate::plan::estimate::Calibration)), its wall time from the executor's rule on N cores
//! ([`estimate::wall_s`](crate::plan::estimate::wall_s)).

mod answer;
mod candidates;
mod claims;
mod pilot;
mod predict;
mod question;

pub use answer::{epochs_text, same_kind};
pub use candidates::{Answer, Candidate, Curves, Learners, Request, Shape, run};
pub use claims::{
    CLAIMS, ClaimSpec, DECIDES, DEFAULT_CLAIMS, DRAWS, PAPER_META_GAP, Read, claim, deltas_of,
};
pub use pilot::{Pilot, check_run_dir, read_run};
pub use predict::{Prediction, predict};
pub use question::Question;

#[cfg(test)]
mod tests;
