//! The crossed two-way random-effects summary of a measure over its cells: mean, components and interval.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::rule::{Design, Factor, Rule, effective_df};
use super::units::{LEVEL, Unit, t_quantile};

/// The variance components of the two-way model (moment estimates, truncated at 0), and
/// the mean squares they come from (NaN where the design has no such mean square).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Components {
    /// σ̂²_task = max(MS_T − MS_E, 0)/S (one seed: the one-way variance over tasks).
    pub task: f64,
    /// σ̂²_seed = max(MS_S − MS_E, 0)/T (one task: the one-way variance over seeds).
    pub seed: f64,
    /// σ̂²_res = MS_E.
    pub residual: f64,
    /// MS_T.
    pub ms_task: f64,
    /// MS_S.
    pub ms_seed: f64,
    /// MS_E.
    pub ms_residual: f64,
}

impl Components {
    fn none() -> Self {
        Components {
            task: f64::NAN,
            seed: f64::NAN,
            residual: f64::NAN,
            ms_task: f64::NAN,
            ms_seed: f64::NAN,
            ms_residual: f64::NAN,
        }
    }
}

/// Mean and 95% interval of μ under the crossed rule, with what the interval is made of.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Cells used (T·S of the complete rectangle).
    pub n: usize,
    /// Tasks T in the rectangle.
    pub tasks: usize,
    /// Seeds S in the rectangle.
    pub seeds: usize,
    /// Cells given but left out: non-finite, repeated, or outside the complete rectangle.
    pub dropped: usize,
    /// The mean x̄ of the rectangle (NaN when empty).
    pub mean: f64,
    /// Half-width of the 95% interval, t_{ν, 0.975}·√V (NaN without an interval).
    pub ci95: f64,
    /// ν.
    pub df: f64,
    /// V, the estimated variance of the mean.
    pub var: f64,
    /// Which interval the cells allowed.
    pub design: Design,
    /// The variance components.
    pub components: Components,
    /// The two parts of V of the crossed design, (tasks, seeds) ([`Summary::terms`]).
    #[serde(default = "nan_pair")]
    pub parts: (f64, f64),
    /// The rule of the interval.
    #[serde(default)]
    pub rule: Rule,
}

fn nan_pair() -> (f64, f64) {
    (f64::NAN, f64::NAN)
}

impl Summary {
    /// The summary of no cell (under the default rule).
    pub fn empty() -> Summary {
        Summary {
            n: 0,
            tasks: 0,
            seeds: 0,
            dropped: 0,
            mean: f64::NAN,
            ci95: f64::NAN,
            df: f64::NAN,
            var: f64::NAN,
            design: Design::Empty,
            components: Components::none(),
            parts: nan_pair(),
            rule: Rule::default(),
        }
    }

    /// The crossed interval of the cells `(unit, value)`: non-finite and repeated cells are
    /// left out, then the cells outside the complete rectangle ([`complete_rectangle`](crate::stats::cells::complete_rectangle)); the
    /// interval is `rule`'s.
    pub fn of_units(cells: &[(Unit, f64)], rule: Rule) -> Summary {
        // The first finite value of each cell.
        let mut kept: BTreeMap<Unit, f64> = BTreeMap::new();
        for &(u, x) in cells {
            if x.is_finite() {
                kept.entry(u).or_insert(x);
            }
        }
        let (tasks, seeds) = rectangle_of(&kept);
        let (t, s) = (tasks.len(), seeds.len());
        // grid[i][j]: task tasks[i], seed seeds[j].
        let mut grid = vec![vec![0.0; s]; t];
        let mut n = 0;
        for (&(task, seed), &x) in &kept {
            if let (Ok(i), Ok(j)) = (tasks.binary_search(&task), seeds.binary_search(&seed)) {
                grid[i][j] = x;
                n += 1;
            }
        }
        debug_assert_eq!(n, t * s);
        let mut out = Summary {
            n,
            tasks: t,
            seeds: s,
            dropped: cells.len() - n,
            rule,
            ..Summary::empty()
        };
        if n == 0 {
            return out;
        }
        let nf = n as f64;
        out.mean = grid.iter().flatten().sum::<f64>() / nf;
        if n == 1 {
            out.design = Design::Single;
            return out;
        }
        if t == 1 || s == 1 {
            // One-way over the factor that varies.
            let xs: Vec<f64> = grid.iter().flatten().copied().collect();
            let var = xs.iter().map(|x| (x - out.mean).powi(2)).sum::<f64>() / (nf - 1.0);
            out.var = var / nf;
            out.df = nf - 1.0;
            let mut c = Components::none();
            if s == 1 {
                out.design = Design::OverTasks;
                (c.task, c.ms_task) = (var, var * s as f64);
            } else {
                out.design = Design::OverSeeds;
                (c.seed, c.ms_seed) = (var, var * t as f64);
            }
            out.components = c;
            out.ci95 = t_quantile(0.5 + LEVEL / 2.0, out.df) * out.var.sqrt();
            return out;
        }
        let (tf, sf) = (t as f64, s as f64);
        let row: Vec<f64> = grid.iter().map(|r| r.iter().sum::<f64>() / sf).collect();
        let col: Vec<f64> = (0..s)
            .map(|j| grid.iter().map(|r| r[j]).sum::<f64>() / tf)
            .collect();
        let g = out.mean;
        let ms_t = sf * row.iter().map(|m| (m - g).powi(2)).sum::<f64>() / (tf - 1.0);
        let ms_s = tf * col.iter().map(|m| (m - g).powi(2)).sum::<f64>() / (sf - 1.0);
        let mut sse = 0.0;
        for (i, r) in grid.iter().enumerate() {
            for (j, x) in r.iter().enumerate() {
                sse += (x - row[i] - col[j] + g).powi(2);
            }
        }
        let ms_e = sse / ((tf - 1.0) * (sf - 1.0));
        let dropped = out.dropped;
        Summary {
            dropped,
            ..Summary::two_way(g, t, s, (ms_t, ms_s, ms_e), out.rule)
        }
    }

