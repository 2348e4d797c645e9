//! The per-cell rows of a reproduction, from which every table, figure and verdict is
//! recomputed without rerunning a stage (`mcqr-cli report DIR`).
//!
//! - `rows.csv`: one line per (evaluation, algorithm, acting rule, test task, seed,
//!   fine-tune epoch), every metric of the evaluation. Floats are written with Rust's
//!   shortest round-trip formatting (`NaN`, `inf` as such), so they read back to the same
//!   bits; an undefined metric (the power of a policy that never transmitted, the loss of
//!   epoch 0) is an empty field. Text fields that hold a comma or a quote are quoted.
//! - `evals.json`: each evaluation's id, place in the report (main, Fig. 2a size, Fig. 2b
//!   train-task count, Fig. 2c λ), row label, acting rule and resolved settings.
//!
//! [`read`] with the run's `config.toml` gives back the [`Results`] the report was made
//! from, bit for bit; the reproduction writes its own report from what it reads back, so
//! the two cannot differ.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::config::ExperimentConfig;
use crate::io::write_atomic;
use crate::meta_test::{EvalAlgo, EvalConfig, EvalOutput, ScoreRow, risk_label, table_row};
use crate::report::Results;
use uav_env::Scores;

/// The rows file.
pub const ROWS_FILE: &str = "rows.csv";
/// The evaluations file.
pub const EVALS_FILE: &str = "evals.json";
/// `format` of the evaluations file.
pub const FORMAT: &str = "mcqr-report-rows";
/// Its version.
pub const VERSION: u32 = 1;

/// The columns of `rows.csv`, in order: the evaluation's id and the row's labels, then
/// the scores ([`Scores::KEYS`]). A run written before the last scores existed has a prefix
/// of these, and reads with those scores' defaults.
pub fn columns() -> Vec<&'static str> {
    ["eval", "algo", "acting", "task"]
        .into_iter()
        .chain(crate::meta_test::metric_columns())
        .collect()
}

/// The columns of `rows.csv` before the scores: `eval`, `algo`, `acting`, `task`, then
/// `task_index`, `lambda`, `seed`, `epoch`, `loss`.
const LABEL_COLUMNS: usize = 9;

/// Where an evaluation goes in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "part", rename_all = "kebab-case")]
pub enum Place {
    /// Table I, Fig. 1 and the claims.
    Main,
    /// Fig. 2a: fine-tuned on the first `rows` rows of each test task.
    Size {
        /// Fine-tune rows per task.
        rows: usize,
    },
    /// Fig. 2b: meta-trained on the first `train_tasks` train tasks.
    Tasks {
        /// Train tasks.
        train_tasks: usize,
    },
    /// Fig. 2c: the test layouts with λ set to `lambda`.
    Lambda {
        /// λ.
        lambda: f64,
    },
}

/// One evaluation of `evals.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Entry {
    /// Its id in `rows.csv` (`main/m-ctde-cqr`, `lambda-100/ctde-cqr`); the acting rules of
    /// one evaluation share it and differ by `label`.
    pub id: String,
    /// Its place in the report.
    #[serde(flatten)]
    pub place: Place,
    /// The row label (`M-CTDE-CQR`, `M-CTDE-CQR (CVaR 0.15)`).
    pub label: String,
    /// The acting rule (`mean`, `cvar:0.15`; `none` for RW and det, `external` for rows
    /// scored elsewhere).
    pub acting: String,
    /// The evaluation's resolved settings.
    pub config: EvalConfig,
}

#[derive(Debug, Serialize, Deserialize)]
struct EvalsFile {
    format: String,
    version: u32,
    evaluations: Vec<Entry>,
}

/// The acting rule of rows labelled `label` of an evaluation with settings `cfg`.
fn acting_of(cfg: &EvalConfig, label: &str) -> String {
    match cfg.algo {
        EvalAlgo::Baseline(_) => "none".into(),
        EvalAlgo::External => "external".into(),
        EvalAlgo::Learned(_) => {
            let main = cfg.algo.label();
            std::iter::once(cfg.risk)
                .chain(cfg.extra_risks.iter().copied())
                .find(|r| risk_label(&main, *r) == label)
                .unwrap_or(cfg.risk)
                .to_string()
        }
    }
}

