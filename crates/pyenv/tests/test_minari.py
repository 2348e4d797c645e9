"""Minari interop: export in the joint view and import back, lossless where the formats
overlap; what cannot be carried is listed; continuous actions are refused; a
single-agent learner (d3rlpy's DiscreteCQL) trains on the exported dataset."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Callable, Dict

import numpy as np
import pytest

import mcqr_env

minari = pytest.importorskip("minari", reason="minari is not installed (pip install 'mcqr-env[minari]')")
pytest.importorskip("h5py", reason="minari's HDF5 storage needs h5py (pip install 'mcqr-env[minari]')")


@pytest.fixture(autouse=True)
def minari_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def random_behaviour(seed: int, n: int) -> Callable[[Dict[Any, np.ndarray]], Dict[Any, int]]:
    rng = np.random.default_rng(seed)
    return lambda obs: {a: int(rng.integers(n)) for a in obs}


class ToyEnv:
    """Two agents, Discrete(3) actions, observations of 2, 3-step episodes, no state()."""

    metadata: Dict[str, Any] = {"name": "toy"}

    def __init__(self) -> None:
        from gymnasium.spaces import Box, Discrete

        self.possible_agents = ["a", "b"]
        self.agents = list(self.possible_agents)
        self._act, self._obs = Discrete(3), Box(-10, 10, (2,))
        self.t, self.rng = 0, np.random.default_rng(0)

    def action_space(self, agent: str) -> Any:
        return self._act

    def observation_space(self, agent: str) -> Any:
        return self._obs

    def _o(self) -> Dict[str, Any]:
        return {a: self.rng.normal(size=2).astype(np.float32) for a in self.agents}

    def reset(self, seed: Any = None, options: Any = None) -> Any:
        self.t, self.rng = 0, np.random.default_rng(seed)
        return self._o(), {a: {} for a in self.agents}

    def step(self, actions: Dict[str, int]) -> Any:
        self.t += 1
        r = -float(actions["a"]) - 0.5 * float(actions["b"])
        end = self.t >= 3
        return self._o(), {a: r for a in self.agents}, {a: end for a in self.agents}, {a: False for a in self.agents}, {a: {} for a in self.agents}


def recorded(tmp_path: Path) -> Path:
    """A recorded dataset: rows chain within episodes, a global state, done at the end."""
    spread = pytest.importorskip("mpe2.simple_spread_v4", reason="mpe2 is not installed (pip install mpe2)")
    env_fn = lambda task: spread.parallel_env(N=2, max_cycles=5, continuous_actions=False)  # noqa: E731
    mcqr_env.record(
        env_fn, [{"layout": 0}], random_behaviour(0, 5), episodes=3, query_episodes=2,
        out=tmp_path / "spread", env_name="mpe2.simple_spread_v4", seed=4,
    )
    return tmp_path / "spread" / "train" / "train-000.mcap"


def assert_same_rows(a: Dict[str, Any], b: Dict[str, Any], keys: Any = ("obs", "next_obs", "actions", "reward", "done", "state", "next_state")) -> None:
    for k in keys:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


def test_round_trip_is_lossless_where_the_formats_overlap(tmp_path: Path) -> None:
    path = recorded(tmp_path)
    src = mcqr_env.load_dataset(path)
    r = mcqr_env.export_minari(path, "mpe2/spread-random-v0")
    agents, obs_dim = src["shape"]["agents"], src["shape"]["obs_dim"]
    assert r["action_space"] == "Discrete(25)" and r["episodes"] == 5
    assert r["steps"] == len(src["support"]["reward"]) + len(src["query"]["reward"])
    # Only the .mcap layout fields are dropped from recorded generic data.
    assert len(r["dropped"]) == 1 and "layout" in r["dropped"][0]

    # The Minari side: joint observation, joint Discrete action, one episode per done.
    ds = minari.load_dataset("mpe2/spread-random-v0")
    assert ds.action_space.n == 5**agents and ds.observation_space.shape == (agents * obs_dim,)
    ep = ds[0]
    s = src["support"]
    t = len(ep.rewards)
    np.testing.assert_array_equal(ep.observations[:-1], s["obs"][:t].reshape(t, -1))
    np.testing.assert_array_equal(ep.observations[-1], s["next_obs"][t - 1].reshape(-1))
    np.testing.assert_array_equal(ep.actions, s["actions"][:t, 0] * 5 + s["actions"][:t, 1])
    np.testing.assert_array_equal(ep.rewards, s["reward"][:t])
    assert ep.terminations.tolist() == s["done"][:t].tolist() and not ep.truncations.any()

    # And back: every column and the metadata as written.
    back = mcqr_env.import_minari("mpe2/spread-random-v0", out=tmp_path / "back.mcap")
    assert back["dropped"] == []
    again = mcqr_env.load_dataset(tmp_path / "back.mcap")
    for split in ("support", "query"):
        assert_same_rows(again[split], src[split])
    assert again["shape"] == src["shape"]
    for k in ("name", "env", "env_version", "task", "behaviour", "seed", "num_actions", "episode_len"):
        assert again["meta"][k] == src["meta"][k], k

    # An existing id is kept unless forced.
    with pytest.raises(mcqr_env.FileError) as e:
        mcqr_env.export_minari(path, "mpe2/spread-random-v0")
    assert e.value.field == "dataset_id"
    mcqr_env.export_minari(path, "mpe2/spread-random-v0", force=True)


def test_uav_datasets_export_saying_what_they_drop(dataset_path: Path) -> None:
    src = mcqr_env.load_dataset(dataset_path)
    r = mcqr_env.export_minari(dataset_path, "uav/eps-det-v0")
    text = " ".join(r["dropped"])
    assert "power_w" in text and "served" in text and "mcqr_env.UavEnv" in text
    assert r["action_space"] == "Discrete(3025)"
    back = mcqr_env.import_minari("uav/eps-det-v0")
    for split in ("support", "query"):
        assert_same_rows(back[split], src[split], keys=("obs", "next_obs", "actions", "reward", "done"))
    assert back["meta"]["env"] == "mcqr_env.UavEnv"
    assert back["meta"]["task"]["task"] == src["meta"]["task"]


def test_rows_that_do_not_chain_are_cut_and_listed(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    n = 8
    split = {
        "obs": rng.normal(size=(n, 2, 3)).astype(np.float32),
        "next_obs": rng.normal(size=(n, 2, 3)).astype(np.float32),
        "actions": rng.integers(0, 4, size=(n, 2)),
        "reward": rng.normal(size=n).astype(np.float32),
        "done": np.arange(n) % 4 == 3,
    }
    meta = {"name": "d", "env": "toy", "behaviour": "random", "num_actions": 4}
    r = mcqr_env.export_minari({"support": split, "query": split, "meta": meta}, "toy/cut-v0")
    assert r["episodes"] == 2 * n and any("done" in d for d in r["dropped"])
    back = mcqr_env.import_minari("toy/cut-v0")
    assert_same_rows(back["support"], split, keys=("obs", "next_obs", "actions", "reward"))
    assert back["support"]["done"].all()


def test_foreign_minari_datasets_import_and_continuous_actions_are_refused(tmp_path: Path) -> None:
    from gymnasium.spaces import Box, Discrete, MultiDiscrete
    from minari.data_collector import EpisodeBuffer

    def make(dataset_id: str, act_space: Any, actions: Callable[[int], Any], obs_dim: int = 4, episodes: int = 4) -> None:
        rng = np.random.default_rng(1)
        buf = [
            EpisodeBuffer(
                observations=rng.normal(size=(6, obs_dim)).astype(np.float32),
                actions=actions(5),
                rewards=rng.normal(size=5),
                terminations=np.arange(5) == 4,
                truncations=np.zeros(5, bool),
                infos={"x": np.zeros(6)},
            )
            for _ in range(episodes)
        ]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            minari.create_dataset_from_buffers(
                dataset_id, buf, observation_space=Box(-np.inf, np.inf, (obs_dim,), np.float32),
                action_space=act_space, algorithm_name="random",
            )

    make("ext/joint-v0", Discrete(9), lambda t: np.arange(t) % 9)
    r = mcqr_env.import_minari("ext/joint-v0", agents=2, query_episodes=1)
    assert r["support"]["actions"].shape == (15, 2) and r["query"]["obs"].shape == (5, 2, 2)
    assert r["support"]["actions"][:5].tolist() == [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1]]
    assert any("infos ['x']" in d for d in r["dropped"])
    assert r["meta"]["num_actions"] == 3 and r["meta"]["behaviour"]["name"] == "random"

    make("ext/multi-v0", MultiDiscrete([4, 4]), lambda t: np.stack([np.arange(t) % 4, np.ones(t, int)], 1))
    r = mcqr_env.import_minari("ext/multi-v0")
    assert r["support"]["actions"][:, 1].tolist() == [1] * 10 and r["meta"]["num_actions"] == 4

    make("ext/box-v0", Box(-1, 1, (2,), np.float32), lambda t: np.zeros((t, 2), np.float32))
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.import_minari("ext/box-v0", agents=2)
    assert e.value.field == "action_space" and "continuous" in str(e.value)

    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.import_minari("ext/joint-v0", agents=3)
    assert e.value.field == "agents"
    with pytest.raises(mcqr_env.FileError) as e:
        mcqr_env.import_minari("ext/missing-v0")
    assert e.value.field == "dataset_id"
    make("ext/one-v0", Discrete(3), lambda t: np.zeros(t, int), episodes=1)
    with pytest.raises(mcqr_env.DatasetError) as e:
        mcqr_env.import_minari("ext/one-v0")
    assert e.value.field == "episodes"


def test_bad_exports_are_refused_and_leave_nothing(tmp_path: Path, minari_root: Path) -> None:
    n = 4
    split = {
        "obs": np.zeros((n, 2, 3), np.float32), "next_obs": np.zeros((n, 2, 3), np.float32),
        "actions": np.zeros((n, 2), np.int64), "reward": np.zeros(n), "done": np.arange(n) == n - 1,
    }
    meta = {"name": "d", "env": "toy", "behaviour": "random", "num_actions": 4}
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.export_minari({"support": split, "query": split, "meta": meta}, "no version")
    assert e.value.field == "dataset_id"
    bad = dict(split, reward=np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(mcqr_env.DatasetError) as e:
        mcqr_env.export_minari({"support": bad, "query": split, "meta": meta}, "toy/bad-v0")
    assert e.value.field == "reward"
    empty = {k: v[:0] for k, v in split.items()}
    with pytest.raises(mcqr_env.DatasetError):
        mcqr_env.export_minari({"support": split, "query": empty, "meta": meta}, "toy/bad-v0")
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.export_minari({"support": split, "query": split, "meta": dict(meta, num_actions=10**10)}, "toy/bad-v0")
    assert e.value.field == "actions"
    assert not (minari_root / "toy" / "bad-v0").exists()


def test_d3rlpy_discrete_cql_trains_on_the_exported_dataset(tmp_path: Path) -> None:
    d3rlpy = pytest.importorskip("d3rlpy", reason="d3rlpy is not installed (pip install d3rlpy): the single-agent peer check is skipped")
    m = mcqr_env.record(
        lambda t: ToyEnv(), [{}], random_behaviour(0, 3), episodes=4, out=tmp_path / "toy", env_name="toy",
    )
    assert m["shape"]["agents"] == 2
    mcqr_env.export_minari(tmp_path / "toy" / "train" / "train-000.mcap", "toy/random-v0")
    ds = minari.load_dataset("toy/random-v0")
    eps = list(ds.iterate_episodes())
    # d3rlpy's layout: one observation per step (the episode's last next observation is not kept).
    observations = np.concatenate([e.observations[:-1] for e in eps])
    actions = np.concatenate([e.actions for e in eps])
    rewards = np.concatenate([e.rewards for e in eps])
    terminals = np.concatenate([e.terminations for e in eps]).astype(np.float32)
    timeouts = np.concatenate([e.truncations for e in eps]).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mdp = d3rlpy.dataset.MDPDataset(
            observations, actions, rewards, terminals, timeouts,
            action_space=d3rlpy.constants.ActionSpace.DISCRETE, action_size=ds.action_space.n,
        )
        cql = d3rlpy.algos.DiscreteCQLConfig(batch_size=4).create(device=False)
        cql.fit(mdp, n_steps=4, n_steps_per_epoch=4, show_progress=False, logger_adapter=d3rlpy.logging.NoopAdapterFactory())
        a = cql.predict(observations[:3])
    assert a.shape == (3,) and ((0 <= a) & (a < 9)).all()
