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
//! E[MS_T] = σ²_res + S′σ²_task, E[MS_S] = σ²_res + T′σ²_seed, E[MS_E] = σ²_res, put into the
//! analysis plan's interval rule (its `rule`, by default Banerjee's; with the t quantiles of T′ − 1 and S′ − 1
//! degrees of freedom), give the expected 95% half-width. Power and equivalence come from
//! the sampling distribution of the rule's interval under the normal model, by simulation
//! (the grand mean and the three mean squares are independent: x̄ ~ N(μ, σ²_task/T′ +
//! σ²_seed/S′ + σ²_res/(T′S′)), MS ~ E[MS]·χ²_ν/ν): **power** is the chance the 95%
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
//! ([`Plan::build`]); its jobs' seconds come from the cost model calibrated on a run's job
//! profiles ([`Calibration`]), its wall time from the executor's rule on N cores
//! ([`estimate::wall_s`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use statrs::distribution::{ChiSquared, ContinuousCDF};
use uav_env::Metric;

use crate::config::ExperimentConfig;
use crate::pipeline::Layout;
use crate::plan::Plan;
use crate::plan::estimate::{self, Calibration};
use crate::report::analysis::AnalysisPlan;
use crate::report::{Results, find, rows_at, units_of};
use crate::stats::{Rule, Summary, Unit, paired_differences, t_quantile, with_rule};

/// The paper's meta − plain gap in return (÷1000) at Table I's epoch.
pub const PAPER_META_GAP: f64 = 0.6;
/// Power or probability of equivalence at which a design decides a claim.
pub const DECIDES: f64 = 0.8;
/// Simulated intervals per (design, claim).
pub const DRAWS: usize = 4000;

/// What a claim compares per cell, with the epochs of the analysis plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Read {
    /// The normalized return at the plan's read-out epoch.
    Readout,
    /// The mean normalized return over the plan's early window (every epoch evaluated).
    Early,
    /// The mean normalized return over the plan's area window.
    Area,
}

impl Read {
    fn window(self, plan: &AnalysisPlan) -> [usize; 2] {
        match self {
            Read::Readout => [plan.readout_epoch, plan.readout_epoch],
            Read::Early => plan.early_window,
            Read::Area => plan.area_window,
        }
    }

    fn name(self, plan: &AnalysisPlan) -> String {
        match (self, self.window(plan)) {
            (Read::Readout, [e, _]) => format!("return at epoch {e}"),
            (_, [a, b]) => format!("mean return over epochs {a}–{b}"),
        }
    }

    /// The epochs it needs evaluated.
    fn epochs(self, plan: &AnalysisPlan) -> Vec<usize> {
        let [a, b] = self.window(plan);
        (a..=b).collect()
    }
}

/// A claim `design` can size: a − b, claimed greater than 0.
#[derive(Debug, Clone, PartialEq)]
pub struct ClaimSpec {
    /// Its name on the command line.
    pub id: &'static str,
    /// Row label of a.
    pub a: &'static str,
    /// Row label of b.
    pub b: &'static str,
    /// What is compared.
    pub read: Read,
    /// The analysis plan's metric of its δ (`return`, `area`).
    pub delta_key: &'static str,
    /// The paper's size of the effect, where the paper states it.
    pub paper: Option<f64>,
}

impl ClaimSpec {
    /// `a − b, what` under the analysis plan `plan`.
    pub fn words(&self, plan: &AnalysisPlan) -> String {
        format!("{} − {}, {}", self.a, self.b, self.read.name(plan))
    }

    /// Whether a and b differ in something made once per seed (needs ≥ 3 seeds).
    fn per_seed(&self) -> bool {
        crate::report::claims::per_seed_treatment(self.a, self.b)
    }

    fn slugs(&self) -> [String; 2] {
        [slug(self.a), slug(self.b)]
    }
}

/// A row label's file-system name (`M-CTDE-CQR` → `m-ctde-cqr`).
fn slug(label: &str) -> String {
    label.to_ascii_lowercase()
}

