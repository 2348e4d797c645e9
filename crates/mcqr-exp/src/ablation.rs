//! The ablation of design §5.2: what each claim needs.
//!
//! The base configuration (by default `quick` with Table I only: no Fig. 2 sweeps, the
//! curves evaluated at epoch 0 and the table epoch) is run once as it is and once per
//! single-factor change: data behaviour, data window (the authors' rows / the final rows),
//! loss convention, α, meta budget, meta outer loss (θ′ / θ), fine-tune optimiser (one Adam /
//! a new Adam per minibatch), fine-tune target init (copy / independent), fine-tune rows
//! (support + query / support), collection-time penalty, fading (none / Rayleigh), acting
//! rule and the TD loss of DQN/CQL; plus one configuration with every factor as the
//! authors' code ran it (the `authors` profile, [`crate::profile`]). Every claim of [`crate::report::claims`]
//! is judged in every configuration; `ablation.md` / `ablation.csv` tabulate claim ×
//! configuration → verdict, with the paired effect and its 95% CI.
//!
//! Configurations that differ only in later stages share the earlier ones: the datasets
//! live under `shared/data-<key>/` keyed by the data settings, the meta-trainings under
//! `shared/runs-<key>/` keyed by everything meta-training reads; each stage's marker keeps
//! a stage of other settings from being reused.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use uav_env::Fading;

use crate::collect::DataWindow;
use crate::config::{ExperimentConfig, FACTORS};
use crate::executor::reproduce_in;
use crate::hooks::Progress;
use crate::io::write_atomic;
use crate::pipeline::{Layout, short_key};
use crate::profile::Profile;
use crate::refuse;
use crate::report::claims::{Claim, judge};
use crate::setting::Setting;
use crate::stats::Verdict;

/// One configuration of the ablation.
#[derive(Debug, Clone)]
pub struct Variant {
    /// Directory name and column id (`default`, `convention-dabney`, …).
    pub id: String,
    /// The factor changed (`default` for the base).
    pub factor: String,
    /// Its value in this configuration.
    pub value: String,
    /// The configuration.
    pub config: ExperimentConfig,
}

/// The base of the ablation from `quick` (or any config): Table I only, curves
/// evaluated at epoch 0 and the table epoch, which is the last.
pub fn base_of(mut c: ExperimentConfig) -> ExperimentConfig {
    c.figures.enabled = false;
    c.meta_test.curve_epochs = c.meta_test.table_epoch.max(1);
    c.meta_test.curve_points = Some(Vec::new());
    c.name = format!("{}-ablation", c.name);
    c
}

/// The single-factor changes of `base` (the base first).
pub fn variants(base: &ExperimentConfig) -> Vec<Variant> {
    let mut v = vec![Variant {
        id: "default".into(),
        factor: "default".into(),
        value: "—".into(),
        config: base.clone(),
    }];
    let mut push = |factor: &str, value: &str, edit: &dyn Fn(&mut ExperimentConfig)| {
        let mut c = base.clone();
        edit(&mut c);
        if c != *base {
            v.push(Variant {
                id: format!("{factor}-{value}").replace([':', ' '], "_"),
                factor: factor.into(),
                value: value.into(),
                config: c,
            });
        }
    };
    // Cheapest first (the table's order), so that an interrupted ablation has the most
    // configurations.
    for f in &FACTORS {
        for (value, edit) in (f.changes)(base) {
            push(f.name, &value, &*edit);
        }
    }
    // Every factor as the other profile has it (from the paper's: the authors' code).
    let other = match base.profile {
        Profile::Paper => Profile::Authors,
        Profile::Authors => Profile::Paper,
    };
    push("profile", other.name(), &|c| c.apply_profile(other));
    v
}

/// The layout of one variant under `out`: its own `eval/` and report, the shared data and
/// meta-training directories of its settings.
pub fn layout_of(out: &Path, v: &Variant) -> Layout {
    let c = &v.config;
    let data_key = short_key(&(data_key_of(c), c.seed));
    Layout {
        out: out.join(&v.id),
        data: out.join("shared").join(format!("data-{data_key}")),
        lambda_data: out.join("shared").join(format!("data-lambda-{data_key}")),
        runs: out.join("shared").join("runs"),
        keyed_runs: true,
        shared_eval: Some(out.join("shared").join("eval")),
    }
}

