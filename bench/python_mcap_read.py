"""Python read speed of an M-CQR dataset with the PyPI `mcap` + `mcap-protobuf-support`
packages (budget: 1 M transitions in ≤ 3 s).

    python bench/python_mcap_read.py [FILE.mcap]

Without FILE it first writes one 1 M-transition dataset (paper preset, 500 k support +
500 k query, eps-det:0.3) with target/release/mcqr-cli (or $MCQR_CLI) into a temp dir.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "crates" / "uav-env" / "tests" / "python"))
from mcqr_mcap import read_dataset  # noqa: E402


def make_million(tmp: Path) -> Path:
    exe = os.environ.get("MCQR_CLI") or str(ROOT / "target" / "release" / "mcqr-cli")
    subprocess.run(
        [exe, "collect", "--train-tasks", "1", "--test-tasks", "0", "--seed", "1",
         "--support", "500000", "--query", "500000", "--behaviour", "eps-det:0.3",
         "--out", str(tmp / "million")],
        check=True,
    )
    return tmp / "million" / "train" / "train-000.mcap"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(sys.argv[1]) if len(sys.argv) > 1 else make_million(Path(tmp))
        size = path.stat().st_size
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            ds = read_dataset(str(path))
            best = min(best, time.perf_counter() - t0)
        rows = len(ds["support"]["reward"]) + len(ds["query"]["reward"])
        print(f"python mcap read: {rows} transitions ({size / 2**20:.1f} MiB) in {best:.2f} s "
              f"(best of 3; budget 3 s)")


if __name__ == "__main__":
    main()