/// Every claim `design` sizes.
pub const CLAIMS: [ClaimSpec; 10] = [
    ClaimSpec {
        id: "meta-return-ctde",
        a: "M-CTDE-CQR",
        b: "CTDE-CQR",
        read: Read::Readout,
        delta_key: "return",
        paper: Some(PAPER_META_GAP),
    },
    ClaimSpec {
        id: "meta-return-i",
        a: "M-I-CQR",
        b: "I-CQR",
        read: Read::Readout,
        delta_key: "return",
        paper: Some(PAPER_META_GAP),
    },
    ClaimSpec {
        id: "meta-early-ctde",
        a: "M-CTDE-CQR",
        b: "CTDE-CQR",
        read: Read::Early,
        delta_key: "area",
        paper: None,
    },
    ClaimSpec {
        id: "meta-early-i",
        a: "M-I-CQR",
        b: "I-CQR",
        read: Read::Early,
        delta_key: "area",
        paper: None,
    },
    ClaimSpec {
        id: "meta-area-ctde",
        a: "M-CTDE-CQR",
        b: "CTDE-CQR",
        read: Read::Area,
        delta_key: "area",
        paper: None,
    },
    ClaimSpec {
        id: "meta-area-i",
        a: "M-I-CQR",
        b: "I-CQR",
        read: Read::Area,
        delta_key: "area",
        paper: None,
    },
    ClaimSpec {
        id: "cqr-cql-ctde",
        a: "CTDE-CQR",
        b: "CTDE-CQL",
        read: Read::Readout,
        delta_key: "return",
        paper: None,
    },
    ClaimSpec {
        id: "cqr-cql-i",
        a: "I-CQR",
        b: "I-CQL",
        read: Read::Readout,
        delta_key: "return",
        paper: None,
    },
    ClaimSpec {
        id: "cql-dqn-ctde",
        a: "CTDE-CQL",
        b: "CTDE-DQN",
        read: Read::Readout,
        delta_key: "return",
        paper: None,
    },
    ClaimSpec {
        id: "cql-dqn-i",
        a: "I-CQL",
        b: "I-DQN",
        read: Read::Readout,
        delta_key: "return",
        paper: None,
    },
];

/// The claims sized when none are named: every one but the areas over 1–20.
pub const DEFAULT_CLAIMS: [&str; 8] = [
    "meta-return-ctde",
    "meta-return-i",
    "meta-early-ctde",
    "meta-early-i",
    "cqr-cql-ctde",
    "cqr-cql-i",
    "cql-dqn-ctde",
    "cql-dqn-i",
];

/// The claim named `id`, or an error naming `flag` and the allowed names.
pub fn claim(id: &str, flag: &str) -> Result<&'static ClaimSpec> {
    CLAIMS.iter().find(|c| c.id == id).with_context(|| {
        format!(
            "{flag} {id:?}: not a claim design sizes; allowed: {}",
            CLAIMS.iter().map(|c| c.id).collect::<Vec<_>>().join(", ")
        )
    })
}

