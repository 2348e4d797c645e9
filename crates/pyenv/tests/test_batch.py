"""BatchEnv: preallocated arrays, auto-reset, determinism, GIL release, bad input."""

from __future__ import annotations

import threading
from typing import List

import numpy as np
import pytest

import mcqr_env
from mcqr_env import BatchEnv, EnvConfig, Task


def test_shapes_and_preallocation(tasks: List[Task]) -> None:
    b = BatchEnv(8, tasks=tasks, seed=1)
    assert len(b) == b.num_envs == 8 and b.tasks == tasks
    assert b.obs.shape == (8, 2, 12) and b.obs.dtype == np.float32
    assert b.rewards.shape == (8,) and b.rewards.dtype == np.float64
    assert b.dones.dtype == np.bool_ and b.served.dtype == np.int32
    assert b.power_w.shape == b.in_risk.shape == b.penalty.shape == (8, 2)
    obs_id = id(b.obs)
    obs, rew, done = b.step(np.zeros((8, 2), dtype=np.int64))
    assert obs is b.obs and id(b.obs) == obs_id and rew is b.rewards and done is b.dones
    assert np.all(rew < 0)
    assert b.states().shape == (8, 14)
    out = np.zeros((8, 14), dtype=np.float32)
    assert b.states(out) is out and np.array_equal(out, b.states())


def test_matches_single_envs_and_auto_resets(task: Task) -> None:
    cfg = EnvConfig(episode_len=7, p_risk=1.0)  # no randomness after reset
    b = BatchEnv(3, tasks=task, seed=5, config=cfg)
    assert b.tasks == [task] * 3
    rng = np.random.default_rng(1)
    start = b.obs.copy()
    acts = [rng.integers(0, 55, size=(3, 2)) for _ in range(7)]
    rewards = []
    for a in acts:
        b.step(a)
        rewards.append(b.rewards.copy())
    assert b.dones.all() and np.array_equal(b.t, [0, 0, 0])
    # final_obs holds the last observation; obs is the fresh episode's.
    assert np.all(b.obs[:, :, 2:] == 1) and not np.all(b.final_obs[:, :, 2:] == 1)
    # Each env behaves like a UavEnv started from the same cells.
    for k in range(3):
        env = mcqr_env.UavEnv(task, config=cfg)
        cells = [(int(x), int(y)) for x, y in start[k, :, :2]]
        env.reset_to(cells, seed=0)
        for a, r in zip(acts, rewards):
            assert env.step(a[k])[1] == r[k]


def test_determinism() -> None:
    def run(seed: int) -> np.ndarray:
        b = BatchEnv(16, seed=seed, config=EnvConfig(p_risk=0.5))
        rng = np.random.default_rng(0)
        out = []
        for _ in range(250):
            b.step(rng.integers(0, 55, size=(16, 2)))
            out.append(b.rewards.copy())
        return np.array(out)

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))
    b = BatchEnv(4, seed=2)
    first = b.obs.copy()
    b.step(np.zeros((4, 2), dtype=np.int64))
    assert np.array_equal(b.reset(), first)


def test_bad_input_leaves_batch_untouched() -> None:
    b = BatchEnv(4, seed=0)
    before = b.obs.copy()
    for bad in [
        np.zeros((4, 3), dtype=np.int64),
        np.zeros((3, 2), dtype=np.int64),
        np.zeros((4, 2), dtype=np.float32),
        np.full((4, 2), 55),
        np.array([[0, 0], [0, 0], [0, -1], [0, 0]]),
        [[0, 0]] * 4 + [[0, 0]],
    ]:
        with pytest.raises(mcqr_env.ActionError) as e:
            b.step(bad)
        assert e.value.field == "actions"
    assert np.array_equal(b.obs, before) and np.array_equal(b.t, [0] * 4)
    b.step([[1, 2]] * 4)  # nested lists go through numpy
    with pytest.raises(mcqr_env.ConfigError):
        BatchEnv(0)
    with pytest.raises(mcqr_env.ShapeError):
        BatchEnv(3, tasks=mcqr_env.sample_tasks(2))
    with pytest.raises(mcqr_env.TaskError):
        BatchEnv(2, tasks=[1, 2])  # type: ignore[list-item]


def test_steps_from_threads() -> None:
    # The GIL is released while stepping: two threads step two batches concurrently and
    # get the same results as sequential runs.
    acts = np.random.default_rng(0).integers(0, 55, size=(64, 2))
    results: List[np.ndarray] = [np.empty(0)] * 2

    def work(i: int) -> None:
        b = BatchEnv(64, seed=9)
        total = np.zeros(64)
        for _ in range(300):
            b.step(acts)
            total += b.rewards
        results[i] = total

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert np.array_equal(results[0], results[1])