/// The evaluations of `res` in report order, with their outputs.
fn entries(res: &Results) -> Vec<(Entry, &EvalOutput)> {
    let mut out: Vec<(Entry, &EvalOutput)> = Vec::new();
    let mut list: Vec<(String, Place, &EvalOutput)> = Vec::new();
    for o in &res.main {
        list.push(("main".into(), Place::Main, o));
    }
    for (r, outs) in &res.sizes {
        for o in outs {
            list.push((format!("size-{r}"), Place::Size { rows: *r }, o));
        }
    }
    for (n, o) in &res.task_counts {
        list.push((format!("tasks-{n}"), Place::Tasks { train_tasks: *n }, o));
    }
    for (l, outs) in &res.lambdas {
        for o in outs {
            list.push((format!("lambda-{l}"), Place::Lambda { lambda: *l }, o));
        }
    }
    for (variant, place, o) in list {
        let label = o.table.algo.clone();
        let base = format!("{variant}/{}", o.config.algo.slug());
        // Two outputs of one evaluation (its acting rules) share the id; anything else
        // that would collide (two rows files of external policies with one label) gets
        // its own.
        let mut id = base.clone();
        let mut k = 2;
        while out.iter().any(|(e, _)| e.id == id && e.label == label) {
            id = format!("{base}-{k}");
            k += 1;
        }
        out.push((
            Entry {
                id,
                place,
                acting: acting_of(&o.config, &label),
                label,
                config: o.config.clone(),
            },
            o,
        ));
    }
    out
}