/// The analysis plan's δ per metric, by its name in `analysis.toml` (`return`, `area`, …).
pub fn deltas_of(plan: &AnalysisPlan) -> BTreeMap<String, f64> {
    let d = &plan.delta;
    [
        ("return", d.ret),
        ("cvar", d.cvar),
        ("violations", d.violations),
        ("aoi", d.aoi),
        ("power", d.power),
        ("epochs", d.epochs),
        ("area", d.area),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// One claim's variance components, from one run's cells.
#[derive(Debug, Clone, PartialEq)]
pub struct Pilot {
    /// The run they come from.
    pub run: PathBuf,
    /// Its tasks T and seeds S (the complete rectangle of the paired cells).
    pub tasks: usize,
    /// S.
    pub seeds: usize,
    /// Episodes of its evaluations (e₀).
    pub episodes: usize,
    /// The observed mean difference.
    pub mean: f64,
    /// The lower end of its 95% interval under the rule (the smallest effect the run
    /// allows the claimed way).
    pub lower: f64,
    /// (MS_T, MS_S, MS_E).
    pub ms: (f64, f64, f64),
    /// σ̂²_task.
    pub task: f64,
    /// σ̂²_seed, the point estimate (not used for predictions).
    pub seed_point: f64,
    /// The upper 95% bound of σ²_seed (used).
    pub seed_upper: f64,
    /// σ̂²_res.
    pub residual: f64,
}

/// The paired cells of `spec` in `res`, when it has every epoch the claim reads.
fn cells(res: &Results, spec: &ClaimSpec, plan: &AnalysisPlan) -> Option<Vec<(Unit, f64)>> {
    let (oa, ob) = (find(&res.main, spec.a)?, find(&res.main, spec.b)?);
    let per_cell = |o: &crate::meta_test::EvalOutput| -> Option<Vec<(Unit, f64)>> {
        let mut sum: BTreeMap<Unit, (f64, usize)> = BTreeMap::new();
        let epochs = spec.read.epochs(plan);
        for &e in &epochs {
            let at: Vec<_> = rows_at(o, e).into_iter().filter(|r| r.epoch == e).collect();
            if at.is_empty() {
                return None;
            }
            for (u, x) in units_of(&at, Metric::NormalizedReturn) {
                let s = sum.entry(u).or_insert((0.0, 0));
                s.0 += x;
                s.1 += 1;
            }
        }
        Some(
            sum.into_iter()
                .map(|(u, (s, n))| {
                    (
                        u,
                        if n == epochs.len() {
                            s / n as f64
                        } else {
                            f64::NAN
                        },
                    )
                })
                .collect(),
        )
    };
    Some(paired_differences(&per_cell(oa)?, &per_cell(ob)?))
}

/// The lower `p` quantile of χ² with `df` degrees of freedom.
fn chi2_quantile(p: f64, df: f64) -> f64 {
    ChiSquared::new(df).map_or(f64::NAN, |c| c.inverse_cdf(p))
}

impl Pilot {
    /// The components of `spec` in the run `dir` read as `res`; None when the run lacks
    /// one of its learners or epochs, or has fewer than 2 tasks or seeds.
    pub fn of(dir: &Path, res: &Results, spec: &ClaimSpec, plan: &AnalysisPlan) -> Option<Pilot> {
        let d = cells(res, spec, plan)?;
        let s = with_rule(plan.rule, || Summary::of_units(&d));
        if s.design != crate::stats::Design::TwoWay {
            return None;
        }
        let c = s.components;
        let (t, sd) = (s.tasks as f64, s.seeds as f64);
        let chi = chi2_quantile(0.025, sd - 1.0);
        let seed_upper = (((sd - 1.0) * c.ms_seed / chi - c.ms_residual) / t).max(0.0);
        let episodes = [spec.a, spec.b]
            .iter()
            .filter_map(|l| find(&res.main, l))
            .map(|o| o.config.episodes)
            .min()
            .unwrap_or(0);
        Some(Pilot {
            run: dir.to_path_buf(),
            tasks: s.tasks,
            seeds: s.seeds,
            episodes,
            mean: s.mean,
            lower: s.lo(),
            ms: (c.ms_task, c.ms_seed, c.ms_residual),
            task: c.task,
            seed_point: c.seed,
            seed_upper,
            residual: c.residual,
        })
    }

    /// σ²_res with `episodes` episodes per evaluation (conservative both ways: see the
    /// module's notes).
    pub fn residual_at(&self, episodes: usize) -> f64 {
        if episodes > 0 && episodes < self.episodes {
            self.residual * self.episodes as f64 / episodes as f64
        } else {
            self.residual
        }
    }
}

/// Refuses `dir` (given by `flag`) unless it holds a finished run's rows: `config.toml`,
/// `rows.csv`, `evals.json`.
pub fn check_run_dir(dir: &Path, flag: &str) -> Result<()> {
    if !dir.is_dir() {
        bail!(
            "{flag} {}: no such directory (a finished run with rows, e.g. docs/results/paper-table1)",
            dir.display()
        );
    }
    for f in [
        "config.toml",
        crate::report::rows::ROWS_FILE,
        crate::report::rows::EVALS_FILE,
    ] {
        if !dir.join(f).is_file() {
            bail!(
                "{flag} {}: no {f}; design needs a finished run with rows (config.toml, rows.csv, evals.json), e.g. docs/results/paper-table1",
                dir.display()
            );
        }
    }
    Ok(())
}

/// Reads the rows of the run in `dir` (its `config.toml`, `rows.csv`, `evals.json`).
pub fn read_run(dir: &Path, flag: &str) -> Result<Results> {
    check_run_dir(dir, flag)?;
    crate::report::read_run(dir).with_context(|| format!("{flag} {}", dir.display()))
}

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
}

/// A small deterministic generator (SplitMix64) with normal and χ² draws, so that every
/// run of `design` prints the same numbers.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1).
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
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
fn half_of(rule: Rule, t: usize, s: usize, ms: (f64, f64, f64), q: (f64, f64), level: f64) -> f64 {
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

/// Which learners a candidate runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Learners {
    /// Every algorithm the base configuration evaluates.
    All,
    /// The four CQR learners.
    Cqr,
    /// M-CTDE-CQR and CTDE-CQR.
    CtdePair,
}

impl Learners {
    /// Every set.
    pub const ALL: [Learners; 3] = [Learners::All, Learners::Cqr, Learners::CtdePair];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Learners::All => "all",
            Learners::Cqr => "cqr",
            Learners::CtdePair => "ctde-pair",
        }
    }

    /// The set named `name`, or an error naming `flag` and the allowed names.
    pub fn parse(name: &str, flag: &str) -> Result<Learners> {
        name.parse().map_err(|e| anyhow::anyhow!("{flag}: {e}"))
    }

    fn keeps(self, slug: &str) -> bool {
        match self {
            Learners::All => true,
            Learners::Cqr => ["i-cqr", "ctde-cqr", "m-i-cqr", "m-ctde-cqr"].contains(&slug),
            Learners::CtdePair => ["ctde-cqr", "m-ctde-cqr"].contains(&slug),
        }
    }
}

