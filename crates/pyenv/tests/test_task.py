"""Task: sampling, dict/JSON/TOML round trips, tasks files, validation errors."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

import mcqr_env
from mcqr_env import EnvConfig, Task, TaskError


def test_sampling_is_deterministic_and_prefix_stable() -> None:
    a = mcqr_env.sample_tasks(20, seed=3)
    assert a == mcqr_env.sample_tasks(20, seed=3)
    assert a[:5] == mcqr_env.sample_tasks(5, seed=3)
    assert a != mcqr_env.sample_tasks(20, seed=4)
    for t in a:
        t.validate()
        assert len(t.devices) == 10
        assert t.lambda_ in {100.0 * k for k in range(1, 11)}
        i, j = t.risk_origin
        assert 0 <= i <= 6 and 0 <= j <= 5
    small = mcqr_env.sample_tasks(3, seed=0, config=EnvConfig(devices=4))
    assert all(len(t.devices) == 4 for t in small)


def test_round_trips(tmp_path: Path, task: Task) -> None:
    assert Task.from_dict(task.to_dict()) == task
    assert Task.from_json(task.to_json()) == task
    assert pickle.loads(pickle.dumps(task)) == task
    t = Task(task.devices, task.risk_origin, 300.0, weights=[0.1] * 10)
    for name in ["t.json", "t.toml"]:
        t.save(tmp_path / name)
        assert Task.from_file(tmp_path / name) == t
    d = t.to_dict()
    assert d["lambda"] == 300.0 and d["weights"] == [0.1] * 10
    ts = mcqr_env.sample_tasks(4, seed=1)
    for name in ["l.json", "l.toml"]:
        mcqr_env.save_tasks(tmp_path / name, ts)
        assert mcqr_env.load_tasks(tmp_path / name) == ts


def test_validation_names_fields(task: Task) -> None:
    cases = [
        (lambda: Task(task.devices[:3], task.risk_origin, 100.0).validate(), "devices"),
        (lambda: Task([(10, 0)] * 10, (0, 0), 100.0).validate(), "devices"),
        (lambda: Task(task.devices, (7, 0), 100.0).validate(), "risk_origin"),
        (lambda: Task(task.devices, (0, 0), -1.0), "lambda"),
        (lambda: Task(task.devices, (0, 0), 1.0, weights=[1.0] * 3).validate(), "weights"),
        (lambda: Task(task.devices, (0, 0), 1.0, weights=[-1.0] * 10), "weights"),
        (lambda: Task([(1, 2, 3)], (0, 0), 1.0), "devices"),
        (lambda: Task(task.devices, (0,), 1.0), "risk_origin"),
        (lambda: Task.from_dict({"devices": task.devices, "risk_origin": (0, 0)}), "lambda"),
        (lambda: Task.from_dict({**task.to_dict(), "lam": 1}), "lam"),
    ]
    for make, field in cases:
        with pytest.raises(TaskError) as e:
            make()
        assert e.value.field == field, (field, str(e.value))
    with pytest.raises(TaskError):
        mcqr_env.UavEnv(Task(task.devices, (7, 0), 100.0))


def test_bad_counts() -> None:
    for n in [0, -1]:
        with pytest.raises(mcqr_env.ConfigError) as e:
            mcqr_env.sample_tasks(n)
        assert e.value.field == "n"
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.sample_tasks(2, seed=-5)
    assert e.value.field == "seed"
