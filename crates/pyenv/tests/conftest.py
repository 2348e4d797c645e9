"""Shared fixtures of the mcqr_env test suite."""

from __future__ import annotations

from pathlib import Path
from typing import List

import pytest

import mcqr_env


@pytest.fixture
def task() -> mcqr_env.Task:
    return mcqr_env.sample_tasks(1, seed=7)[0]


@pytest.fixture
def tasks() -> List[mcqr_env.Task]:
    return mcqr_env.sample_tasks(8, seed=3)


@pytest.fixture
def dataset_path(tmp_path: Path, task: mcqr_env.Task) -> Path:
    path = tmp_path / "train-000.mcap"
    mcqr_env.collect_dataset(path, task, "eps-det:0.3", seed=5, support=300, query=200)
    return path
