#!/usr/bin/env python3
"""The naive and the crossed interval of a paired comparison, from a report's rows.csv.

    python3 scripts/naive_vs_crossed.py DIR/rows.csv A B [METRIC] [EPOCH]

For every (test task, seed) cell both algorithms have (evaluation `main/…`, acting as the
label says), d = A − B. The naive interval treats the T·S cells as independent (a t-interval
with T·S − 1 degrees of freedom, what the report used before); the crossed ones are the report's
two-way random-effects rules (d = μ + a_t + b_s + e): `quadrature`, the default,
√(t²_{T−1}·A + t²_{S−1}·B) with A = max(MS_T − MS_E, 0)/(T·S) and B = max(MS_S, MS_E)/(T·S) when S ≤ T
(mirrored otherwise), and `satterthwaite`, t_ν·√V with V = (max(MS_T, MS_E) + max(MS_S, MS_E)
− MS_E)/(T·S) and Satterthwaite's ν. Standard library only: t quantiles by bisection on the
regularised incomplete beta function.
"""

import csv
import math
import sys


def betacf(a, b, x):
    """Continued fraction of the incomplete beta function (Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        for num in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                    -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
    return h


def t_cdf(t, nu):
    x = nu / (nu + t * t)
    a, b = nu / 2.0, 0.5
    lbeta = math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    front = math.exp(a * math.log(x) + b * math.log(1 - x) - lbeta)
    ib = front * betacf(a, b, x) / a if x < (a + 1) / (a + b + 2) else 1 - front * betacf(b, a, 1 - x) / b
    return 1 - 0.5 * ib if t > 0 else 0.5 * ib


def t_quantile(p, nu):
    lo, hi = 0.0, 1e4
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if t_cdf(mid, nu) < p else (lo, mid)
    return (lo + hi) / 2


def main():
    path, a, b = sys.argv[1:4]
    metric = sys.argv[4] if len(sys.argv) > 4 else "normalized_return"
    epoch = sys.argv[5] if len(sys.argv) > 5 else "20"
    val = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["eval"].startswith("main/") and r["epoch"] == epoch and r[metric] not in ("", "NaN"):
                val[(r["algo"], r["acting"], int(r["task_index"]), int(r["seed"]))] = float(r[metric])

    def cells(label):
        acting = "cvar" if "(CVaR" in label else None
        algo = label.split(" (CVaR")[0]
        return {(t, s): v for (al, ac, t, s), v in val.items()
                if al == algo and (acting is None or ac.startswith("cvar")) and (acting or not ac.startswith("cvar"))}

    ca, cb = cells(a), cells(b)
    keys = sorted(set(ca) & set(cb))
    tasks = sorted({t for t, _ in keys})
    seeds = sorted({s for _, s in keys})
    d = {k: ca[k] - cb[k] for k in keys}
    T, S, n = len(tasks), len(seeds), len(keys)
    assert n == T * S, "an incomplete tasks × seeds rectangle"
    mean = sum(d.values()) / n
    sd = math.sqrt(sum((x - mean) ** 2 for x in d.values()) / (n - 1))
    naive = t_quantile(0.975, n - 1) * sd / math.sqrt(n)
    mt = {t: sum(d[(t, s)] for s in seeds) / S for t in tasks}
    ms = {s: sum(d[(t, s)] for t in tasks) / T for s in seeds}
    MS_T = S * sum((mt[t] - mean) ** 2 for t in tasks) / (T - 1)
    MS_S = T * sum((ms[s] - mean) ** 2 for s in seeds) / (S - 1)
    MS_E = sum((d[(t, s)] - mt[t] - ms[s] + mean) ** 2 for t in tasks for s in seeds) / ((T - 1) * (S - 1))
    terms = []  # (coefficient, mean square, df)
    if MS_T > MS_E:
        terms.append((1, MS_T, T - 1))
    if MS_S > MS_E:
        terms.append((1, MS_S, S - 1))
    if MS_T > MS_E and MS_S > MS_E:
        terms.append((-1, MS_E, (T - 1) * (S - 1)))
    if not terms:
        terms.append((1, MS_E, (T - 1) * (S - 1)))
    V = sum(c * m for c, m, _ in terms) / (T * S)
    nu = (sum(c * m for c, m, _ in terms) ** 2) / sum(m * m / df for _, m, df in terms)
    satt = t_quantile(0.975, nu) * math.sqrt(V)
    if S <= T:
        A, B = max(MS_T - MS_E, 0) / n, max(MS_S, MS_E) / n
    else:
        A, B = max(MS_T, MS_E) / n, max(MS_S - MS_E, 0) / n
    quad = math.sqrt(t_quantile(0.975, T - 1) ** 2 * A + t_quantile(0.975, S - 1) ** 2 * B)
    print(f"{a} − {b} ({metric}, epoch {epoch}), {T} tasks × {S} seeds: μ̂ = {mean:+.3f}; "
          f"naive ± {naive:.3f} (df {n - 1}); crossed ± {quad:.3f} (quadrature); "
          f"satterthwaite ± {satt:.3f} (ν = {nu:.1f})")


if __name__ == "__main__":
    main()