/// Which fine-tune epochs a candidate evaluates (its curves run to the base's last epoch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Curves {
    /// Epoch 0, the read-out epoch and the last (`meta_test.curve_points = []`).
    Readout,
    /// Those and the early window, epochs 1–5.
    Early,
    /// Every epoch up to the area's last (1–20), then the base's points.
    Window,
    /// As the base configuration.
    Base,
}

impl Curves {
    /// Every schedule.
    pub const ALL: [Curves; 4] = [Curves::Readout, Curves::Early, Curves::Window, Curves::Base];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Curves::Readout => "readout",
            Curves::Early => "early",
            Curves::Window => "window",
            Curves::Base => "base",
        }
    }

    /// The schedule named `name`, or an error naming `flag` and the allowed names.
    pub fn parse(name: &str, flag: &str) -> Result<Curves> {
        name.parse().map_err(|e| anyhow::anyhow!("{flag}: {e}"))
    }
}

crate::finetune::by_name!(Learners: "learner set", Curves: "curve schedule");

/// One point of the grid of candidate designs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Shape {
    /// Test tasks T.
    pub tasks: usize,
    /// Seeds S.
    pub seeds: usize,
    /// Episodes per evaluation.
    pub episodes: usize,
    /// Learners.
    pub learners: Learners,
    /// Evaluated curve epochs.
    pub curves: Curves,
}

/// A candidate design and what it predicts.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Its shape.
    pub shape: Shape,
    /// Its evaluated fine-tune epochs.
    pub epochs: Vec<usize>,
    /// Predicted thread-CPU seconds.
    pub cpu_s: f64,
    /// Predicted wall seconds on the cores asked for.
    pub wall_s: f64,
    /// Per claim (in the order asked): its prediction, None where the design cannot
    /// judge it (a learner or epoch missing, or too few seeds) or the pilot lacks it.
    pub claims: Vec<Option<Prediction>>,
}

impl Candidate {
    /// Claims it decides ([`Prediction::decides`]).
    pub fn decided(&self, delta_only: bool) -> usize {
        self.claims
            .iter()
            .flatten()
            .filter(|p| p.decides(delta_only))
            .count()
    }
}

/// What `design` is asked.
#[derive(Debug, Clone)]
pub struct Request {
    /// Runs with rows to estimate the components from, in order of preference.
    pub from: Vec<PathBuf>,
    /// The base configuration the candidates vary.
    pub base: ExperimentConfig,
    /// Where the base came from, for the header.
    pub base_source: String,
    /// The claims.
    pub claims: Vec<&'static ClaimSpec>,
    /// The analysis plan: its rule, read-out epoch, windows and δ per metric.
    pub plan: AnalysisPlan,
    /// Where the plan came from, as the header cites it.
    pub plan_cite: String,
    /// The grid.
    pub tasks: Vec<usize>,
    /// Seeds.
    pub seeds: Vec<usize>,
    /// Episodes.
    pub episodes: Vec<usize>,
    /// Learner sets.
    pub learners: Vec<Learners>,
    /// Curve schedules.
    pub curves: Vec<Curves>,
    /// Cores of the wall time.
    pub cores: usize,
    /// The calibration of the cost model.
    pub calibration: Calibration,
    /// Count a claim decided only by its power at δ or its equivalence, not by its power
    /// at the run's own lower bound.
    pub delta_only: bool,
}

/// `design`'s answer.
#[derive(Debug, Clone)]
pub struct Answer {
    /// The rule the half-widths follow.
    pub rule: Rule,
    /// Per claim asked: its components (None: no run of `from` has its cells).
    pub pilots: Vec<Option<Pilot>>,
    /// Every candidate, cheapest first.
    pub candidates: Vec<Candidate>,
    /// As the request's.
    pub delta_only: bool,
}

