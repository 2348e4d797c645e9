"""UavEnv: Gymnasium-style reset/step, determinism, bad actions, the authors' reference."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import mcqr_env
from mcqr_env import ActionError, EnvConfig, Task, UavEnv

REFERENCE = Path(__file__).resolve().parents[2] / "uav-env/tests/data/authors_env_trajectories.json"


def rollout(env: UavEnv, seed: int, steps: int = 100) -> np.ndarray:
    env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out = []
    for _ in range(steps):
        obs, r, _, _, _ = env.step(rng.integers(0, env.num_actions, size=env.num_agents))
        out.append(np.concatenate([obs.ravel(), [r]]))
    return np.array(out)


def test_reset_and_step_shapes(task: Task) -> None:
    env = UavEnv(task, seed=1)
    assert env.agents == ["uav_0", "uav_1"]
    obs, info = env.reset(seed=1)
    assert obs.shape == (2, 12) and obs.dtype == np.float32
    assert np.all(obs[:, 2:] == 1)
    assert info.t == 0
    obs, reward, terminated, truncated, info = env.step([0, 7])
    assert isinstance(reward, float) and reward < 0
    assert terminated is False and truncated is False
    assert info.power_w.shape == (2,) and info.power_w.dtype == np.float64
    assert list(info.served) == [0, 1]
    assert info.in_risk.dtype == np.bool_ and info.aoi_mean > 0
    assert set(info.to_dict()) == {"power_w", "in_risk", "penalty", "served", "lost", "aoi_mean", "t"}
    st = env.state()
    assert st.shape == (14,) and st.dtype == np.float32
    assert np.array_equal(st[:4], obs[:, :2].ravel()) and np.array_equal(st[4:], obs[0, 2:])


def test_episode_end_and_over(task: Task) -> None:
    env = UavEnv(task, config=EnvConfig(episode_len=5))
    env.reset(seed=0)
    for t in range(5):
        _, _, term, trunc, _ = env.step([54, 54])
        assert trunc == (t == 4) and not term
    with pytest.raises(mcqr_env.EpisodeOverError):
        env.step([0, 0])
    env.reset()
    assert env.t == 0


def test_determinism(task: Task) -> None:
    a = rollout(UavEnv(task), seed=11)
    b = rollout(UavEnv(task, seed=99), seed=11)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, rollout(UavEnv(task), seed=12))


def test_snapshot_restore(task: Task) -> None:
    env = UavEnv(task, config=EnvConfig(p_risk=0.5))
    env.reset(seed=3)
    for _ in range(10):
        env.step([3, 8])
    snap = env.snapshot()
    after = [env.step([4, 9])[1] for _ in range(20)]
    env.restore(snap)
    assert [env.step([4, 9])[1] for _ in range(20)] == after
    with pytest.raises(mcqr_env.ConfigError):
        env.restore('{"t": "x"}')


@pytest.mark.parametrize(
    "actions",
    [
        [0],
        [0, 1, 2],
        [0, 55],
        [-1, 0],
        [0.0, 1.0],
        [True, 0],
        ["a", 0],
        np.array([0.0, 1.0]),
        np.array([[0, 1]]),
        np.array([0, 55], dtype=np.uint8),
        np.array([0, -3], dtype=np.int8),
        np.array(3),
        None,
        "ab",
    ],
)
def test_bad_actions(task: Task, actions: Any) -> None:
    env = UavEnv(task)
    env.reset(seed=0)
    before = env.snapshot()
    with pytest.raises(ActionError) as e:
        env.step(actions)
    assert e.value.field == "actions"
    assert env.snapshot() == before


@pytest.mark.parametrize(
    "actions",
    [[3, 7], (3, 7), np.array([3, 7]), np.array([3, 7], dtype=np.uint32), np.array([3, 7], dtype=np.int16),
     [np.int64(3), np.int32(7)], np.array([[3, 0], [7, 0]])[:, 0]],
)
def test_accepted_action_forms(task: Task, actions: Any) -> None:
    env = UavEnv(task)
    env.reset(seed=0)
    r = env.step(actions)[1]
    env.reset(seed=0)
    assert env.step([3, 7])[1] == r


def test_reset_to_and_bad_start(task: Task) -> None:
    env = UavEnv(task)
    i, j = task.risk_origin
    with pytest.raises(mcqr_env.ConfigError) as e:
        env.reset_to([(i, j), (0, 0)])
    assert e.value.field == "cells"
    with pytest.raises(mcqr_env.ConfigError):
        env.reset_to([(0, 0)])


@pytest.mark.skipif(not REFERENCE.exists(), reason="reference trajectories not in this checkout")
def test_replays_the_authors_reference() -> None:
    episodes = json.loads(REFERENCE.read_text())["episodes"]
    assert len(episodes) == 6
    for e, ep in enumerate(episodes):
        task = Task(ep["devices"], ep["risk_origin"], ep["lambda"])
        env = UavEnv(task, config=EnvConfig(p_risk=ep["p_risk"]))
        env.reset_to([tuple(c) for c in ep["initial_uav_cells"]], seed=e)
        for s in ep["steps"]:
            _, r, _, trunc, _ = env.step(s["actions"])
            assert env.state().tolist() == s["state"]
            assert abs(r - s["reward"]) <= 1e-9 * max(abs(s["reward"]), 1e-12)
            assert trunc == s["done"]
