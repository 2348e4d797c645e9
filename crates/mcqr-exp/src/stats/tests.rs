use super::*;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// Cells of a T × S grid, value `f(t, s)`.
fn grid(t: usize, s: usize, f: impl Fn(usize, usize) -> f64) -> Vec<(Unit, f64)> {
    (0..t)
        .flat_map(|i| (0..s).map(move |j| (i, j)))
        .map(|(i, j)| ((i, j), f(i, j)))
        .collect()
}

#[test]
fn t_quantiles_are_computed() {
    // Published two-sided 95% values.
    for (df, want) in [(1.0, 12.706), (2.0, 4.303), (9.0, 2.262), (30.0, 2.042)] {
        assert!((t_quantile(0.975, df) - want).abs() < 5e-4, "df {df}");
    }
    assert!((t_quantile(0.975, 1e6) - 1.96).abs() < 1e-3);
    // A non-integer ν, between its neighbours.
    let q = t_quantile(0.975, 2.5);
    assert!(q < 4.303 && q > 3.182, "{q}");
    assert!(t_quantile(0.975, 0.0).is_nan());
}

#[test]
fn two_way_hand_case_banerjee() {
    // 3 tasks × 2 seeds. Row means 2, 4, 9; column means 4, 6; grand mean 5.
    let x = [[1.0, 3.0], [3.0, 5.0], [8.0, 10.0]];
    let s = Summary::of_units(&grid(3, 2, |i, j| x[i][j]), Rule::default());
    assert_eq!(s.rule, Rule::Banerjee);
    // MS_T = 26, MS_S = 6, MS_E = 0: A = 26/6 (tasks), B = 6/6 (seeds, with the
    // residual); half-width √(t²_2·26/6 + t²_1·6/6).
    let (a, b) = s.terms();
    assert!((a - 26.0 / 6.0).abs() < 1e-12 && (b - 1.0).abs() < 1e-12);
    assert!((s.var - 32.0 / 6.0).abs() < 1e-12);
    let (q2, q1) = (t_quantile(0.975, 2.0), t_quantile(0.975, 1.0));
    let h = (q2 * q2 * 26.0 / 6.0 + q1 * q1).sqrt();
    assert!((s.ci95 - h).abs() < 1e-12);
    // The printed ν reproduces the half-width, between the two factors' ν.
    assert!((t_quantile(0.975, s.df) * s.var.sqrt() - h).abs() < 1e-6 * h);
    assert!(s.df > 1.0 && s.df < 2.0, "{}", s.df);
    // The components, not the quantiles, say which factor dominates: σ̂²_task/T = 13/3
    // against σ̂²_seed/S = 2/2.
    assert_eq!(s.dominant(), Some(Factor::Tasks));
    // The Bonferroni half-width uses the same parts at the wider level.
    let l = 1.0 - 0.05 / 3.0;
    let (q2, q1) = (
        t_quantile(0.5 + l / 2.0, 2.0),
        t_quantile(0.5 + l / 2.0, 1.0),
    );
    assert!((s.half_width(l) - (q2 * q2 * 26.0 / 6.0 + q1 * q1).sqrt()).abs() < 1e-9);
    // More seeds than tasks: the mirror, the tasks carry the residual.
    let m = Summary::of_units(&grid(2, 3, |i, j| x[j][i]), Rule::default());
    let (a, b) = m.terms();
    assert!((a - 6.0 / 6.0).abs() < 1e-12 && (b - 26.0 / 6.0).abs() < 1e-12);
}

