#!/usr/bin/env python3
"""Offline CQL baseline in PyTorch, trained on an M-CQR dataset file, evaluated with
`mcqr_env.evaluate` (independent learners, I-CQL in the paper's naming).

    pip install torch
    python examples/python/torch_offline_cql.py [--dataset train-000.mcap] [--steps 3000]

Without `--dataset`, a dataset is collected first with the eps-det:0.3 behaviour
(3,000 + 3,000 transitions, SPEC §3). Per UAV, a Q-network obs → 256 → 256 → A (ReLU)
is trained on the union of both splits with the CQL loss (SPEC §4):

    ½·mean (r + γ(1−d)·max_a′ Q̂(o′, a′) − Q(o, a))² + α·mean[logsumexp_ã Q(o, ã) − Q(o, a)]

γ = 0.99, α = 1, Adam 1e-4, global grad-norm clip 1.0, soft target update τ = 1e-3 (here
5e-3 to converge in a short demo run), batch 64. The greedy policy is then evaluated on
the dataset's own task and compared with det. Exits 0 with a message when torch is
not installed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

import mcqr_env

try:
    import torch
    from torch import nn
except ImportError:  # pragma: no cover - depends on the environment
    print("torch is not installed; skipping the PyTorch CQL example (pip install torch)")
    sys.exit(0)


def q_network(obs_dim: int, num_actions: int) -> nn.Module:
    return nn.Sequential(
        nn.Linear(obs_dim, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, num_actions)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, help="dataset MCAP file (default: collect one)")
    ap.add_argument("--steps", type=int, default=3000, help="gradient steps")
    ap.add_argument("--episodes", type=int, default=100, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--alpha", type=float, default=1.0, help="CQL weight")
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)

    with tempfile.TemporaryDirectory() as tmp:
        path = args.dataset
        if path is None:
            path = Path(tmp) / "train-000.mcap"
            task0 = mcqr_env.sample_tasks(1, seed=args.seed)[0]
            mcqr_env.collect_dataset(path, task0, "eps-det:0.3", seed=args.seed)
        data = mcqr_env.load_dataset(path)

    cfg, task = data["config"], data["task"]
    split = {k: np.concatenate([data["support"][k], data["query"][k]]) for k in data["support"]}
    n, agents, obs_dim = split["obs"].shape
    num_actions = cfg.num_actions
    print(f"dataset {data['meta']['name']}: {n} transitions, behaviour {data['meta']['behaviour']}")

    # Observations are scaled to about [0, 1] (cells by the grid, AoI by its cap).
    scale = torch.tensor([cfg.grid] * 2 + [cfg.aoi_max] * cfg.devices, dtype=torch.float32)
    obs = torch.from_numpy(split["obs"]) / scale
    next_obs = torch.from_numpy(split["next_obs"]) / scale
    actions = torch.from_numpy(split["actions"])
    # Rewards are in the hundreds; the paper's plotted scale (÷1000) keeps Q small.
    reward = torch.from_numpy(split["reward"]) / 1000.0
    done = torch.from_numpy(split["done"].astype(np.float32))

    nets = [q_network(obs_dim, num_actions) for _ in range(agents)]
    targets = [q_network(obs_dim, num_actions) for _ in range(agents)]
    for t, q in zip(targets, nets):
        t.load_state_dict(q.state_dict())
    params = [p for q in nets for p in q.parameters()]
    opt = torch.optim.Adam(params, lr=1e-4)
    gamma, tau, batch = 0.99, 5e-3, 64
    gen = torch.Generator().manual_seed(args.seed)

    for step in range(1, args.steps + 1):
        idx = torch.randint(0, n, (batch,), generator=gen)
        loss = torch.zeros(())
        for i, (q, qt) in enumerate(zip(nets, targets)):
            qs = q(obs[idx, i])
            q_a = qs.gather(1, actions[idx, i : i + 1]).squeeze(1)
            with torch.no_grad():
                y = reward[idx] + gamma * (1 - done[idx]) * qt(next_obs[idx, i]).max(1).values
            td = 0.5 * ((y - q_a) ** 2).mean()
            conservative = (torch.logsumexp(qs, dim=1) - q_a).mean()
            loss = loss + td + args.alpha * conservative
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)  # global norm, as the paper
        opt.step()
        with torch.no_grad():
            for q, qt in zip(nets, targets):
                for p, pt in zip(q.parameters(), qt.parameters()):
                    pt.mul_(1 - tau).add_(tau * p)
        if step % 500 == 0 or step == args.steps:
            print(f"step {step:5d}  loss {loss.item():.4f}")

    @torch.no_grad()
    def policy(o: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(o) / scale
        return np.stack([nets[i](x[:, i]).argmax(1).numpy() for i in range(agents)], axis=1)

    for name, pol in [("I-CQL (torch)", policy), ("det", "det"), ("RW", "random")]:
        m = mcqr_env.evaluate(pol, task, episodes=args.episodes, seed=args.seed, config=cfg)
        print(
            f"{name:>14}: normalized return {m['normalized_return']:8.3f}  "
            f"CVaR15 {m['normalized_cvar']:8.3f}  violations {m['violation_pct']:5.1f}%"
        )


if __name__ == "__main__":
    main()
