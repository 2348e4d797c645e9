#!/usr/bin/env python3
"""The stage profile of a `mcqr-cli reproduce` directory.

    python bench/stage_profile.py DIR [--peak-gflops 150] [--markdown]

DIR is a reproduce directory, or a committed copy of a run's results whose job profiles sit
under `DIR/profiles/` in the run's layout (`docs/results/paper-table1`): the FLOP and CPU
columns come out the same; the wall column needs the run's stage markers, which such a
copy does not hold.

Every job writes its profile beside its outputs: each collected task (`data/profile/TASK.json`,
and the λ collections'), every training or meta-training run (`runs/**/seed-K/profile.json`),
every evaluation job (`eval/**/seed-K/profile.json`, split into its fine-tune epochs and its
episodes). Each holds the FLOPs of the
matrix products the host kernels ran (counted by `cqr_learn::thread_flops`, 2·m·n·k per
product) and the CPU seconds of the threads that ran them. The wall seconds are each job's
own (its `stage.json` marker, or the task's profile), summed: jobs run side by side, so
their sum exceeds the run's wall time.

This prints one line per stage: stage → FLOPs → CPU seconds → GFLOP per CPU second → % of
one core's FMA peak (`--peak-gflops`, default 150: AVX-512, two FMA units at ≈ 2.3–2.5 GHz;
give your machine's), and the wall seconds of its markers. Stages reused from an earlier
run keep the profile of the run that made them. Work that is not a matrix product (env
steps, the DQN behaviour's replay, sampling) counts CPU time but no FLOPs.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import OrderedDict
from pathlib import Path
from typing import Dict, List


def load(p: Path) -> dict:
    return json.loads(p.read_text())


def marker_seconds(dir_: Path) -> float:
    m = dir_ / "stage.json"
    if not m.is_file():
        return float("nan")
    return float(load(m).get("seconds", float("nan")))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dir", type=Path, help="a reproduce output directory")
    ap.add_argument("--peak-gflops", type=float, default=150.0, help="one core's FMA peak, GFLOP/s")
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = ap.parse_args()
    root: Path = args.dir
    # A finished run has its config.toml; one in progress (or stopped) its plan.json.
    if not any((root / f).is_file() for f in ("config.toml", "plan.json")):
        print(f"{root}: not a reproduce directory (no config.toml or plan.json)", file=sys.stderr)
        return 2

    # A committed copy of a run's results: its profiles, in the run's layout, under profiles/.
    if not (root / "data").is_dir() and (root / "profiles").is_dir():
        root = root / "profiles"

    # stage -> {units, flops, cpu_s, wall_s}
    rows: "OrderedDict[str, Dict[str, float]]" = OrderedDict()

    def add(stage: str, units: float, unit: str, flops: float, cpu_s: float, wall_s: float) -> None:
        r = rows.setdefault(stage, {"units": 0.0, "unit": unit, "flops": 0.0, "cpu_s": 0.0, "wall_s": 0.0})
        r["units"] += units
        r["flops"] += flops
        r["cpu_s"] += cpu_s
        if wall_s == wall_s:  # not NaN
            r["wall_s"] += wall_s

    data_dirs = [root / "data"] + (sorted((root / "data-lambda").glob("*")) if (root / "data-lambda").is_dir() else [])
    for d in data_dirs:
        for p in sorted((d / "profile").glob("*.json")):
            j = load(p)
            name = "collect" if d.name == "data" else "collect (λ sweep)"
            add(f"{name}: {j['behaviour']}", 1, "tasks", j["cost"]["flops"], j["cost"]["cpu_s"], j.get("wall_s", float("nan")))
    for p in sorted((root / "runs").rglob("profile.json")) if (root / "runs").is_dir() else []:
        j = load(p)
        add(f"{j['stage']}: {j['algorithm']}", j["epochs_run"], "epochs", j["cost"]["flops"], j["cost"]["cpu_s"], marker_seconds(p.parent))
    for p in sorted((root / "eval").rglob("profile.json")) if (root / "eval").is_dir() else []:
        j = load(p)
        c = j["cost"]
        purpose = p.relative_to(root / "eval").parts[0]  # main, size-R, tasks-N, lambda-L
        group = "Table I / Fig. 1" if purpose == "main" else "Fig. 2"
        add(f"fine-tune ({group})", c["epochs"], "epochs", c["finetune"]["flops"], c["finetune"]["cpu_s"], float("nan"))
        add(f"episodes ({group})", c["episodes"], "episodes", c["act"]["flops"], c["act"]["cpu_s"], float("nan"))
        add(f"evaluation jobs ({group}): wall", 1, "jobs", 0.0, 0.0, marker_seconds(p.parent))
    if not rows:
        print(f"{root}: no profile.json below it (made by a version before the stage profile?)", file=sys.stderr)
        return 2

    total_cpu = sum(r["cpu_s"] for r in rows.values())
    head = ["stage", "units", "FLOPs (counted)", "CPU s", "% of CPU", "GFLOP/s per core", "% of peak", "wall s (markers)"]
    lines: List[List[str]] = []
    for stage, r in rows.items():
        gflops = r["flops"] / r["cpu_s"] / 1e9 if r["cpu_s"] > 0 else 0.0
        lines.append([
            stage,
            f"{r['units']:.0f} {r['unit']}",
            f"{r['flops']:.3e}" if r["flops"] else "—",
            f"{r['cpu_s']:.1f}" if r["cpu_s"] else "—",
            f"{100 * r['cpu_s'] / total_cpu:.1f}" if r["cpu_s"] else "—",
            f"{gflops:.1f}" if r["flops"] else "—",
            f"{100 * gflops / args.peak_gflops:.0f}%" if r["flops"] else "—",
            f"{r['wall_s']:.0f}" if r["wall_s"] else "—",
        ])
    total_flops = sum(r["flops"] for r in rows.values())
    lines.append(["total", "", f"{total_flops:.3e}", f"{total_cpu:.1f}", "100", f"{total_flops / total_cpu / 1e9:.1f}", f"{100 * total_flops / total_cpu / 1e9 / args.peak_gflops:.0f}%", ""])
    if args.markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for l in lines:
            print("| " + " | ".join(l) + " |")
    else:
        widths = [max(len(x[i]) for x in lines + [head]) for i in range(len(head))]
        for l in [head] + lines:
            print("  ".join(x.ljust(w) if i == 0 else x.rjust(w) for i, (x, w) in enumerate(zip(l, widths))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