#[test]
fn a_seed_mean_square_below_the_residual_is_not_floored() {
    // No seed effect (columns identical in mean), tasks and noise: MS_S < MS_E. Under
    // Banerjee's rule the seed part is MS_S/(T·S) as it is, with t_{S−1}; only the task
    // part is truncated. The legacy `quadrature` floors it at MS_E/(T·S).
    let e = [[0.5, -0.5], [-0.3, 0.3], [0.2, -0.2], [0.1, -0.1]];
    let cells = grid(4, 2, |i, j| 10.0 * i as f64 + e[i][j]);
    let s = Summary::of_units(&cells, Rule::default());
    let c = s.components;
    assert!(c.ms_seed < c.ms_residual);
    let (a, b) = s.terms();
    assert!((a - (c.ms_task - c.ms_residual) / 8.0).abs() < 1e-12);
    assert!((b - c.ms_seed / 8.0).abs() < 1e-12);
    let (q3, q1) = (t_quantile(0.975, 3.0), t_quantile(0.975, 1.0));
    assert!((s.ci95 - (q3 * q3 * a + q1 * q1 * b).sqrt()).abs() < 1e-12);
    let q = Summary::of_units(&cells, Rule::Quadrature);
    assert!((q.terms().1 - c.ms_residual / 8.0).abs() < 1e-12);
    assert!(q.ci95 > s.ci95);
    // Both components estimated at 0 or not, the dominant factor is read off them.
    assert_eq!(s.dominant(), Some(Factor::Tasks));
}

#[test]
fn seeds_whose_means_coincide() {
    // Whole numbers (epochs to a threshold): both seeds' mean difference is exactly −1/6,
    // the task means tie with the noise (MS_T < MS_E), yet the cells differ. Banerjee's
    // rule has no floor, so both parts are 0 and the interval is the point (the claims
    // never judge a treatment made once per seed on fewer than 3 seeds); the legacy
    // `quadrature` keeps the residual's share.
    let x = [
        [0.0, -1.0],
        [-1.0, 0.0],
        [0.0, 0.0],
        [0.0, 0.0],
        [0.0, 0.0],
        [0.0, 0.0],
    ];
    let cells = grid(6, 2, |i, j| x[i][j]);
    let s = Summary::of_units(&cells, Rule::default());
    let c = s.components;
    assert_eq!(c.ms_seed, 0.0);
    assert!(c.ms_task < c.ms_residual && c.ms_residual > 0.0);
    assert_eq!((s.var, s.ci95), (0.0, 0.0), "{s:?}");
    assert_eq!(s.dominant(), Some(Factor::Residual));
    let q = Summary::of_units(&cells, Rule::Quadrature);
    assert!(q.var > 0.0 && q.df.is_finite(), "{q:?}");
    assert!(q.mean - q.ci95 < 0.0 && q.mean + q.ci95 > 0.0, "{q:?}");
}

#[test]
fn two_way_hand_case_satterthwaite() {
    let x = [[1.0, 3.0], [3.0, 5.0], [8.0, 10.0]];
    let s = Summary::of_units(&grid(3, 2, |i, j| x[i][j]), Rule::Satterthwaite);
    assert_eq!(s.rule, Rule::Satterthwaite);
    assert_eq!((s.n, s.tasks, s.seeds, s.design), (6, 3, 2, Design::TwoWay));
    assert!((s.mean - 5.0).abs() < 1e-12);
    // Additive: MS_E = 0; MS_T = 2·(9 + 1 + 16)/2 = 26; MS_S = 3·(1 + 1)/1 = 6.
    let c = s.components;
    assert!((c.ms_task - 26.0).abs() < 1e-12 && (c.ms_seed - 6.0).abs() < 1e-12);
    assert!(c.ms_residual.abs() < 1e-12);
    // V = (26 + 6 − 0)/6; ν = 32²/(26²/2 + 6²/1).
    assert!((s.var - 32.0 / 6.0).abs() < 1e-12);
    let nu = 32.0f64.powi(2) / (26.0f64.powi(2) / 2.0 + 36.0);
    assert!((s.df - nu).abs() < 1e-9);
    assert!((s.ci95 - t_quantile(0.975, nu) * (32.0f64 / 6.0).sqrt()).abs() < 1e-12);
    assert_eq!(s.dominant(), Some(Factor::Tasks));
}

#[test]
fn a_truncated_component_cancels_against_the_residual_under_satterthwaite() {
    satterthwaite_truncation(Rule::Satterthwaite);
}