/// The data settings that key a variant's datasets: `data` without the keys that do not
/// change them (the window of a behaviour other than `dqn`) and without the keys at their
/// defaults (so the datasets of a configuration keep the directory they had before the
/// window and fading keys existed).
fn data_key_of(c: &ExperimentConfig) -> serde_json::Value {
    let mut v = serde_json::to_value(&c.data).expect("the data settings serialize");
    let o = v.as_object_mut().expect("a table");
    if c.data.window == DataWindow::default() || !c.data.behaviour.starts_with("dqn") {
        o.remove("window");
    }
    if c.data.fading == Fading::default() {
        o.remove("fading");
    }
    v
}

/// One row of the ablation table: one claim in one configuration.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cell {
    /// Claim id.
    pub claim: String,
    /// Variant id.
    pub variant: String,
    /// Factor and value.
    pub factor: String,
    /// Value of the factor.
    pub value: String,
    /// The claim's verdict.
    pub verdict: Verdict,
    /// Its first comparison's paired effect (mean, 95% CI half-width, units), the headline.
    pub effect: Option<(String, f64, f64, usize)>,
}

/// Keeps the variants whose factor is not in `skip` (the base always stays). Errors on
/// a factor name that does not exist.
pub fn without(vars: Vec<Variant>, skip: &[String]) -> Result<Vec<Variant>> {
    let known: Vec<String> = vars.iter().map(|v| v.factor.clone()).collect();
    let ids: Vec<String> = vars.iter().map(|v| v.id.clone()).collect();
    for s in skip {
        if s == "default" || !(known.contains(s) || ids.contains(s)) {
            let factors = known
                .iter()
                .filter(|k| *k != "default")
                .fold(Vec::<&String>::new(), |mut acc, k| {
                    if !acc.contains(&k) {
                        acc.push(k);
                    }
                    acc
                })
                .iter()
                .map(|k| k.as_str())
                .collect::<Vec<_>>()
                .join(", ");
            refuse!(
                Setting::Skip,
                format!(
                    " {s}: not a factor or configuration of the ablation; factors: {factors} (or a configuration id the ablation lists)"
                )
            );
        }
    }
    Ok(vars
        .into_iter()
        .filter(|v| !skip.contains(&v.factor) && !skip.contains(&v.id))
        .collect())
}

/// Runs every variant and writes `ablation.md`, `ablation.csv` and `ablation.json` into
/// `out`. Returns the cells.
pub fn run_ablation(
    base: &ExperimentConfig,
    vars: &[Variant],
    out: &Path,
    jobs: usize,
    progress: &dyn Progress,
) -> Result<Vec<Cell>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    write_atomic(&out.join("base.toml"), base.to_toml().as_bytes())?;
    let mut cells = Vec::new();
    let mut claims_by: Vec<(Variant, Vec<Claim>)> = Vec::new();
    for v in vars {
        progress.line(&format!("ablation: {} = {} ({})", v.factor, v.value, v.id));
        let res = reproduce_in(&v.config, &layout_of(out, v), jobs, &[], progress)
            .with_context(|| format!("ablation variant {}", v.id))?;
        let claims = judge(&res);
        for c in &claims {
            cells.push(Cell {
                claim: c.id.clone(),
                variant: v.id.clone(),
                factor: v.factor.clone(),
                value: v.value.clone(),
                verdict: c.verdict,
                effect: c.parts.first().map(|p| {
                    (
                        format!("{} − {}", p.a, p.b),
                        p.diff.mean,
                        p.diff.ci95,
                        p.diff.n,
                    )
                }),
            });
        }
        claims_by.push((v.clone(), claims));
        // The tables so far, after every configuration: an interrupted ablation leaves
        // the verdicts of what finished, and says what did not run.
        write_tables(base, vars, &claims_by, &cells, out)?;
    }
    Ok(cells)
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        String::new()
    }
}

fn write_tables(
    base: &ExperimentConfig,
    vars: &[Variant],
    claims_by: &[(Variant, Vec<Claim>)],
    cells: &[Cell],
    out: &Path,
) -> Result<()> {
    write_atomic(
        &out.join("ablation.json"),
        serde_json::to_string_pretty(cells)?.as_bytes(),
    )?;
    write_atomic(&out.join("ablation.csv"), csv(cells).as_bytes())?;
    let not_run: Vec<String> = variants(base)
        .into_iter()
        .filter(|v| !claims_by.iter().any(|(w, _)| w.id == v.id))
        .map(|v| {
            let why = if vars.iter().any(|w| w.id == v.id) {
                "not finished yet"
            } else {
                "skipped"
            };
            format!("{} = {} ({why})", v.factor, v.value)
        })
        .collect();
    write_atomic(
        &out.join("ablation.md"),
        markdown(base, claims_by, &not_run).as_bytes(),
    )
}

