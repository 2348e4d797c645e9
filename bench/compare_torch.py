#!/usr/bin/env python3
"""Time one CTDE-CQR gradient step in PyTorch (one thread) and compare with the Rust/burn step.

The PyTorch step is the same computation as `cqr_learn::Learner::train_step` for
`ctde-cqr` at paper settings (crates/cqr-learn/benches/train_step.rs, `train_step/ctde-cqr`):

- 2 agents, each an MLP 12 -> 256 -> 256 -> 55*8 (ReLU), output viewed as (B, N=8, A=55);
  a Polyak target copy per agent; batch B = 64;
- loss = QR + alpha * sum_i conservative_i (design §4, loss convention `paper`, the Rust default):
  VDN sums of the data-action quantiles, targets r + gamma (1 - d) sum_i Zhat^i(o', a*^i) with
  a*^i = argmax of the target mean, quantile Huber (kappa = 1) weighted by tau of the *predicted*
  quantile, (1/N^2) mean_b sum_j sum_j';
  conservative term mean_b (1/N) sum_j [logsumexp_a Z_j - Z_j(a)];
- backward, clip_grad_norm_(all parameters, 1.0), Adam(lr 1e-4, eps 1e-8) step, Polyak tau = 1e-3.

The Rust time comes from criterion's estimate for `train_step/ctde-cqr`
(target/criterion/train_step/ctde-cqr/new/estimates.json), from `--rust-ms`, or, with
`--run-rust`, from running `cargo bench -p cqr-learn --bench train_step -- train_step/ctde-cqr`
first. Prints both times and the ratio torch / rust (> 1 means Rust is faster).

torch is optional and not needed by the project: without it the script says so and exits 2.

Usage:  python3 bench/compare_torch.py [--run-rust] [--clock wall|cpu] [--rust-ms 4.2] [--steps 300]

With --clock cpu both sides time their thread's CPU time (MCQR_BENCH_CLOCK=cpu for the Rust
bench, time.thread_time for PyTorch), so a busy machine slows neither measurement much.
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
ESTIMATES = ROOT / "target" / "criterion" / "train_step" / "ctde-cqr" / "new" / "estimates.json"

AGENTS, OBS, ACTIONS, N, HIDDEN, BATCH = 2, 12, 55, 8, 256, 64
GAMMA, ALPHA, KAPPA, LR, EPS, CLIP, TAU = 0.99, 1.0, 1.0, 1e-4, 1e-8, 1.0, 1e-3


def rust_ms(args):
    if args.rust_ms is not None:
        return args.rust_ms, "--rust-ms"
    if args.run_rust or not ESTIMATES.exists():
        cmd = ["cargo", "bench", "-p", "cqr-learn", "--bench", "train_step", "--", "train_step/ctde-cqr"]
        env = dict(os.environ)
        if args.clock == "cpu":
            env["MCQR_BENCH_CLOCK"] = "cpu"
        print("running:", "MCQR_BENCH_CLOCK=cpu" if args.clock == "cpu" else "", " ".join(cmd), flush=True)
        subprocess.run(cmd, cwd=ROOT, check=True, env=env)
    est = json.loads(ESTIMATES.read_text())
    # criterion stores nanoseconds; the median is robust to the other load on a shared box
    return est["median"]["point_estimate"] / 1e6, str(ESTIMATES.relative_to(ROOT))


def torch_ms(steps, clock):
    import torch
    import torch.nn as nn

    torch.set_num_threads(1)
    torch.manual_seed(0)

    def mlp():
        return nn.Sequential(nn.Linear(OBS, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
                             nn.Linear(HIDDEN, ACTIONS * N))

    nets = [mlp() for _ in range(AGENTS)]
    targets = [mlp() for _ in range(AGENTS)]
    for t, n in zip(targets, nets):
        t.load_state_dict(n.state_dict())
    params = [p for n in nets for p in n.parameters()]
    opt = torch.optim.Adam(params, lr=LR, eps=EPS)
    taus = ((2 * torch.arange(N, dtype=torch.float32) + 1) / (2 * N)).view(1, N, 1)

    g = torch.Generator().manual_seed(1)
    obs = [torch.randint(0, 100, (BATCH, OBS), generator=g).float() for _ in range(AGENTS)]
    nxt = [torch.randint(0, 100, (BATCH, OBS), generator=g).float() for _ in range(AGENTS)]
    act = [torch.randint(0, ACTIONS, (BATCH, 1), generator=g) for _ in range(AGENTS)]
    rew = -400 * torch.rand(BATCH, generator=g)
    done = (torch.rand(BATCH, generator=g) < 0.01).float()

    def step():
        pred_sum, next_sum, cons = 0.0, 0.0, 0.0
        for i in range(AGENTS):
            z = nets[i](obs[i]).view(BATCH, N, ACTIONS)
            with torch.no_grad():
                zn = targets[i](nxt[i]).view(BATCH, N, ACTIONS)
                a_star = zn.mean(dim=1).argmax(dim=1, keepdim=True)          # (B, 1)
                next_sum = next_sum + zn.gather(2, a_star.unsqueeze(1).expand(BATCH, N, 1)).squeeze(2)
            idx = act[i].unsqueeze(1).expand(BATCH, N, 1)
            z_a = z.gather(2, idx).squeeze(2)                                   # (B, N)
            pred_sum = pred_sum + z_a
            cons = cons + (torch.logsumexp(z, dim=2) - z_a).mean()
        y = rew.unsqueeze(1) + GAMMA * (1 - done).unsqueeze(1) * next_sum      # (B, N')
        u = y.unsqueeze(1) - pred_sum.unsqueeze(2)                              # (B, N, N')
        huber = torch.where(u.abs() <= KAPPA, 0.5 * u.pow(2), KAPPA * (u.abs() - 0.5 * KAPPA))
        qr = ((taus - (u.detach() < 0).float()).abs() * huber).mean(dim=(1, 2)).mean()
        loss = qr + ALPHA * cons
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(params, CLIP)
        opt.step()
        with torch.no_grad():
            for t, n in zip(targets, nets):
                for tp, p in zip(t.parameters(), n.parameters()):
                    tp.mul_(1 - TAU).add_(p, alpha=TAU)
        return loss.item()

    for _ in range(20):
        step()
    # thread CPU time (as the Rust bench's MCQR_BENCH_CLOCK=cpu) or wall time
    now = time.thread_time if clock == "cpu" else time.perf_counter
    times = []
    for _ in range(steps):
        t0 = now()
        step()
        times.append(now() - t0)
    return statistics.median(times) * 1e3, torch.__version__


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-rust", action="store_true", help="run the criterion bench first")
    ap.add_argument("--rust-ms", type=float, help="use this Rust step time (ms) instead")
    ap.add_argument("--steps", type=int, default=300, help="timed PyTorch steps (median reported)")
    ap.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                    help="wall time, or each side's thread CPU time (fairer on a loaded machine)")
    args = ap.parse_args()
    try:
        import torch  # noqa: F401
    except ImportError:
        print("PyTorch is not installed: this optional comparison needs `pip install torch` (CPU build).\n"
              "The Rust number alone: cargo bench -p cqr-learn --bench train_step -- train_step/ctde-cqr",
              file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    r_ms, r_src = rust_ms(args)
    t_ms, version = torch_ms(args.steps, args.clock)
    print(f"CTDE-CQR step, 2 agents, batch 64, paper network, 1 thread, {args.clock} clock")
    print(f"  rust/burn (Flex): {r_ms:8.3f} ms   ({r_src})")
    print(f"  pytorch {version}: {t_ms:8.3f} ms   (median of {args.steps})")
    print(f"  ratio torch/rust: {t_ms / r_ms:6.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
