"""The example scripts run (the PyTorch one only when torch is installed)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[3] / "examples" / "python"
pytestmark = pytest.mark.skipif(not EXAMPLES.exists(), reason="examples not in this checkout")


def run(script: str, *args: str) -> str:
    r = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def test_numpy_baselines() -> None:
    out = run("baselines.py", "--tasks", "2", "--episodes", "10")
    assert "RW mean" in out and "det mean" in out


def test_torch_cql(tmp_path: Path) -> None:
    rows = tmp_path / "rows.json"
    out = run(
        "torch_offline_cql.py", "--steps", "20", "--hidden", "16", "--episodes", "3",
        "--seeds", "1", "--max-tasks", "1", "--out", str(rows),
    )
    if importlib.util.find_spec("torch") is None:
        assert "torch is not installed" in out and not rows.exists()
    else:
        import mcqr_env

        assert "I-CQL (torch)" in out and "det" in out
        f = mcqr_env.read_rows(rows)
        assert f["algo"] == "I-CQL (torch)" and len(f["rows"]) == 1
