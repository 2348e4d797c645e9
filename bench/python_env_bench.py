#!/usr/bin/env python3
"""Throughput of the Python package `mcqr_env` (its performance targets).

    python bench/python_env_bench.py [--quick]

Measures, on the paper config (2 UAVs, 10 devices):
  * UavEnv.step from Python, µs per step (target ≤ 5 µs; the authors' NumPy env ≈ 240 µs);
  * BatchEnv.step with 1,024 envs, env-steps per second (target ≥ 5 M/s);
  * load_dataset of a 1 M-transition file, seconds (target ≤ 1 s).
Each number is the best of a few repeats (the machine may be busy). Exits 1 if a target
is missed, so CI can run it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, List

import numpy as np

import mcqr_env


def best(fn: Callable[[], float], repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def bench_uav_env(steps: int) -> float:
    task = mcqr_env.sample_tasks(1, seed=0)[0]
    env = mcqr_env.UavEnv(task, seed=0)
    actions = [[int(a), int(b)] for a, b in np.random.default_rng(0).integers(0, 55, size=(100, 2))]

    def run() -> float:
        env.reset(seed=0)
        t0 = time.perf_counter()
        for k in range(steps):
            if env.t == 100:
                env.reset()
            env.step(actions[k % 100])
        return (time.perf_counter() - t0) / steps * 1e6

    return best(run, 3)


def bench_batch(n: int, calls: int) -> float:
    b = mcqr_env.BatchEnv(n, seed=0)
    acts: List[np.ndarray] = [
        np.random.default_rng(k).integers(0, 55, size=(n, 2)) for k in range(8)
    ]
    b.step(acts[0])

    def run() -> float:
        t0 = time.perf_counter()
        for k in range(calls):
            b.step(acts[k % 8])
        return n * calls / (time.perf_counter() - t0)

    return max(run() for _ in range(3))


def bench_load(rows: int, directory: Path) -> float:
    task = mcqr_env.sample_tasks(1, seed=0)[0]
    path = directory / "bench.mcap"
    mcqr_env.collect_dataset(path, task, "eps-det:0.3", seed=0, support=rows // 2, query=rows - rows // 2)

    def run() -> float:
        t0 = time.perf_counter()
        d = mcqr_env.load_dataset(path)
        dt = time.perf_counter() - t0
        assert d["support"]["obs"].shape[0] + d["query"]["obs"].shape[0] == rows
        return dt

    return best(run, 3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer iterations (smoke run)")
    args = ap.parse_args()
    steps, calls, rows = (20_000, 200, 100_000) if args.quick else (200_000, 2_000, 1_000_000)

    us = bench_uav_env(steps)
    sps = bench_batch(1024, calls)
    with tempfile.TemporaryDirectory() as tmp:
        load_s = bench_load(rows, Path(tmp))
    per_m = load_s * 1_000_000 / rows

    ok = us <= 5.0 and sps >= 5e6 and per_m <= 1.0
    print(f"UavEnv.step:            {us:7.2f} µs/step           (target ≤ 5 µs)")
    print(f"BatchEnv(1024).step:    {sps / 1e6:7.2f} M env-steps/s    (target ≥ 5 M/s)")
    print(f"load_dataset({rows:,}): {load_s:7.3f} s  ({per_m:.3f} s per 1 M, target ≤ 1 s)")
    print("all targets met" if ok else "TARGET MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
