"""The PettingZoo ParallelEnv: the official API and seed tests, spaces, state."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test  # type: ignore[import-untyped]

import mcqr_env
from mcqr_env import EnvConfig, Task


def test_parallel_api(task: Task) -> None:
    parallel_api_test(mcqr_env.parallel_env(task, seed=1), num_cycles=300)


def test_parallel_api_three_uavs() -> None:
    cfg = EnvConfig(uavs=3, devices=5, episode_len=20)
    parallel_api_test(mcqr_env.parallel_env(config=cfg), num_cycles=50)


def test_parallel_seed(task: Task) -> None:
    parallel_seed_test(lambda: mcqr_env.parallel_env(task, config=EnvConfig(p_risk=0.5)))


def test_spaces_and_state(task: Task) -> None:
    env = mcqr_env.parallel_env(task, render_mode="ansi")
    obs, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents == ["uav_0", "uav_1"]
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        assert env.action_space(a).n == 55
        assert infos[a] == {}
    assert env.state_space.contains(env.state())
    text = env.render()
    assert text is not None and text.count("\n") >= 10
    steps = 0
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rew, term, trunc, info = env.step(actions)
        steps += 1
        for a in obs:
            assert env.observation_space(a).contains(obs[a])
            assert rew[a] == rew["uav_0"]
            assert set(info[a]) == {"power_w", "in_risk", "penalty", "served", "lost", "aoi_mean"}
    assert steps == 100 and all(trunc.values()) and not any(term.values())
    with pytest.raises(mcqr_env.ActionError):
        env.step({})
    env.reset()
    with pytest.raises(mcqr_env.ActionError):
        env.step({"uav_0": 0})
    with pytest.raises(mcqr_env.ActionError):
        env.step({"uav_0": 0, "uav_1": 99})
    with pytest.raises(ValueError):
        mcqr_env.parallel_env(render_mode="human")
    assert np.asarray(env.state()).dtype == np.float32