fn satterthwaite_truncation(rule: Rule) {
    // No seed effect at all (columns identical in mean), tasks and noise: MS_S < MS_E
    // → V = MS_T/(T·S), ν = T − 1.
    let e = [[0.5, -0.5], [-0.3, 0.3], [0.2, -0.2], [0.1, -0.1]];
    let cells = grid(4, 2, |i, j| 10.0 * i as f64 + e[i][j]);
    let s = Summary::of_units(&cells, rule);
    assert!(s.components.ms_seed < s.components.ms_residual);
    assert_eq!(s.df, 3.0);
    assert!((s.var - s.components.ms_task / 8.0).abs() < 1e-12);
    assert_eq!(s.components.seed, 0.0);
    // Nothing but noise: V = MS_E/(T·S), ν = (T − 1)(S − 1).
    let noise = [[0.5, -0.5, 0.1], [-0.5, 0.5, -0.1], [0.2, 0.1, -0.3]];
    let s = Summary::of_units(&grid(3, 3, |i, j| noise[i][j]), rule);
    if s.components.ms_task <= s.components.ms_residual
        && s.components.ms_seed <= s.components.ms_residual
    {
        assert_eq!(s.df, 4.0);
        assert!((s.var - s.components.ms_residual / 9.0).abs() < 1e-12);
        assert_eq!(s.dominant(), Some(Factor::Residual));
    } else {
        panic!("the hand case should truncate both: {s:?}");
    }
}