/// The base with the shape's sizes and curve schedule set, no Fig. 2 sweeps.
fn configure(
    base: &ExperimentConfig,
    shape: &Shape,
    plan: &AnalysisPlan,
) -> Result<ExperimentConfig> {
    let mut c = base.clone();
    c.data.test_tasks = shape.tasks;
    c.meta_test.seeds = shape.seeds;
    c.meta_test.episodes = shape.episodes;
    c.figures.enabled = false;
    let last = c.meta_test.curve_epochs;
    let upto = |n: usize| (1..=n.min(last)).collect::<Vec<_>>();
    match shape.curves {
        Curves::Readout => c.meta_test.curve_points = Some(Vec::new()),
        Curves::Early => c.meta_test.curve_points = Some(upto(plan.early_window[1])),
        Curves::Window => {
            let mut v = upto(plan.area_window[1]);
            if let Some(pts) = &base.meta_test.curve_points {
                v.extend(pts.iter().copied().filter(|&e| e > plan.area_window[1]));
            }
            c.meta_test.curve_points = if v.len() == last { None } else { Some(v) };
        }
        Curves::Base => {}
    }
    c.validate().with_context(|| {
        format!(
            "the base configuration `{}` with {} tasks × {} seeds × {} episodes, curves `{}`",
            base.name,
            shape.tasks,
            shape.seeds,
            shape.episodes,
            shape.curves.name()
        )
    })?;
    Ok(c)
}

/// The algorithm of a meta-training or evaluation job id (`meta/ALGO/seed-K`,
/// `eval/PLACE/ALGO/seed-K`).
fn job_algo(id: &str) -> Option<&str> {
    let parts: Vec<&str> = id.split('/').collect();
    match parts.as_slice() {
        ["meta", a, ..] => Some(a),
        ["eval", _, a, ..] => Some(a),
        _ => None,
    }
}

