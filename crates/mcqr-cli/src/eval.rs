//! `mcqr-cli eval`: meta-test evaluation (design §5, [`mcqr_exp::meta_test`]).

use crate::out::{errln, out, outln};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use cqr_learn::Risk;
use cqr_learn::loss::{LossConvention, TdLoss};
use mcqr_exp::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};
use mcqr_exp::hooks::Progress;
use mcqr_exp::meta_test::{
    EvalAlgo, EvalConfig, Init, check_outputs, default_jobs, evaluate_tasks, format_table,
    open_eval_tasks, unfinished_inits, units, write_output,
};

use crate::progress::Bars;

/// Flags of `mcqr-cli eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Collection directory made by `mcqr-cli collect` (tasks.json, test/*.mcap).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Initialisation: a meta-train run directory (or a checkpoint file), or `random`.
    /// A run directory with `seed-K/` subdirectories gives seed K its own networks.
    #[arg(long, value_name = "RUN_DIR|random", default_value = "random")]
    init: String,
    /// Algorithm: one of the ten (i-dqn … m-ctde-cqr; meta ones fine-tune with their base
    /// loss), or a baseline `random` (RW) / `det` (no fine-tuning).
    #[arg(long, value_name = "ALGO")]
    algo: String,
    /// Offline fine-tune epochs on each test task's dataset (paper: 20 for Table I).
    #[arg(long, value_name = "N", default_value_t = 20,
          value_parser = clap::value_parser!(u64).range(0..=100_000))]
    finetune_epochs: u64,
    /// Greedy online episodes per evaluation (paper: 100).
    #[arg(long, value_name = "N", default_value_t = 100,
          value_parser = clap::value_parser!(u64).range(1..=100_000))]
    episodes: u64,
    /// Acting rule: `mean` (greedy on the mean of the quantiles) or `cvar:β`.
    #[arg(long, value_name = "mean|cvar:β", default_value = "mean", value_parser = parse_risk)]
    policy: Risk,
    /// Number of seeds (fine-tune shuffles, random inits and episode draws differ per seed).
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..=1000))]
    seeds: u64,
    /// Base seed.
    #[arg(long, value_name = "S", default_value_t = 0, allow_negative_numbers = true, value_parser = crate::progress::parse_seed)]
    seed: u64,
    /// Evaluate only the first N test tasks.
    #[arg(long, value_name = "N")]
    max_tasks: Option<usize>,
    /// Use only the first N transitions of each task's fine-tune data (support + query).
    #[arg(long, value_name = "N")]
    max_rows: Option<usize>,
    /// CVaR level α of the returns (design §2: 0.15); `--alpha` is an old name of it.
    #[arg(long, value_name = "α", default_value_t = 0.15, alias = "alpha")]
    cvar_level: f64,
    /// Hidden layer widths of randomly initialised networks, comma-separated (paper:
    /// 256,256). Networks from a run directory keep their own shape.
    #[arg(
        long,
        value_name = "W,W",
        default_value = "256,256",
        value_delimiter = ','
    )]
    hidden: Vec<usize>,
    /// Quantile-loss convention of the fine-tune: paper (default), dabney or authors.
    #[arg(long, value_name = "NAME", default_value = "paper")]
    convention: LossConvention,
    /// Conservative weight α of the fine-tune loss (paper 1); `--cql-alpha` is an old name
    /// of it.
    #[arg(long, value_name = "α", default_value_t = 1.0, alias = "cql-alpha")]
    cql_weight: f64,
    /// TD loss of DQN / CQL fine-tunes: squared (paper) or huber.
    #[arg(long, value_name = "NAME", default_value = "squared")]
    td_loss: TdLoss,
    /// The fine-tune's Adam: `one` (one Adam for the fine-tune; default), `per-minibatch`
    /// (a new Adam every minibatch: sign steps) or `per-minibatch-ctde` (as the authors'
    /// files: a new Adam every minibatch for the CTDE learners only).
    #[arg(long, value_name = "NAME", default_value = "one")]
    finetune_optimiser: FinetuneOptimiser,
    /// The fine-tune's target network at step 0: `copy` of the online network (default) or
    /// `independent` (a random init of its own; from a run, the run's own target).
    #[arg(long, value_name = "NAME", default_value = "copy")]
    finetune_target: FinetuneTarget,
    /// Rows of each test task the fine-tune trains on: `support-query` (default) or
    /// `support` (the authors' code).
    #[arg(long, value_name = "NAME", default_value = "support-query")]
    finetune_rows: FinetuneRows,
    /// Worker threads across (task, seed) jobs; results do not depend on it. Default:
    /// the number of cores.
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Output directory for metrics.csv, metrics.json, summary.json.
    #[arg(long, value_name = "DIR", value_parser = crate::progress::parse_out_dir)]
    out: Option<PathBuf>,
    /// Also record per-step rollouts of the first test task (seed 0, final policy) as an
    /// MCAP file Foxglove plays back (topics /uav/rollout and /uav/task, JSON).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Overwrite an existing --out evaluation or --record file.
    #[arg(long)]
    force: bool,
    /// Use the --init run's checkpoint even if its status.json says the run is still
    /// running, was killed mid-way or diverged (a warning names what was found).
    #[arg(long)]
    allow_unfinished: bool,
    /// Episodes to record with --record.
    #[arg(long, value_name = "N", default_value_t = 3)]
    record_episodes: usize,
}

