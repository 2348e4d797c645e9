#!/usr/bin/env python3
"""Offline discrete CQL in PyTorch, trained on each test task's data of an M-CQR collection
and scored on Table I's episodes with `mcqr_env.score_policy` (independent learners: I-CQL
in the paper's naming).

    pip install torch
    python examples/python/torch_offline_cql.py [--data DIR] [--steps 1500] [--out rows.json]

`--data` is a collection (`mcqr-cli collect` or `mcqr_env.collect_collection`); without it
a small eps-det:0.3 collection is made in a temporary directory. For every scored
(test task, seed) job — the jobs `mcqr-cli eval` runs, with the same train seed — a
Q-network per UAV, obs → 256 → 256 → A (ReLU), is trained from scratch on that task's
support + query transitions (`mcqr_env.load_dataset`) with the CQL loss (design §4):

    ½·mean (r + γ(1−d)·max_a′ Q̂(o′, a′) − Q(o, a))² + α·mean[logsumexp_ã Q(o, ã) − Q(o, a)]

γ = 0.99, α = 1, Adam 1e-4, global grad-norm clip 1.0, soft target update τ (1e-3 in the
paper; 5e-3 here to converge in a short run), batch 64. The greedy policy is then scored on
the job's episodes; the rows (the fields of `mcqr-cli eval`'s rows) go to `--out` as an
`mcqr-score-rows` file, which the report reads as extra Table I rows (`--extra-rows`).
det is scored on the same episodes for comparison. Exits 0 with a message when torch is
not installed.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable, Dict, List

import numpy as np

import mcqr_env

try:
    import torch
    from torch import nn
except ImportError:  # pragma: no cover - depends on the environment
    print("torch is not installed; skipping the PyTorch CQL example (pip install torch)")
    sys.exit(0)


def q_network(obs_dim: int, num_actions: int, hidden: int) -> nn.Module:
    return nn.Sequential(
        nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
        nn.Linear(hidden, num_actions),
    )


def train_cql(data: Dict[str, Any], args: argparse.Namespace, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """Trains per-UAV CQL Q-networks on one task's dataset; returns the greedy policy."""
    torch.manual_seed(seed)
    cfg = data["config"]
    split = {k: np.concatenate([data["support"][k], data["query"][k]]) for k in data["support"]}
    n, agents, obs_dim = split["obs"].shape
    # Observations scaled to about [0, 1] (cells by the grid, AoI by its cap).
    scale = torch.tensor([cfg.grid] * 2 + [cfg.aoi_max] * cfg.devices, dtype=torch.float32)
    obs = torch.from_numpy(split["obs"]) / scale
    next_obs = torch.from_numpy(split["next_obs"]) / scale
    actions = torch.from_numpy(split["actions"])
    # Rewards are in the hundreds; the paper's plotted scale (÷1000) keeps Q small.
    reward = torch.from_numpy(split["reward"]) / 1000.0
    done = torch.from_numpy(split["done"].astype(np.float32))

    nets = [q_network(obs_dim, cfg.num_actions, args.hidden) for _ in range(agents)]
    targets = [q_network(obs_dim, cfg.num_actions, args.hidden) for _ in range(agents)]
    for t, q in zip(targets, nets):
        t.load_state_dict(q.state_dict())
    params = [p for q in nets for p in q.parameters()]
    opt = torch.optim.Adam(params, lr=1e-4)
    gamma, tau, batch = 0.99, 5e-3, 64
    gen = torch.Generator().manual_seed(seed)
    for _ in range(args.steps):
        idx = torch.randint(0, n, (batch,), generator=gen)
        loss = torch.zeros(())
        for i, (q, qt) in enumerate(zip(nets, targets)):
            qs = q(obs[idx, i])
            q_a = qs.gather(1, actions[idx, i : i + 1]).squeeze(1)
            with torch.no_grad():
                y = reward[idx] + gamma * (1 - done[idx]) * qt(next_obs[idx, i]).max(1).values
            td = 0.5 * ((y - q_a) ** 2).mean()
            conservative = (torch.logsumexp(qs, dim=1) - q_a).mean()
            loss = loss + td + args.cql_weight * conservative
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)  # global norm, as the paper
        opt.step()
        with torch.no_grad():
            for q, qt in zip(nets, targets):
                for p, pt in zip(q.parameters(), qt.parameters()):
                    pt.mul_(1 - tau).add_(tau * p)

    @torch.no_grad()
    def policy(o: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(o) / scale
        return np.stack([nets[i](x[:, i]).argmax(1).numpy() for i in range(agents)], axis=1)

    return policy


def summary(name: str, rows: List[Dict[str, Any]]) -> str:
    col = lambda k: np.array([r[k] for r in rows], dtype=float)  # noqa: E731
    return (
        f"{name:>14}: normalized return {col('normalized_return').mean():8.3f}  "
        f"CVaR15 {col('normalized_cvar').mean():8.3f}  violations {col('violation_pct').mean():5.1f}%"
        f"  ({len(rows)} task × seed jobs)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, help="collection directory (default: collect a small one)")
    ap.add_argument("--out", type=Path, help="write the rows file here (mcqr-score-rows)")
    ap.add_argument("--force", action="store_true", help="overwrite --out")
    ap.add_argument("--steps", type=int, default=1500, help="gradient steps per job")
    ap.add_argument("--hidden", type=int, default=256, help="hidden width")
    ap.add_argument("--episodes", type=int, default=100, help="evaluation episodes per job")
    ap.add_argument("--seeds", type=int, default=2, help="seeds per test task")
    ap.add_argument("--max-tasks", type=int, default=3, help="score the first N test tasks")
    ap.add_argument("--seed", type=int, default=0, help="base seed of the protocol")
    ap.add_argument("--cql-weight", type=float, default=1.0, help="weight of the CQL term")
    args = ap.parse_args()
    torch.set_num_threads(1)

    with tempfile.TemporaryDirectory() as tmp:
        data_dir = args.data
        if data_dir is None:
            data_dir = Path(tmp) / "data"
            mcqr_env.collect_collection(
                data_dir, train_tasks=1, test_tasks=args.max_tasks, behaviour="eps-det:0.3",
                seed=args.seed, support=3000, query=3000,
            )
        manifest = json.loads((data_dir / "tasks.json").read_text())
        files = [data_dir / e["file"] for e in manifest["test"]]

        def make_policy(task_index: int, seed: int, train_seed: int) -> Callable[[np.ndarray], np.ndarray]:
            data = mcqr_env.load_dataset(files[task_index])
            print(f"  training on {data['meta']['name']} (seed {seed}): "
                  f"{len(data['support']['reward']) + len(data['query']['reward'])} transitions",
                  flush=True)
            return train_cql(data, args, train_seed % 2**63)

        common = dict(episodes=args.episodes, seeds=args.seeds, seed=args.seed, max_tasks=args.max_tasks)
        rows = mcqr_env.score_policy(
            make_policy, data_dir, algo="I-CQL (torch)", per_unit=True, out=args.out,
            force=args.force, **common,
        )
        det = mcqr_env.score_baseline("det", data_dir, **common)
    print(summary("I-CQL (torch)", rows))
    print(summary("det", det))
    if args.out:
        print(f"wrote {len(rows)} rows to {args.out}")


if __name__ == "__main__":
    main()