/// A text field, quoted when it holds a comma, a quote or a line break.
fn text(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `rows.csv` of `res`.
pub fn rows_csv(res: &Results) -> String {
    let mut s = columns().join(",");
    s.push('\n');
    for (e, o) in entries(res) {
        for r in &o.rows {
            writeln!(
                s,
                "{},{},{},{},{}",
                text(&e.id),
                text(&r.algo),
                text(&e.acting),
                text(&r.task),
                crate::meta_test::metric_fields(r)
            )
            .expect("writing to a String");
        }
    }
    s
}

/// `evals.json` of `res`.
pub fn evals_json(res: &Results) -> Result<String> {
    let f = EvalsFile {
        format: FORMAT.into(),
        version: VERSION,
        evaluations: entries(res).into_iter().map(|(e, _)| e).collect(),
    };
    Ok(serde_json::to_string_pretty(&f)?)
}

/// Writes `rows.csv` and `evals.json` of `res` into `out`.
pub fn write(out: &Path, res: &Results) -> Result<()> {
    write_atomic(&out.join(EVALS_FILE), evals_json(res)?.as_bytes())?;
    write_atomic(&out.join(ROWS_FILE), rows_csv(res).as_bytes())?;
    Ok(())
}

/// Splits CSV text into records of fields (RFC 4180 quoting), with each record's line.
fn records(text: &str) -> std::result::Result<Vec<(usize, Vec<String>)>, String> {
    let mut out = Vec::new();
    let mut field = String::new();
    let mut rec: Vec<String> = Vec::new();
    let (mut line, mut start) = (1usize, 1usize);
    let mut chars = text.chars().peekable();
    let mut quoted = false;
    let mut any = false;
    while let Some(c) = chars.next() {
        any = true;
        if quoted {
            match c {
                '"' if chars.peek() == Some(&'"') => {
                    chars.next();
                    field.push('"');
                }
                '"' => quoted = false,
                c => {
                    if c == '\n' {
                        line += 1;
                    }
                    field.push(c);
                }
            }
            continue;
        }
        match c {
            '"' if field.is_empty() => quoted = true,
            ',' => rec.push(std::mem::take(&mut field)),
            '\r' if chars.peek() == Some(&'\n') => {}
            '\n' => {
                rec.push(std::mem::take(&mut field));
                out.push((start, std::mem::take(&mut rec)));
                line += 1;
                start = line;
                any = false;
            }
            c => field.push(c),
        }
    }
    if quoted {
        return Err(format!("line {start}: a quoted field is not closed"));
    }
    if any {
        rec.push(field);
        out.push((start, rec));
    }
    Ok(out)
}

/// Reads the rows of `dir` (`rows.csv`, `evals.json`) into the results of `config`.
/// Every malformed field is an error naming the file, the line and the column.
pub fn read(dir: &Path, config: ExperimentConfig) -> Result<Results> {
    let evals_path = dir.join(EVALS_FILE);
    let f = read_evals(&evals_path)?;
    let rows_path = dir.join(ROWS_FILE);
    let rows = read_rows(&rows_path, &f, &evals_path)?;
    check_complete(&config, &f, &rows, &rows_path)?;
    assemble(config, f, rows, &evals_path)
}

/// The evaluations file at `evals_path`, checked: its format and version, and no
/// evaluation twice.
fn read_evals(evals_path: &Path) -> Result<EvalsFile> {
    let text = crate::io::read_text(evals_path, "evals.json", crate::io::MAX_TEXT_BYTES)
        .with_context(|| format!("reading {}", evals_path.display()))?;
    let f: EvalsFile = serde_json::from_str(&text)
        .with_context(|| format!("{}: not an evaluations file", evals_path.display()))?;
    if f.format != FORMAT || f.version != VERSION {
        bail!(
            "{}: format {:?} version {}; expected {FORMAT:?} version {VERSION} (written by `mcqr-cli reproduce`)",
            evals_path.display(),
            f.format,
            f.version
        );
    }
    for (k, e) in f.evaluations.iter().enumerate() {
        if f.evaluations[..k]
            .iter()
            .any(|x| x.id == e.id && x.label == e.label)
        {
            bail!(
                "{}: evaluation {:?} with label {:?} appears twice",
                evals_path.display(),
                e.id,
                e.label
            );
        }
    }
    Ok(f)
}

/// The rows of `rows.csv` at `rows_path`, by evaluation of `f` (read from `evals_path`).
fn read_rows(rows_path: &Path, f: &EvalsFile, evals_path: &Path) -> Result<Vec<Vec<ScoreRow>>> {
    let text = crate::io::read_text(rows_path, "rows.csv of the run", crate::io::MAX_ROWS_BYTES)
        .with_context(|| format!("reading {}", rows_path.display()))?;
    let recs = records(&text).map_err(|e| anyhow::anyhow!("{}: {e}", rows_path.display()))?;
    let columns = columns();
    let Some((_, header)) = recs.first() else {
        bail!(
            "{}: empty; expected the header {}",
            rows_path.display(),
            columns.join(",")
        );
    };
    // The columns, or a prefix of them holding every score without a default.
    let prefix = header.len() > LABEL_COLUMNS
        && header.len() <= columns.len()
        && header.iter().zip(&columns).all(|(h, c)| h == c)
        && Scores::from_pairs(
            columns[LABEL_COLUMNS..header.len()]
                .iter()
                .map(|k| (*k, Some(0.0))),
        )
        .is_ok();
    if !prefix {
        bail!(
            "{}: header {:?}; expected {}",
            rows_path.display(),
            header.join(","),
            columns.join(",")
        );
    }
    let mut rows: Vec<Vec<ScoreRow>> = vec![Vec::new(); f.evaluations.len()];
    let mut seen = std::collections::HashSet::new();
    for (line, rec) in &recs[1..] {
        let (k, r) = parse_row(rows_path, *line, rec, header, f, evals_path)?;
        let (id, label) = (&f.evaluations[k].id, &f.evaluations[k].label);
        r.check_values().map_err(|e| {
            anyhow::anyhow!(
                "{} line {line}: {e}; an edited or damaged rows file is not judged",
                rows_path.display()
            )
        })?;
        if !seen.insert((k, r.task_index, r.seed, r.epoch)) {
            bail!(
                "{} line {line}: a second row of {id} / {label} for task {} seed {} epoch {}",
                rows_path.display(),
                r.task_index,
                r.seed,
                r.epoch
            );
        }
        rows[k].push(r);
    }
    Ok(rows)
}

/// Row `line` of `rows.csv` (its fields `rec`): the index of its evaluation in `f` and the
/// row, every number parsed and finite, its evaluation and acting rule those of `f`.
fn parse_row(
    rows_path: &Path,
    line: usize,
    rec: &[String],
    header: &[String],
    f: &EvalsFile,
    evals_path: &Path,
) -> Result<(usize, ScoreRow)> {
    let at = |col: &str| format!("{} line {line}, column `{col}`", rows_path.display());
    if rec.len() != header.len() {
        bail!(
            "{} line {line}: {} fields; expected {} ({})",
            rows_path.display(),
            rec.len(),
            header.len(),
            header.join(",")
        );
    }
    let get = |col: &str| rec[header.iter().position(|c| c == col).expect("a column")].as_str();
    let int = |col: &str| -> Result<usize> {
        get(col).parse::<usize>().map_err(|_| {
            anyhow::anyhow!("{}: {:?} is not a non-negative integer", at(col), get(col))
        })
    };
    // Every metric a row holds is finite (a policy that never transmitted has an empty
    // power, not a NaN): a NaN or an infinity in rows.csv is damage, not a result.
    let num = |col: &str| -> Result<f64> {
        let x = get(col)
            .parse::<f64>()
            .map_err(|_| anyhow::anyhow!("{}: {:?} is not a number", at(col), get(col)))?;
        if !x.is_finite() {
            bail!(
                "{}: {:?} is not a finite number (a damaged rows file)",
                at(col),
                get(col)
            );
        }
        Ok(x)
    };
    let maybe = |col: &str| -> Result<Option<f64>> {
        if get(col).is_empty() {
            Ok(None)
        } else {
            num(col).map(Some)
        }
    };
    let (id, label) = (get("eval"), get("algo"));
    let Some(k) = f
        .evaluations
        .iter()
        .position(|e| e.id == id && e.label == label)
    else {
        bail!(
            "{}: evaluation {id:?} with label {label:?} is not in {}",
            at("eval"),
            evals_path.display()
        );
    };
    if get("acting") != f.evaluations[k].acting {
        bail!(
            "{}: {:?}, but {} says {:?} for {id} / {label}",
            at("acting"),
            get("acting"),
            evals_path.display(),
            f.evaluations[k].acting
        );
    }
    // The header checked, every column after the labels is a score's.
    let mut pairs = Vec::new();
    for col in &header[LABEL_COLUMNS..] {
        pairs.push((col.as_str(), maybe(col)?));
    }
    let r = ScoreRow {
        algo: label.to_string(),
        task: get("task").to_string(),
        task_index: int("task_index")?,
        lambda: num("lambda")?,
        seed: int("seed")?,
        epoch: int("epoch")?,
        loss: maybe("loss")?,
        scores: Scores::from_pairs(pairs)
            .map_err(|e| anyhow::anyhow!("{} line {line}: {e}", rows_path.display()))?,
    };
    Ok((k, r))
}

/// Checks the rows of every evaluation against its settings and the run's config before
/// anything is judged: the seeds are `0..seeds` of the evaluation (the config's
/// `meta_test.seeds`), a main evaluation has the config's `data.test_tasks` tasks, and each
/// acting rule's rows are the complete rectangle of its tasks × seeds × epochs. The first
/// missing or foreign cell is named; a deleted row, a seed or task the config does not have,
/// or a config.toml of another run is refused instead of judged.
fn check_complete(
    config: &ExperimentConfig,
    f: &EvalsFile,
    rows: &[Vec<ScoreRow>],
    rows_path: &Path,
) -> Result<()> {
    use std::collections::{BTreeSet, HashSet};
    for (e, rows) in f.evaluations.iter().zip(rows) {
        let what = format!("{} / {}", e.id, e.label);
        if rows.is_empty() {
            bail!(
                "{}: no row of {what}, which {EVALS_FILE} lists",
                rows_path.display()
            );
        }
        let external = matches!(e.config.algo, EvalAlgo::External);
        if !external {
            if e.config.seeds != config.meta_test.seeds {
                bail!(
                    "{}: {what} has {} seed(s), but config.toml's meta_test.seeds is {}: the rows and config.toml are not one run's",
                    rows_path.display(),
                    e.config.seeds,
                    config.meta_test.seeds
                );
            }
            if let Some(r) = rows.iter().find(|r| r.seed >= e.config.seeds) {
                bail!(
                    "{}: a row of {what} has seed {}, but the run has seeds 0..{}",
                    rows_path.display(),
                    r.seed,
                    e.config.seeds
                );
            }
        }
        let tasks: BTreeSet<usize> = rows.iter().map(|r| r.task_index).collect();
        let seeds: BTreeSet<usize> = rows.iter().map(|r| r.seed).collect();
        let epochs: BTreeSet<usize> = rows.iter().map(|r| r.epoch).collect();
        if !external && matches!(e.place, Place::Main) && tasks.len() != config.data.test_tasks {
            bail!(
                "{}: {what} has rows of {} test task(s), but config.toml's data.test_tasks is {}",
                rows_path.display(),
                tasks.len(),
                config.data.test_tasks
            );
        }
        if !external && seeds.len() != e.config.seeds {
            let missing = (0..e.config.seeds)
                .find(|s| !seeds.contains(s))
                .unwrap_or(0);
            bail!(
                "{}: {what} has no row of seed {missing} (the run has seeds 0..{})",
                rows_path.display(),
                e.config.seeds
            );
        }
        let have: HashSet<(usize, usize, usize)> = rows
            .iter()
            .map(|r| (r.task_index, r.seed, r.epoch))
            .collect();
        for &t in &tasks {
            for &s in &seeds {
                for &ep in &epochs {
                    if !have.contains(&(t, s, ep)) {
                        bail!(
                            "{}: {what} lacks the row of task {t}, seed {s}, epoch {ep} (its other cells have one): an incomplete rows file is not judged",
                            rows_path.display()
                        );
                    }
                }
            }
        }
    }
    Ok(())
}

/// The results of `config` from the evaluations `f` and their rows.
fn assemble(
    config: ExperimentConfig,
    f: EvalsFile,
    rows: Vec<Vec<ScoreRow>>,
    evals_path: &Path,
) -> Result<Results> {
    let mut res = Results {
        config,
        main: Vec::new(),
        sizes: Vec::new(),
        task_counts: Vec::new(),
        lambdas: Vec::new(),
        wall_s: 0.0,
    };
    // λ in the config's order, each with its evaluations (none is an empty point).
    if res.config.figures.enabled {
        res.lambdas = res
            .config
            .figures
            .lambdas
            .iter()
            .map(|l| (*l, Vec::new()))
            .collect();
    }
    for (e, rows) in f.evaluations.into_iter().zip(rows) {
        let last = rows.iter().map(|r| r.epoch).max().unwrap_or(0);
        let o = EvalOutput {
            table: table_row(&e.label, &rows, last),
            config: e.config,
            rows,
            cost: Default::default(),
        };
        match e.place {
            Place::Main => res.main.push(o),
            Place::Size { rows: r } => match res.sizes.iter_mut().find(|(x, _)| *x == r) {
                Some((_, v)) => v.push(o),
                None => res.sizes.push((r, vec![o])),
            },
            Place::Tasks { train_tasks } => res.task_counts.push((train_tasks, o)),
            Place::Lambda { lambda } => {
                let Some((_, v)) = res.lambdas.iter_mut().find(|(l, _)| *l == lambda) else {
                    bail!(
                        "{}: evaluation {:?} is at λ = {lambda}, which is not in the config's figures.lambdas {:?}",
                        evals_path.display(),
                        e.id,
                        res.config.figures.lambdas
                    );
                };
                v.push(o);
            }
        }
    }
    Ok(res)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_label_columns_are_those_before_the_scores() {
        let c = columns();
        assert_eq!(c.len() - Scores::KEYS.len(), LABEL_COLUMNS);
        assert_eq!(c[LABEL_COLUMNS], Scores::KEYS[0].key);
    }

    #[test]
    fn quoted_fields_and_line_numbers() {
        let r = records("a,b\n\"x,1\",\"say \"\"hi\"\"\"\n3,\n").unwrap();
        assert_eq!(r[0], (1, vec!["a".to_string(), "b".to_string()]));
        assert_eq!(r[1].1, vec!["x,1".to_string(), "say \"hi\"".to_string()]);
        assert_eq!(r[2], (3, vec!["3".to_string(), String::new()]));
        assert!(records("a,\"b\n").unwrap_err().contains("not closed"));
        assert_eq!(text("M-CTDE-CQR (CVaR 0.15)"), "M-CTDE-CQR (CVaR 0.15)");
        assert_eq!(text("a,\"b\""), "\"a,\"\"b\"\"\"");
    }

    #[test]
    fn floats_read_back_to_the_same_bits() {
        for x in [
            0.1 + 0.2,
            -1.7e-12,
            f64::MIN_POSITIVE,
            -0.0,
            1e300,
            f64::INFINITY,
            -123.456_789_012_345_68,
        ] {
            let back: f64 = format!("{x}").parse().unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{x}");
        }
        let nan: f64 = format!("{}", f64::NAN).parse().unwrap();
        assert!(nan.is_nan());
    }
}
