//! The paper's claims, each judged on paired differences over the (test task, seed)
//! cells by the crossed rule of [`crate::stats`], with three answers per claim, each from
//! the same rule and the analysis plan ([`crate::report::analysis`]):
//!
//! 1. **Direction**: *supported* when every comparison's 95% interval excludes 0 the
//!    claimed way (intersection–union), *contradicted* when some comparison points the
//!    other way with a Holm-adjusted p-value ≤ 0.05 (Holm over every comparison of the
//!    plan's family of claims), *inconclusive* otherwise.
//! 2. **The paper's size**, where the paper reports the effect (Table I's gaps between
//!    the algorithms it lists; Fig. 1's ≈ 20 against > 50 epochs): excluded from or inside
//!    the 95% interval.
//! 3. **Practical equivalence**: two one-sided tests at 5% with the plan's δ for the
//!    metric: "no effect as large as δ" when the 90% interval lies inside ±δ.
//!
//! A comparison whose treatment is made once per seed gets none of them with fewer than
//! 3 seeds: it shows its estimate and "needs ≥ 3 seeds".

mod judge;
mod parts;
mod text;
mod types;

pub use judge::{judge, judge_with};
pub use text::{comparison_label, markdown, rule_text};
pub use types::{
    Claim, ClaimEquivalence, ClaimSize, Comparison, LateShare, MIN_SEEDS, Measure, PaperSize,
    ReadoutCheck, RuleInterval, RuleVerdict, SizeAnswer, per_seed_treatment,
};
