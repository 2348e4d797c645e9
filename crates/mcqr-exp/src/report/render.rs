//! The roof of the report: writes the rows and renders Table I, the figures, the forest
//! plot and `report.md` from them; rebuilds a finished run's report.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};

use super::results::Results;
use super::{analysis, claims, figures, forest, rows, table};
use crate::config::ExperimentConfig;
use crate::io::write_atomic;
use crate::refusal;
use crate::setting::Setting;
use crate::stats::Rule;

/// Writes the rows of `res` (`rows.csv`, `evals.json`) into `out`, reads them back, and
/// renders table1.md/csv, claims.json, the figures and report.md from what it read.
pub fn write_all(out: &Path, res: &Results) -> Result<()> {
    rows::write(out, res)?;
    let back = rows::read(out, res.config.clone())
        .with_context(|| format!("reading back the rows just written to {}", out.display()))?;
    render(out, &back)
}

/// Rebuilds the report of the finished run in `dir` from its rows and `config.toml` alone,
/// into `out` (which may be `dir`): the rows, `config.toml`, table1.md/csv, claims.json,
/// the figures and report.md, judged under the run's registered analysis plan (the
/// built-in default for a run that predates it). No stage runs.
pub fn rebuild(dir: &Path, out: &Path) -> Result<Results> {
    rebuild_with(dir, out, &analysis::Judging::of_run(dir)?)
}

/// [`rebuild`] under the plan of `judging`.
pub fn rebuild_with(dir: &Path, out: &Path, judging: &analysis::Judging) -> Result<Results> {
    if !dir.is_dir() {
        bail!("report {}: not a directory", dir.display());
    }
    let cfg_path = dir.join("config.toml");
    let cfg_text = crate::io::read_text(&cfg_path, "config.toml", crate::io::MAX_TEXT_BYTES)
        .with_context(|| format!("reading {}", cfg_path.display()))?;
    let config = ExperimentConfig::from_toml(&cfg_text)
        .with_context(|| format!("{}", cfg_path.display()))?;
    let res = rows::read(dir, config)?;
    if !same_dir(dir, out) {
        check_out_is_this_run(dir, out, &cfg_text)?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if !same_dir(dir, out) {
        write_atomic(&out.join("config.toml"), cfg_text.as_bytes())?;
        let plan = dir.join(analysis::FILE);
        if plan.is_file() {
            let bytes = crate::io::read_bytes(&plan, analysis::FILE, crate::io::MAX_TEXT_BYTES)
                .with_context(|| format!("reading {}", plan.display()))?;
            write_atomic(&out.join(analysis::FILE), &bytes)?;
        }
        rows::write(out, &res)?;
    }
    render_with(out, &res, judging)?;
    Ok(res)
}

/// A report rebuilt into `out` (not the run's own directory) never writes over another
/// run's outputs: `out` must be new or empty, or hold this same run (its `config.toml` and
/// `rows.csv` the bytes of `dir`'s, i.e. an earlier rebuild of it). Anything else is refused
/// with nothing written, naming the file that differs.
fn check_out_is_this_run(dir: &Path, out: &Path, cfg_text: &str) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(());
    };
    let names: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    if names.is_empty() {
        return Ok(());
    }
    let refuse = |why: String| {
        refusal!(
            Setting::Out,
            format!(
                " {}: {why}; a rebuilt report is not written over another run's outputs: choose a new or empty directory (or ",
                out.display()
            ),
            Setting::Out,
            format!(" {} itself)", dir.display())
        )
    };
    let cfg = out.join("config.toml");
    if !cfg.is_file() {
        bail!(refuse(format!(
            "not empty ({} and maybe more) and not a rebuild of {}",
            names[0],
            dir.display()
        )));
    }
    let theirs = crate::io::read_text(
        &cfg,
        "config.toml of the output directory",
        crate::io::MAX_TEXT_BYTES,
    )?;
    if theirs != cfg_text {
        bail!(refuse(format!(
            "its config.toml is not {}'s (another run)",
            dir.display()
        )));
    }
    let (ours, theirs) = (dir.join(rows::ROWS_FILE), out.join(rows::ROWS_FILE));
    if theirs.exists() {
        let limit = crate::io::MAX_OUTPUT_BYTES;
        let a = crate::io::read_bytes(&ours, rows::ROWS_FILE, limit)?;
        let b = crate::io::read_bytes(&theirs, "rows.csv of the output directory", limit)?;
        if a != b {
            bail!(refuse(format!(
                "its {} is not {}'s (another run of the same config)",
                rows::ROWS_FILE,
                dir.display()
            )));
        }
    }
    Ok(())
}

/// A finished run's results from its rows and config.toml alone (checked as [`rows::read`]
/// checks them), no stage run.
pub fn read_run(dir: &Path) -> Result<Results> {
    let cfg_path = dir.join("config.toml");
    let text = crate::io::read_text(&cfg_path, "config.toml", crate::io::MAX_TEXT_BYTES)
        .with_context(|| format!("reading {}", cfg_path.display()))?;
    let config =
        ExperimentConfig::from_toml(&text).with_context(|| format!("{}", cfg_path.display()))?;
    rows::read(dir, config)
}

fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

/// Where a configuration's scale departs from the paper's protocol (design §5: the
/// `paper` preset's scale), one phrase each; empty at the paper's scale.
fn scale_gaps(p: &ExperimentConfig) -> Vec<String> {
    let paper = ExperimentConfig::preset("paper").expect("the embedded `paper` preset parses");
    let mut v = Vec::new();
    if p.data.test_tasks != paper.data.test_tasks {
        v.push(format!("{} unseen test tasks", p.data.test_tasks));
    }
    if p.meta_test.episodes != paper.meta_test.episodes {
        v.push(format!("{} episodes per evaluation", p.meta_test.episodes));
    }
    if (p.data.support, p.data.query) != (paper.data.support, paper.data.query) {
        v.push(format!(
            "{} + {} transitions per task",
            p.data.support, p.data.query
        ));
    }
    if p.meta_test.curve_epochs < paper.meta_test.curve_epochs {
        v.push(format!("curves to {} epochs", p.meta_test.curve_epochs));
    }
    if p.meta_test.curve_points.is_some() {
        v.push(format!(
            "curves evaluated only at epochs {:?}",
            p.eval_epochs()
        ));
    }
    if !p.figures.enabled {
        v.push("no Fig. 2 sweeps".into());
    }
    v
}

/// Renders table1.md/csv, claims.json, the figures and report.md of `res` into `out`,
/// judged under the analysis plan `out` holds (the built-in default where it holds none).
pub fn render(out: &Path, res: &Results) -> Result<()> {
    render_with(out, res, &analysis::Judging::of_run(out)?)
}

/// [`render`] under the plan of `judging`: its rule for every interval, its δ, read-out,
/// windows and families for the claims.
pub fn render_with(out: &Path, res: &Results, judging: &analysis::Judging) -> Result<()> {
    let plan = &judging.used.plan;
    let rule = plan.rule;
    let p = &res.config;
    write_atomic(&out.join("table1.csv"), table::csv(res, rule).as_bytes())?;
    write_atomic(
        &out.join("table1.md"),
        table::markdown(res, rule).as_bytes(),
    )?;
    let (fig1, sweep) = if p.figures.enabled {
        let (fig1, sweep) = figures::write_figures(out, res, rule)?;
        (fig1, Some(sweep))
    } else {
        (figures::write_curves(out, res, rule)?, None)
    };
    let claims = claims::judge_with(res, plan);
    write_atomic(
        &out.join("claims.json"),
        serde_json::to_string_pretty(&claims)?.as_bytes(),
    )?;

    let forest = forest::write(out, &claims)?;
    let mut r = String::new();
    writeln!(r, "# M-CQR reproduction report (`{}`)\n", p.name)?;
    writeln!(r, "## The paper's claims: three answers\n")?;
    writeln!(
        r,
        "{} Interval rule `{}`; each claim's direction, whether its interval excludes the paper's size, and whether it shows no effect as large as the plan's δ (rule, δ and families with the claims below).\n",
        judging.statement(),
        plan.rule.name()
    )?;
    r.push_str(&forest::claims_table(&claims));
    if !forest.is_empty() {
        writeln!(
            r,
            "\n![Forest plot of every comparison](figures/forest.png)\n\nEvery comparison a − b in units of its δ: dot and bar, the estimate and its 95% interval (green: supported the claimed way, red: contradicted, blue: neither; a hollow dot: no interval, fewer than 3 seeds); red cross, the paper's value (with an arrow where the paper gives a bound); grey band, ±δ ([SVG](figures/forest.svg)).\n"
        )?;
    } else {
        r.push('\n');
    }
    writeln!(
        r,
        "Produced by the jobs of [`plan.json`](plan.json) (`mcqr-cli reproduce`, `mcqr-cli job` or the Ray executor: every executor gives the same bytes). Settings: [`config.toml`](config.toml) (rerun with `mcqr-cli reproduce --config config.toml`).\n"
    )?;
    settings_section(&mut r, p, rule)?;
    let gaps = scale_gaps(p);
    if !gaps.is_empty() {
        writeln!(
            r,
            "Reduced scale: this is not the paper's (design §5: 100 test tasks × 100 episodes, 3,000 + 3,000 transitions, curves to 60 epochs, the Fig. 2 sweeps): {}.\n",
            gaps.join("; ")
        )?;
    }
    writeln!(
        r,
        "## Table I\n\nSee [table1.md](table1.md) ([csv](table1.csv)).\n"
    )?;
    r.push_str(&table::body(res, rule));
    writeln!(
        r,
        "\n### Zero-shot: the initialisation before any fine-tune (epoch 0)\n"
    )?;
    r.push_str(&table::zero_shot(res, rule));
    writeln!(r, "\n### Power, read three ways\n")?;
    r.push_str(&table::power_readings(res, rule));
    if !fig1.is_empty() || sweep.is_some() {
        r.push_str("\n## Figures\n\n");
        r.push_str(&figures::captions(&fig1, sweep.is_some()));
    }
    match &sweep {
        Some(sweep) => r.push_str(&figures::sweep_section(res, sweep, rule)),
        // The captions end with a blank line; the next section brings its own.
        None if !fig1.is_empty() => {
            r.pop();
        }
        None => {}
    }
    r.push_str("\n## The paper's claims against this run\n\n");
    r.push_str(&claims::markdown(&claims, plan));
    files_section(&mut r, sweep.is_some())?;
    write_atomic(&out.join("report.md"), r.as_bytes())?;
    Ok(())
}

