"""load_dataset / collect_dataset: arrays, metadata, consistency, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mcqr_env
from mcqr_env import Task


def test_load(dataset_path: Path, task: Task) -> None:
    d = mcqr_env.load_dataset(dataset_path)
    assert d["task"] == task and d["config"] == mcqr_env.PAPER
    meta = d["meta"]
    assert meta["name"] == "train-000" and meta["seed"] == 5
    assert meta["behaviour"] == {"kind": "eps-det", "epsilon": 0.3}
    assert meta["format_version"] == 1
    s, q = d["support"], d["query"]
    assert s["obs"].shape == s["next_obs"].shape == (300, 2, 12)
    assert q["obs"].shape == (200, 2, 12)
    dtypes = {
        "obs": np.float32, "next_obs": np.float32, "actions": np.int64, "reward": np.float32,
        "done": np.bool_, "power_w": np.float32, "in_risk": np.bool_, "penalty": np.bool_,
        "served": np.int32, "state": np.float32, "next_state": np.float32,
    }
    for split in (s, q):
        assert set(split) == set(dtypes)
        for k, dt in dtypes.items():
            assert split[k].dtype == dt, k
        # UAV datasets have no global state column: (n, 0).
        assert split["state"].shape == split["next_state"].shape == (len(split["reward"]), 0)
        assert split["actions"].min() >= 0 and split["actions"].max() < 55
    # Rows are consecutive steps: next_obs of a step is obs of the next unless done.
    cont = ~s["done"][:-1]
    assert np.array_equal(s["next_obs"][:-1][cont], s["obs"][1:][cont])
    assert s["done"].sum() == 3 and s["done"][99]
    # Same seed, same file contents.
    assert mcqr_env.load_dataset(dataset_path)["support"]["reward"].tobytes() == s["reward"].tobytes()


def test_replays_in_the_env(dataset_path: Path) -> None:
    d = mcqr_env.load_dataset(dataset_path)
    s = d["support"]
    env = mcqr_env.UavEnv(d["task"], config=d["config"].replace(p_risk=0.0))
    env.reset_to([(int(x), int(y)) for x, y in s["obs"][0, :, :2]])
    for k in range(100):
        obs, r, *_ = env.step(s["actions"][k])
        assert np.array_equal(obs, s["next_obs"][k])
        if not s["penalty"][k].any():
            assert r == pytest.approx(float(s["reward"][k]), rel=1e-6)


def test_bad_files(tmp_path: Path, dataset_path: Path) -> None:
    data = dataset_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world" * 100)
    for p in [cut, junk]:
        with pytest.raises(mcqr_env.DatasetError) as e:
            mcqr_env.load_dataset(p)
        assert e.value.path == str(p)
        assert isinstance(e.value, ValueError)
    with pytest.raises(mcqr_env.FileError):
        mcqr_env.load_dataset(tmp_path / "missing.mcap")
    with pytest.raises(mcqr_env.ConfigError) as ce:
        mcqr_env.collect_dataset(tmp_path / "x.mcap", mcqr_env.sample_tasks(1)[0], "eps-det:2")
    assert ce.value.field == "behaviour"
    with pytest.raises(mcqr_env.ConfigError) as ce:
        mcqr_env.collect_dataset(tmp_path / "x.mcap", mcqr_env.sample_tasks(1)[0], support=0)
    assert ce.value.field == "support" and "support" in str(ce.value)


def test_collect_dataset_refuses_an_existing_file_unless_forced(tmp_path):
    path = tmp_path / "x.mcap"
    task = mcqr_env.sample_tasks(1)[0]
    mcqr_env.collect_dataset(path, task, support=20, query=20)
    before = path.read_bytes()
    with pytest.raises(mcqr_env.FileError, match="force=True"):
        mcqr_env.collect_dataset(path, task, "random", support=20, query=20)
    assert path.read_bytes() == before
    mcqr_env.collect_dataset(path, task, "random", support=20, query=20, force=True)
    assert path.read_bytes() != before


def test_collect_collection_honours_the_collect_lock_even_with_force(tmp_path):
    import fcntl

    out = tmp_path / "c"
    out.mkdir()
    with open(out / ".collect.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(mcqr_env.FileError, match="another collect is writing"):
            mcqr_env.collect_collection(out, train_tasks=1, test_tasks=1, support=20, query=20, force=True)
    assert not (out / "tasks.json").exists()
