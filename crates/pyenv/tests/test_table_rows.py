"""A Table I row scored from Python is the CLI's row. `det` scored with
`mcqr_env.score_baseline` equals `mcqr-cli eval --algo det` on the same collection, unit by
unit; and `mcqr-cli reproduce --extra-rows` takes a rows file scored on its own data and
refuses one scored on another collection.

The CLI is taken from $MCQR_CLI, else release/mcqr-cli of the checkout's cargo target
directory: $CARGO_TARGET_DIR if set (relative to the checkout root if relative), else the
`target_directory` that `cargo metadata` reports, else target/. Without a binary the tests
are skipped (build it with `cargo build --release -p mcqr-cli`).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
from pathlib import Path
from typing import Any, Dict, List

import pytest

import mcqr_env
from mcqr_env import EnvConfig

ROOT = Path(__file__).resolve().parents[3]
KEYS = ["task", "seed", "mean_return", "cvar", "aoi", "power_dbm", "violation_pct"]


def target_dir() -> Path:
    env = os.environ.get("CARGO_TARGET_DIR")
    if env:
        return ROOT / env  # an absolute $CARGO_TARGET_DIR replaces ROOT
    try:
        r = subprocess.run(
            ["cargo", "metadata", "--format-version", "1", "--no-deps"],
            cwd=ROOT, capture_output=True, text=True, timeout=60,
        )
        if r.returncode == 0:
            return Path(json.loads(r.stdout)["target_directory"])
    except (OSError, subprocess.TimeoutExpired, ValueError, KeyError):
        pass
    return ROOT / "target"


@pytest.fixture(scope="module")
def cli() -> str:
    exe = os.environ.get("MCQR_CLI") or str(target_dir() / "release" / "mcqr-cli")
    if not Path(exe).is_file():
        pytest.skip(
            f"mcqr-cli not found at {exe}: run `cargo build --release -p mcqr-cli` or set MCQR_CLI"
        )
    return exe


def run(cli: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([cli, *args], capture_output=True, text=True, timeout=600)


def close(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return abs(float(a) - float(b)) <= 1e-12 * max(1.0, abs(float(a)))
    return bool(a == b)


def same_rows(py: List[Dict[str, Any]], cli_rows: List[Dict[str, Any]]) -> None:
    assert len(py) == len(cli_rows)
    for p, c in zip(py, cli_rows):
        for k in KEYS:
            assert close(p[k], c[k]), f"{k} of task {p['task']} seed {p['seed']}: {p[k]} vs {c[k]}"


def test_det_from_python_equals_cli_eval(cli: str, tmp_path: Path) -> None:
    data = tmp_path / "data"
    mcqr_env.collect_collection(
        data, train_tasks=1, test_tasks=3, behaviour="eps-det:0.3", seed=11,
        support=60, query=40, config=EnvConfig(episode_len=20),
    )
    py = mcqr_env.score_baseline("det", data, episodes=3, seeds=2, seed=0, out=tmp_path / "rows.json")
    e = tmp_path / "eval"
    r = run(cli, "eval", "--data", str(data), "--algo", "det", "--episodes", "3", "--seeds", "2",
            "--seed", "0", "--out", str(e))
    assert r.returncode == 0, r.stderr
    cli_rows = json.loads((e / "metrics.json").read_text())["rows"]
    same_rows(py, cli_rows)
    # The CSV says the same (it is what the table is made from).
    with open(e / "metrics.csv", newline="") as f:
        csv_rows = list(csv.DictReader(f))
    same_rows(py, [{k: (c[k] if k == "task" else int(c[k]) if k == "seed" else float(c[k]))
                    for k in KEYS} for c in csv_rows])
    # And the rows file written from Python holds the same rows.
    same_rows(mcqr_env.read_rows(tmp_path / "rows.json")["rows"], cli_rows)


def table(path: Path) -> Dict[str, Dict[str, str]]:
    with open(path, newline="") as f:
        return {r[next(iter(r))]: r for r in csv.DictReader(f)}


def test_reproduce_extra_rows_only_from_its_own_data(cli: str, tmp_path: Path) -> None:
    out = tmp_path / "reproduce-out"
    r = run(cli, "reproduce", "--preset", "tiny", "--jobs", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    # The tiny preset's protocol: 3 episodes, 2 seeds, seed 0 (as its eval/main/det).
    cfg = json.loads((out / "eval/main/det/metrics.json").read_text())["config"]
    own = tmp_path / "own.json"
    mcqr_env.score_baseline("det", out / "data", episodes=cfg["episodes"], seeds=cfg["seeds"],
                            seed=cfg["seed"], out=own, algo="py-det")
    r = run(cli, "reproduce", "--preset", "tiny", "--jobs", "1", "--out", str(out),
            "--extra-rows", str(own))
    assert r.returncode == 0, r.stderr
    t = table(out / "table1.csv")
    assert "py-det" in t, list(t)
    # Scored from Python on the same episodes, it is the CLI's det row.
    for col in ("return_mean", "cvar_mean", "aoi_mean", "violation_pct_mean"):
        assert close(float(t["py-det"][col]), float(t["det"][col])), col

    # Rows of another collection pair with nothing here: refused, naming both hashes' files.
    other = tmp_path / "other"
    mcqr_env.collect_collection(other, train_tasks=1, test_tasks=2, behaviour="det", seed=3,
                                support=40, query=20, config=EnvConfig(episode_len=20))
    foreign = tmp_path / "foreign.json"
    mcqr_env.score_baseline("det", other, episodes=cfg["episodes"], seeds=cfg["seeds"],
                            seed=cfg["seed"], out=foreign, algo="py-det")
    before = (out / "table1.csv").read_bytes()
    r = run(cli, "reproduce", "--preset", "tiny", "--jobs", "1", "--out", str(out),
            "--extra-rows", str(foreign))
    assert r.returncode != 0
    assert "foreign.json" in r.stderr and "scored on the collection" in r.stderr, r.stderr
    assert (out / "table1.csv").read_bytes() == before