/// The report's settings: data, learner, meta-training, meta-test and statistics.
fn settings_section(r: &mut String, p: &ExperimentConfig, rule: Rule) -> std::fmt::Result {
    writeln!(r, "## Settings\n")?;
    writeln!(
        r,
        "- Data: {} train tasks, {} unseen test tasks, {} + {} transitions per task from the `{}` behaviour{}{}.",
        p.data.train_tasks,
        p.data.test_tasks,
        p.data.support,
        p.data.query,
        p.data.behaviour,
        if p.data.behaviour == "dqn" {
            format!(
                " ({} online episodes per task: the paper's data, design §3)",
                p.data.dqn_episodes
            )
        } else {
            " — **not** the paper's online-DQN experience, so absolute numbers are not comparable with the paper's".into()
        },
        match p.data.collection_penalty {
            Some(pen) => format!("; rewards collected under penalty {pen} (evaluation: the env's)"),
            None => String::new(),
        }
    )?;
    writeln!(
        r,
        "- Learner: Q-networks {:?}; loss convention `{}` (design §4), α = {}, TD loss of DQN/CQL `{}`.",
        p.learner.hidden,
        p.learner.loss.convention,
        p.learner.loss.cql_weight,
        p.learner.loss.td_loss
    )?;
    writeln!(
        r,
        "- Meta-training: {} meta-epochs, {} tasks per epoch, meta-gradient `{}`, budget `{}` (design §4.1).",
        p.meta.epochs, p.meta.tasks_per_epoch, p.meta.mode, p.meta.budget
    )?;
    writeln!(
        r,
        "- Meta-test: fine-tune {} epochs (Table I at epoch {}), {} greedy episodes per evaluation acting on `{}`, {} seed(s); non-meta algorithms start from a random initialisation, meta algorithms from their meta-learned θ (design §5).{}",
        p.meta_test.curve_epochs,
        p.meta_test.table_epoch,
        p.meta_test.episodes,
        p.meta_test.acting,
        p.meta_test.seeds,
        match p.meta_test.cvar_rows_beta {
            Some(b) => format!(
                " The CQR learners also act on CVaR_{b} of their quantiles, on the same fine-tuned networks (rows marked *(CVaR {b})*)."
            ),
            None => String::new(),
        }
    )?;
    writeln!(
        r,
        "- Statistics: a cell is one (test task, seed) evaluation, and the cells are crossed (every seed fine-tunes on the same test tasks, every task of a seed starts from the same θ), so every mean ± 95% interval — Table I, the curve bands, the claims, the ablation — is the {} over tasks × seeds (rule `{}`; with one seed the one-way interval over tasks, which leaves the seed effect out). Claims compare algorithms on their **paired** differences over the shared cells (rule and formulas with the claims below). Every number here is recomputed from [`rows.csv`](rows.csv) and [`evals.json`](evals.json) by `mcqr-cli report DIR`.\n",
        rule.words(),
        rule.name()
    )?;
    Ok(())
}

/// The report's list of files (the λ sweep's only where the Fig. 2 sweeps ran).
fn files_section(r: &mut String, sweep: bool) -> std::fmt::Result {
    // The λ sweep's table and data exist only where the Fig. 2 sweeps ran.
    let sweep_files = if sweep {
        (
            ", [fig2c_lambda.csv](fig2c_lambda.csv)",
            "; `data-lambda/lambda-L/`: the λ sweep's",
        )
    } else {
        ("", "")
    };
    writeln!(
        r,
        "\n## Files\n\n- [rows.csv](rows.csv), [evals.json](evals.json): every (evaluation, algorithm, acting rule, task, seed, epoch) metric and each evaluation's settings, from which `mcqr-cli report DIR` rebuilds everything else\n- [table1.md](table1.md), [table1.csv](table1.csv), [claims.json](claims.json){}\n- `figures/`: PNG and SVG of every figure\n- `eval/<variant>/<algo>/metrics.csv|json`: every task × seed × epoch evaluation\n- `runs/`: meta-training runs (checkpoints, `metrics.jsonl`)\n- `data/`: the MCAP datasets and `tasks.json`{}",
        sweep_files.0, sweep_files.1
    )?;
    Ok(())
}
