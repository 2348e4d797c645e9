use super::*;
use cqr_learn::{Algorithm, Checkpoint, Learner, LearnerConfig};
use uav_env::EnvConfig;

use crate::collect::{CollectSettings, Existing, collect, plan};
use crate::finetune::{FinetuneRows, FinetuneTarget};
use crate::hooks::Quiet;
use cqr_learn::AgentNets;
use cqr_learn::maml::{MetaConfig, RunOptions, TaskData, meta_train};
use uav_env::{Behaviour, SplitSizes};

/// Weights of every agent, flattened.
fn weights(n: &AgentNets) -> Vec<f32> {
    n.nets
        .iter()
        .flat_map(|q| q.parameters())
        .flat_map(|(w, b)| w.into_iter().chain(b))
        .collect()
}

fn small_learner(algo: Algorithm, seed: u64) -> Learner {
    let env = EnvConfig::paper();
    let mut cfg = LearnerConfig::paper(algo, 2, env.obs_dim(), env.num_actions());
    cfg.net.hidden = vec![8];
    cfg.seed = seed;
    Learner::new(cfg).unwrap()
}

/// `finetune_target = "independent"`: a random init's target differs from its online
/// network at step 0 (drawn from its own seed, the same on every run); a meta learner's
/// is the meta-training's target, θ; the default is a copy.
#[test]
fn an_independent_target_is_not_a_copy_of_the_online_network() {
    let l = small_learner(Algorithm::CtdeCqr, 5);
    assert_eq!(weights(l.target()), weights(l.online()));
    let l = with_finetune_target(l, FinetuneTarget::Copy, None, 9).unwrap();
    assert_eq!(weights(l.target()), weights(l.online()));
    let l = with_finetune_target(l, FinetuneTarget::Independent, None, 9).unwrap();
    let (t, o) = (weights(l.target()), weights(l.online()));
    assert_eq!(t.len(), o.len());
    let differ = t.iter().zip(&o).filter(|(a, b)| a != b).count();
    assert!(
        differ > t.len() / 2,
        "{differ} of {} weights differ",
        t.len()
    );
    let again = small_learner(Algorithm::CtdeCqr, 5);
    let again = with_finetune_target(again, FinetuneTarget::Independent, None, 9).unwrap();
    assert_eq!(weights(again.target()), t);

    // A meta-training's checkpoint: bootstrapped from stop-gradient θ, it saves no other
    // target, so the fine-tune's target is θ.
    let dir = tempfile::tempdir().unwrap();
    let env = EnvConfig::paper();
    let task = uav_env::TaskDistribution::new(&env).sample(1);
    let sizes = SplitSizes {
        support: 32,
        query: 32,
    };
    let ds = uav_env::Dataset::collect(
        "train-000",
        &env,
        &task,
        &Behaviour::EpsDet { epsilon: 0.3 },
        3,
        sizes,
    )
    .unwrap();
    let mut mc = MetaConfig::paper(
        Algorithm::MCtdeCqr,
        env.uavs as usize,
        env.obs_dim(),
        env.num_actions(),
    );
    mc.learner.net.hidden = vec![8];
    mc.epochs = 2;
    mc.tasks_per_epoch = 1;
    let run = dir.path().join("run");
    meta_train(&mc, &[TaskData::from(ds)], &RunOptions::new(&run), &mut ()).unwrap();
    let ck = Checkpoint::load(resolve_checkpoint(&run, 0, false).unwrap()).unwrap();
    assert!(!ck.header.has_target);
    let theta = ck.online_nets(&cqr_learn::train_device()).unwrap();
    let mut lc = LearnerConfig::paper(
        Algorithm::MCtdeCqr,
        env.uavs as usize,
        env.obs_dim(),
        env.num_actions(),
    );
    lc.net = ck.header.net.clone();
    let l = Learner::with_nets(lc, theta.clone()).unwrap();
    let l = with_finetune_target(l, FinetuneTarget::Independent, Some(&ck), 9).unwrap();
    assert_eq!(weights(l.target()), weights(&theta));
    assert_eq!(weights(l.online()), weights(&theta));
    // A checkpoint that stores targets gives those.
    let other = small_learner(Algorithm::CtdeCqr, 6);
    let ck2 = Checkpoint::from_nets(
        l.online(),
        Some(other.online()),
        None,
        serde_json::Value::Null,
    )
    .unwrap();
    let l = with_finetune_target(l, FinetuneTarget::Independent, Some(&ck2), 9).unwrap();
    assert_eq!(weights(l.target()), weights(other.online()));
}