/// `ablation.csv`: claim, variant, factor, value, verdict, headline comparison, effect, CI, n.
pub fn csv(cells: &[Cell]) -> String {
    let mut s =
        String::from("claim,variant,factor,value,verdict,comparison,effect_mean,effect_ci95,n\n");
    for c in cells {
        let (cmp, m, ci, n) = c.effect.clone().unwrap_or_default();
        writeln!(
            s,
            "{},{},{},{},{},{},{},{},{}",
            c.claim,
            c.variant,
            c.factor,
            c.value,
            c.verdict,
            cmp,
            num(m),
            num(ci),
            n
        )
        .unwrap();
    }
    s
}

/// `ablation.md`: one table per claim, configurations as rows, every comparison's paired
/// effect with its 95% CI.
pub fn markdown(
    base: &ExperimentConfig,
    by: &[(Variant, Vec<Claim>)],
    skipped: &[String],
) -> String {
    let mut s = format!(
        "# Ablation: what each claim needs (design §5.2)\n\nBase: `{}` ({} train / {} test tasks, {} + {} transitions of `{}`, {} episodes, {} seed(s), Table I at epoch {}). Each row changes one factor of the base. Cells: the verdict and each comparison's paired difference ± 95% interval (crossed tasks × seeds) over the (test task, seed) cells, with its ν.\n\n",
        base.name,
        base.data.train_tasks,
        base.data.test_tasks,
        base.data.support,
        base.data.query,
        base.data.behaviour,
        base.meta_test.episodes,
        base.meta_test.seeds,
        base.meta_test.table_epoch
    );
    if !skipped.is_empty() {
        writeln!(s, "Not in this table: {}.\n", skipped.join("; ")).unwrap();
    }
    let Some((_, first)) = by.first() else {
        return s;
    };
    let verdicts: usize = by.iter().map(|(_, c)| c.len()).sum();
    writeln!(
        s,
        "This table holds {verdicts} verdicts ({} configuration(s) × their claims). Each is judged on its own by the rule of the report (every interval the crossed tasks × seeds one; Holm only across the comparisons of one configuration's claims): they are **not corrected across configurations**, so among this many some verdicts other than *inconclusive* can arise by chance alone.\n",
        by.len()
    )
    .unwrap();
    // Summary grid: claims × configurations.
    s.push_str("| configuration |");
    for c in first {
        write!(s, " {} |", c.id).unwrap();
    }
    s.push_str("\n|---|");
    for _ in first {
        s.push_str("---|");
    }
    s.push('\n');
    for (v, claims) in by {
        write!(s, "| {} = {} |", v.factor, v.value).unwrap();
        for c in first {
            let verdict = claims
                .iter()
                .find(|x| x.id == c.id)
                .map_or("—".to_string(), |x| x.verdict.to_string());
            write!(s, " {verdict} |").unwrap();
        }
        s.push('\n');
    }
    for c in first {
        writeln!(s, "\n## `{}`: {}\n", c.id, c.text).unwrap();
        s.push_str("| configuration | verdict |");
        for p in &c.parts {
            write!(
                s,
                " {} − {} ({}, {}) |",
                p.a,
                p.b,
                p.metric.label(),
                p.measure.name()
            )
            .unwrap();
        }
        s.push_str("\n|---|---|");
        for _ in &c.parts {
            s.push_str("---:|");
        }
        s.push('\n');
        for (v, claims) in by {
            let Some(x) = claims.iter().find(|x| x.id == c.id) else {
                continue;
            };
            write!(s, "| {} = {} | {} |", v.factor, v.value, x.verdict).unwrap();
            for p in &c.parts {
                let cell = x
                    .parts
                    .iter()
                    .find(|q| {
                        q.a == p.a
                            && q.b == p.b
                            && q.metric == p.metric
                            && q.measure.name() == p.measure.name()
                    })
                    .map_or("—".to_string(), |q| {
                        format!("{} (ν = {:.1})", q.diff.fmt(3), q.diff.df)
                    });
                write!(s, " {cell} |").unwrap();
            }
            s.push('\n');
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};
    use cqr_learn::loss::LossConvention;
    use cqr_learn::maml::OuterLoss;

    #[test]
    fn variants_change_one_factor_each() {
        let base = base_of(ExperimentConfig::preset("quick").unwrap());
        let vs = variants(&base);
        assert_eq!(vs[0].id, "default");
        let ids: Vec<&str> = vs.iter().map(|v| v.id.as_str()).collect();
        for want in [
            "behaviour-eps-det_0.3",
            "convention-dabney",
            "convention-authors",
            "alpha-0.25",
            "alpha-4",
            "meta-budget-minibatch",
            "meta-budget-per-query-minibatch",
            "collection-penalty-1100",
            "acting-cvar_0.15",
            "td-loss-huber",
            "outer-loss-initial",
            "finetune-optimiser-per-minibatch",
            "finetune-target-independent",
            "finetune-rows-support",
            "data-window-final",
            "fading-rayleigh",
            "profile-authors",
        ] {
            assert!(ids.contains(&want), "{want} missing from {ids:?}");
        }
        // No variant equals the base, and each is valid.
        for v in &vs[1..] {
            assert_ne!(v.config, base);
            v.config.validate().unwrap();
        }
        // Shared stages: a new loss convention keeps the data; a new behaviour shares
        // nothing; every variant writes its own report.
        let out = Path::new("/x");
        let l0 = layout_of(out, &vs[0]);
        let by = |id: &str| layout_of(out, vs.iter().find(|v| v.id == id).unwrap());
        assert_eq!(by("convention-dabney").data, l0.data);
        assert_ne!(by("behaviour-eps-det_0.3").data, l0.data);
        assert_ne!(by("acting-cvar_0.15").out, l0.out);
        assert!(l0.keyed_runs && l0.shared_eval.is_some());
        // Each new factor's row changes that one key of the base; the profile row changes
        // every factor the authors' code differs in.
        let of = |id: &str| &vs.iter().find(|v| v.id == id).unwrap().config;
        let mut want = base.clone();
        want.meta.outer_loss = OuterLoss::Initial;
        assert_eq!(of("outer-loss-initial"), &want);
        let mut want = base.clone();
        want.meta_test.finetune_optimiser = FinetuneOptimiser::PerMinibatch;
        assert_eq!(of("finetune-optimiser-per-minibatch"), &want);
        let mut want = base.clone();
        want.meta_test.finetune_target = FinetuneTarget::Independent;
        assert_eq!(of("finetune-target-independent"), &want);
        let mut want = base.clone();
        want.meta_test.finetune_rows = FinetuneRows::Support;
        assert_eq!(of("finetune-rows-support"), &want);
        let mut want = base.clone();
        want.data.window = DataWindow::Final;
        assert_eq!(of("data-window-final"), &want);
        let mut want = base.clone();
        want.data.fading = Fading::Rayleigh;
        assert_eq!(of("fading-rayleigh"), &want);
        let authors = of("profile-authors");
        assert_eq!(authors.profile, Profile::Authors);
        assert_eq!(authors.data.collection_penalty, Some(1100.0));
        assert_eq!(authors.learner.loss.convention, LossConvention::Authors);
        assert_eq!(authors.meta.outer_loss, OuterLoss::Initial);
        assert_eq!(
            authors.meta_test.finetune_optimiser,
            FinetuneOptimiser::PerMinibatchCtde
        );
        assert_eq!(
            authors.meta_test.finetune_target,
            FinetuneTarget::Independent
        );
        assert_eq!(authors.meta_test.finetune_rows, FinetuneRows::Support);
        assert_eq!(authors.meta.epochs, base.meta.epochs);
        // The fine-tune factors share the data; the window and fading do not. The
        // default's data directory does not depend on the keys added at their defaults.
        assert_eq!(by("finetune-rows-support").data, l0.data);
        assert_eq!(by("outer-loss-initial").data, l0.data);
        assert_ne!(by("data-window-final").data, l0.data);
        assert_ne!(by("fading-rayleigh").data, l0.data);
        assert_eq!(
            data_key_of(&base),
            serde_json::json!({
                "train_tasks": base.data.train_tasks,
                "test_tasks": base.data.test_tasks,
                "support": base.data.support,
                "query": base.data.query,
                "behaviour": base.data.behaviour,
                "dqn_episodes": base.data.dqn_episodes,
            })
        );
        // Skipping a factor drops its variants; an unknown one is an error naming the
        // allowed factors.
        let kept = without(vs.clone(), &["meta-budget".into()]).unwrap();
        assert!(kept.iter().all(|v| v.factor != "meta-budget"));
        assert_eq!(kept.len(), vs.len() - 2);
        let e = without(vs, &["budget".into()]).unwrap_err().to_string();
        assert!(e.contains("meta-budget") && e.contains("td-loss"), "{e}");
    }
}
