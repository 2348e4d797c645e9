"""Shared fixtures of the mcqr_learn test suite: synthetic array tasks (no binary needed)
and, for the tests that compare with the CLI, a tiny UAV collection written by
``mcqr-cli collect`` (``MCQR_CLI``, what ``scripts/test.sh`` passes, else ``mcqr-cli`` on
the PATH; those tests skip, saying so, without one)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any, Dict, List

import numpy as np
import pytest

AGENTS = 2
OBS_DIM = 5
NUM_ACTIONS = 4


def arrays(rows: int, seed: int) -> Dict[str, Any]:
    """One split of random transitions of the synthetic shape."""
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.normal(size=(rows, AGENTS, OBS_DIM)).astype(np.float32),
        "actions": rng.integers(0, NUM_ACTIONS, size=(rows, AGENTS)),
        "reward": rng.normal(size=rows).astype(np.float32),
        "next_obs": rng.normal(size=(rows, AGENTS, OBS_DIM)).astype(np.float32),
        "done": rng.random(rows) < 0.05,
    }


def task(k: int, rows: int = 96) -> Dict[str, Any]:
    return {
        "name": f"synthetic-{k}",
        "support": arrays(rows, 2 * k),
        "query": arrays(rows // 2, 2 * k + 1),
        "num_actions": NUM_ACTIONS,
    }


@pytest.fixture
def tasks() -> List[Dict[str, Any]]:
    return [task(k) for k in range(3)]


@pytest.fixture(scope="session")
def cli() -> str:
    path = os.environ.get("MCQR_CLI") or shutil.which("mcqr-cli")
    if not path:
        pytest.skip("no mcqr-cli: set MCQR_CLI to the binary (scripts/test.sh does)")
    assert os.access(path, os.X_OK), f"MCQR_CLI={path} is not an executable"
    return path


@pytest.fixture(scope="session")
def collection(cli: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 train and 1 test task of 120 + 80 rows of the UAV network, by `mcqr-cli collect`."""
    out = tmp_path_factory.mktemp("collection") / "data"
    subprocess.run(
        [cli, "collect", "--train-tasks", "3", "--test-tasks", "1", "--support", "120",
         "--query", "80", "--behaviour", "eps-det:0.3", "--seed", "3", "--jobs", "1",
         "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return out
