use std::path::{Path, PathBuf};

use statrs::distribution::{ChiSquared, ContinuousCDF};

use super::predict::{Rng, half_of};
use super::*;
use crate::config::ExperimentConfig;
use crate::pipeline::Layout;
use crate::plan::Plan;
use crate::plan::estimate::Calibration;
use crate::report::analysis::AnalysisPlan;
use crate::setting::Setting;
use crate::stats::{Rule, Summary, Unit, t_quantile};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn pilot(task: f64, seed: f64, residual: f64) -> Pilot {
    Pilot {
        run: PathBuf::from("simulated"),
        tasks: 0,
        seeds: 0,
        episodes: 100,
        mean: 0.0,
        lower: f64::NAN,
        ms: (f64::NAN, f64::NAN, f64::NAN),
        task,
        seed_point: seed,
        seed_upper: seed,
        residual,
    }
}

/// Crossed cells μ + a_t + b_s + e_ts with normal effects of these variances.
fn crossed(
    rng: &mut Rng,
    t: usize,
    s: usize,
    mu: f64,
    (vt, vs, ve): (f64, f64, f64),
) -> Vec<(Unit, f64)> {
    let a: Vec<f64> = (0..t).map(|_| rng.normal() * vt.sqrt()).collect();
    let b: Vec<f64> = (0..s).map(|_| rng.normal() * vs.sqrt()).collect();
    let mut cells = Vec::with_capacity(t * s);
    for (i, ai) in a.iter().enumerate() {
        for (j, bj) in b.iter().enumerate() {
            cells.push(((i, j), mu + ai + bj + rng.normal() * ve.sqrt()));
        }
    }
    cells
}

#[test]
fn the_simulated_half_width_is_the_rules() {
    let mut rng = Rng(7);
    for rule in Rule::ALL {
        for (t, s) in [(10, 3), (30, 5), (5, 20), (100, 20), (3, 3)] {
            for _ in 0..50 {
                let ms = (
                    rng.uniform() * 0.05,
                    rng.uniform() * 0.05,
                    rng.uniform() * 0.03,
                );
                for level in [0.95, 0.90] {
                    let p = 0.5 + level / 2.0;
                    let q = (t_quantile(p, t as f64 - 1.0), t_quantile(p, s as f64 - 1.0));
                    let want = Summary::two_way(0.0, t, s, ms, rule).half_width(level);
                    let got = half_of(rule, t, s, ms, q, level);
                    assert!(
                        (got - want).abs() <= 1e-12 * want.max(1e-12),
                        "{rule:?} {t}×{s} {ms:?} at {level}: {got} vs {want}"
                    );
                }
            }
        }
    }
}

/// The predicted half-width (the rule at the expected mean squares) against the mean
/// half-width the rule gives on simulated crossed data: within 15% in every setting; and
/// the simulated power and probability of equivalence against the rates on the same data.
#[test]
fn predicted_half_widths_hold_on_simulated_crossed_data() {
    let spec = claim("meta-return-ctde").unwrap();
    let rule = AnalysisPlan::default().rule;
    let delta = 0.05;
    let mut rng = Rng(0xC0FFEE);
    let mixes = [
        ("tasks", (0.05f64.powi(2), 0.0, 0.12f64.powi(2))),
        ("seeds", (0.01f64.powi(2), 0.06f64.powi(2), 0.10f64.powi(2))),
        (
            "residual",
            (0.02f64.powi(2), 0.02f64.powi(2), 0.15f64.powi(2)),
        ),
    ];
    let reps = 300;
    eprintln!(
        "setting                 predicted  achieved  ratio | power δ: predicted achieved | equivalence: predicted achieved"
    );
    let mut worst = 0.0f64;
    for (name, v) in mixes {
        for t in [10, 30, 100] {
            for s in [3, 5, 10, 20] {
                let p = pilot(v.0, v.1, v.2);
                let pred = predict(&p, spec, t, s, 100, delta, rule).unwrap();
                let (mut sum_h, mut hits, mut equiv) = (0.0, 0usize, 0usize);
                for _ in 0..reps {
                    let d = Summary::of_units(&crossed(&mut rng, t, s, delta, v), rule);
                    sum_h += d.ci95;
                    if d.lo() > 0.0 {
                        hits += 1;
                    }
                    let z = Summary::of_units(&crossed(&mut rng, t, s, 0.0, v), rule);
                    let h90 = z.half_width(0.90);
                    if z.mean.abs() + h90 < delta {
                        equiv += 1;
                    }
                }
                let achieved = sum_h / reps as f64;
                let ratio = achieved / pred.half;
                let (pw, eq) = (hits as f64 / reps as f64, equiv as f64 / reps as f64);
                eprintln!(
                    "{name:<8} T={t:<3} S={s:<2}   ±{:.4}   ±{achieved:.4}  {ratio:.3} |  {:.3} {pw:.3} | {:.3} {eq:.3}",
                    pred.half, pred.power_delta, pred.equivalence
                );
                worst = worst.max((ratio - 1.0).abs());
                assert!((ratio - 1.0).abs() <= 0.15, "{name} T={t} S={s}: {ratio}");
                // The simulated intervals' mean is the achieved one, up to the error of 300
                // replicates (with 3 seeds the half-width's CV is ≈ 0.5: ±3% standard error).
                let sim = achieved / pred.mean_half;
                assert!(
                    (sim - 1.0).abs() <= 0.10,
                    "{name} T={t} S={s}: simulated {sim}"
                );
                // 300 replicates: a rate's standard error is at most 0.029.
                assert!(
                    (pw - pred.power_delta).abs() <= 0.1,
                    "{name} T={t} S={s}: power {pw} vs {}",
                    pred.power_delta
                );
                assert!(
                    (eq - pred.equivalence).abs() <= 0.1,
                    "{name} T={t} S={s}: equivalence {eq} vs {}",
                    pred.equivalence
                );
            }
        }
    }
    eprintln!(
        "largest departure of the mean half-width from the prediction: {:.1}%",
        100.0 * worst
    );
}

