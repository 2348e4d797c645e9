//! The sections of a reproduction's settings: data, learner, meta-training, meta-test and
//! Fig. 2's sweeps (the tables of [`super::ExperimentConfig`]'s TOML file).

use cqr_learn::loss::{LossConvention, LossSettings, TdLoss};
use cqr_learn::maml::{MetaBudget, MetaGradMode, OuterLoss};
use serde::{Deserialize, Serialize};
use uav_env::Fading;

use crate::collect::DataWindow;
use crate::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};

/// The datasets (design §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Train tasks (paper 10).
    pub train_tasks: usize,
    /// Unseen test tasks (paper 100).
    pub test_tasks: usize,
    /// Support transitions per task (paper 3,000).
    pub support: usize,
    /// Query transitions per task (paper 3,000).
    pub query: usize,
    /// Behaviour policy: `dqn` (the paper's online DQN experience), `random`, `det` or
    /// `eps-det:ε`.
    pub behaviour: String,
    /// With `dqn`: online episodes per task (paper 300).
    #[serde(default = "default_dqn_episodes")]
    pub dqn_episodes: usize,
    /// Risk penalty under which the datasets' rewards are computed, if not the env's 300
    /// (the authors collected at 1100 and evaluate at 300). Recorded in every dataset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collection_penalty: Option<f64>,
    /// With `dqn`: the rows of the experience kept, `authors` (their 22,000–28,000 of
    /// 30,000; default) or `final` (the last support + query rows). No effect on the other
    /// behaviours.
    #[serde(default)]
    pub window: DataWindow,
    /// Fading of the env the datasets are collected in and the policies evaluated in (the
    /// evaluation runs the datasets' env): `none` (the authors' env; default) or `rayleigh`.
    #[serde(default)]
    pub fading: Fading,
}

fn default_dqn_episodes() -> usize {
    300
}

/// The learner: networks and loss (design §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "LearnerFile", into = "LearnerFile")]
pub struct LearnerSettings {
    /// Hidden widths of the Q-networks (paper 256, 256).
    pub hidden: Vec<usize>,
    /// The loss settings: the quantile-loss convention (`paper`, the paper's equations;
    /// `dabney` or `authors`), the conservative weight α (paper 1; `alpha` in the file) and
    /// the TD loss of DQN and CQL (`squared`, paper and authors; or `huber`, d3rlpy and the
    /// usual DQN).
    pub loss: LossSettings,
}

/// The `[learner]` table as the file holds it (an older file may lack the loss keys: the
/// paper's values then). The conservative weight is written `alpha`, and read as `alpha` or
/// as `cql_weight`, its name in flags and in Python.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LearnerFile {
    hidden: Vec<usize>,
    #[serde(default)]
    convention: LossConvention,
    #[serde(default = "one", alias = "cql_weight")]
    alpha: f64,
    #[serde(default)]
    td_loss: TdLoss,
}

fn one() -> f64 {
    1.0
}

impl From<LearnerFile> for LearnerSettings {
    fn from(f: LearnerFile) -> Self {
        let (convention, cql_weight, td_loss) = (f.convention, f.alpha, f.td_loss);
        LearnerSettings {
            hidden: f.hidden,
            loss: LossSettings {
                convention,
                cql_weight,
                td_loss,
            },
        }
    }
}

impl From<LearnerSettings> for LearnerFile {
    fn from(l: LearnerSettings) -> Self {
        LearnerFile {
            hidden: l.hidden,
            convention: l.loss.convention,
            alpha: l.loss.cql_weight,
            td_loss: l.loss.td_loss,
        }
    }
}

/// Meta-training (design §4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetaSettings {
    /// Meta-epochs (paper 100).
    pub epochs: usize,
    /// Tasks sampled per meta-epoch (paper 5).
    pub tasks_per_epoch: usize,
    /// Meta-gradient: `fd-hvp` (second order) or `first-order`.
    #[serde(default)]
    pub mode: MetaGradMode,
    /// Data of one meta-epoch: `whole-set` (Algorithm 1: inner step and meta-gradient over
    /// the whole support and query sets, one outer step), `minibatch` (one 64-row minibatch
    /// per task) or `per-query-minibatch` (one outer step per query minibatch).
    #[serde(default)]
    pub budget: MetaBudget,
    /// Where the query loss is taken: `adapted` (at θ′, MAML; default) or `initial` (at θ,
    /// the authors' code: a multi-task initialisation).
    #[serde(default)]
    pub outer_loss: OuterLoss,
    /// Which train tasks a seed meta-trains on: `shared` (every seed on the same
    /// `data.train_tasks` tasks, drawn from the base seed; default, the paper's protocol) or
    /// `per-seed` (seed s on its own `data.train_tasks` tasks, drawn with the
    /// [`uav_env::protocol::salt::SEED_TRAIN_TASKS`] salt, so an interval over seeds also
    /// covers the draw of the train tasks).
    #[serde(default, skip_serializing_if = "TrainTaskDraw::is_shared")]
    pub train_tasks: TrainTaskDraw,
}

