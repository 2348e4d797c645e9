"""The worked example (examples/mpe2_spread.py) runs its whole chain at the tiny size on
mpe2's simple_spread: record, meta_fit, fit, finetune, grid, the crossed table. Skipped,
saying so, without mpe2 or mcqr_env (the environment package, ./crates/pyenv)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import mcqr_learn

pytest.importorskip("mpe2", reason="mpe2 is not installed (pip install mpe2): the worked example is skipped")
pytest.importorskip("mcqr_env", reason="mcqr_env is not installed (pip install ./crates/pyenv): the worked example is skipped")

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "mpe2_spread.py"
ALGOS = ("behaviour", "m-ctde-cqr", "m-i-cqr", "ctde-cqr", "i-cqr", "ctde-cql")


def test_the_example_runs_at_the_tiny_size(tmp_path: Path) -> None:
    out = tmp_path / "spread"
    run = subprocess.run(
        [sys.executable, str(EXAMPLE), "--size", "tiny", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    table = (out / "table.md").read_text()
    assert table in run.stdout
    for algo in ALGOS:
        assert f"| {algo} |" in table
    assert "| m-ctde-cqr − ctde-cqr |" in table and "| ctde-cqr − behaviour |" in table
    assert "CPU: " in table and "wall time" in table
    rows = mcqr_learn.read_rows(out / "rows.csv")
    assert {r["algo"] for r in rows} >= set(ALGOS)
    assert {(r["task_index"], r["seed"]) for r in rows if r["algo"] == "ctde-cqr"} == {(t, s) for t in range(2) for s in range(2)}
    assert len(sorted((out / "data" / "train").glob("*.mcap"))) == 4
    assert len(sorted((out / "data" / "test").glob("*.mcap"))) == 2
    if "d3rlpy's DiscreteCQL skipped" not in run.stdout:
        assert "| d3rlpy-discrete-cql |" in table