#[test]
fn one_seed_or_one_task_is_one_way_and_says_so() {
    let s = Summary::of_units(&grid(4, 1, |i, _| [1.0, 2.0, 3.0, 4.0][i]), Rule::default());
    assert_eq!(s.design, Design::OverTasks);
    assert_eq!(s.df, 3.0);
    // s² = 5/3: half-width t_{3}·√(5/3)/2.
    assert!((s.ci95 - t_quantile(0.975, 3.0) * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
    assert!(
        s.basis().contains("one seed: one-way over tasks"),
        "{}",
        s.basis()
    );
    let s = Summary::of_units(&grid(1, 3, |_, j| j as f64), Rule::default());
    assert_eq!((s.design, s.df), (Design::OverSeeds, 2.0));
    assert_eq!(s.dominant(), Some(Factor::Seeds));
    let one = Summary::of_units(&grid(1, 1, |_, _| 7.0), Rule::default());
    assert_eq!(one.design, Design::Single);
    assert!(one.ci95.is_nan());
    assert_eq!(one.fmt(1), "7.0");
    assert_eq!(Summary::of_units(&[], Rule::default()).fmt(1), "n/a");
    assert_eq!(
        Verdict::of_part(&one, Claimed::Greater, one.p_value()),
        Verdict::Inconclusive
    );
}

#[test]
fn missing_and_non_finite_cells_leave_a_complete_rectangle() {
    // 4 tasks × 3 seeds; task 2 lacks seed 1 (NaN), seed 2 lacks task 0 and task 3.
    let mut cells = grid(4, 3, |i, j| (i * 3 + j) as f64);
    cells.retain(|((t, s), _)| !(*s == 2 && (*t == 0 || *t == 3)));
    for c in &mut cells {
        if c.0 == (2, 1) {
            c.1 = f64::NAN;
        }
    }
    let (tasks, seeds) = complete_rectangle(
        &cells
            .iter()
            .copied()
            .filter(|(_, x)| x.is_finite())
            .collect::<Vec<_>>(),
    );
    // Seed 2 misses half its tasks: it goes; then task 2 (one missing of two seeds).
    assert_eq!(seeds, vec![0, 1]);
    assert_eq!(tasks, vec![0, 1, 3]);
    let s = Summary::of_units(&cells, Rule::default());
    assert_eq!((s.n, s.tasks, s.seeds), (6, 3, 2));
    assert_eq!(s.dropped, cells.len() - 6);
    assert!(s.basis().contains("left out"), "{}", s.basis());
    // A repeated cell counts as left out, not twice.
    let mut rep = grid(2, 2, |i, j| (i + j) as f64);
    rep.push(((0, 0), 100.0));
    let s = Summary::of_units(&rep, Rule::default());
    assert_eq!((s.n, s.dropped), (4, 1));
    assert!((s.mean - 1.0).abs() < 1e-12);
}

#[test]
fn a_built_in_difference_is_found_when_paired() {
    // Tasks differ a lot, but a beats b by 0.5 ± small noise on every cell.
    let b = grid(4, 3, |i, j| 10.0 * i as f64 + j as f64);
    let noise = [
        0.01, -0.02, 0.03, 0.0, 0.02, -0.01, 0.01, 0.0, -0.03, 0.02, 0.01, -0.01,
    ];
    let a: Vec<(Unit, f64)> = b
        .iter()
        .zip(noise)
        .map(|((u, x), e)| (*u, x + 0.5 + e))
        .collect();
    let (sa, sb) = (
        Summary::of_units(&a, Rule::default()),
        Summary::of_units(&b, Rule::default()),
    );
    assert!(sa.lo() < sb.hi(), "the unpaired intervals overlap");
    let d = paired(&a, &b, Rule::default());
    assert_eq!(d.n, 12);
    assert!((d.mean - 0.5 - noise.iter().sum::<f64>() / 12.0).abs() < 1e-12);
    assert_eq!(
        Verdict::of_part(&d, Claimed::Greater, d.p_value()),
        Verdict::Supported
    );
    assert_eq!(
        Verdict::of_part(&d, Claimed::Less, d.p_value()),
        Verdict::Contradicted
    );
    assert_eq!(
        Verdict::of_part(&paired(&b, &a, Rule::default()), Claimed::Less, 1.0),
        Verdict::Supported
    );
    // Pairing uses common finite cells only.
    let x = vec![
        ((0, 0), 1.0),
        ((0, 1), f64::NAN),
        ((1, 0), 3.0),
        ((2, 0), 9.0),
    ];
    let y = vec![((1, 0), 1.0), ((0, 0), 0.5), ((0, 1), 2.0)];
    assert_eq!(
        paired_differences(&x, &y),
        vec![((0, 0), 0.5), ((1, 0), 2.0)]
    );
}

#[test]
fn contradiction_needs_the_holm_adjusted_p_value() {
    // A difference against the claim whose 95% interval excludes 0 but whose p-value,
    // Holm-adjusted in a family of 20 tests of which it is the smallest, does not clear
    // 0.05: contradicted alone, inconclusive in the family.
    let d = Summary::of_units(
        &grid(6, 1, |i, _| -1.0 + [0.4, -0.4, 0.3, -0.3, 0.8, -0.8][i]),
        Rule::default(),
    );
    assert!(d.hi() < 0.0);
    let p = d.p_value();
    assert!(p < 0.05 && 20.0 * p > 0.05, "{p}");
    // The p-value is where the interval's level reaches |μ̂|.
    assert!((d.half_width(1.0 - p) - d.mean.abs()).abs() < 1e-9);
    let mut family = vec![0.5; 20];
    family[3] = p;
    let adj = holm(&family);
    assert!((adj[3] - 20.0 * p).abs() < 1e-12);
    assert_eq!(
        Verdict::of_part(&d, Claimed::Greater, p),
        Verdict::Contradicted
    );
    assert_eq!(
        Verdict::of_part(&d, Claimed::Greater, adj[3]),
        Verdict::Inconclusive
    );
    // Pointing the claimed way is never a contradiction, whatever its p-value.
    assert_eq!(Verdict::of_part(&d, Claimed::Less, p), Verdict::Supported);
    use Verdict::*;
    assert_eq!(Verdict::all(&[Supported, Supported]), Supported);
    assert_eq!(Verdict::all(&[Supported, Inconclusive]), Inconclusive);
    assert_eq!(Verdict::all(&[Supported, Contradicted]), Contradicted);
    assert_eq!(Verdict::all(&[]), Inconclusive);
}

#[test]
fn seeds_needed_is_the_first_seed_count_that_clears_zero() {
    // Seeds dominate: seed effects ±1, tiny task effects, mean 0.6.
    let seed = [1.0, -1.0, 0.5];
    let task = [0.01, -0.01, 0.02, -0.02];
    let cells = grid(4, 3, |i, j| {
        0.6 + seed[j] + task[i] + 0.001 * ((i * j) % 3) as f64
    });
    let s = Summary::of_units(&cells, Rule::default());
    assert_eq!(s.dominant(), Some(Factor::Seeds));
    assert!(s.ci95 > s.mean.abs(), "inconclusive with 3 seeds: {s:?}");
    let need = s.seeds_needed().expect("seeds can do it");
    // The half-width with S′ seeds: the task part as estimated, the seed part's
    // variance per seed over S′ with t_{S′−1}.
    let (a, b) = s.terms();
    let qt = t_quantile(0.975, 3.0);
    let half = |s2: usize| {
        let qs = t_quantile(0.975, s2 as f64 - 1.0);
        (qt * qt * a + qs * qs * b * 3.0 / s2 as f64).sqrt()
    };
    assert!(half(need) < s.mean.abs(), "{need} seeds clear 0");
    assert!(
        need == 4 || half(need - 1) >= s.mean.abs(),
        "{need} is the first"
    );
    // An interval that already excludes 0 needs nothing.
    let clear = Summary::of_units(
        &grid(4, 3, |i, j| 5.0 + 0.1 * (i + j) as f64),
        Rule::default(),
    );
    assert_eq!(clear.seeds_needed(), None);
    // Under Satterthwaite's rule, the same question with its own ν.
    let sat = Summary::of_units(&cells, Rule::Satterthwaite);
    if let Some(n) = sat.seeds_needed() {
        let (a, b) = sat.terms();
        let t = t_quantile(0.975, sat.df);
        assert!(t * (a + b * 3.0 / n as f64).sqrt() < sat.mean.abs());
    }
}

/// One replicate of the crossed model: T × S cells with effects of the given sizes.
fn replicate(
    rng: &mut Pcg64,
    t: usize,
    s: usize,
    (sa, sb, se): (f64, f64, f64),
    mu: f64,
) -> Vec<(Unit, f64)> {
    let mut normal = || {
        // Box–Muller (a test's sampler; nothing here is a result path).
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let a: Vec<f64> = (0..t).map(|_| sa * normal()).collect();
    let b: Vec<f64> = (0..s).map(|_| sb * normal()).collect();
    let mut cells = Vec::with_capacity(t * s);
    for (i, ai) in a.iter().enumerate() {
        for (j, bj) in b.iter().enumerate() {
            cells.push(((i, j), mu + ai + bj + se * normal()));
        }
    }
    cells
}

/// The naive interval that treats the T·S cells as independent: x̄ ± t_{n−1}·s/√n.
fn naive_covers(cells: &[(Unit, f64)], mu: f64) -> bool {
    let n = cells.len() as f64;
    let m = cells.iter().map(|(_, x)| x).sum::<f64>() / n;
    let var = cells.iter().map(|(_, x)| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m - mu).abs() <= t_quantile(0.975, n - 1.0) * (var / n).sqrt()
}

#[test]
fn the_crossed_interval_covers_and_the_naive_one_does_not() {
    const REPS: usize = 2000;
    let mu = 0.3;
    // (σ_task, σ_seed, σ_res).
    let effects = [
        (0.0, 0.0, 1.0),
        (1.0, 0.0, 1.0),
        (0.0, 1.0, 1.0),
        (1.0, 1.0, 1.0),
        (2.0, 0.5, 0.5),
        (0.3, 2.0, 0.5),
        (0.0, 0.5, 1.0),
        (0.0, 2.0, 1.0),
    ];
    let mut rng = Pcg64::seed_from_u64(0x5eed_c0de);
    let (mut ours_all, mut sat_all) = (Vec::new(), Vec::new());
    let mut report = String::new();
    let mut naive_by = Vec::new();
    for t in [10, 100] {
        for s in [2, 3, 5] {
            for eff in effects {
                let (mut ours, mut sat, mut naive) = (0usize, 0usize, 0usize);
                for _ in 0..REPS {
                    let cells = replicate(&mut rng, t, s, eff, mu);
                    let q = Summary::of_units(&cells, Rule::default());
                    ours += usize::from((q.mean - mu).abs() <= q.ci95);
                    let w = Summary::of_units(&cells, Rule::Satterthwaite);
                    sat += usize::from((w.mean - mu).abs() <= w.ci95);
                    naive += usize::from(naive_covers(&cells, mu));
                }
                let r = REPS as f64;
                let (c, w, n) = (ours as f64 / r, sat as f64 / r, naive as f64 / r);
                report.push_str(&format!(
                    "T={t} S={s} σ={eff:?}: crossed {c:.3}, satterthwaite {w:.3}, naive {n:.3}\n"
                ));
                ours_all.push(c);
                sat_all.push(w);
                assert!(
                    c >= 0.90,
                    "crossed coverage {c} at T={t} S={s} {eff:?}\n{report}"
                );
                naive_by.push((t, s, eff, n));
            }
        }
    }
    // Where the seed effect is as large as the residual and the task effect, the naive
    // interval misses the seed term of the variance: it under-covers, the more so the
    // more tasks there are (its width shrinks with T·S, the seed term only with S).
    for &(t, s, eff, n) in &naive_by {
        if eff.1 >= eff.2 && eff.1 >= eff.0 {
            assert!(
                n <= 0.65,
                "naive coverage {n} at T={t} S={s} {eff:?}\n{report}"
            );
        }
        if eff.1 == eff.2 && eff.1 >= eff.0 {
            assert!(
                (0.15..=0.65).contains(&n),
                "naive coverage {n} at T={t} S={s} {eff:?}\n{report}"
            );
        }
    }
    let avg = ours_all.iter().sum::<f64>() / ours_all.len() as f64;
    let min = ours_all.iter().copied().fold(1.0, f64::min);
    let sat_min = sat_all.iter().copied().fold(1.0, f64::min);
    assert!(avg >= 0.94, "average crossed coverage {avg}\n{report}");
    // Satterthwaite's ν falls below the floor with two seeds: why it is not the default.
    assert!(
        sat_min < 0.90,
        "satterthwaite's worst setting {sat_min}\n{report}"
    );
    println!(
        "{report}crossed (default rule): worst {min:.4}, average {avg:.4}; satterthwaite: worst {sat_min:.4}"
    );
}

#[test]
fn equal_cells_give_a_point_interval_with_a_stated_nu() {
    // The difference of two learners that score alike on every (task, seed) cell.
    let cells = grid(4, 3, |_, _| 0.0);
    let q = Summary::of_units(&cells, Rule::Quadrature);
    assert_eq!(
        (q.design, q.mean, q.var, q.ci95),
        (Design::TwoWay, 0.0, 0.0, 0.0)
    );
    // every ν gives the point; the smaller factor's (S − 1 = 2) is the one stated
    assert_eq!(q.df, 2.0);
    let s = Summary::of_units(&cells, Rule::Satterthwaite);
    assert_eq!((s.ci95, s.df), (0.0, 6.0));
    for x in [&q, &s] {
        assert_eq!(
            Verdict::of_part(x, Claimed::Greater, x.p_value()),
            Verdict::Inconclusive
        );
    }
    // a constant, non-zero difference is a point too, and clears zero
    let c = Summary::of_units(&grid(4, 3, |_, _| 1.5), Rule::Quadrature);
    assert_eq!((c.ci95, c.df), (0.0, 2.0));
    assert_eq!(
        Verdict::of_part(&c, Claimed::Greater, c.p_value()),
        Verdict::Supported
    );
}

/// One replicate's grand mean and mean squares (MS_T, MS_S, MS_E), straight from the
/// simulated grid (the simulation's fast path; [`Summary::of_units`] computes the same).
fn mean_squares(grid: &[Vec<f64>]) -> (f64, (f64, f64, f64)) {
    let (t, s) = (grid.len(), grid[0].len());
    let (tf, sf) = (t as f64, s as f64);
    let row: Vec<f64> = grid.iter().map(|r| r.iter().sum::<f64>() / sf).collect();
    let col: Vec<f64> = (0..s)
        .map(|j| grid.iter().map(|r| r[j]).sum::<f64>() / tf)
        .collect();
    let g = row.iter().sum::<f64>() / tf;
    let ms_t = sf * row.iter().map(|m| (m - g).powi(2)).sum::<f64>() / (tf - 1.0);
    let ms_s = tf * col.iter().map(|m| (m - g).powi(2)).sum::<f64>() / (sf - 1.0);
    let mut sse = 0.0;
    for (i, r) in grid.iter().enumerate() {
        for (j, x) in r.iter().enumerate() {
            sse += (x - row[i] - col[j] + g).powi(2);
        }
    }
    (g, (ms_t, ms_s, sse / ((tf - 1.0) * (sf - 1.0))))
}

/// The simulation that chose the default rule. Synthetic crossed data x_ts = μ + a_t +
/// b_s + e_ts with task, seed and residual effects of several sizes (seed effect 0
/// included), T ∈ {10, 30, 100}, S ∈ {3, 5, 10, 20}, 2,000 replicates per setting; for
/// every rule the coverage of μ and the mean half-width relative to the interval with
/// known variance components, x̄ ± 1.96·√V_true. The criterion: coverage ≥ 0.93 in every
/// setting and ≥ 0.945 on average, mean width within 1.25× the known-components one at
/// S ≥ 5. Run with `--nocapture` to see the table.
#[test]
fn the_rules_by_coverage_and_width() {
    const REPS: usize = 2000;
    let mu = 0.3;
    let effects = [
        (0.0, 0.0, 1.0),
        (1.0, 0.0, 1.0),
        (2.0, 0.0, 0.5),
        (0.0, 1.0, 1.0),
        (1.0, 1.0, 1.0),
        (2.0, 0.5, 0.5),
        (0.3, 2.0, 0.5),
        (0.0, 0.5, 1.0),
    ];
    let z = {
        use statrs::distribution::{ContinuousCDF, Normal};
        Normal::new(0.0, 1.0).unwrap().inverse_cdf(0.975)
    };
    let mut rng = Pcg64::seed_from_u64(0xc0de_4a6e);
    // Per rule: (T, S, σ, coverage, width ratio).
    let mut table: Vec<Vec<(usize, usize, (f64, f64, f64), f64, f64)>> =
        vec![Vec::new(); Rule::ALL.len()];
    let mut text =
        String::from("T    S   (σ_task, σ_seed, σ_res)   coverage / width ÷ known-components\n");
    for (k, r) in Rule::ALL.iter().enumerate() {
        text.push_str(&format!("{}{}", if k == 0 { "" } else { " | " }, r.name()));
    }
    text.push('\n');
    for t in [10, 30, 100] {
        for s in [3, 5, 10, 20] {
            for eff in effects {
                let v_true = eff.0 * eff.0 / t as f64
                    + eff.1 * eff.1 / s as f64
                    + eff.2 * eff.2 / (t * s) as f64;
                let known = z * v_true.sqrt();
                let mut cover = [0usize; 3];
                let mut width = [0.0f64; 3];
                for rep in 0..REPS {
                    let cells = replicate(&mut rng, t, s, eff, mu);
                    let grid: Vec<Vec<f64>> = cells
                        .chunks(s)
                        .map(|c| c.iter().map(|x| x.1).collect())
                        .collect();
                    let (g, ms) = mean_squares(&grid);
                    for (k, &rule) in Rule::ALL.iter().enumerate() {
                        let q = Summary::two_way_core(g, t, s, ms, rule, false);
                        if rep == 0 {
                            // The fast path is the report's path.
                            let full = Summary::of_units(&cells, rule);
                            assert!((full.ci95 - q.ci95).abs() <= 1e-9 * (1.0 + q.ci95));
                            assert!((full.mean - q.mean).abs() <= 1e-12 * (1.0 + q.mean.abs()));
                        }
                        cover[k] += usize::from((q.mean - mu).abs() <= q.ci95);
                        width[k] += q.ci95;
                    }
                }
                text.push_str(&format!(
                    "{t:<4} {s:<3} ({:.1}, {:.1}, {:.1})      ",
                    eff.0, eff.1, eff.2
                ));
                for k in 0..Rule::ALL.len() {
                    let c = cover[k] as f64 / REPS as f64;
                    let w = width[k] / REPS as f64 / known;
                    table[k].push((t, s, eff, c, w));
                    text.push_str(&format!(
                        "{}{c:.3} / {w:.2}",
                        if k == 0 { "" } else { " | " }
                    ));
                }
                text.push('\n');
            }
        }
    }
    text.push_str(
        "\nsummary (S ≥ 3): worst coverage, mean coverage, widest mean width at S ≥ 5 (where)\n",
    );
    for (k, r) in Rule::ALL.iter().enumerate() {
        let rows = &table[k];
        let worst = rows.iter().map(|x| x.3).fold(1.0, f64::min);
        let mean = rows.iter().map(|x| x.3).sum::<f64>() / rows.len() as f64;
        let wide = rows
            .iter()
            .filter(|x| x.1 >= 5)
            .max_by(|a, b| a.4.total_cmp(&b.4))
            .unwrap();
        let over: Vec<String> = rows
            .iter()
            .filter(|x| x.1 >= 5 && x.4 > 1.25)
            .map(|x| format!("T={} S={} σ={:?}: {:.2}", x.0, x.1, x.2, x.4))
            .collect();
        text.push_str(&format!(
            "{:<13} worst {worst:.3}, mean {mean:.4}, widest {:.2} (T={} S={} σ={:?}); {} setting(s) at S ≥ 5 over 1.25×{}\n",
            r.name(),
            wide.4,
            wide.0,
            wide.1,
            wide.2,
            over.len(),
            if over.is_empty() {
                String::new()
            } else {
                format!(": {}", over.join("; "))
            }
        ));
    }
    println!("{text}");
    // The default meets the coverage criterion in every setting.
    let rows = &table[0];
    assert_eq!(Rule::ALL[0], Rule::default());
    let worst = rows.iter().map(|x| x.3).fold(1.0, f64::min);
    let mean = rows.iter().map(|x| x.3).sum::<f64>() / rows.len() as f64;
    assert!(worst >= 0.93, "worst coverage {worst}\n{text}");
    assert!(mean >= 0.945, "mean coverage {mean}\n{text}");
    // Its width is within 1.25× the known-components interval from S = 10 on. At S = 5 no
    // rule is, wherever the seeds or the residual carry the variance: the seed part's
    // quantile t_{4, 0.975} = 2.78 is 1.42× z = 1.96, and a rule that covers cannot avoid
    // it (Satterthwaite's ν is near 4 there too).
    for x in rows.iter().filter(|x| x.1 >= 10) {
        assert!(
            x.4 <= 1.25,
            "width {} at T={} S={} {:?}\n{text}",
            x.4,
            x.0,
            x.1,
            x.2
        );
    }
    for rows in &table {
        assert!(rows.iter().any(|x| x.1 == 5 && x.4 > 1.25), "{text}");
    }
    // Satterthwaite falls below 0.93 somewhere at S = 3: why it is not the default.
    let sat = &table[1];
    assert!(sat.iter().any(|x| x.1 == 3 && x.3 < 0.93), "{text}");
}

#[test]
fn holm_steps_down() {
    // p = 0.01, 0.04, 0.03, NaN (no test), 0.005: m = 4. Sorted 0.005, 0.01, 0.03, 0.04
    // → 4·0.005, 3·0.01, 2·0.03, 1·0.04 with the running maximum: 0.02, 0.03, 0.06, 0.06.
    let adj = holm(&[0.01, 0.04, 0.03, f64::NAN, 0.005]);
    let want = [0.03, 0.06, 0.06, f64::NAN, 0.02];
    for (a, w) in adj.iter().zip(want) {
        assert!(a.is_nan() && w.is_nan() || (a - w).abs() < 1e-12, "{adj:?}");
    }
    assert_eq!(holm(&[0.9, 0.8]), vec![1.0, 1.0]);
    assert_eq!(holm(&[0.3, 0.2]), vec![0.4, 0.4]);
    assert!(holm(&[]).is_empty());
}

#[test]
fn p_values_agree_with_the_interval_under_every_rule() {
    let mut rng = Pcg64::seed_from_u64(7);
    for rule in Rule::ALL {
        for _ in 0..20 {
            let cells = replicate(&mut rng, 10, 3, (0.5, 0.3, 1.0), 0.4);
            let q = Summary::of_units(&cells, rule);
            let p = q.p_value();
            assert!((0.0..=1.0).contains(&p), "{rule:?} {p}");
            let excludes = q.lo() > 0.0 || q.hi() < 0.0;
            assert_eq!(excludes, p < 0.05, "{rule:?}: {q:?} p = {p}");
        }
    }
}
