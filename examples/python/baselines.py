#!/usr/bin/env python3
"""Evaluate the paper's two baselines, RW (random) and det, with numpy only.

    python examples/python/baselines.py [--tasks 5] [--episodes 100] [--seed 0]

For each of `--tasks` tasks drawn from the paper's distribution, runs both baselines
for `--episodes` episodes and prints the design §2 metrics (normalized return, CVaR 15%,
AoI, power in dBm, violation rate), then the mean and spread over tasks. Also shows the
same det numbers computed by stepping a BatchEnv by hand with a numpy policy.
"""

from __future__ import annotations

import argparse

import numpy as np

import mcqr_env


def greedy_aoi(obs: np.ndarray) -> np.ndarray:
    """A numpy policy: each UAV hovers and schedules the device with the largest AoI."""
    return np.argmax(obs[:, :, 2:], axis=2) * 5


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    tasks = mcqr_env.sample_tasks(args.tasks, seed=args.seed)
    cols = ["norm. return", "CVaR15 (norm.)", "AoI", "power dBm", "violation %"]
    print(f"{'policy':>10} {'task':>4} " + " ".join(f"{c:>15}" for c in cols))
    summary: dict = {}
    for name, policy in [("RW", "random"), ("det", "det"), ("greedy-AoI", greedy_aoi)]:
        rows = []
        for k, task in enumerate(tasks):
            m = mcqr_env.evaluate(policy, task, episodes=args.episodes, seed=args.seed + k)
            power = m["power_dbm"] if m["power_dbm"] is not None else float("nan")
            row = [m["normalized_return"], m["normalized_cvar"], m["aoi"], power, m["violation_pct"]]
            rows.append(row)
            print(f"{name:>10} {k:>4} " + " ".join(f"{v:15.3f}" for v in row))
        summary[name] = np.array(rows)
    print()
    for name, rows in summary.items():
        mean, std = rows.mean(axis=0), rows.std(axis=0)
        print(f"{name:>10} mean " + " ".join(f"{m:8.3f} ± {s:5.2f}" for m, s in zip(mean, std)))

    # The same kind of number by hand: 100 episodes of task 0 side by side in a BatchEnv.
    batch = mcqr_env.BatchEnv(args.episodes, tasks=tasks[0], seed=args.seed)
    returns = np.zeros(args.episodes)
    for _ in range(batch.config.episode_len):
        batch.step(greedy_aoi(batch.obs))
        returns += batch.rewards
    print(f"\ngreedy-AoI on task 0 via BatchEnv: normalized return {returns.mean() / 1000:.3f}")


if __name__ == "__main__":
    main()
