"""Generic datasets from Python: the array and episode writers, collections, and the
PettingZoo recorder on envs no one here wrote (mpe2), with each bad input refused by a
typed exception naming the field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Dict

import numpy as np
import pytest

import mcqr_env


def split(n: int = 12, agents: int = 2, obs_dim: int = 3, state_dim: int = 0, seed: int = 0) -> Dict[str, Any]:
    rng = np.random.default_rng(seed)
    d: Dict[str, Any] = {
        "obs": rng.normal(size=(n, agents, obs_dim)).astype(np.float32),
        "actions": rng.integers(0, 4, size=(n, agents)),
        "reward": rng.normal(size=n),
        "next_obs": rng.normal(size=(n, agents, obs_dim)).astype(np.float32),
        "done": np.arange(n) % 4 == 3,
    }
    if state_dim:
        d["state"] = rng.normal(size=(n, state_dim))
        d["next_state"] = rng.normal(size=(n, state_dim))
    return d


META = {
    "name": "train-000",
    "env": "toy",
    "env_version": "1.0",
    "task": {"layout": [[0.5, -0.5]]},
    "behaviour": {"name": "random", "settings": {"eps": 1.0}},
    "seed": 3,
    "num_actions": 4,
    "episode_len": 4,
}


def test_write_dataset_round_trips_every_column(tmp_path: Path) -> None:
    s, q = split(state_dim=5, seed=1), split(n=8, state_dim=5, seed=2)
    path = tmp_path / "train-000.mcap"
    mcqr_env.write_dataset(path, support=s, query=q, meta=META)
    ds = mcqr_env.load_dataset(path)
    assert ds["shape"] == {"agents": 2, "obs_dim": 3, "state_dim": 5, "num_actions": 4}
    assert ds["config"] is None and ds["task"] is None
    for name, src in (("support", s), ("query", q)):
        got = ds[name]
        np.testing.assert_array_equal(got["obs"], src["obs"])
        np.testing.assert_array_equal(got["actions"], src["actions"])
        np.testing.assert_array_equal(got["reward"], src["reward"].astype(np.float32))
        np.testing.assert_array_equal(got["done"], src["done"])
        np.testing.assert_array_equal(got["state"], src["state"].astype(np.float32))
        np.testing.assert_array_equal(got["next_state"], src["next_state"].astype(np.float32))
        assert "power_w" not in got
    m = ds["meta"]
    assert (m["env"], m["env_version"], m["num_actions"], m["seed"]) == ("toy", "1.0", 4, 3)
    assert m["task"] == META["task"] and m["behaviour"] == META["behaviour"]
    # An existing file is kept unless forced.
    with pytest.raises(mcqr_env.FileError) as e:
        mcqr_env.write_dataset(path, support=s, query=q, meta=META)
    assert e.value.field == "path"
    mcqr_env.write_dataset(path, support=s, query=q, meta=META, force=True)


def test_generic_files_decode_with_the_mcap_package(tmp_path: Path) -> None:
    pytest.importorskip("mcap_protobuf")
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = tmp_path / "d.mcap"
    mcqr_env.write_dataset(path, support=split(state_dim=2), query=split(n=4, state_dim=2), meta=META)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        chunks = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/dataset/transitions"])]
    assert meta["mcqr.dataset"]["origin"] == "generic"
    assert meta["mcqr.env"]["name"] == "toy"
    assert chunks[0].state_dim == 2 and len(chunks[0].state) == chunks[0].rows * 2
    assert len(chunks[0].power_w) == 0


def test_writer_episode_by_episode_is_atomic(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    meta = dict(META, episode_len=None)
    with mcqr_env.DatasetWriter(path, meta=meta) as w:
        for sp in ("support", "query"):
            for _ in range(2):
                for _ in range(3):
                    w.add_step(np.zeros((2, 3)), [1, 2], -1.0, np.ones((2, 3)), split=sp, state=np.zeros(4), next_state=np.ones(4))
                w.end_episode(sp)
    ds = mcqr_env.load_dataset(path)
    assert ds["support"]["done"].tolist() == [False, False, True] * 2
    assert ds["query"]["state"].shape == (6, 4)

    # A failing block, or a writer never closed, leaves nothing.
    bad = tmp_path / "bad.mcap"
    with pytest.raises(RuntimeError):
        with mcqr_env.DatasetWriter(bad, meta=meta) as w:
            w.add_step(np.zeros((2, 3)), [0, 0], 0.0, np.zeros((2, 3)))
            raise RuntimeError("stop")
    w2 = mcqr_env.DatasetWriter(bad, meta=meta)
    w2.add_step(np.zeros((2, 3)), [0, 0], 0.0, np.zeros((2, 3)))
    del w2
    # Closing with an empty query split fails and writes nothing.
    w3 = mcqr_env.DatasetWriter(bad, meta=meta)
    w3.add_step(np.zeros((2, 3)), [0, 0], 0.0, np.zeros((2, 3)))
    with pytest.raises(mcqr_env.DatasetError, match="query"):
        w3.close()
    assert list(tmp_path.iterdir()) == [path]
    # Agents changing between steps are refused.
    w4 = mcqr_env.DatasetWriter(bad, meta=meta)
    w4.add_step(np.zeros((2, 3)), [0, 0], 0.0, np.zeros((2, 3)))
    with pytest.raises(mcqr_env.ShapeError) as e:
        w4.add_step(np.zeros((3, 3)), [0, 0, 0], 0.0, np.zeros((3, 3)))
    assert e.value.field == "obs"
    with pytest.raises(mcqr_env.DatasetError) as e:
        w4.add_step(np.zeros((2, 3)), [0, 0], float("nan"), np.zeros((2, 3)))
    assert e.value.field == "reward"


def _spoil(key: str, value: Any) -> Callable[[Dict[str, Any]], None]:
    def f(d: Dict[str, Any]) -> None:
        d[key] = value

    return f


BAD_SPLITS = [
    ("nan reward", lambda d: d["reward"].__setitem__(2, np.nan), mcqr_env.DatasetError, "reward"),
    ("inf obs", lambda d: d["obs"].__setitem__((1, 0, 0), np.inf), mcqr_env.DatasetError, "obs"),
    ("obs of 2 dims", lambda d: d.__setitem__("obs", d["obs"][:, 0]), mcqr_env.ShapeError, "obs"),
    ("string obs", lambda d: d.__setitem__("obs", d["obs"].astype(str)), mcqr_env.ShapeError, "obs"),
    ("short reward", lambda d: d.__setitem__("reward", d["reward"][:-1]), mcqr_env.ShapeError, "reward"),
    ("float actions", lambda d: d.__setitem__("actions", d["actions"] * 0.5), mcqr_env.ShapeError, "actions"),
    ("action out of range", lambda d: d["actions"].__setitem__((0, 1), 4), mcqr_env.ConfigError, "actions"),
    ("negative action", lambda d: d["actions"].__setitem__((0, 1), -1), mcqr_env.ConfigError, "actions"),
    ("empty split", lambda d: [d.__setitem__(k, v[:0]) for k, v in list(d.items())], mcqr_env.DatasetError, "support"),
    ("next_obs of other shape", lambda d: d.__setitem__("next_obs", d["next_obs"][:, :1]), mcqr_env.ShapeError, "next_obs"),
    ("state without next_state", lambda d: d.__setitem__("state", np.zeros((12, 2))), mcqr_env.ShapeError, "state"),
    ("unknown column", lambda d: d.__setitem__("power", 1), mcqr_env.ConfigError, "power"),
    ("missing done", lambda d: d.pop("done"), mcqr_env.ShapeError, "done"),
]


@pytest.mark.parametrize("what,spoil,exc,field", BAD_SPLITS, ids=[c[0] for c in BAD_SPLITS])
def test_bad_arrays_are_refused_naming_the_field(tmp_path: Path, what: str, spoil: Any, exc: type, field: str) -> None:
    s = split()
    spoil(s)
    path = tmp_path / "bad.mcap"
    with pytest.raises(exc) as e:
        mcqr_env.write_dataset(path, support=s, query=split(), meta=META)
    assert e.value.field == field, (what, str(e.value))
    assert field in str(e.value)
    assert not path.exists() and list(tmp_path.iterdir()) == []


BAD_META = [
    ("zero actions", {"num_actions": 0}, "num_actions"),
    ("no env", {"env": ""}, "env"),
    ("bool seed", {"seed": True}, "seed"),
    ("zero episode_len", {"episode_len": 0}, "episode_len"),
    ("nameless behaviour", {"behaviour": {"settings": 1}}, "behaviour"),
    ("unknown key", {"agents": 3}, "agents"),
    ("non-JSON task", {"task": {"x": object()}}, "task"),
]


@pytest.mark.parametrize("what,change,field", BAD_META, ids=[c[0] for c in BAD_META])
def test_bad_meta_is_refused_naming_the_field(tmp_path: Path, what: str, change: Dict[str, Any], field: str) -> None:
    meta = dict(META, **change)
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.write_dataset(tmp_path / "m.mcap", support=split(), query=split(), meta=meta)
    assert e.value.field == field, (what, str(e.value))


def test_write_collection_lays_out_a_collection(tmp_path: Path) -> None:
    def item(name: str, k: int) -> Dict[str, Any]:
        return {"support": split(seed=k), "query": split(seed=k + 50), "meta": dict(META, name=name, task={"k": k})}

    out = tmp_path / "data"
    m = mcqr_env.write_collection(out, train=[item("train-000", 0), item("train-001", 1)], test=[item("test-000", 2)])
    assert m["origin"] == "generic" and m["complete"] is True
    assert [e["file"] for e in m["train"]] == ["train/train-000.mcap", "train/train-001.mcap"]
    assert json.loads((out / "tasks.json").read_text())["shape"]["num_actions"] == 4
    assert mcqr_env.load_dataset(out / "test" / "test-000.mcap")["meta"]["task"] == {"k": 2}
    with pytest.raises(mcqr_env.ConfigError, match="unique"):
        mcqr_env.write_collection(tmp_path / "d2", train=[item("a", 0), item("a", 1)])
    with pytest.raises(mcqr_env.ConfigError, match="env"):
        other = item("b", 1)
        other["meta"]["env"] = "other"
        mcqr_env.write_collection(tmp_path / "d3", train=[item("a", 0), other])
    assert not (tmp_path / "d3" / "tasks.json").exists()


# --- the recorder ------------------------------------------------------------------


def random_behaviour(seed: int, n: int) -> Callable[[Dict[Any, np.ndarray]], Dict[Any, int]]:
    rng = np.random.default_rng(seed)
    return lambda obs: {a: int(rng.integers(n)) for a in obs}


def test_record_simple_spread(tmp_path: Path) -> None:
    simple_spread_v4 = pytest.importorskip("mpe2.simple_spread_v4", reason="mpe2 is not installed (pip install mpe2)")

    def env_fn(task: Dict[str, Any]) -> Any:
        return simple_spread_v4.parallel_env(N=task["n"], max_cycles=6, continuous_actions=False)

    out = tmp_path / "spread"
    m = mcqr_env.record(
        env_fn, [{"n": 3}, {"n": 3}], random_behaviour(0, 5), episodes=2, query_episodes=1, out=out,
        env_name="mpe2.simple_spread_v4", test_tasks=[{"n": 3}], behaviour_name="random", seed=10,
    )
    assert m["shape"]["agents"] == 3 and m["shape"]["num_actions"] == 5
    ds = mcqr_env.load_dataset(out / "train" / "train-001.mcap")
    assert ds["support"]["obs"].shape == (12, 3, 18)
    assert ds["query"]["obs"].shape == (6, 3, 18)
    assert ds["support"]["done"].tolist() == ([False] * 5 + [True]) * 2
    # simple_spread has a global state (env.state()).
    assert ds["shape"]["state_dim"] == ds["support"]["state"].shape[1] > 0
    # Rows chain within an episode.
    np.testing.assert_array_equal(ds["support"]["obs"][1], ds["support"]["next_obs"][0])
    assert ds["meta"]["task"] == {"n": 3} and ds["meta"]["seed"] == 10
    # Same seeds and behaviour, same bytes.
    out2 = tmp_path / "spread2"
    mcqr_env.record(
        env_fn, [{"n": 3}, {"n": 3}], random_behaviour(0, 5), episodes=2, query_episodes=1, out=out2,
        env_name="mpe2.simple_spread_v4", test_tasks=[{"n": 3}], behaviour_name="random", seed=10,
    )
    assert (out / "tasks.json").read_bytes() == (out2 / "tasks.json").read_bytes()
    # Continuous actions are refused.
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.record(
            lambda t: simple_spread_v4.parallel_env(N=2, max_cycles=3, continuous_actions=True), [{}],
            random_behaviour(0, 5), episodes=1, out=tmp_path / "c", env_name="x",
        )
    assert e.value.field == "action_space"


def test_record_simple_reference(tmp_path: Path) -> None:
    simple_reference_v3 = pytest.importorskip("mpe2.simple_reference_v3", reason="mpe2 is not installed (pip install mpe2)")
    env_fn = lambda task: simple_reference_v3.parallel_env(max_cycles=4, continuous_actions=False)  # noqa: E731
    probe = env_fn(None)
    n = int(probe.action_space(probe.possible_agents[0]).n)
    probe.close()
    m = mcqr_env.record(
        env_fn, [None], random_behaviour(1, n), episodes=2, out=tmp_path / "ref",
        env_name="mpe2.simple_reference_v3", reward="sum",
    )
    assert m["shape"]["agents"] == 2 and m["shape"]["num_actions"] == n
    ds = mcqr_env.load_dataset(tmp_path / "ref" / "train" / "train-000.mcap")
    assert ds["support"]["obs"].shape[:2] == (8, 2)


class ToyEnv:
    """A two-agent ParallelEnv-like env whose faults are switched on by name."""

    metadata: Dict[str, Any] = {"name": "toy"}

    def __init__(self, fault: str = "") -> None:
        from gymnasium.spaces import Box, Discrete

        self.fault = fault
        self.possible_agents = ["a", "b"]
        self.agents = list(self.possible_agents)
        self._act = Box(-1, 1, (2,)) if fault == "box" else Discrete(3)
        self._obs = Box(-1, 1, (2,))
        self.t = 0

    def action_space(self, agent: str) -> Any:
        return self._act

    def observation_space(self, agent: str) -> Any:
        return self._obs

    def _o(self) -> Dict[str, Any]:
        if self.fault == "str-obs":
            return {a: np.array(["x", "y"]) for a in self.agents}
        if self.fault == "shape" and self.t == 2:
            return {a: np.zeros(3, np.float32) for a in self.agents}
        return {a: np.full(2, self.t, np.float32) for a in self.agents}

    def reset(self, seed: Any = None, options: Any = None) -> Any:
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._o(), {a: {} for a in self.agents}

    def step(self, actions: Dict[str, int]) -> Any:
        self.t += 1
        if self.fault == "drop" and self.t == 2:
            self.agents = ["a"]
        r = float("nan") if self.fault == "nan" and self.t == 2 else -1.0
        end = self.t >= 4
        term = {a: end or (self.fault == "early" and a == "a" and self.t == 2) for a in self.agents}
        return self._o(), {a: r for a in self.agents}, term, {a: False for a in self.agents}, {a: {} for a in self.agents}


RECORDER_FAULTS = [
    ("box", mcqr_env.ConfigError, "action_space"),
    ("str-obs", mcqr_env.ShapeError, "obs"),
    ("shape", mcqr_env.ShapeError, "obs"),
    ("drop", mcqr_env.ShapeError, "agents"),
    ("early", mcqr_env.ShapeError, "agents"),
    ("nan", mcqr_env.DatasetError, "reward"),
]


@pytest.mark.parametrize("fault,exc,field", RECORDER_FAULTS, ids=[c[0] for c in RECORDER_FAULTS])
def test_recorder_refuses_bad_envs_naming_the_field(tmp_path: Path, fault: str, exc: type, field: str) -> None:
    with pytest.raises(exc) as e:
        mcqr_env.record(lambda t: ToyEnv(fault), [{}], random_behaviour(0, 3), episodes=1, out=tmp_path / "o", env_name="toy")
    assert e.value.field == field, str(e.value)
    assert not (tmp_path / "o" / "tasks.json").exists()


def test_recorder_refuses_bad_behaviours_and_counts(tmp_path: Path) -> None:
    out = tmp_path / "o"
    with pytest.raises(mcqr_env.ActionError) as e:
        mcqr_env.record(lambda t: ToyEnv(), [{}], lambda obs: {"a": 0}, episodes=1, out=out, env_name="toy")
    assert e.value.field == "actions"
    with pytest.raises(mcqr_env.ActionError):
        mcqr_env.record(lambda t: ToyEnv(), [{}], lambda obs: {"a": 3, "b": 0}, episodes=1, out=out, env_name="toy")
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.record(lambda t: ToyEnv(), [{}], random_behaviour(0, 3), episodes=0, out=out, env_name="toy")
    assert e.value.field == "episodes"
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.record(lambda t: ToyEnv(), [], random_behaviour(0, 3), episodes=1, out=out, env_name="toy")
    assert e.value.field == "tasks"
    # Without env.state() the state is the agents' observations, concatenated.
    m = mcqr_env.record(lambda t: ToyEnv(), [{}], random_behaviour(0, 3), episodes=1, out=out, env_name="toy")
    assert m["shape"]["state_dim"] == 4
    ds = mcqr_env.load_dataset(out / "train" / "train-000.mcap")
    np.testing.assert_array_equal(ds["support"]["state"], ds["support"]["obs"].reshape(4, 4))
