#!/usr/bin/env python3
"""Fig. 1's "> 50 epochs without meta-learning", tested directly on a run's rows.

    python3 scripts/fig1_late_share.py RUN [RUN ...]   (runs whose curves reach ≥ 60 epochs)

For every (test task, seed) cell of a learner's main evaluation (mean acting), the cell's own
threshold is 95% of the way from its epoch-0 return to its plateau (the mean of its last 10
evaluated epochs), and its time is the first evaluated epoch at which its curve reaches the
threshold (from below for a rising curve, from above for a falling one). Every cell reaches its
own threshold by the last epoch (some epoch of the plateau is at least its mean), so no time is
censored. Printed per learner: the cells, the median time, and the share of cells that need more
than 50 epochs (the paper: the plain learners need > 50, the meta learners ≈ 20). Read from
`RUN/rows.csv` alone.
"""

from __future__ import annotations

import csv
import statistics
import sys
from collections import defaultdict
from pathlib import Path

LEARNERS = ["I-CQR", "CTDE-CQR", "M-I-CQR", "M-CTDE-CQR", "I-CQL", "CTDE-CQL", "M-I-CQL", "M-CTDE-CQL"]
PLATEAU = 10


def cell_times(rows_csv: Path) -> dict[str, list[int]]:
    curves: dict[tuple[str, int, int], dict[int, float]] = defaultdict(dict)
    with rows_csv.open(newline="") as f:
        for r in csv.DictReader(f):
            if not r["eval"].startswith("main/") or r["algo"] not in LEARNERS:
                continue
            curves[(r["algo"], int(r["task_index"]), int(r["seed"]))][int(r["epoch"])] = float(
                r["normalized_return"]
            )
    times: dict[str, list[int]] = defaultdict(list)
    for (algo, _, _), c in sorted(curves.items()):
        epochs = sorted(c)
        if epochs[0] != 0 or epochs[-1] < 60:
            raise SystemExit(f"{rows_csv}: {algo}'s curves end at epoch {epochs[-1]}; need ≥ 60")
        start = c[0]
        plateau = statistics.fmean(c[e] for e in epochs[-PLATEAU:])
        thr = start + 0.95 * (plateau - start)
        rising = plateau >= start
        t = next(e for e in epochs if (c[e] >= thr if rising else c[e] <= thr))
        times[algo].append(t)
    return times


def main(argv: list[str]) -> int:
    if not argv:
        raise SystemExit(__doc__)
    print("| run | learner | cells | median epochs to its own 95% threshold | share of cells > 50 epochs |")
    print("|---|---|---:|---:|---:|")
    for run in argv:
        times = cell_times(Path(run) / "rows.csv")
        for algo in LEARNERS:
            if algo not in times:
                continue
            t = times[algo]
            late = sum(1 for x in t if x > 50)
            print(
                f"| {Path(run).name} | {algo} | {len(t)} | {statistics.median(t):g} | {late}/{len(t)} = {late / len(t):.2f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
