"""evaluate: design §2 metrics for the baselines and Python callables."""

from __future__ import annotations

import numpy as np
import pytest

import mcqr_env
from mcqr_env import BatchEnv, EnvConfig, Task
from typed_keys import typed_dict_keys

KEYS = typed_dict_keys("_Metrics")


def test_baselines(task: Task) -> None:
    rw = mcqr_env.evaluate("random", task, episodes=20, seed=1)
    det = mcqr_env.evaluate("det", task, episodes=20, seed=1)
    for m in (rw, det):
        assert set(m) == KEYS and all(set(u) == typed_dict_keys("_UavMetrics") for u in m["per_uav"])
        assert m["returns"].shape == (20,)
        assert m["mean_return"] == pytest.approx(m["returns"].mean())
        assert m["normalized_return"] == pytest.approx(m["mean_return"] / 1000)
        worst = np.sort(m["returns"])[:3]  # ceil(0.15 * 20) = 3
        assert m["cvar"] == pytest.approx(worst.mean())
        assert 0 <= m["violation_pct"] <= 100 and len(m["per_uav"]) == 2
    assert det["mean_return"] > rw["mean_return"]
    again = mcqr_env.evaluate("det", task, episodes=20, seed=1)
    assert np.array_equal(again["returns"], det["returns"]) and again["aoi"] == det["aoi"]


def test_callable_matches_a_manual_rollout(task: Task) -> None:
    def policy(obs: np.ndarray) -> np.ndarray:
        assert obs.shape == (5, 2, 12) and obs.dtype == np.float32
        # Schedule the device with the largest AoI, hover.
        return np.argmax(obs[:, :, 2:], axis=2) * 5

    m = mcqr_env.evaluate(policy, task, episodes=5, seed=4, alpha=1.0)
    b = BatchEnv(5, tasks=task, seed=4)
    total = np.zeros(5)
    for _ in range(100):
        b.step(policy(b.obs))
        total += b.rewards
    assert np.allclose(m["returns"], total)
    assert m["cvar"] == pytest.approx(total.mean())


def test_errors(task: Task) -> None:
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.evaluate("greedy", task)
    assert e.value.field == "policy"
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.evaluate("det", task, episodes=0)
    assert e.value.field == "episodes"
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.evaluate("det", task, alpha=0.0)
    assert e.value.field == "alpha"
    with pytest.raises(mcqr_env.ConfigError):
        mcqr_env.evaluate(42, task)  # type: ignore[arg-type]
    with pytest.raises(mcqr_env.ActionError):
        mcqr_env.evaluate(lambda o: np.zeros((3, 2), dtype=np.int64), task, episodes=5)
    with pytest.raises(mcqr_env.ActionError):
        mcqr_env.evaluate(lambda o: np.full(o.shape[:2], 1000), task, episodes=5)

    def boom(obs: np.ndarray) -> np.ndarray:
        raise KeyError("policy failed")

    with pytest.raises(KeyError):
        mcqr_env.evaluate(boom, task, episodes=2)
    with pytest.raises(mcqr_env.TaskError):
        mcqr_env.evaluate("det", task, config=EnvConfig(devices=3))
