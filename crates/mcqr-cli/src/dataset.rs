//! `mcqr-cli dataset info FILE`: metadata, counts and return statistics of a dataset.

use crate::out::outln;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use uav_env::dataset::{GenericOrigin, Origin, UavOrigin};
use uav_env::{Dataset, SplitStats};

/// Flags of `mcqr-cli dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    #[command(subcommand)]
    command: DatasetCommand,
}

/// `mcqr-cli dataset` subcommands.
#[derive(Debug, Subcommand)]
enum DatasetCommand {
    /// Print a dataset's metadata, split sizes and return statistics (checks the whole file).
    Info(InfoArgs),
}

/// Flags of `mcqr-cli dataset info`.
#[derive(Debug, Args)]
struct InfoArgs {
    /// The dataset file (.mcap, as written by `mcqr-cli collect` or by the Python writer
    /// for another environment).
    file: PathBuf,
    /// Print JSON (metadata and statistics) instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `mcqr-cli dataset …`.
pub fn run(args: DatasetArgs) -> Result<()> {
    match args.command {
        DatasetCommand::Info(a) => info(a),
    }
}

fn info(args: InfoArgs) -> Result<()> {
    let ds =
        Dataset::read(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    let (support, query) = ds.stats();
    if args.json {
        let v = serde_json::json!({
            "file": args.file.display().to_string(),
            "meta": ds.meta,
            "shape": ds.shape(),
            "support": summary_json(&support, ds.is_uav()),
            "query": summary_json(&query, ds.is_uav()),
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let m = &ds.meta;
    let bytes = std::fs::metadata(&args.file)
        .map(|md| md.len())
        .unwrap_or(0);
    outln!(
        "{}  ({:.1} KiB)",
        args.file.display(),
        bytes as f64 / 1024.0
    );
    outln!("  name            {}", m.name);
    outln!(
        "  format          mcqr-dataset v{} (written by uav-env {})",
        m.format_version,
        m.crate_version
    );
    match &m.origin {
        Origin::Uav(u) => print_uav(u)?,
        Origin::Generic(g) => print_generic(g)?,
    }
    outln!("  seed            {}", m.seed);
    outln!(
        "  experience rows support {}.., query {}..",
        m.support_start,
        m.query_start
    );
    let shape = ds.shape();
    outln!(
        "  shapes          {} agents × obs_dim {}, {}, {} actions per agent",
        shape.agents,
        shape.obs_dim,
        if shape.state_dim == 0 {
            "no global state".to_string()
        } else {
            format!("global state of {}", shape.state_dim)
        },
        shape.num_actions
    );
    let uav = ds.is_uav();
    for (name, s) in [("support", &support), ("query", &query)] {
        print_split(name, s, uav)?;
    }
    Ok(())
}

fn print_uav(u: &UavOrigin) -> Result<()> {
    outln!("  behaviour       {}", u.behaviour);
    if let uav_env::Behaviour::Dqn { settings } = &u.behaviour
        && !settings.is_null()
    {
        outln!("  dqn settings    {settings}");
    }
    let t = &u.task;
    outln!(
        "  task            λ = {}, risk origin ({}, {}), devices {:?}{}",
        t.lambda,
        t.risk_origin[0],
        t.risk_origin[1],
        t.devices,
        if t.weights.is_some() {
            ", weighted"
        } else {
            ""
        }
    );
    let c = &u.config;
    outln!(
        "  env             {}×{} grid, {} devices, {} UAVs, T = {}, p_risk {}, penalty {}, fading {}",
        c.grid,
        c.grid,
        c.devices,
        c.uavs,
        c.episode_len,
        c.p_risk,
        c.penalty,
        c.fading
    );
    Ok(())
}

fn print_generic(g: &GenericOrigin) -> Result<()> {
    outln!("  behaviour       {}", g.behaviour.name);
    if !g.behaviour.settings.is_null() {
        outln!("  settings        {}", g.behaviour.settings);
    }
    outln!("  task            {}", g.task);
    outln!(
        "  env             {} {} (generic){}",
        g.env,
        g.env_version,
        g.episode_len
            .map_or(String::new(), |t| format!(", T = {t}"))
    );
    Ok(())
}

fn print_split(name: &str, s: &SplitStats, uav: bool) -> anyhow::Result<()> {
    outln!(
        "  {name:<8} {} transitions, {} complete episodes (+{} rows of partial ones)",
        s.rows,
        s.episodes,
        s.partial_rows
    );
    if s.episodes > 0 {
        outln!(
            "           return mean {:.1} ± {:.1} (normalized {:.3}), min {:.1}, max {:.1}, CVaR15% {:.1}",
            s.mean_return,
            s.std_return,
            s.normalized_mean_return(),
            s.min_return,
            s.max_return,
            s.cvar15_return
        );
    }
    if uav {
        outln!(
            "           reward/step {:.3}, violations {:.2}% of UAV-steps, {} penalties, power {}",
            s.mean_reward,
            s.violation_pct,
            s.penalties,
            s.power_dbm
                .map_or("n/a".to_string(), |p| format!("{p:.2} dBm"))
        );
    } else {
        outln!("           reward/step {:.3}; {UAV_ONLY}", s.mean_reward);
    }
    Ok(())
}

/// What `dataset info` says of the UAV statistics on generic data.
const UAV_ONLY: &str = "violations, penalties and power: UAV-only statistics (n/a on generic data)";

fn summary_json(s: &SplitStats, uav: bool) -> serde_json::Value {
    let num = |x: f64| {
        if x.is_finite() {
            serde_json::json!(x)
        } else {
            serde_json::Value::Null
        }
    };
    let mut v = serde_json::json!({
        "rows": s.rows,
        "episodes": s.episodes,
        "partial_rows": s.partial_rows,
        "mean_return": num(s.mean_return),
        "std_return": num(s.std_return),
        "min_return": num(s.min_return),
        "max_return": num(s.max_return),
        "cvar15_return": num(s.cvar15_return),
        "mean_reward": num(s.mean_reward),
    });
    let o = v.as_object_mut().expect("an object");
    if uav {
        o.insert("violation_pct".into(), num(s.violation_pct));
        o.insert("penalties".into(), s.penalties.into());
        o.insert("power_dbm".into(), serde_json::json!(s.power_dbm));
    } else {
        o.insert("uav_only".into(), UAV_ONLY.into());
    }
    v
}