fn parse_risk(s: &str) -> Result<Risk, String> {
    s.parse::<Risk>().map_err(|e| e.to_string())
}

fn config_of(args: EvalArgs) -> Result<EvalConfig> {
    let algo = EvalAlgo::parse(&args.algo)?;
    let init = if args.init.eq_ignore_ascii_case("random") {
        Init::Random
    } else {
        Init::Run(PathBuf::from(&args.init))
    };
    if matches!(algo, EvalAlgo::Baseline(_)) && init != Init::Random {
        bail!(
            "--init {}: the baselines (random, det) have no networks; leave --init out",
            args.init
        );
    }
    if args.allow_unfinished && init == Init::Random {
        bail!("--allow-unfinished: applies to an --init run directory; --init is `random`");
    }
    if args.record_episodes == 0 {
        bail!("--record-episodes 0: must be ≥ 1");
    }
    crate::meta_train::check_hidden(&args.hidden)?;
    if !(args.cql_weight.is_finite() && args.cql_weight >= 0.0) {
        bail!(
            "--cql-weight {}: must be a finite number ≥ 0 (paper 1)",
            args.cql_weight
        );
    }
    if args.jobs == Some(0) {
        bail!("--jobs 0: must be ≥ 1");
    }
    Ok(EvalConfig {
        data: args.data,
        init,
        algo,
        finetune_epochs: if matches!(algo, EvalAlgo::Baseline(_)) {
            0
        } else {
            args.finetune_epochs as usize
        },
        episodes: args.episodes as usize,
        risk: args.policy,
        seeds: args.seeds as usize,
        seed: args.seed,
        max_tasks: args.max_tasks,
        max_rows: args.max_rows,
        cvar_level: args.cvar_level,
        hidden: args.hidden,
        convention: args.convention,
        cql_weight: args.cql_weight,
        td_loss: args.td_loss,
        finetune_optimiser: args.finetune_optimiser,
        finetune_target: args.finetune_target,
        finetune_rows: args.finetune_rows,
        eval_epochs: None,
        allow_unfinished: args.allow_unfinished,
        extra_risks: Vec::new(),
        extra_risks_epoch: 0,
        threads: args.jobs.unwrap_or_else(default_jobs),
        record: args.record,
        record_episodes: args.record_episodes,
    })
}

/// Refuses an evaluation whose fine-tune learners (one per worker thread) would not fit in
/// memory, naming the flags that size them.
fn check_memory(cfg: &EvalConfig, env: &uav_env::EnvConfig) -> Result<()> {
    let mcqr_exp::meta_test::EvalAlgo::Learned(algo) = cfg.algo else {
        // Baselines have no network.
        return Ok(());
    };
    let mut learner =
        cqr_learn::LearnerConfig::paper(algo, env.uavs as usize, env.obs_dim(), env.num_actions());
    learner.net.hidden = cfg.hidden.clone();
    let (net, agents, shared_copies, flags) = match &cfg.init {
        Init::Random => (learner.net.clone(), learner.agents, 0, "--hidden/--jobs"),
        Init::Run(run) => {
            // The networks are the checkpoint's, sized from its header alone; a checkpoint
            // that cannot be found or read is reported by the evaluation itself.
            let header = mcqr_exp::meta_test::resolve_checkpoint(run, 0, true)
                .ok()
                .and_then(|p| cqr_learn::Checkpoint::read_header(p).ok());
            let Some(h) = header else {
                return Ok(());
            };
            // Every seed's checkpoint is held (online and target) beside the learners.
            let held = 2 * cfg.seeds;
            (h.net, h.agents, held, "--init/--jobs")
        }
    };
    mcqr_exp::memory::check_learner_memory(
        "eval",
        flags,
        &mcqr_exp::memory::LearnerSize {
            net: &net,
            agents,
            batch: learner.batch_size,
            extra_copies: 0,
            learners: cfg.threads,
            shared_copies,
        },
    )
}