/// Runs `design`: the components of every claim, then every candidate of the grid.
pub fn run(req: &Request) -> Result<Answer> {
    if req.claims.is_empty() {
        bail!("--claims: name at least one claim");
    }
    let rule = req.plan.rule;
    if req.base.meta_test.table_epoch != req.plan.readout_epoch {
        bail!(
            "the base configuration `{}` reads Table I at epoch {} (meta_test.table_epoch), the analysis plan `{}` at epoch {} (readout_epoch): make them agree",
            req.base.name,
            req.base.meta_test.table_epoch,
            req.plan.name,
            req.plan.readout_epoch
        );
    }
    let deltas = deltas_of(&req.plan);
    let mut runs = Vec::new();
    for dir in &req.from {
        runs.push((dir.clone(), read_run(dir, "--from")?));
    }
    let pilots: Vec<Option<Pilot>> = req
        .claims
        .iter()
        .map(|spec| {
            runs.iter()
                .find_map(|(d, r)| Pilot::of(d, r, spec, &req.plan))
        })
        .collect();
    if pilots.iter().all(Option::is_none) {
        bail!(
            "--from {}: no run holds the paired cells of any claim asked ({}): it needs both learners of a claim with ≥ 2 tasks and ≥ 2 seeds",
            req.from
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            req.claims
                .iter()
                .map(|c| c.id)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let mut plans: BTreeMap<(usize, usize, usize, Curves), (Plan, Vec<f64>)> = BTreeMap::new();
    let mut candidates = Vec::new();
    for &tasks in &req.tasks {
        for &seeds in &req.seeds {
            for &episodes in &req.episodes {
                for &curves in &req.curves {
                    let key = (tasks, seeds, episodes, curves);
                    let shape0 = Shape {
                        tasks,
                        seeds,
                        episodes,
                        learners: Learners::All,
                        curves,
                    };
                    let c = configure(&req.base, &shape0, &req.plan)?;
                    let plan = Plan::build(&c, &Layout::single(Path::new("")), &[])?;
                    let secs: Vec<f64> = plan
                        .jobs
                        .iter()
                        .map(|j| req.calibration.job_s(&plan, j))
                        .collect();
                    plans.insert(key, (plan, secs));
                    let (plan, secs) = &plans[&key];
                    let epochs = plan.config.eval_epochs();
                    let evaluated: Vec<String> = plan
                        .jobs
                        .iter()
                        .filter_map(|j| job_algo(&j.id).filter(|_| j.id.starts_with("eval/")))
                        .map(str::to_string)
                        .collect();
                    for &learners in &req.learners {
                        let keep: Vec<bool> = plan
                            .jobs
                            .iter()
                            .map(|j| job_algo(&j.id).is_none_or(|a| learners.keeps(a)))
                            .collect();
                        if !plan
                            .jobs
                            .iter()
                            .zip(&keep)
                            .any(|(j, k)| *k && j.id.starts_with("eval/"))
                        {
                            continue;
                        }
                        let cpu_s: f64 = secs
                            .iter()
                            .zip(&keep)
                            .filter(|(_, k)| **k)
                            .map(|(s, _)| s)
                            .sum();
                        let wall_s = estimate::wall_s(plan, &keep, secs, req.cores);
                        let shape = Shape { learners, ..shape0 };
                        let claims =
                            req.claims
                                .iter()
                                .zip(&pilots)
                                .map(|(spec, pilot)| {
                                    let pilot = pilot.as_ref()?;
                                    let has = spec.slugs().iter().all(|s| {
                                        learners.keeps(s) && evaluated.iter().any(|e| e == s)
                                    });
                                    let epochs_ok = spec
                                        .read
                                        .epochs(&req.plan)
                                        .iter()
                                        .all(|e| epochs.contains(e));
                                    if !(has && epochs_ok) {
                                        return None;
                                    }
                                    let delta = *deltas.get(spec.delta_key)?;
                                    predict(pilot, spec, tasks, seeds, episodes, delta, rule)
                                })
                                .collect();
                        candidates.push(Candidate {
                            shape,
                            epochs: epochs.clone(),
                            cpu_s,
                            wall_s,
                            claims,
                        });
                    }
                }
            }
        }
    }
    candidates.sort_by(|a, b| a.cpu_s.total_cmp(&b.cpu_s).then(a.shape.cmp(&b.shape)));
    Ok(Answer {
        rule,
        pilots,
        candidates,
        delta_only: req.delta_only,
    })
}

impl Answer {
    /// The candidate that decides the most claims within `budget_s` CPU seconds (ties: the
    /// cheapest); None when none fits.
    pub fn best_within(&self, budget_s: f64) -> Option<&Candidate> {
        self.candidates
            .iter()
            .filter(|c| c.cpu_s <= budget_s)
            .min_by(|a, b| {
                b.decided(self.delta_only)
                    .cmp(&a.decided(self.delta_only))
                    .then(a.cpu_s.total_cmp(&b.cpu_s))
            })
    }

    /// The frontier: for each number ≥ 1 of decided claims, the cheapest candidate
    /// deciding at least that many, cheapest first (the cheapest candidate alone when none
    /// decides any).
    pub fn frontier(&self) -> Vec<&Candidate> {
        let mut out: Vec<&Candidate> = Vec::new();
        let mut best = 0;
        for c in &self.candidates {
            let d = c.decided(self.delta_only);
            if d > best {
                best = d;
                out.push(c);
            }
        }
        if out.is_empty() {
            out.extend(self.candidates.first());
        }
        out
    }
}

/// The Zen generation and matrix kernel a CPU-kind string names, to tell whether two
/// kinds are the same.
fn kind_tokens(kind: &str) -> (Option<String>, Option<String>) {
    let zen = kind
        .find("Zen ")
        .map(|i| kind[i..].chars().take(5).collect::<String>());
    let kernel = kind.find("kernel ").map(|i| {
        kind[i + 7..]
            .split([',', ')', ' '])
            .next()
            .unwrap_or("")
            .to_string()
    });
    (zen, kernel)
}

/// Whether the CPU kinds `a` and `b` (as [`estimate::this_cpu`] and a profile's machine
/// file name them) are the same generation on the same matrix kernel.
pub fn same_kind(a: &str, b: &str) -> bool {
    let (x, y) = (kind_tokens(a), kind_tokens(b));
    x.0.is_some() && x == y
}

fn hours(s: f64) -> String {
    format!("{:.2}", s / 3600.0)
}

fn pct(p: f64) -> String {
    format!("{:.2}", p)
}

impl Answer {
    /// The printed answer: the header, the components, the candidates (the frontier,
    /// within the budget if any, or every candidate with `all`) and, with a budget, the
    /// design that decides the most claims within it.
    pub fn text(&self, req: &Request, budget_h: Option<f64>, all: bool) -> String {
        use std::fmt::Write as _;
        let mut o = String::new();
        let cal = &req.calibration;
        let here = estimate::this_cpu();
        let _ = writeln!(o, "# mcqr-cli design\n");
        let _ = writeln!(
            o,
            "Components from the rows of {}. Analysis plan {}: interval rule `{}`, its half-width at the expected mean squares; power and equivalence from {} simulated intervals per design and claim (normal model). δ: {}. A claim is decided at power ≥ {DECIDES} at δ or probability of equivalence ≥ {DECIDES}{}.",
            req.from
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", then "),
            req.plan_cite,
            self.rule.name(),
            DRAWS,
            deltas_of(&req.plan)
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", "),
            if req.delta_only {
                " (`--at-delta-only`)"
            } else {
                ", or at power ≥ 0.8 at the run's own lower 95% bound where that lies beyond δ (an effect the run has shown to be at least that large; `--at-delta-only` counts δ alone)"
            }
        );
        let b = &req.base;
        let _ = writeln!(
            o,
            "\nBase configuration `{}` ({}): {} train tasks {}, curves to {} epochs, read-out epoch {}, no Fig. 2 sweeps; each candidate sets its tasks, seeds, episodes, evaluated epochs and learners.",
            b.name,
            req.base_source,
            b.data.train_tasks,
            match b.meta.train_tasks {
                crate::config::TrainTaskDraw::PerSeed => "drawn per seed",
                _ => "shared by the seeds",
            },
            b.meta_test.curve_epochs,
            req.plan.readout_epoch
        );
        let _ = writeln!(
            o,
            "\nTime: the cost model calibrated on {} — CPU kind **{}**; {} core(s) for the wall time (the executor's rule: highest priority first).",
            cal.source.display(),
            cal.cpu_kind,
            req.cores
        );
        if same_kind(&here, &cal.cpu_kind) {
            let _ = writeln!(o, "This machine: {here} (the same kind).");
        } else {
            let _ = writeln!(
                o,
                "This machine: {here}. **No committed profiles of this kind: the times are those of the calibration's kind**, not this machine's."
            );
        }
        let _ = writeln!(o, "\n| part of the cost | factor on the model |\n|---|---|");
        for (p, f) in &cal.factors {
            let note = if cal.unmeasured.contains(p) {
                " (not measured: 1)"
            } else {
                ""
            };
            let _ = writeln!(o, "| {} | {f:.3}{note} |", p.name());
        }
        let _ = writeln!(
            o,
            "\n| profiled jobs | jobs | measured CPU s | model s | calibrated s | calibrated ÷ measured |\n|---|---|---|---|---|---|"
        );
        for c in &cal.checks {
            let _ = writeln!(
                o,
                "| {} | {} | {:.0} | {:.0} | {:.0} | {:.3} |",
                c.group,
                c.jobs,
                c.measured_s,
                c.model_s,
                c.predicted_s,
                c.ratio()
            );
        }
        let _ = writeln!(
            o,
            "\n## Variance components of the paired differences (SD, return ÷1000)\n\nσ_seed is used at its upper 95% bound, √max(((S−1)·MS_S/χ²_{{S−1, 0.025}} − MS_E)/T, 0), not its point estimate.\n\n| claim | comparison | run | T × S | e₀ | mean | σ_task | σ_seed (point) | σ_seed (upper 95%, used) | σ_res |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for (spec, p) in req.claims.iter().zip(&self.pilots) {
            match p {
                Some(p) => {
                    let _ = writeln!(
                        o,
                        "| {} | {} | {} | {} × {} | {} | {:+.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
                        spec.id,
                        spec.words(&req.plan),
                        p.run.display(),
                        p.tasks,
                        p.seeds,
                        p.episodes,
                        p.mean,
                        p.task.sqrt(),
                        p.seed_point.sqrt(),
                        p.seed_upper.sqrt(),
                        p.residual.sqrt()
                    );
                }
                None => {
                    let _ = writeln!(
                        o,
                        "| {} | {} | none of the runs has both learners at every epoch it reads | — | — | — | — | — | — | — |",
                        spec.id,
                        spec.words(&req.plan)
                    );
                }
            }
        }
        let _ = writeln!(
            o,
            "\nEpisodes: the rows hold each cell's mean over its episodes, so the episodes' noise cannot be separated from the residual. With fewer episodes than e₀, σ²_res is scaled by e₀/e (as if all of it were episode noise); with more, it is held at the run's (as if none were). The time to threshold is not sized here (its censored times need a rank test, not this normal model)."
        );
        if b.meta.train_tasks == crate::config::TrainTaskDraw::PerSeed {
            let _ = writeln!(
                o,
                "Train tasks per seed: the runs the components come from shared one draw of train tasks, so their seed component holds none of that draw's variance; the upper bound is the margin for it."
            );
        }
        let budget_s = budget_h.map(|h| h * 3600.0);
        let shown: Vec<&Candidate> = if all {
            self.candidates
                .iter()
                .filter(|c| budget_s.is_none_or(|b| c.cpu_s <= b))
                .collect()
        } else {
            self.frontier()
                .into_iter()
                .filter(|c| budget_s.is_none_or(|b| c.cpu_s <= b))
                .collect()
        };
        let _ = writeln!(
            o,
            "\n## Candidates ({} of {}{})\n",
            if all {
                "every design"
            } else {
                "the cheapest design for each number of decided claims"
            },
            self.candidates.len(),
            budget_h.map_or(String::new(), |h| format!(", within {h} CPU-hours"))
        );
        let table = |o: &mut String, list: &[&Candidate]| {
            let _ = writeln!(
                o,
                "| T tasks | S seeds | episodes | learners | epochs evaluated | CPU h | wall h ({} cores) | decided | claim | expected ± (95%) | mean simulated ± | power at δ | power at paper's size | power at run's lower bound | P(equivalence \\| 0) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
                req.cores
            );
            for c in list {
                let s = &c.shape;
                let lead = format!(
                    "| {} | {} | {} | {} | {} ({}) | {} | {} | {}/{} ",
                    s.tasks,
                    s.seeds,
                    s.episodes,
                    s.learners.name(),
                    epochs_text(&c.epochs),
                    c.epochs.len(),
                    hours(c.cpu_s),
                    hours(c.wall_s),
                    c.decided(self.delta_only),
                    req.claims.len()
                );
                let blank = "| | | | | | | | ";
                let mut first = true;
                for (spec, p) in req.claims.iter().zip(&c.claims) {
                    let Some(p) = p else { continue };
                    let head = if first { lead.as_str() } else { blank };
                    first = false;
                    let _ = writeln!(
                        o,
                        "{head}| {}{} | ±{:.4} | ±{:.4} | {} | {} | {} | {} |",
                        spec.id,
                        if p.decides(self.delta_only) {
                            " ✓"
                        } else {
                            ""
                        },
                        p.half,
                        p.mean_half,
                        pct(p.power_delta),
                        p.power_paper.map_or("—".into(), pct),
                        p.power_lower
                            .map_or("—".into(), |(l, w)| format!("{} (at {l:+.3})", pct(w))),
                        pct(p.equivalence)
                    );
                }
                let not: Vec<&str> = req
                    .claims
                    .iter()
                    .zip(&c.claims)
                    .filter(|(_, p)| p.is_none())
                    .map(|(spec, _)| spec.id)
                    .collect();
                if !not.is_empty() {
                    let head = if first { lead.as_str() } else { blank };
                    let _ = writeln!(o, "{head}| not judged: {} | | | | | | |", not.join(", "));
                }
            }
        };
        if shown.is_empty() {
            let _ = writeln!(o, "No candidate fits.");
        } else {
            table(&mut o, &shown);
        }
        if let Some(h) = budget_h {
            let _ = writeln!(o, "\n## Within {h} CPU-hours\n");
            match self.best_within(h * 3600.0) {
                Some(c) => {
                    let s = &c.shape;
                    let decided: Vec<&str> = req
                        .claims
                        .iter()
                        .zip(&c.claims)
                        .filter(|(_, p)| p.is_some_and(|p| p.decides(self.delta_only)))
                        .map(|(spec, _)| spec.id)
                        .collect();
                    let _ = writeln!(
                        o,
                        "The design that decides the most claims: **{} tasks × {} seeds × {} episodes, learners `{}`, epochs {}**: {} CPU-hours, {} h wall on {} cores; decides {} of {}{}.\n",
                        s.tasks,
                        s.seeds,
                        s.episodes,
                        s.learners.name(),
                        epochs_text(&c.epochs),
                        hours(c.cpu_s),
                        hours(c.wall_s),
                        req.cores,
                        decided.len(),
                        req.claims.len(),
                        if decided.is_empty() {
                            String::new()
                        } else {
                            format!(" ({})", decided.join(", "))
                        }
                    );
                    table(&mut o, &[c]);
                }
                None => {
                    let cheapest = self.candidates.first().map_or(f64::NAN, |c| c.cpu_s);
                    let _ = writeln!(
                        o,
                        "No candidate fits: the cheapest needs {} CPU-hours.",
                        hours(cheapest)
                    );
                }
            }
        }
        o
    }
}

/// The epochs as ranges: `0–5, 20`.
pub fn epochs_text(e: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < e.len() {
        let mut j = i;
        while j + 1 < e.len() && e[j + 1] == e[j] + 1 {
            j += 1;
        }
        // Every second epoch: 22, 24, …, 60.
        let mut k = i;
        while j == i
            && k + 1 < e.len()
            && e[k + 1] == e[k] + 2
            && (k + 2 >= e.len() || e[k + 2] != e[k + 1] + 1)
        {
            k += 1;
        }
        if j > i {
            out.push(format!("{}–{}", e[i], e[j]));
            i = j + 1;
        } else if k >= i + 2 {
            out.push(format!("{}–{} by 2", e[i], e[k]));
            i = k + 1;
        } else {
            out.push(e[i].to_string());
            i += 1;
        }
    }
    out.join(", ")
}

#[cfg(test)]
mod tests;
