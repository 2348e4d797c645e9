//! The one aggregation rule of the experiment: a crossed two-way random-effects interval.
//!
//! **The design is crossed.** Every algorithm is evaluated on the same T test tasks × S
//! seeds. Cells share a task effect (every seed fine-tunes on the same test dataset) and a
//! seed effect (within a seed every task starts from the same meta-learned θ and the seed's
//! random streams), so the T·S cells are not independent units. A value per cell is
//! modelled as
//!
//! ```text
//! x_ts = μ + a_t + b_s + e_ts,   a_t ~ (0, σ²_task), b_s ~ (0, σ²_seed), e_ts ~ (0, σ²_res)
//! ```
//!
//! with one observation per cell (two-way ANOVA without replication).
//!
//! **Interval for μ** ([`Summary::of_units`]), from the mean squares
//! MS_T = S·Σ_t (x̄_t· − x̄)²/(T − 1), MS_S = T·Σ_s (x̄_·s − x̄)²/(S − 1) and
//! MS_E = Σ (x_ts − x̄_t· − x̄_·s + x̄)²/((T − 1)(S − 1)). The variance of x̄ is
//! σ²_task/T + σ²_seed/S + σ²_res/(T·S). With no more seeds than tasks (S ≤ T, every run
//! of the experiment) the default rule, [`Rule::Banerjee`] (Banerjee's conservative
//! t²-weighted sum, without any floor), estimates it in two parts,
//!
//! ```text
//! A = max(MS_T − MS_E, 0)/(T·S)   (σ̂²_task/T, on T − 1 degrees of freedom)
//! B = MS_S/(T·S)                  (the seed means' variance / S = σ̂²_seed/S + σ̂²_res/(T·S),
//!                                  on S − 1 degrees of freedom)
//! x̄ ± √(t²_{T−1, 0.975}·A + t²_{S−1, 0.975}·B)
//! ```
//!
//! (mirrored when S > T: A = MS_T/(T·S), B = max(MS_S − MS_E, 0)/(T·S)). Each part gets
//! the t quantile of its own degrees of freedom, so a factor measured on few levels keeps
//! its wide quantile whatever its mean square happens to be, and the factor with fewer
//! levels carries the residual, so the part on few degrees of freedom is never truncated.
//! The ν a report prints is the effective one, t_ν·√(A + B) = the half-width. The rule was
//! chosen by the coverage-and-width simulation of this module's tests (2,000 replicates in
//! each of 72 settings, T ∈ {10, 30, 100}, S ∈ {3, 5, 10, 20}, seed effect 0 included),
//! which prints the table for every rule.
//!
//! [`Rule::Satterthwaite`] is the textbook alternative, V = (max(MS_T, MS_E) +
//! max(MS_S, MS_E) − MS_E)/(T·S) and t_ν·√V with ν by Satterthwaite over the mean squares
//! V combines (a component truncated at zero cancels against MS_E); it under-covers with
//! few seeds, because when MS_S falls below MS_E by chance the seed term leaves V and ν
//! jumps to T − 1, while x̄'s seed error is independent of how close the seed means are.
//! [`Rule::Quadrature`] is Banerjee's sum with the seeds' part floored at the residual's
//! share, max(MS_S, MS_E)/(T·S); the floor adds only width. Both are named options of
//! `mcqr-cli report --interval` and the report's sensitivity column, never the default.
//!
//! With one seed (S = 1) the rule is the one-way interval over the tasks (V = s²/T,
//! ν = T − 1: the seed effect cannot be separated from μ and is not in the interval), with
//! one task (T = 1) the one-way interval over the seeds; [`Design`] says which. t
//! quantiles are computed (statrs), not read from a table.
//!
//! **Cells.** Non-finite values (e.g. the power of a policy that never transmitted) are
//! left out, and so is every cell outside the largest complete rectangle of tasks × seeds
//! the greedy rule of [`complete_rectangle`] finds; [`Summary::dropped`] counts them, and
//! every printed interval says so.
//!
//! **Comparisons** ([`paired`]): the same rule on the paired differences a − b over the
//! (task, seed) cells both have.
//!
//! **Verdicts** ([`Verdict::of_part`], [`Verdict::all`]): a claim of k comparisons is
//! *supported* when every comparison's 95% interval excludes 0 the claimed way
//! (intersection–union: no correction needed), *contradicted* when at least one
//! comparison points the other way with a Holm-adjusted p-value ≤ 0.05 ([`holm`] over the
//! family of claims the analysis plan names; each p-value is the two-sided one the rule's
//! interval implies, [`Summary::p_value`]), *inconclusive* otherwise. Point estimates alone
//! never support a claim.

mod cells;
mod rule;
mod summary;
mod units;
mod verdict;

pub use cells::{complete_rectangle, paired, paired_differences};
pub use rule::{Design, Factor, Rule};
pub use summary::{Components, Summary};
pub use units::{LEVEL, Unit, t_quantile};
pub use verdict::{Claimed, Verdict, bonferroni_level, holm};

#[cfg(test)]
mod tests;
