#!/usr/bin/env python3
"""Times `mcqr-cli train` against `mcqr_learn.fit` on the same data and settings, in one
process run: alternating, a few repeats each, the medians and their ratio, and the CPU.

    python scripts/bench_pylearn.py [--cli target/release/mcqr-cli] [--repeats 5]
        [--data DIR] [--algo ctde-cqr] [--epochs 3]

Without --data it first collects a small UAV collection with the CLI (3 train tasks of
1,000 + 1,000 rows). Each timing is a whole call (the CLI: process start, loading,
training, writing its run directory; Python: the same inside `fit`, into a run directory
as well). The checkpoints of both sides are checked to be the same bytes."""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Dict, List

import mcqr_learn


def cpu() -> str:
    """The CPU model, family and model number (Linux /proc/cpuinfo), else the platform's."""
    info: Dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "cpu family", "model") and key not in info:
                info[key] = value.strip()
    except OSError:
        pass
    if "model name" not in info:
        return platform.processor() or platform.machine()
    return f"{info['model name']} (family {info.get('cpu family', '?')}, model {info.get('model', '?')})"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cli", default=os.environ.get("MCQR_CLI", "target/release/mcqr-cli"))
    p.add_argument("--data", type=Path)
    p.add_argument("--algo", default="ctde-cqr")
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-pylearn-"))
    try:
        data = a.data
        if data is None:
            data = work / "data"
            subprocess.run(
                [a.cli, "collect", "--train-tasks", "3", "--test-tasks", "1", "--support", "1000",
                 "--query", "1000", "--seed", "0", "--out", str(data)],
                check=True, capture_output=True,
            )
        settings = dict(algo=a.algo, epochs=a.epochs)
        times: Dict[str, List[float]] = {"mcqr-cli train": [], "mcqr_learn.fit": []}
        # CPU seconds too: on a loaded machine the wall clock also measures the neighbours.
        cpu_s: Dict[str, List[float]] = {"mcqr-cli train": [], "mcqr_learn.fit": []}
        for r in range(a.repeats):
            out_cli, out_py = work / f"cli-{r}", work / f"py-{r}"
            c = resource.getrusage(resource.RUSAGE_CHILDREN)
            t = time.perf_counter()
            subprocess.run(
                [a.cli, "train", "--data", str(data), "--algo", a.algo, "--epochs",
                 str(a.epochs), "--quiet", "--out", str(out_cli)],
                check=True, capture_output=True,
            )
            times["mcqr-cli train"].append(time.perf_counter() - t)
            c2 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu_s["mcqr-cli train"].append(c2.ru_utime + c2.ru_stime - c.ru_utime - c.ru_stime)
            p0 = time.process_time()
            t = time.perf_counter()
            mcqr_learn.fit(data, settings["algo"], settings["epochs"], out=out_py, progress=False)
            times["mcqr_learn.fit"].append(time.perf_counter() - t)
            cpu_s["mcqr_learn.fit"].append(time.process_time() - p0)
            same = (out_cli / "last.ckpt").read_bytes() == (out_py / "last.ckpt").read_bytes()
            if not same:
                raise SystemExit(f"repeat {r}: the checkpoints differ")
            shutil.rmtree(out_cli)
            shutil.rmtree(out_py)
        print(f"CPU: {cpu()}")
        print(f"data: {data}; {a.algo}, {a.epochs} epochs, {a.repeats} repeats, alternating")
        med = {k: statistics.median(v) for k, v in times.items()}
        for k, v in times.items():
            print(f"{k:>15}: median {med[k]:.3f} s  ({', '.join(f'{x:.3f}' for x in v)})")
        cmed = {k: statistics.median(v) for k, v in cpu_s.items()}
        for k, v in cpu_s.items():
            print(f"{k:>15}: median {cmed[k]:.3f} CPU s  ({', '.join(f'{x:.3f}' for x in v)})")
        ratio = med["mcqr_learn.fit"] / med["mcqr-cli train"]
        cratio = cmed["mcqr_learn.fit"] / cmed["mcqr-cli train"]
        print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
        print(f"ratio fit / cli: wall {ratio:.3f} ({(ratio - 1) * 100:+.1f}%), "
              f"CPU {cratio:.3f} ({(cratio - 1) * 100:+.1f}%); checkpoints identical")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
