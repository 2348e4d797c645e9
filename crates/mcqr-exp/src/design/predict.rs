//! The predicted interval half-width of a design, and its power and probability of equivalence by simulation.

use super::claims::{ClaimSpec, DECIDES, DRAWS};
use super::pilot::Pilot;
use crate::stats::{Rule, Summary, t_quantile};

/// What one design predicts for one claim.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// The expected 95% half-width (the rule at the expected mean squares).
    pub half: f64,
    /// The mean 95% half-width of the simulated intervals.
    pub mean_half: f64,
    /// The standard deviation of the estimate.
    pub sd: f64,
    /// Chance the 95% interval excludes 0 the claimed way when the effect is δ.
    pub power_delta: f64,
    /// The same at the paper's size (None where the paper states none).
    pub power_paper: Option<f64>,
    /// Where the run's own 95% interval lies beyond δ the claimed way: that lower end
    /// (the smallest effect the run allows) and the power there.
    pub power_lower: Option<(f64, f64)>,
    /// Chance the 90% interval lies inside ±δ when the effect is 0.
    pub equivalence: f64,
}

impl Prediction {
    /// Power at δ or probability of equivalence ≥ [`DECIDES`]; unless `delta_only`, also
    /// power ≥ [`DECIDES`] at the run's own lower 95% bound where that exceeds δ (an effect
    /// the run has already shown to be at least that large).
    pub fn decides(&self, delta_only: bool) -> bool {
        self.power_delta >= DECIDES
            || self.equivalence >= DECIDES
            || (!delta_only && self.power_lower.is_some_and(|(_, p)| p >= DECIDES))
    }

    /// Power ≥ [`DECIDES`] at the paper's size: the interval excludes 0 with that chance if
    /// the paper's effect is true and, the interval being symmetric, excludes the paper's
    /// size with the same chance if there is no effect. The design answers "is the effect as
    /// large as the paper's?" either way.
    pub fn answers_paper(&self) -> bool {
        self.power_paper.is_some_and(|p| p >= DECIDES)
    }
}

/// A small deterministic generator (SplitMix64) with normal and χ² draws, so that every
/// run of `design` prints the same numbers.
pub(super) struct Rng(pub(super) u64);

impl Rng {
    pub(super) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1).
    pub(super) fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    pub(super) fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// Gamma(shape, 1) by Marsaglia and Tsang (shape < 1 by the u^(1/shape) boost).
    fn gamma(&mut self, shape: f64) -> f64 {
        if shape < 1.0 {
            let u = self.uniform();
            return self.gamma(shape + 1.0) * u.powf(1.0 / shape);
        }
        let d = shape - 1.0 / 3.0;
        let c = 1.0 / (9.0 * d).sqrt();
        loop {
            let x = self.normal();
            let v = (1.0 + c * x).powi(3);
            if v <= 0.0 {
                continue;
            }
            let u = self.uniform();
            if u.ln() < 0.5 * x * x + d - d * v + d * v.ln() {
                return d * v;
            }
        }
    }

    /// χ²_df / df.
    fn chi2_mean(&mut self, df: f64) -> f64 {
        2.0 * self.gamma(df / 2.0) / df
    }
}

/// The half-width at `level` of a T × S design under `rule` from its mean squares: for
/// the t²-weighted rules, what [`Summary::half_width`] computes from the parts
/// [`Summary::two_way`] forms, with the quantiles `q = (t_{T−1}, t_{S−1})` at that level
/// passed in (the same for every draw); otherwise [`Summary::two_way`] itself.
pub(super) fn half_of(
    rule: Rule,
    t: usize,
    s: usize,
    ms: (f64, f64, f64),
    q: (f64, f64),
    level: f64,
) -> f64 {
    let (ms_t, ms_s, ms_e) = ms;
    let nf = (t * s) as f64;
    let few = |m: f64| {
        if rule == Rule::Quadrature {
            m.max(ms_e)
        } else {
            m
        }
    };
    match rule {
        Rule::Banerjee | Rule::Quadrature => {
            let (a, b) = if s <= t {
                ((ms_t - ms_e).max(0.0) / nf, few(ms_s) / nf)
            } else {
                (few(ms_t) / nf, (ms_s - ms_e).max(0.0) / nf)
            };
            (q.0 * q.0 * a + q.1 * q.1 * b).sqrt()
        }
        _ => Summary::two_way(0.0, t, s, ms, rule).half_width(level),
    }
}

/// Predicts `spec` (components `p`) for T × S × `episodes` under `rule` with δ `delta`.
pub fn predict(
    p: &Pilot,
    spec: &ClaimSpec,
    t: usize,
    s: usize,
    episodes: usize,
    delta: f64,
    rule: Rule,
) -> Option<Prediction> {
    if t < 2 || s < 2 || (spec.per_seed() && s < crate::report::claims::MIN_SEEDS) {
        return None;
    }
    let (tf, sf) = (t as f64, s as f64);
    let res = p.residual_at(episodes);
    let e_ms = (res + sf * p.task, res + tf * p.seed_upper, res);
    let half = Summary::two_way(0.0, t, s, e_ms, rule).ci95;
    let var = p.task / tf + p.seed_upper / sf + res / (tf * sf);
    let sd = var.sqrt();
    let (df_t, df_s, df_e) = (tf - 1.0, sf - 1.0, (tf - 1.0) * (sf - 1.0));
    let q95 = (t_quantile(0.975, df_t), t_quantile(0.975, df_s));
    let q90 = (t_quantile(0.95, df_t), t_quantile(0.95, df_s));
    // The same draws for every design and claim (common random numbers).
    let mut rng = Rng(0x5EED_DE51_6E00_0001);
    let lower = (p.lower.is_finite() && p.lower > delta).then_some(p.lower);
    let (mut hit_delta, mut hit_paper, mut hit_lower, mut equiv) = (0usize, 0usize, 0usize, 0usize);
    let mut sum_half = 0.0;
    for _ in 0..DRAWS {
        let z = rng.normal() * sd;
        let ms = (
            e_ms.0 * rng.chi2_mean(df_t),
            e_ms.1 * rng.chi2_mean(df_s),
            e_ms.2 * rng.chi2_mean(df_e),
        );
        let h95 = half_of(rule, t, s, ms, q95, 0.95);
        let h90 = half_of(rule, t, s, ms, q90, 0.90);
        sum_half += h95;
        if let Some(l) = lower
            && l + z - h95 > 0.0
        {
            hit_lower += 1;
        }
        // Claimed greater: the interval excludes 0 from above.
        if delta + z - h95 > 0.0 {
            hit_delta += 1;
        }
        if let Some(g) = spec.paper
            && g + z - h95 > 0.0
        {
            hit_paper += 1;
        }
        if z.abs() + h90 < delta {
            equiv += 1;
        }
    }
    let n = DRAWS as f64;
    Some(Prediction {
        half,
        mean_half: sum_half / n,
        sd,
        power_delta: hit_delta as f64 / n,
        power_paper: spec.paper.map(|_| hit_paper as f64 / n),
        power_lower: lower.map(|l| (l, hit_lower as f64 / n)),
        equivalence: equiv as f64 / n,
    })
}