#[test]
fn the_seed_component_is_taken_at_its_upper_bound() {
    let dir = repo().join("docs/results/paper-table1");
    let res = read_run(&dir, Setting::From).unwrap();
    let spec = claim("meta-return-ctde").unwrap();
    let p = Pilot::of(&dir, &res, spec, &AnalysisPlan::default()).unwrap();
    assert_eq!((p.tasks, p.seeds, p.episodes), (100, 3, 100));
    let (_, ms_s, ms_e) = p.ms;
    let chi = ChiSquared::new(2.0).unwrap().inverse_cdf(0.025);
    let want = ((2.0 * ms_s / chi - ms_e) / 100.0).max(0.0);
    assert!(
        (p.seed_upper - want).abs() <= 1e-12,
        "{} vs {want}",
        p.seed_upper
    );
    assert!(p.seed_upper >= p.seed_point);
    // paper-table1 evaluates epochs 0 and 20 only: no early window.
    assert!(
        Pilot::of(
            &dir,
            &res,
            claim("meta-early-ctde").unwrap(),
            &AnalysisPlan::default()
        )
        .is_none()
    );
    // Fewer episodes scale the residual, more keep it.
    assert_eq!(p.residual_at(50), 2.0 * p.residual);
    assert_eq!(p.residual_at(200), p.residual);
}