/// A fine-tune divergence in words that name what eval lets one change (its fine-tune
/// learning rate is the paper's, not a flag).
fn diverged_error(e: anyhow::Error) -> anyhow::Error {
    match e.downcast_ref::<cqr_learn::Error>() {
        Some(cqr_learn::Error::Diverged { epoch, what }) => anyhow::anyhow!(
            "fine-tuning diverged in epoch {epoch}: {what} is not finite (the fine-tune uses the paper's Adam, learning rate 1e-4); check the --init checkpoint, --cql-weight and --convention, or the collection's rewards"
        ),
        _ => e,
    }
}

/// A collection's refusal of `max_tasks` / `max_rows` in the words of their flags.
fn collection_flag_error(e: anyhow::Error) -> anyhow::Error {
    // The library's message carries the field's name (the error reaches here as text).
    let text = format!("{e:#}");
    let flag = if text.contains("`max_tasks`") {
        "--max-tasks"
    } else if text.contains("`max_rows`") {
        "--max-rows"
    } else {
        return e;
    };
    e.context(format!("{flag}: out of range for this collection"))
}

/// Runs `mcqr-cli eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    let out = args.out.clone();
    // Every setting first, then the outputs: a bad flag is named as such.
    let outputs = check_outputs(args.out.as_deref(), args.record.as_deref(), args.force);
    let cfg = config_of(args)?;
    mcqr_exp::meta_test::check_eval(&cfg)?;
    if cfg.allow_unfinished {
        for found in unfinished_inits(&cfg)? {
            errln!("warning: --init {found}; used anyway (--allow-unfinished)");
        }
    }
    let (env, tasks) = open_eval_tasks(&cfg).map_err(collection_flag_error)?;
    check_memory(&cfg, &env)?;
    outputs?;
    // The recording goes to a temporary file, renamed over --record only once the whole
    // evaluation (and its --out) succeeded: a failed evaluation leaves no recording.
    let record = cfg.record.clone();
    let mut cfg = cfg;
    cfg.record = record.as_deref().map(uav_env::temp_path);
    // Where the recording cannot be written, say so of --record before the evaluation runs
    // (not of its temporary file, after it).
    if let (Some(tmp), Some(r)) = (&cfg.record, &record) {
        if let Err(e) = std::fs::File::create(tmp) {
            bail!(
                "--record {}: cannot be written there ({e}); give a .mcap path in a writable directory",
                r.display()
            );
        }
        let _ = std::fs::remove_file(tmp);
    }
    let result = (|| -> Result<_> {
        let bars = Bars::new(&format!("eval {}", cfg.algo.label()));
        let bar = bars.bar(
            units(&cfg, tasks.len()),
            &format!("eval {}", cfg.algo.label()),
        );
        let o = evaluate_tasks(&cfg, &env, &tasks, bar.as_ref()).map_err(diverged_error)?;
        bar.finish();
        bars.finish();
        if let Some(out) = &out {
            write_output(out, &o)?;
        }
        if let (Some(tmp), Some(r)) = (&cfg.record, &record) {
            std::fs::rename(tmp, r)
                .with_context(|| format!("--record {}: renaming {}", r.display(), tmp.display()))?;
        }
        Ok(o)
    })();
    if let Some(tmp) = &cfg.record
        && result.is_err()
    {
        let _ = std::fs::remove_file(tmp);
    }
    let o = result?;
    cfg.record = record;
    outln!(
        "{} on {} test task(s) × {} seed(s), {} episodes each, after {} fine-tune epoch(s) (mean ± 95% CI over tasks × seeds):",
        cfg.algo.label(),
        tasks.len(),
        cfg.seeds,
        cfg.episodes,
        o.table.epoch
    );
    out!("{}", format_table(std::slice::from_ref(&o.table)));
    if let Some(out) = &out {
        outln!(
            "wrote {}/metrics.csv, metrics.json, summary.json",
            out.display()
        );
    }
    if let Some(r) = &cfg.record {
        outln!(
            "recorded {} episode(s) of {} into {}",
            cfg.record_episodes,
            tasks.name(0),
            r.display()
        );
    }
    Ok(())
}