/// Which train tasks each seed meta-trains on (`meta.train_tasks`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainTaskDraw {
    /// Every seed on the same train tasks, drawn from the base seed (one collection).
    #[default]
    Shared,
    /// Seed s on its own train tasks, drawn from `splitmix64(base ^ SEED_TRAIN_TASKS ^ (s
    /// << 16))`, collected once (`data-seed-K/`) and shared by that seed's learners.
    PerSeed,
}

impl TrainTaskDraw {
    /// `shared` or `per-seed`.
    pub fn name(self) -> &'static str {
        match self {
            TrainTaskDraw::Shared => "shared",
            TrainTaskDraw::PerSeed => "per-seed",
        }
    }

    /// Whether it is the default, `shared`.
    pub fn is_shared(&self) -> bool {
        *self == TrainTaskDraw::Shared
    }
}

/// The meta-test protocol (design §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetaTestSettings {
    /// Fine-tune epochs of the curves (Fig. 1; paper 50).
    pub curve_epochs: usize,
    /// The epoch Table I reports (paper 20).
    pub table_epoch: usize,
    /// Greedy episodes per evaluation (paper 100).
    pub episodes: usize,
    /// Seeds (independent meta-trainings, inits, fine-tunes and episode draws).
    pub seeds: usize,
    /// Acting rule of the main rows: `mean` (the paper's) or `cvar:β`.
    #[serde(default = "default_acting")]
    pub acting: String,
    /// The algorithms evaluated, by file-system name (`rw`, `det`, `i-dqn`, …,
    /// `m-ctde-cqr`; [`EVALUATED`](uav_env::EVALUATED)); absent: all of Table I. A meta algorithm is
    /// meta-trained only when it is listed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub algorithms: Option<Vec<String>>,
    /// β of the extra risk-averse rows of the CQR learners (design §5.1); absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cvar_rows_beta: Option<f64>,
    /// Evaluate the curves only at these fine-tune epochs (besides 0 and the table epoch);
    /// absent: every epoch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curve_points: Option<Vec<usize>>,
    /// The fine-tune's Adam: `one` for the fine-tune (default), `per-minibatch` (a new Adam
    /// every minibatch, every learner) or `per-minibatch-ctde` (the authors' files: a new
    /// Adam every minibatch for the CTDE learners, one for the independent ones).
    #[serde(default)]
    pub finetune_optimiser: FinetuneOptimiser,
    /// The fine-tune's target network at step 0: `copy` of the online network (default) or
    /// `independent` (the authors': a random init of its own for plain learners; the
    /// meta-training's own target, θ, for meta learners).
    #[serde(default)]
    pub finetune_target: FinetuneTarget,
    /// Rows of each test task the fine-tune trains on: `support-query` (default) or
    /// `support` (the authors').
    #[serde(default)]
    pub finetune_rows: FinetuneRows,
}

fn default_acting() -> String {
    "mean".into()
}

/// The Fig. 2 sweeps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FigureSettings {
    /// Run the Fig. 2 sweeps at all.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Fig. 2a: fine-tune dataset sizes (support + query rows of each test task).
    pub sizes: Vec<usize>,
    /// Fig. 2b: numbers of train tasks for meta-training (0 = random init).
    pub task_counts: Vec<usize>,
    /// Fine-tune epochs of the Fig. 2 points (paper 50).
    pub fig2_epochs: usize,
    /// Fig. 2c: the λ values of the sweep, applied to the same test layouts.
    pub lambdas: Vec<f64>,
    /// Fig. 2c: test layouts per λ (the first `lambda_tasks` test tasks).
    pub lambda_tasks: usize,
}

fn yes() -> bool {
    true
}