    /// The crossed interval of a T × S design (T, S ≥ 2) from its grand mean and mean
    /// squares (MS_T, MS_S, MS_E), under `rule`: what [`Summary::of_units`] computes once it
    /// has them.
    pub fn two_way(mean: f64, t: usize, s: usize, ms: (f64, f64, f64), rule: Rule) -> Summary {
        Summary::two_way_core(mean, t, s, ms, rule, true)
    }

    /// [`Summary::two_way`], with the effective ν of a t²-weighted rule (a bisection over
    /// t quantiles, for the report only) left NaN unless `effective_nu`.
    pub(super) fn two_way_core(
        mean: f64,
        t: usize,
        s: usize,
        (ms_t, ms_s, ms_e): (f64, f64, f64),
        rule: Rule,
        effective_nu: bool,
    ) -> Summary {
        let (tf, sf) = (t as f64, s as f64);
        let nf = tf * sf;
        let (df_t, df_s, df_e) = (tf - 1.0, sf - 1.0, (tf - 1.0) * (sf - 1.0));
        let mut out = Summary {
            n: t * s,
            tasks: t,
            seeds: s,
            mean,
            design: Design::TwoWay,
            rule,
            ..Summary::empty()
        };
        out.components = Components {
            task: (ms_t - ms_e).max(0.0) / sf,
            seed: (ms_s - ms_e).max(0.0) / tf,
            residual: ms_e,
            ms_task: ms_t,
            ms_seed: ms_s,
            ms_residual: ms_e,
        };
        match rule {
            Rule::Banerjee | Rule::Quadrature => {
                // The factor with fewer levels carries the residual through its means'
                // variance (under `quadrature` never below the residual's share); the other
                // factor's component is truncated at zero.
                let few = |ms: f64| {
                    if rule == Rule::Quadrature {
                        ms.max(ms_e)
                    } else {
                        ms
                    }
                };
                let (a, b) = if s <= t {
                    ((ms_t - ms_e).max(0.0) / nf, few(ms_s) / nf)
                } else {
                    (few(ms_t) / nf, (ms_s - ms_e).max(0.0) / nf)
                };
                out.parts = (a, b);
                out.var = a + b;
                out.ci95 = out.half_width(LEVEL);
                if effective_nu {
                    out.df = effective_df(out.ci95, out.var, df_t.min(df_s));
                }
            }
            Rule::Satterthwaite => {
                // The mean squares V combines, with their signs and degrees of freedom: a
                // component truncated at zero cancels against MS_E.
                let mut terms: Vec<(f64, f64)> = Vec::with_capacity(3);
                let (keep_t, keep_s) = (ms_t > ms_e, ms_s > ms_e);
                if keep_t {
                    terms.push((ms_t, df_t));
                }
                if keep_s {
                    terms.push((ms_s, df_s));
                }
                match (keep_t, keep_s) {
                    (true, true) => terms.push((-ms_e, df_e)),
                    (false, false) => terms.push((ms_e, df_e)),
                    _ => {}
                }
                let sum: f64 = terms.iter().map(|(m, _)| m).sum();
                out.var = sum / nf;
                out.df = if terms.len() == 1 {
                    terms[0].1
                } else {
                    sum * sum / terms.iter().map(|(m, d)| m * m / d).sum::<f64>()
                };
                let c = &out.components;
                out.parts = (c.task / tf, c.seed / sf + c.residual / nf);
                out.ci95 = t_quantile(0.5 + LEVEL / 2.0, out.df) * out.var.max(0.0).sqrt();
            }
        }
        out
    }