#[test]
fn unknown_claims_and_runs_without_rows_are_refused() {
    let e = claim("meta-wins").unwrap_err().to_string();
    assert!(
        e.contains("`claims`") && e.contains("meta-return-ctde"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let e = format!("{:#}", read_run(dir.path(), Setting::From).unwrap_err());
    assert!(e.contains("`from`") && e.contains("config.toml"), "{e}");
    let e = format!(
        "{:#}",
        read_run(&dir.path().join("x"), Setting::From).unwrap_err()
    );
    assert!(e.contains("no such directory"), "{e}");
    assert!(
        Learners::parse("most")
            .unwrap_err()
            .to_string()
            .contains("ctde-pair")
    );
    assert!(
        Curves::parse("late")
            .unwrap_err()
            .to_string()
            .contains("readout")
    );
}

#[test]
fn candidates_cost_more_with_more_tasks_and_seeds_and_judge_what_they_evaluate() {
    let dir = repo().join("docs/results/paper-table1");
    let base = ExperimentConfig::from_file(&dir.join("config.toml")).unwrap();
    let plan = Plan::build(&base, &Layout::single(Path::new("")), &[]).unwrap();
    let calibration = Calibration::fit(&plan, &dir.join("profiles")).unwrap();
    let req = Request {
        from: vec![dir.clone()],
        base,
        base_source: "test".into(),
        claims: ["meta-return-ctde", "meta-early-ctde", "cqr-cql-ctde"]
            .iter()
            .map(|c| claim(c).unwrap())
            .collect(),
        plan: AnalysisPlan::default(),
        plan_cite: "the built-in default".into(),
        tasks: vec![10, 30],
        seeds: vec![3, 10],
        episodes: vec![100],
        learners: vec![Learners::All, Learners::CtdePair, Learners::Ctde],
        curves: vec![Curves::Readout, Curves::Early],
        cores: 2,
        calibration,
        delta_only: false,
    };
    let a = run(&req).unwrap();
    assert_eq!(a.candidates.len(), 24);
    assert!(a.pilots[0].is_some() && a.pilots[1].is_none() && a.pilots[2].is_some());
    let find = |t, s, l, c| {
        a.candidates
            .iter()
            .find(|x| {
                x.shape.tasks == t
                    && x.shape.seeds == s
                    && x.shape.learners == l
                    && x.shape.curves == c
            })
            .unwrap()
    };
    let small = find(10, 3, Learners::All, Curves::Readout);
    assert!(find(30, 3, Learners::All, Curves::Readout).cpu_s > small.cpu_s);
    assert!(find(10, 10, Learners::All, Curves::Readout).cpu_s > small.cpu_s);
    assert!(find(10, 3, Learners::All, Curves::Early).cpu_s > small.cpu_s);
    let pair = find(10, 3, Learners::CtdePair, Curves::Readout);
    assert!(pair.cpu_s < small.cpu_s);
    // The pair has no CQL learner; no run has the early window.
    assert!(pair.claims[0].is_some() && pair.claims[1].is_none() && pair.claims[2].is_none());
    assert!(small.claims[2].is_some());
    // The CTDE side: the pair and its CQL and DQN learners, without the independent ones
    // or M-CTDE-CQL.
    let ctde = find(10, 3, Learners::Ctde, Curves::Readout);
    assert!(pair.cpu_s < ctde.cpu_s && ctde.cpu_s < small.cpu_s);
    assert!(ctde.claims[0].is_some() && ctde.claims[2].is_some());
    assert_eq!(ctde.claims[0], small.claims[0]);
    for slug in [
        "rw",
        "det",
        "ctde-dqn",
        "ctde-cql",
        "ctde-cqr",
        "m-ctde-cqr",
    ] {
        assert!(Learners::Ctde.keeps(slug), "{slug}");
    }
    for slug in ["i-cqr", "m-i-cqr", "m-ctde-cql", "i-dqn"] {
        assert!(!Learners::Ctde.keeps(slug), "{slug}");
    }
    // More seeds narrow the meta claim's interval.
    let more = find(10, 10, Learners::All, Curves::Readout);
    assert!(more.claims[0].unwrap().half < small.claims[0].unwrap().half);
    for c in &a.candidates {
        assert!(
            c.wall_s >= c.cpu_s / 2.0 - 1e-6 && c.wall_s <= c.cpu_s + 1e-6,
            "{c:?}"
        );
    }
    let best = a.best_within(f64::INFINITY).unwrap();
    assert!(
        a.candidates
            .iter()
            .all(|c| c.score(false) <= best.score(false))
    );
    // The paper's size of the meta claim (+0.6) is told apart from none by every candidate
    // that judges it here, and only the meta claim has a paper's size.
    for c in &a.candidates {
        for (k, p) in c.claims.iter().enumerate() {
            let Some(p) = p else { continue };
            assert_eq!(p.answers_paper(), p.power_paper.is_some_and(|w| w >= 0.8));
            assert_eq!(p.power_paper.is_some(), k == 0, "{c:?}");
        }
    }
    assert!(small.paper_answers() == 1 && small.claims[0].unwrap().answers_paper());
    // The frontier's scores rise as its cost does.
    let f = a.frontier();
    assert!(
        f.windows(2)
            .all(|w| w[0].score(false) < w[1].score(false) && w[0].cpu_s <= w[1].cpu_s)
    );
    // CTDE-CQR − CTDE-CQL: the run's lower bound lies far beyond δ, and 10 tasks × 3
    // seeds already have the power there.
    let p = small.claims[2].unwrap();
    assert!(
        p.power_lower.is_some_and(|(l, w)| l > 1.0 && w >= 0.8),
        "{p:?}"
    );
    assert!(p.decides(false) && !p.decides(true));
    let text = a.text(&req, Some(12.0), false);
    assert!(
        text.contains("Zen 3") && text.contains("banerjee") && text.contains("Within 12 CPU-hours"),
        "{text}"
    );
}

#[test]
fn epochs_print_as_ranges() {
    assert_eq!(epochs_text(&[0, 20]), "0, 20");
    assert_eq!(epochs_text(&[0, 1, 2, 3, 4, 5, 20]), "0–5, 20");
    let mq: Vec<usize> = (0..=20).chain((22..=60).step_by(2)).collect();
    assert_eq!(epochs_text(&mq), "0–20, 22–60 by 2");
}
