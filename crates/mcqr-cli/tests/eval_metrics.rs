//! Issue 6: the aggregation behind `eval`'s table and `reproduce`'s Table I, against
//! hand-computed values (CI95, CVaR with ties and n not divisible by 1/α, dBm, violation
//! share, per-seed means).

#[path = "../src/stats.rs"]
#[allow(dead_code)]
mod stats;

use stats::{Summary, cvar, dbm, group_means, t_crit_95, violation_pct};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9 * (1.0 + b.abs())
}

#[test]
fn ci95_hand_cases() {
    // Two values 1, 3: mean 2, s = √2, CI = 12.706 · √2 / √2 = 12.706.
    let s = Summary::of(&[1.0, 3.0]);
    assert!(close(s.mean, 2.0) && close(s.std, 2f64.sqrt()) && close(s.ci95, 12.706));
    // Five values 2, 4, 4, 4, 6: mean 4, s² = (4+0+0+0+4)/4 = 2, CI = 2.776 · √2 / √5.
    let s = Summary::of(&[2.0, 4.0, 4.0, 4.0, 6.0]);
    assert!(close(s.mean, 4.0));
    assert!(close(s.ci95, 2.776 * 2f64.sqrt() / 5f64.sqrt()));
    assert!(close(s.lo(), 4.0 - s.ci95) && close(s.hi(), 4.0 + s.ci95));
    // Identical values: zero spread.
    assert_eq!(Summary::of(&[-1.5; 4]).ci95, 0.0);
    // Non-finite values (a policy that never transmitted has no power) are skipped.
    let s = Summary::of(&[1.0, f64::NAN, 3.0]);
    assert_eq!(s.n, 2);
    assert!(close(s.mean, 2.0));
    // One value: a mean, no interval.
    let s = Summary::of(&[5.0]);
    assert!(s.ci95.is_nan() && s.lo() == 5.0 && s.fmt(2) == "5.00");
    assert_eq!(Summary::of(&[1.0, 3.0]).fmt(1), "2.0 ± 12.7");
    // Large n tends to the normal quantile.
    assert_eq!(t_crit_95(1000), 1.96);
    assert_eq!(t_crit_95(9), 2.262);
}

#[test]
fn cvar_ties_and_uneven_n() {
    // n = 7, α = 0.15: ⌈1.05⌉ = 2 worst values.
    let v = [-5.0, -1.0, -3.0, -3.0, 0.0, 2.0, 9.0];
    assert_eq!(cvar(&v, 0.15), Some(-4.0));
    // n = 10: ⌈1.5⌉ = 2 worst; ties at the cut do not matter.
    let v = [4.0, -2.0, -2.0, -2.0, 7.0, 1.0, 0.0, 3.0, 5.0, 6.0];
    assert_eq!(cvar(&v, 0.15), Some(-2.0));
    // n = 100: exactly 15 worst (α·n = 15.000000000000002 must not round up to 16).
    let v: Vec<f64> = (0..100).map(f64::from).collect();
    assert_eq!(cvar(&v, 0.15), Some(7.0));
    // n = 21: ⌈3.15⌉ = 4 worst of 0..21 → (0+1+2+3)/4.
    let v: Vec<f64> = (0..21).rev().map(f64::from).collect();
    assert_eq!(cvar(&v, 0.15), Some(1.5));
    // α = 1 is the mean; a single value is itself.
    assert_eq!(cvar(&[1.0, 2.0, 6.0], 1.0), Some(3.0));
    assert_eq!(cvar(&[-3.0], 0.15), Some(-3.0));
    assert_eq!(cvar(&[], 0.15), None);
    assert_eq!(cvar(&[1.0], 0.0), None);
    // Same definition as the env's per-task CVaR.
    for v in [
        vec![-5.0, -1.0, -3.0, -3.0, 0.0, 2.0, 9.0],
        (0..37).map(|k| ((k * 7919) % 101) as f64).collect(),
    ] {
        assert_eq!(cvar(&v, 0.15).unwrap(), uav_env::cvar(&v, 0.15).unwrap());
    }
}

#[test]
fn dbm_and_violation_share() {
    assert!(close(dbm(1e-3), 0.0));
    assert!(close(dbm(1.0), 30.0));
    assert!(close(dbm(2e-3), 10.0 * 2f64.log10()));
    assert!(close(dbm(1e-3), uav_env::dbm(1e-3)));
    // 3 of 8 UAV-steps in the risk region.
    let flags = [true, false, false, true, false, false, true, false];
    assert!(close(violation_pct(&flags), 37.5));
    assert_eq!(violation_pct(&[]), 0.0);
}

#[test]
fn per_seed_means_then_spread() {
    // Seed 0: tasks 1, 3 → 2; seed 1: tasks 5, 7 → 6. Spread over seeds: mean 4, CI 12.706·√8/√2.
    let groups = [0, 0, 1, 1];
    let vals = [1.0, 3.0, 5.0, 7.0];
    let m = group_means(&groups, &vals);
    assert_eq!(m, vec![2.0, 6.0]);
    let s = Summary::of(&m);
    assert!(close(s.mean, 4.0));
    assert!(close(s.ci95, 12.706 * 8f64.sqrt() / 2f64.sqrt()));
}