    /// Half-width of the two-sided interval at `level` (e.g. 0.90 for the equivalence
    /// test), same parts: under [`Rule::Banerjee`] and [`Rule::Quadrature`]
    /// √(t²_{T−1}·A + t²_{S−1}·B), under [`Rule::Satterthwaite`] and the one-way designs
    /// t_ν·√V.
    pub fn half_width(&self, level: f64) -> f64 {
        if !self.var.is_finite() || self.n < 2 {
            return f64::NAN;
        }
        let p = 0.5 + level / 2.0;
        if self.design == Design::TwoWay && self.rule.weighted() {
            let (a, b) = self.parts;
            let qt = t_quantile(p, self.tasks as f64 - 1.0);
            let qs = t_quantile(p, self.seeds as f64 - 1.0);
            return (qt * qt * a + qs * qs * b).sqrt();
        }
        t_quantile(p, self.df) * self.var.max(0.0).sqrt()
    }

    /// The two-sided p-value of μ = 0 that the interval implies: 1 − the largest level
    /// whose interval (by [`Summary::half_width`]) still excludes 0 (bisection on the
    /// level). 0 for a point interval away from 0, 1 at x̄ = 0; NaN without an interval.
    pub fn p_value(&self) -> f64 {
        if !(self.mean.is_finite() && self.ci95.is_finite()) {
            return f64::NAN;
        }
        let m = self.mean.abs();
        if m == 0.0 {
            return 1.0;
        }
        if self.ci95 == 0.0 {
            return 0.0;
        }
        // half_width grows with the level: find the level where it equals |x̄|.
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        if self.half_width(1.0 - 1e-15) < m {
            return 1e-15;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.half_width(mid) < m {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        1.0 - 0.5 * (lo + hi)
    }

    /// The two parts of V, (tasks, seeds): under [`Rule::Banerjee`] the task part
    /// σ̂²_task/T and the seed part MS_S/(T·S) (σ̂²_seed/S + σ̂²_res/(T·S)) when there are
    /// no more seeds than tasks (the mirror otherwise); under [`Rule::Quadrature`] the
    /// same with the seed part max(MS_S, MS_E)/(T·S); under [`Rule::Satterthwaite`]
    /// σ̂²_task/T and σ̂²_seed/S + σ̂²_res/(T·S). The one-way designs put all of V on their
    /// factor.
    pub fn terms(&self) -> (f64, f64) {
        match self.design {
            Design::TwoWay => self.parts,
            Design::OverTasks => (self.var, 0.0),
            Design::OverSeeds => (0.0, self.var),
            _ => (f64::NAN, f64::NAN),
        }
    }

    /// The factor whose estimated variance component contributes more to the variance of
    /// x̄: σ̂²_task/T against σ̂²_seed/S (moment estimates, truncated at 0, the same under
    /// every rule); [`Factor::Residual`] when both are estimated at 0. The one-way designs
    /// name their factor. None without an interval.
    pub fn dominant(&self) -> Option<Factor> {
        if !self.ci95.is_finite() {
            return None;
        }
        match self.design {
            Design::OverTasks => return Some(Factor::Tasks),
            Design::OverSeeds => return Some(Factor::Seeds),
            Design::TwoWay => {}
            _ => return None,
        }
        let c = &self.components;
        let (a, b) = (c.task / self.tasks as f64, c.seed / self.seeds as f64);
        if !(a.is_finite() && b.is_finite()) {
            return None;
        }
        Some(if a == 0.0 && b == 0.0 {
            Factor::Residual
        } else if a >= b {
            Factor::Tasks
        } else {
            Factor::Seeds
        })
    }

    /// The seeds S′ with which the observed mean would make the 95% interval exclude 0,
    /// the tasks and the variance components staying as estimated: the smallest S′ > S
    /// whose half-width (same rule, the seed part scaled by S/S′ and its quantile taken at
    /// S′ − 1 degrees of freedom) falls below |x̄|. `None` when the interval already
    /// excludes 0, without an interval, when x̄ = 0, or when the task part alone keeps the
    /// interval over 0 (more seeds alone cannot do it).
    pub fn seeds_needed(&self) -> Option<usize> {
        if !(self.ci95.is_finite() && self.mean != 0.0) || self.ci95 < self.mean.abs() {
            return None;
        }
        let (a, b) = match self.design {
            Design::TwoWay => self.terms(),
            Design::OverSeeds => (0.0, self.var),
            _ => return None,
        };
        let s = self.seeds as f64;
        let per_seed = b * s;
        let quad = self.rule.weighted() || self.design == Design::OverSeeds;
        let half = |s2: f64| -> f64 {
            if quad {
                let qt = if a > 0.0 {
                    t_quantile(0.975, self.tasks as f64 - 1.0)
                } else {
                    0.0
                };
                let qs = t_quantile(0.975, s2 - 1.0);
                (qt * qt * a + qs * qs * per_seed / s2).sqrt()
            } else {
                // Satterthwaite: this ν (it grows with S′, so this errs towards more seeds).
                t_quantile(0.975, self.df) * (a + per_seed / s2).sqrt()
            }
        };
        let target = self.mean.abs();
        const MAX: f64 = 1e6;
        // No S′ up to MAX gets below the target (or the half-width is NaN).
        if half(MAX).partial_cmp(&target).is_none_or(|o| o.is_ge()) {
            return None;
        }
        // The half-width falls with S′: bisect for the first S′ below the target.
        let (mut lo, mut hi) = (s, MAX);
        while hi - lo > 1.0 {
            let mid = ((lo + hi) / 2.0).floor();
            if half(mid) < target {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Some((hi as usize).max(self.seeds + 1))
    }

    /// Lower end of the 95% interval (the mean when there is no interval).
    pub fn lo(&self) -> f64 {
        if self.ci95.is_finite() {
            self.mean - self.ci95
        } else {
            self.mean
        }
    }

    /// Upper end of the 95% interval (the mean when there is no interval).
    pub fn hi(&self) -> f64 {
        if self.ci95.is_finite() {
            self.mean + self.ci95
        } else {
            self.mean
        }
    }

    /// `mean ± half-width` with `digits` decimals (`mean` alone when there is no interval,
    /// `n/a` when empty).
    pub fn fmt(&self, digits: usize) -> String {
        if !self.mean.is_finite() {
            "n/a".into()
        } else if self.ci95.is_finite() {
            format!("{:.*} ± {:.*}", digits, self.mean, digits, self.ci95)
        } else {
            format!("{:.*}", digits, self.mean)
        }
    }

    /// What the interval rests on, for a report: `10 tasks × 3 seeds, ν = 8.4, tasks
    /// dominate`, plus the rule when it is not the crossed one and the cells left out.
    pub fn basis(&self) -> String {
        let mut s = format!("{} tasks × {} seeds", self.tasks, self.seeds);
        if self.df.is_finite() {
            s.push_str(&format!(", ν = {:.1}", self.df));
        }
        if let Some(f) = self.dominant() {
            s.push_str(&match f {
                Factor::Residual => ", residual only".to_string(),
                f => format!(", {} dominate", f.word()),
            });
        }
        if self.design != Design::TwoWay {
            s.push_str(&format!(" ({})", self.design.words()));
        }
        if self.dropped > 0 {
            s.push_str(&format!(
                "; {} cell(s) left out (non-finite or outside the complete rectangle)",
                self.dropped
            ));
        }
        s
    }
}

pub(super) fn rectangle_of(cells: &BTreeMap<Unit, f64>) -> (Vec<usize>, Vec<usize>) {
    let mut tasks: Vec<usize> = cells.keys().map(|(t, _)| *t).collect();
    let mut seeds: Vec<usize> = cells.keys().map(|(_, s)| *s).collect();
    tasks.sort_unstable();
    tasks.dedup();
    seeds.sort_unstable();
    seeds.dedup();
    if cells.len() == tasks.len() * seeds.len() {
        return (tasks, seeds);
    }
    let has = |t: usize, s: usize| cells.contains_key(&(t, s));
    loop {
        let miss_t: Vec<usize> = tasks
            .iter()
            .map(|&t| seeds.iter().filter(|&&s| !has(t, s)).count())
            .collect();
        if miss_t.iter().all(|&m| m == 0) {
            return (tasks, seeds);
        }
        let miss_s: Vec<usize> = seeds
            .iter()
            .map(|&s| tasks.iter().filter(|&&t| !has(t, s)).count())
            .collect();
        // (share missing, −present lost, task first, index): the largest is removed.
        let key = |miss: usize, len: usize, is_task: bool, idx: usize| {
            (
                miss as f64 / len as f64,
                -((len - miss) as i64),
                is_task,
                idx,
            )
        };
        let best_t = (0..tasks.len())
            .map(|i| (key(miss_t[i], seeds.len(), true, tasks[i]), i))
            .max_by(|a, b| a.0.partial_cmp(&b.0).expect("finite shares"));
        let best_s = (0..seeds.len())
            .map(|j| (key(miss_s[j], tasks.len(), false, seeds[j]), j))
            .max_by(|a, b| a.0.partial_cmp(&b.0).expect("finite shares"));
        match (best_t, best_s) {
            (Some((kt, i)), Some((ks, j))) => {
                if kt.partial_cmp(&ks) == Some(std::cmp::Ordering::Less) {
                    seeds.remove(j);
                } else {
                    tasks.remove(i);
                }
            }
            _ => return (Vec::new(), Vec::new()),
        }
    }
}