/// `finetune_rows = "support"`: each test task's fine-tune data are its support split
/// (capped by a row limit); the default is support then query.
#[test]
fn support_only_fine_tunes_see_only_the_support_rows() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = CollectSettings::new(Behaviour::EpsDet { epsilon: 0.3 });
    s.train_tasks = Some(1);
    s.test_tasks = Some(2);
    s.sizes = SplitSizes {
        support: 40,
        query: 30,
    };
    s.threads = 1;
    let p = plan(&s).unwrap();
    collect(&p, dir.path(), 1, Existing::Refuse, &Quiet).unwrap();
    let mut cfg = EvalConfig::new(dir.path().to_path_buf(), EvalAlgo::Learned(Algorithm::ICqr));
    let (_, all) = open_eval_tasks(&cfg).unwrap();
    cfg.finetune_rows = FinetuneRows::Support;
    let (_, support) = open_eval_tasks(&cfg).unwrap();
    cfg.max_rows = Some(25);
    let (_, first) = open_eval_tasks(&cfg).unwrap();
    cfg.max_rows = Some(60);
    let (_, capped) = open_eval_tasks(&cfg).unwrap();
    for k in 0..2 {
        let file = dir.path().join(&p.test[k].file);
        let ds = uav_env::Dataset::read(&file).unwrap();
        assert_eq!(all.load(k).unwrap().data.len(), 70);
        assert_eq!(support.load(k).unwrap().data, ds.support, "task {k}");
        assert_eq!(capped.load(k).unwrap().data, ds.support, "task {k}");
        let f = first.load(k).unwrap().data;
        assert_eq!(f.len(), 25);
        assert_eq!(f.reward[..], ds.support.reward[..25]);
    }
    // A limit beyond the collection is still the collection's error.
    cfg.max_rows = Some(71);
    let e = format!("{:#}", open_eval_tasks(&cfg).unwrap_err());
    assert!(e.contains("max_rows"), "{e}");
}

/// A seed finished under the key format before input hashes is kept when what it
/// recorded is still on disk (its marker is rewritten in the current format), and run
/// again when it is not.
#[test]
fn an_earlier_format_marker_is_upgraded_only_when_its_inputs_are_unchanged() {
    use crate::job::{JobCtx, StageJob, marker_key, write_marker};
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = root.join("data");
    std::fs::create_dir_all(&data).unwrap();
    write_marker(&data, &serde_json::json!({"collection": 1}), 1.0, &[]).unwrap();
    let job = EvalSeedJob {
        eval: EvalConfig::new("data".into(), EvalAlgo::Baseline(BaselineName::Rw)),
        dir: "eval/rw".into(),
        seed: 1,
        threads: 1,
    };
    let cx = JobCtx::new(root);
    let seed = root.join(job.seed_dir());
    std::fs::create_dir_all(&seed).unwrap();
    std::fs::write(seed.join(ROWS_JSON), b"[]").unwrap();
    let earlier = job.earlier_keys(&cx).unwrap().remove(0);
    write_marker(&seed, &earlier, 2.0, &[ROWS_JSON.into()]).unwrap();
    assert!(job.is_done(&cx).unwrap());
    assert_eq!(marker_key(&seed), Some(job.key(&cx).unwrap()), "rewritten");
    assert!(
        job.is_done(&cx).unwrap(),
        "and finished under the current key"
    );

    // The collection's marker changed since: not finished.
    write_marker(&seed, &earlier, 2.0, &[ROWS_JSON.into()]).unwrap();
    write_marker(&data, &serde_json::json!({"collection": 2}), 1.0, &[]).unwrap();
    assert!(!job.is_done(&cx).unwrap());
    assert_eq!(marker_key(&seed), Some(earlier), "left as it was");
}
