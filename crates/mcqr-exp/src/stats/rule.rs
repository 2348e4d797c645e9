//! The design of a measure, its factors, and the interval rule of every mean and comparison.

use serde::{Deserialize, Serialize};

use super::units::{LEVEL, t_quantile};

/// Which interval the cells allowed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Design {
    /// T ≥ 2 tasks × S ≥ 2 seeds: the crossed two-way interval.
    TwoWay,
    /// One seed: the one-way interval over the tasks (the seed effect is not in it).
    OverTasks,
    /// One task: the one-way interval over the seeds (the task effect is not in it).
    OverSeeds,
    /// One cell: a value, no interval.
    Single,
    /// No finite cell.
    Empty,
}

impl Design {
    /// How a report names the rule behind an interval.
    pub fn words(self) -> &'static str {
        match self {
            Design::TwoWay => "crossed tasks × seeds",
            Design::OverTasks => "one seed: one-way over tasks, seed effect not in the interval",
            Design::OverSeeds => "one task: one-way over seeds, task effect not in the interval",
            Design::Single => "one cell: no interval",
            Design::Empty => "no finite cell",
        }
    }
}

/// The factor whose term is the largest part of V.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Factor {
    /// σ̂²_task/T: more test tasks narrow the interval most.
    Tasks,
    /// σ̂²_seed/S: more seeds narrow the interval most.
    Seeds,
    /// Both effects estimated at 0: only σ̂²_res/(T·S) is left, and more of either helps.
    Residual,
}

impl Factor {
    /// `tasks`, `seeds` or `residual`.
    pub fn word(self) -> &'static str {
        match self {
            Factor::Tasks => "tasks",
            Factor::Seeds => "seeds",
            Factor::Residual => "residual",
        }
    }
}

/// How the crossed design's interval combines its two factors.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rule {
    /// The default: Banerjee's conservative t²-weighted sum of the task and the seed part,
    /// without any floor. With no more seeds than tasks, A = max(MS_T − MS_E, 0)/(T·S)
    /// (σ̂²_task/T) and B = MS_S/(T·S) (the seed means' variance over S, which holds the
    /// residual: σ̂²_seed/S + σ̂²_res/(T·S)); mirrored when there are more seeds than tasks
    /// (A = MS_T/(T·S), B = max(MS_S − MS_E, 0)/(T·S)). Half-width √(t²_{T−1}·A + t²_{S−1}·B):
    /// each part with the quantile of its own degrees of freedom.
    #[default]
    Banerjee,
    /// V = (max(MS_T, MS_E) + max(MS_S, MS_E) − MS_E)/(T·S) and t_ν·√V with ν by
    /// Satterthwaite over the mean squares V combines (for this balanced design what REML
    /// with Satterthwaite's ν gives). Under-covers with few seeds (a seed component
    /// truncated at zero takes the seed term out of V and ν up to T − 1).
    Satterthwaite,
    /// The earlier default, kept as a named option: Banerjee's sum with the part of the
    /// factor with fewer levels floored at the residual's share, B = max(MS_S, MS_E)/(T·S).
    /// The floor only adds width.
    Quadrature,
}

impl Rule {
    /// Every rule, the default first.
    pub const ALL: [Rule; 3] = [Rule::Banerjee, Rule::Satterthwaite, Rule::Quadrature];

    /// `banerjee`, `satterthwaite` or `quadrature`.
    pub fn name(self) -> &'static str {
        match self {
            Rule::Banerjee => "banerjee",
            Rule::Satterthwaite => "satterthwaite",
            Rule::Quadrature => "quadrature",
        }
    }

    /// The rule named `name`.
    pub fn from_name(name: &str) -> Option<Rule> {
        Rule::ALL.into_iter().find(|r| r.name() == name)
    }

    /// Whether the half-width is the t²-weighted sum of two parts (each with its own
    /// quantile) rather than one t_ν·√V.
    pub(super) fn weighted(self) -> bool {
        matches!(self, Rule::Banerjee | Rule::Quadrature)
    }

    /// How a report states the rule.
    pub fn words(self) -> &'static str {
        match self {
            Rule::Banerjee => {
                "crossed two-way random-effects interval by Banerjee's conservative t²-weighted sum, without any floor: x̄ ± √(t²_{T−1}·max(MS_T − MS_E, 0)/(T·S) + t²_{S−1}·MS_S/(T·S)), each factor's part with the t quantile of its own degrees of freedom (mirrored when there are more seeds than tasks)"
            }
            Rule::Satterthwaite => {
                "crossed two-way random-effects interval with Satterthwaite's ν: x̄ ± t_ν·√V, V = (max(MS_T, MS_E) + max(MS_S, MS_E) − MS_E)/(T·S)"
            }
            Rule::Quadrature => {
                "crossed two-way random-effects interval, Banerjee's t²-weighted sum with the seeds' part floored at the residual's share: x̄ ± √(t²_{T−1}·max(MS_T − MS_E, 0)/(T·S) + t²_{S−1}·max(MS_S, MS_E)/(T·S)) (mirrored when there are more seeds than tasks)"
            }
        }
    }
}

/// The ν with t_{ν, 0.975}·√`var` = `half` (so a report can state one ν for an interval
/// whose parts have their own quantiles), at least `floor`; bisection on log ν. A point
/// interval (V = 0: every cell equal, e.g. a difference of two identical learners) holds
/// for every ν and reports `floor`.
pub(super) fn effective_df(half: f64, var: f64, floor: f64) -> f64 {
    if half == 0.0 && var == 0.0 {
        return floor;
    }
    if !(half > 0.0 && var > 0.0) {
        return f64::NAN;
    }
    let want = half / var.sqrt();
    let q = |nu: f64| t_quantile(0.5 + LEVEL / 2.0, nu);
    if q(1e6) >= want {
        return 1e6;
    }
    let (mut lo, mut hi) = (floor.max(1e-3).ln(), 1e6f64.ln());
    if q(lo.exp()) <= want {
        return lo.exp();
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if q(mid.exp()) > want {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}
