"""Hostile inputs for every public callable of mcqr_env, by construction.

The harness (`crates/pyenv/tests/hostile_harness.py`, shared with the other package's suite)
gives the hostile values per kind and the guarded call. A REGISTRY lists every public
callable of the package (module functions, constructors, methods) with one valid baseline call and the kind of each argument. Every registry
entry × argument × hostile value of that argument's kind is one case: the baseline is
called with that one argument replaced, and the outcome must be a clean refusal: an
exception of the package's own hierarchy (``McqrError`` and its subclasses) or a
``TypeError``/``ValueError``/``OverflowError`` for a value of the wrong Python type, whose
``field`` (or, without one, whose message) names the argument; never a pyo3
``PanicException`` (nor any other ``BaseException`` that is not an ``Exception``), never a
hang (each call runs under ``signal.alarm``; a FIFO is unblocked from outside and a call
that waited on it fails; a hard ``faulthandler`` backstop ends a call stuck in native
code), and nothing left behind in the case's directory (the output path included) after a
refusal. Values that are valid for an argument (e.g. ``seed = 2**64 - 1``) are listed in
the argument's ``ok`` set: those may succeed, or fail cleanly.

``test_the_registry_names_every_public_callable`` introspects ``mcqr_env`` so that a new
function, class or method without an entry fails the suite (and an entry for something
that is gone fails it too). Cases that reveal a real defect are listed in
``DEFECT_FAMILIES`` (left out of the parametrised cases, with what they do) instead of
being asserted.
"""

from __future__ import annotations

import collections
import inspect
import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Optional, Set, Tuple

import numpy as np
import pytest

import mcqr_env
from mcqr_env import EnvConfig, Task
from hostile_harness import (
    Arg,
    Boom,
    CALLABLE,
    CallTimeout,
    Case,
    Entry,
    Factory,
    KINDS,
    MAPPING,
    NAN,
    PATH_KINDS,
    PROBE,
    TYPE_ERRORS,
    WithArgs,
    _devzero,
    const,
    describe,
    guarded_call,
    names_the_argument,
    snapshot,
)

PKG = mcqr_env
PKG_ERROR: type = mcqr_env.McqrError
#: Clean refusals of a value of the wrong Python type (pyo3's own conversions).
#: Failures of a run that started (not refusals): what the run recorded may stay.
RUN_FAILURES: Tuple[type, ...] = ()


# --- the shared inputs ------------------------------------------------------------------

#: A small config: short episodes keep every call cheap.
CFG = EnvConfig(episode_len=5)


def split(n: int = 6, agents: int = 2, obs_dim: int = 3, seed: int = 0) -> Dict[str, Any]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.normal(size=(n, agents, obs_dim)).astype(np.float32),
        "actions": rng.integers(0, 4, size=(n, agents)),
        "reward": rng.normal(size=n),
        "next_obs": rng.normal(size=(n, agents, obs_dim)).astype(np.float32),
        "done": np.arange(n) % 3 == 2,
    }


def meta(name: str = "train-000") -> Dict[str, Any]:
    return {"name": name, "env": "toy", "env_version": "1", "task": {"k": 1}, "behaviour": "random",
            "seed": 0, "num_actions": 4}


class ToyEnv:
    """A two-agent ParallelEnv-like env: Discrete(3) actions, observations of 2, 3 steps."""

    metadata: Dict[str, Any] = {"name": "toy"}

    def __init__(self) -> None:
        from gymnasium.spaces import Box, Discrete

        self.possible_agents = ["a", "b"]
        self.agents = list(self.possible_agents)
        self._act, self._obs = Discrete(3), Box(-10, 10, (2,))
        self.t = 0

    def action_space(self, agent: str) -> Any:
        return self._act

    def observation_space(self, agent: str) -> Any:
        return self._obs

    def _o(self) -> Dict[str, Any]:
        return {a: np.full(2, self.t, np.float32) for a in self.agents}

    def reset(self, seed: Any = None, options: Any = None) -> Any:
        self.t = 0
        return self._o(), {a: {} for a in self.agents}

    def step(self, actions: Dict[str, int]) -> Any:
        self.t += 1
        end = self.t >= 3
        return (self._o(), {a: -1.0 for a in self.agents}, {a: end for a in self.agents},
                {a: False for a in self.agents}, {a: {} for a in self.agents})


def toy_behaviour(obs: Dict[Any, Any]) -> Dict[Any, int]:
    return {a: 1 for a in obs}


def zeros_policy(obs: np.ndarray) -> np.ndarray:
    return np.zeros(obs.shape[:2], dtype=np.int64)


class Ctx:
    """The module's shared, read-only inputs (built once)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.cfg = CFG
        self.task = mcqr_env.sample_tasks(1, seed=7, config=CFG)[0]
        self.misfit = Task([(50, 50)] * CFG.devices, (0, 0), 1.0)
        self.collection = root / "data"
        mcqr_env.collect_collection(self.collection, train_tasks=1, test_tasks=2, behaviour="det", seed=4,
                                    support=10, query=10, config=CFG)
        self.dataset = root / "d.mcap"
        mcqr_env.collect_dataset(self.dataset, self.task, "det", seed=1, support=10, query=10, config=CFG)
        self.generic = root / "g.mcap"
        mcqr_env.write_dataset(self.generic, support=split(), query=split(seed=1), meta=meta())
        self.config_json = root / "cfg.json"
        CFG.save(self.config_json)
        self.task_json = root / "task.json"
        self.task.save(self.task_json)
        self.tasks_json = root / "tasks.json"
        mcqr_env.save_tasks(self.tasks_json, mcqr_env.sample_tasks(2, seed=3, config=CFG))
        self.rows_json = root / "rows.json"
        mcqr_env.score_baseline("det", self.collection, episodes=1, seeds=1, out=self.rows_json)
        env = mcqr_env.UavEnv(self.task, CFG, seed=0)
        env.step([0, 0])
        self.snapshot = env.snapshot()
        self.minari_root = root / "minari"
        self.minari_id = "toy/base-v0"
        self._minari_ok: Optional[bool] = None

    def minari(self, case: Case) -> None:
        """MINARI_DATASETS_PATH in the case's directory, holding the dataset ``minari_id``."""
        if self._minari_ok is None:
            try:
                import h5py  # noqa: F401
                import minari  # noqa: F401
                self._minari_ok = True
            except ImportError:
                self._minari_ok = False
        if not self._minari_ok:
            pytest.skip("minari[hdf5] is not installed")
        if not self.minari_root.exists():
            old = os.environ.get("MINARI_DATASETS_PATH")
            os.environ["MINARI_DATASETS_PATH"] = str(self.minari_root)
            try:
                mcqr_env.export_minari(self.generic, self.minari_id)
            finally:
                if old is None:
                    del os.environ["MINARI_DATASETS_PATH"]
                else:
                    os.environ["MINARI_DATASETS_PATH"] = old
        root = case.path("minari")
        shutil.copytree(self.minari_root, root)
        os.environ["MINARI_DATASETS_PATH"] = str(root)


def collection_variant(case: Case, change: Callable[[Dict[str, Any], Path], None]) -> Path:
    """A copy of the shared collection with its manifest changed by ``change``."""
    d = case.path("data-variant")
    shutil.copytree(case.ctx.collection, d, ignore=shutil.ignore_patterns(".collect.lock"))
    m = json.loads((d / "tasks.json").read_text())
    change(m, d)
    (d / "tasks.json").write_text(json.dumps(m))
    return d


def _dotdot_entry(case: Case, base: Any) -> Path:
    def change(m: Dict[str, Any], d: Path) -> None:
        # The file exists (one directory up) and its hash is right: only `..` is wrong.
        entry = m["test"][0]
        shutil.copy(d / entry["file"], d.parent / "outside.mcap")
        entry["file"] = "../outside.mcap"

    return collection_variant(case, change)


def _truncated_member(case: Case, base: Any) -> Path:
    def change(m: Dict[str, Any], d: Path) -> None:
        for split_name in ("train", "test"):
            for e in m[split_name]:
                p = d / e["file"]
                p.write_bytes(p.read_bytes()[: e["bytes"] // 2])

    return collection_variant(case, change)


def _garbage_manifest(case: Case, base: Any) -> Path:
    d = collection_variant(case, lambda m, d: None)
    (d / "tasks.json").write_bytes(b"\x00\xff garbage {")
    return d


def _truncated_manifest(case: Case, base: Any) -> Path:
    d = collection_variant(case, lambda m, d: None)
    text = (d / "tasks.json").read_bytes()
    (d / "tasks.json").write_bytes(text[: len(text) // 2])
    return d


def _empty_dir(case: Case, base: Any) -> Path:
    d = case.path("empty-dir")
    d.mkdir()
    return d


#: A collection directory to read: its own hostile classes.
COLLECTION_DIR: Dict[str, Factory] = {
    "missing": lambda case, base: case.path("missing-dir"),
    "not_a_dir": lambda case, base: case.ctx.dataset,
    "empty_dir": _empty_dir,
    "fifo": lambda case, base: case.fifo(),
    "devzero": _devzero,
    "garbage": _garbage_manifest,
    "truncated": _truncated_manifest,
    "truncated_member": _truncated_member,
    "dotdot": _dotdot_entry,
    "not_a_path": const(42),
}
KINDS["read_dir"] = COLLECTION_DIR
PATH_KINDS.add("read_dir")


# --- the registry -----------------------------------------------------------------------


#: Free-text labels (names, authors, descriptions): any text but the empty one is valid,
#: NUL included (JSON and the dataset files hold it).
FREE_TEXT = {"nope", "str_10k", "nul"}


def count(name: str, **kw: Any) -> Arg:
    return Arg(name, "count", **kw)


def seed(name: str = "seed", **kw: Any) -> Arg:
    return Arg(name, "seed", ok={"seed_max"} | kw.pop("ok", set()), **kw)


def config_arg(name: str = "config") -> Arg:
    return Arg(name, "object", values={"wrong_object": lambda case, base: case.ctx.task})


def task_arg(name: str = "task", **kw: Any) -> Arg:
    # A TaskError names the task's field that does not fit the config (the convention).
    return Arg(name, "object", values={"wrong_object": lambda case, base: case.ctx.cfg},
               extra={"misfit": lambda case, base: case.ctx.misfit}, aliases=TASK_FIELDS, **kw)


TASK_FIELDS = {"devices", "risk_origin", "lambda", "weights"}


def bool_arg(name: str) -> Arg:
    return Arg(name, "bool")


def env(case: Case) -> mcqr_env.UavEnv:
    return mcqr_env.UavEnv(case.ctx.task, case.ctx.cfg, seed=0)


def batch(case: Case) -> mcqr_env.BatchEnv:
    return mcqr_env.BatchEnv(2, seed=0, config=case.ctx.cfg)


def pz(case: Case) -> Any:
    e = mcqr_env.UavParallelEnv(task=case.ctx.task, config=case.ctx.cfg, seed=0)
    e.reset(seed=0)
    return e


def writer(case: Case, path: Optional[Path] = None) -> mcqr_env.DatasetWriter:
    return mcqr_env.DatasetWriter(path or case.path("w.mcap"), meta=meta())


def write_through(**kwargs: Any) -> None:
    """DatasetWriter(**kwargs), one episode per split, close(): the path is used at close."""
    w = mcqr_env.DatasetWriter(**kwargs)
    for sp in ("support", "query"):
        for _ in range(2):
            w.add_step(np.zeros((2, 3)), [0, 1], -1.0, np.ones((2, 3)), split=sp)
        w.end_episode(sp)
    w.close()


def step_values(case: Case, base: Any) -> Any:
    return base


ENV_ACTIONS = dict(
    wrong_shape=const([0, 0, 0]),
    wrong_dtype=const(np.array([0.5, 1.5])),
    nan_entries=const([NAN, 0]),
    empty=const([]),
)
BATCH_ACTIONS = dict(
    wrong_shape=const(np.zeros((3, 2), np.int64)),
    wrong_dtype=const(np.zeros((2, 2), np.float64)),
    nan_entries=const(np.array([[NAN, 0], [0, 0]])),
    empty=const(np.zeros((0, 2), np.int64)),
)


def spoil(key: str, f: Callable[[np.ndarray], Any]) -> Factory:
    def make(case: Case, base: Any) -> Any:
        d = dict(base)
        d[key] = f(np.asarray(d[key]))
        return d

    return make


def nan_at(a: np.ndarray) -> np.ndarray:
    a = a.astype(np.float64).copy()
    a.flat[1] = np.nan
    return a


SPLIT_VALUES = dict(
    wrong_shape=spoil("obs", lambda a: a[:, 0]),
    wrong_dtype=spoil("obs", lambda a: a.astype(str)),
    nan_entries=spoil("reward", nan_at),
    empty=lambda case, base: {k: np.asarray(v)[:0] for k, v in base.items()},
)


def split_arg(name: str) -> Arg:
    return Arg(name, "array", values={**SPLIT_VALUES, "not_dict": const(42)})


def _writer_with_step(case: Case) -> mcqr_env.DatasetWriter:
    w = writer(case)
    w.add_step(np.zeros((2, 3)), [0, 1], -1.0, np.ones((2, 3)))
    return w


def _full_writer(case: Case) -> mcqr_env.DatasetWriter:
    w = writer(case)
    for sp in ("support", "query"):
        w.add_step(np.zeros((2, 3)), [0, 1], -1.0, np.ones((2, 3)), split=sp)
        w.end_episode(sp)
    return w


def _escaping_id(case: Case, base: Any) -> str:
    """An id with `..` naming a real dataset outside MINARI_DATASETS_PATH."""
    shutil.copytree(case.ctx.minari_root / case.ctx.minari_id, case.path("escape-v0"))
    return "../escape-v0"


def _minari_call(case: Case, fn: Callable[..., Any]) -> Callable[..., Any]:
    case.ctx.minari(case)
    return fn


REGISTRY: List[Entry] = [
    # EnvConfig -------------------------------------------------------------------------
    Entry("EnvConfig", lambda case: (EnvConfig, {"episode_len": 5}), [
        count("grid"), count("devices"), count("uavs"), count("move_cells"), count("episode_len"),
        count("aoi_max"), count("risk_w"), count("risk_h"),
        # Huge but finite values are valid where the worst step's power and cost stay finite
        # f32s (EnvConfig::validate); 0 where the field is "≥ 0".
        Arg("cell_m", "real", ok={"pow2_64"}), Arg("altitude_m", "real", ok={"zero", "pow2_64"}),
        Arg("bandwidth_hz", "real", ok={"pow2_64", "1e300"}), Arg("packet_bits", "real"),
        Arg("noise_w", "real", ok={"zero", "pow2_64"}), Arg("gain_ref", "real", ok={"pow2_64", "1e300"}),
        Arg("p_risk", "real", ok={"zero"}), Arg("penalty", "real", ok={"zero", "pow2_64"}),
        Arg("p_max_w", "real", ok={"pow2_64", "1e300"}),
        Arg("fading", "choice"),
    ], unlisted={"fields": "the **fields are listed one by one"}),
    Entry("EnvConfig.paper", lambda case: (EnvConfig.paper, {})),
    Entry("EnvConfig.fields", lambda case: (EnvConfig.fields, {})),
    # The error names the preset as field `preset` (the method has no other argument).
    Entry("EnvConfig.preset", lambda case: (EnvConfig.preset, {"name": "paper"}), [Arg("name", "choice", aliases={"preset"})]),
    Entry("EnvConfig.from_dict", lambda case: (EnvConfig.from_dict, {"d": {"uavs": 3}}), [Arg("d", "mapping", ok={"empty_dict"})]),
    Entry("EnvConfig.from_toml", lambda case: (EnvConfig.from_toml, {"text": CFG.to_toml()}),
          [Arg("text", "text", ok={"empty_str", "truncated_text"})]),
    Entry("EnvConfig.from_json", lambda case: (EnvConfig.from_json, {"text": CFG.to_json()}), [Arg("text", "text")]),
    Entry("EnvConfig.from_file", lambda case: (EnvConfig.from_file, {"path": case.ctx.config_json}), [Arg("path", "read_path")]),
    Entry("EnvConfig.replace", lambda case: (CFG.replace, {"uavs": 3}), [
        count("uavs"), Arg("p_risk", "real", ok={"zero"}), Arg("fading", "choice"),
    ], unlisted={"fields": "the same fields as EnvConfig(); three of them stand for all"}),
    Entry("EnvConfig.to_dict", lambda case: (CFG.to_dict, {})),
    Entry("EnvConfig.to_toml", lambda case: (CFG.to_toml, {})),
    Entry("EnvConfig.to_json", lambda case: (CFG.to_json, {})),
    Entry("EnvConfig.save", lambda case: (CFG.save, {"path": case.path("cfg.json")}), [Arg("path", "write_path")]),
    # Task ------------------------------------------------------------------------------
    Entry("Task", lambda case: (Task, {"devices": [(1, 2), (3, 4)], "risk_origin": (0, 0), "lambda_": 1.0, "weights": [0.5, 0.5]}), [
        Arg("devices", "sequence", ok={"empty_seq"}, extra={"nan_cell": const([(NAN, 1)]), "neg_cell": const([(-1, 1)]), "short_cell": const([(1,)])}),
        Arg("risk_origin", "sequence", extra={"nan_cell": const((NAN, 0)), "neg_cell": const((-1, 0))}),
        Arg("lambda_", "real", ok={"zero", "pow2_64", "1e300"}, aliases={"lambda"}),
        Arg("weights", "sequence", ok={"empty_seq"}, values={"bad_item": const(["a"])},
            extra={"nan_weight": const([NAN, 1.0]), "neg_weight": const([-1.0, 1.0])}),
    ]),
    Entry("Task.validate", lambda case: (case.ctx.task.validate, {"config": CFG}), [config_arg()]),
    Entry("Task.to_dict", lambda case: (case.ctx.task.to_dict, {})),
    Entry("Task.to_json", lambda case: (case.ctx.task.to_json, {})),
    Entry("Task.from_dict", lambda case: (Task.from_dict, {"d": case.ctx.task.to_dict()}), [Arg("d", "mapping")]),
    Entry("Task.from_json", lambda case: (Task.from_json, {"text": case.ctx.task.to_json(), "config": CFG}), [
        Arg("text", "text"), config_arg(),
    ]),
    Entry("Task.from_file", lambda case: (Task.from_file, {"path": case.ctx.task_json, "config": CFG}), [
        Arg("path", "read_path"), config_arg(),
    ]),
    Entry("Task.save", lambda case: (case.ctx.task.save, {"path": case.path("task.json")}), [Arg("path", "write_path")]),
    # UavEnv ----------------------------------------------------------------------------
    Entry("UavEnv", lambda case: (mcqr_env.UavEnv, {"task": case.ctx.task, "config": CFG, "seed": 0}), [
        task_arg(), config_arg(), seed(),
    ]),
    Entry("UavEnv.reset", lambda case: (env(case).reset, {"seed": 1}), [seed()]),
    Entry("UavEnv.reset_to", lambda case: (env(case).reset_to, {"cells": [(0, 0), (1, 1)], "seed": 0}), [
        Arg("cells", "sequence", extra={"nan_cell": const([(NAN, 0), (1, 1)]), "neg_cell": const([(-1, 0), (1, 1)]),
                                         "off_grid": const([(99, 0), (1, 1)])}),
        seed(),
    ]),
    Entry("UavEnv.step", lambda case: (env(case).step, {"actions": [0, 1]}), [
        Arg("actions", "array", values={**ENV_ACTIONS, "out_of_range": const([10**6, 0]), "neg": const([-1, 0])}),
    ]),
    Entry("UavEnv.observe", lambda case: (env(case).observe, {})),
    Entry("UavEnv.state", lambda case: (env(case).state, {})),
    Entry("UavEnv.snapshot", lambda case: (env(case).snapshot, {})),
    Entry("UavEnv.restore", lambda case: (env(case).restore, {"snapshot": case.ctx.snapshot}), [Arg("snapshot", "text")]),
    # StepInfo --------------------------------------------------------------------------
    Entry("StepInfo", lambda case: (mcqr_env.StepInfo, {}), no_constructor=True),
    Entry("StepInfo.to_dict", lambda case: (env(case).reset()[1].to_dict, {})),
    # BatchEnv --------------------------------------------------------------------------
    Entry("BatchEnv", lambda case: (mcqr_env.BatchEnv, {"n": 2, "tasks": None, "seed": 0, "config": CFG, "task_seed": 1}), [
        count("n"), Arg("tasks", "sequence", extra={"misfit": lambda case, base: [case.ctx.misfit] * 2}),
        seed(), config_arg(), seed("task_seed"),
    ]),
    Entry("BatchEnv.reset", lambda case: (batch(case).reset, {"seed": 1}), [seed()]),
    Entry("BatchEnv.step", lambda case: (batch(case).step, {"actions": np.zeros((2, 2), np.int64)}), [
        Arg("actions", "array", values=BATCH_ACTIONS),
    ]),
    Entry("BatchEnv.states", lambda case: (batch(case).states, {"out": np.zeros((2, CFG.state_dim), np.float32)}), [
        Arg("out", "array", values=dict(
            wrong_shape=const(np.zeros((3, CFG.state_dim), np.float32)),
            wrong_dtype=const(np.zeros((2, CFG.state_dim), np.float64)),
            nan_entries=const(np.full((2, CFG.state_dim), np.nan, np.float32)),
            empty=const(np.zeros((0, CFG.state_dim), np.float32)),
        ), ok={"nan_entries"}),
    ]),
    # module functions ------------------------------------------------------------------
    Entry("sample_tasks", lambda case: (mcqr_env.sample_tasks, {"n": 2, "seed": 0, "config": CFG}), [
        count("n"), seed(), config_arg(),
    ]),
    Entry("load_tasks", lambda case: (mcqr_env.load_tasks, {"path": case.ctx.tasks_json, "config": CFG}), [
        Arg("path", "read_path"), config_arg(),
    ]),
    Entry("save_tasks", lambda case: (mcqr_env.save_tasks, {"path": case.path("tasks.json"), "tasks": [case.ctx.task]}), [
        Arg("path", "write_path"), Arg("tasks", "sequence", ok={"empty_seq"}),
    ]),
    Entry("evaluate", lambda case: (mcqr_env.evaluate, {"policy": "det", "task": case.ctx.task, "episodes": 2, "seed": 0,
                                                         "cvar_level": 0.5, "config": CFG}), [
        Arg("policy", "choice", extra={k: v for k, v in CALLABLE.items() if k != "not_callable"}, raises=Boom,
            aliases={"actions"}),  # an ActionError names the actions the policy returned
        task_arg(), count("episodes"), seed(), Arg("cvar_level", "real", ok=set()), config_arg(),
        Arg("alpha", "real", ok=set()),  # the old name of cvar_level: beside it, refused naming `alpha`
    ]),
    Entry("load_dataset", lambda case: (mcqr_env.load_dataset, {"path": case.ctx.dataset}), [Arg("path", "read_path")]),
    Entry("collect_dataset", lambda case: (mcqr_env.collect_dataset, {
        "path": case.path("c.mcap"), "task": case.ctx.task, "behaviour": "det", "seed": 0, "support": 5, "query": 5,
        "config": CFG, "name": "c", "force": False}), [
        Arg("path", "write_path"), task_arg(), Arg("behaviour", "choice"), seed(), count("support"), count("query"),
        config_arg(), Arg("name", "choice", ok={"nope", "str_10k", "nul"}), bool_arg("force"),
    ]),
    Entry("collect_collection", lambda case: (mcqr_env.collect_collection, {
        "out": case.path("coll"), "train_tasks": 1, "test_tasks": 1, "behaviour": "det", "seed": 0, "support": 5,
        "query": 5, "config": CFG, "collection_penalty": 10.0, "force": False}), [
        Arg("out", "write_dir", ok={"out_missing_parent"}), count("train_tasks"), count("test_tasks"),
        Arg("behaviour", "choice"), seed(), count("support"), count("query"), config_arg(),
        Arg("collection_penalty", "real", ok={"zero", "pow2_64"}), bool_arg("force"),
    ]),
    Entry("score_policy", lambda case: (mcqr_env.score_policy, {
        "policy": zeros_policy, "data_dir": case.ctx.collection, "algo": "zeros", "episodes": 1, "seeds": 1, "seed": 0,
        "cvar_level": 0.5, "out": case.path("rows.json"), "max_tasks": 1, "force": False, "per_unit": False}), [
        Arg("policy", "callable", raises=Boom, aliases={"actions"}), Arg("data_dir", "read_dir"),
        Arg("algo", "choice", ok={"nope", "str_10k"}), count("episodes"), count("seeds"), seed(),
        Arg("cvar_level", "real"), Arg("out", "write_path"), count("max_tasks"),
        bool_arg("force"), bool_arg("per_unit"), Arg("alpha", "real"), bool_arg("per_job"),
    ]),
    Entry("score_baseline", lambda case: (mcqr_env.score_baseline, {
        "baseline": "det", "data_dir": case.ctx.collection, "episodes": 1, "seeds": 1, "seed": 0, "cvar_level": 0.5,
        "out": case.path("rows.json"), "max_tasks": 1, "force": False, "algo": "det"}), [
        Arg("baseline", "choice"), Arg("data_dir", "read_dir"), count("episodes"), count("seeds"),
        seed(), Arg("cvar_level", "real"), Arg("out", "write_path"), count("max_tasks"), bool_arg("force"),
        Arg("algo", "choice", ok={"nope", "str_10k"}), Arg("alpha", "real"),
    ]),
    Entry("read_rows", lambda case: (mcqr_env.read_rows, {"path": case.ctx.rows_json}), [Arg("path", "read_path")]),
    Entry("write_dataset", lambda case: (mcqr_env.write_dataset, {
        "path": case.path("w.mcap"), "support": split(), "query": split(seed=1), "meta": meta(), "force": False}), [
        Arg("path", "write_path"), split_arg("support"), split_arg("query"), Arg("meta", "mapping"), bool_arg("force"),
    ]),
    Entry("write_collection", lambda case: (mcqr_env.write_collection, {
        "out": case.path("gcoll"), "train": [{"support": split(), "query": split(seed=1), "meta": meta()}],
        "test": [{"support": split(seed=2), "query": split(seed=3), "meta": meta("test-000")}], "force": False}), [
        Arg("out", "write_dir", ok={"out_missing_parent"}), Arg("train", "sequence"), Arg("test", "sequence", ok={"empty_seq"}),
        bool_arg("force"),
    ]),
    Entry("DatasetWriter", lambda case: (write_through, {"path": case.path("w.mcap"), "meta": meta(), "force": False}), [
        Arg("path", "write_path"), Arg("meta", "mapping"), bool_arg("force"),
    ]),
    Entry("DatasetWriter.add_step", lambda case: (writer(case).add_step, {
        "obs": np.zeros((2, 3)), "actions": [0, 1], "reward": -1.0, "next_obs": np.ones((2, 3)), "split": "support",
        "done": False, "state": np.zeros(4), "next_state": np.ones(4)}), [
        Arg("obs", "array", values=dict(wrong_shape=const(np.zeros(3)), wrong_dtype=const(np.array([["a"] * 3] * 2)),
                                        nan_entries=const(np.full((2, 3), NAN)), empty=const(np.zeros((0, 3))))),
        Arg("actions", "array", values=dict(wrong_shape=const([0, 1, 2]), wrong_dtype=const([0.5, 1.5]),
                                            nan_entries=const([NAN, 1]), empty=const([]))),
        Arg("reward", "real", ok={"neg1", "zero", "pow2_64", "1e300"}),
        Arg("next_obs", "array", values=dict(wrong_shape=const(np.zeros(3)), wrong_dtype=const(np.array([["a"] * 3] * 2)),
                                             nan_entries=const(np.full((2, 3), NAN)), empty=const(np.zeros((0, 3))))),
        Arg("split", "choice"), Arg("done", "bool"),
        Arg("state", "array", values=dict(wrong_shape=const(np.zeros((2, 2))), wrong_dtype=const(np.array(["a"] * 4)),
                                          nan_entries=const(np.full(4, NAN)), empty=const(np.zeros(0)))),
        Arg("next_state", "array", values=dict(wrong_shape=const(np.zeros((2, 2))), wrong_dtype=const(np.array(["a"] * 4)),
                                               nan_entries=const(np.full(4, NAN)), empty=const(np.zeros(0)))),
    ]),
    Entry("DatasetWriter.end_episode", lambda case: (_writer_with_step(case).end_episode, {"split": "support"}), [
        Arg("split", "choice"),
    ]),
    Entry("DatasetWriter.close", lambda case: (_full_writer(case).close, {})),
    Entry("DatasetWriter.discard", lambda case: (_full_writer(case).discard, {})),
    Entry("export_minari", lambda case: (_minari_call(case, mcqr_env.export_minari), {
        "source": case.ctx.generic, "dataset_id": "toy/new-v0", "force": False, "author": "a", "author_email": "a@b.c",
        "code_permalink": "https://example.org", "description": "d", "data_format": "hdf5"}), [
        Arg("source", "read_path", values={"not_a_path": const(42)}),
        Arg("dataset_id", "choice", extra={"dotdot": const("../../escape-v0"), "abs": lambda case, base: str(case.path("abs")) + "/x-v0"}),
        bool_arg("force"), Arg("author", "choice", ok=FREE_TEXT | {"empty_str"}),
        Arg("author_email", "choice", ok=FREE_TEXT | {"empty_str"}),
        Arg("code_permalink", "choice", ok=FREE_TEXT | {"empty_str"}),
        Arg("description", "choice", ok=FREE_TEXT | {"empty_str"}), Arg("data_format", "choice"),
    ]),
    Entry("import_minari", lambda case: (_minari_call(case, mcqr_env.import_minari), {
        "dataset_id": case.ctx.minari_id, "agents": None, "query_episodes": None, "out": case.path("i.mcap"),
        "name": "imported", "force": False}), [
        Arg("dataset_id", "choice", extra={"dotdot": _escaping_id}),
        count("agents"), count("query_episodes"), Arg("out", "write_path"),
        Arg("name", "choice", ok=FREE_TEXT), bool_arg("force"),
    ]),
    Entry("record", lambda case: (mcqr_env.record, {
        "env_fn": lambda t: ToyEnv(), "tasks": [{}], "behaviour": toy_behaviour, "episodes": 1, "out": case.path("rec"),
        "env_name": "toy", "env_version": "1", "query_episodes": 1, "test_tasks": [], "behaviour_name": "fixed",
        "behaviour_settings": None, "seed": 0, "reward": "mean", "max_steps": 10, "force": False}), [
        Arg("env_fn", "callable", raises=Boom), Arg("tasks", "sequence", ok={"bad_item"}),
        Arg("behaviour", "callable", raises=Boom), count("episodes"), Arg("out", "write_dir", ok={"out_missing_parent"}),
        Arg("env_name", "choice", ok=FREE_TEXT), Arg("env_version", "choice", ok=FREE_TEXT | {"empty_str"}),
        count("query_episodes"), Arg("test_tasks", "sequence", ok={"empty_seq", "bad_item"}),
        Arg("behaviour_name", "choice", ok=FREE_TEXT),
        Arg("behaviour_settings", "mapping",
            ok={"not_dict", "unknown_key", "nonstr_key", "empty_dict"}, values={"unknown_key": const({"eps": 1}), "nonstr_key": const({1: 2})}, extra={"non_json": const(object())}),
        seed(), Arg("reward", "choice"), count("max_steps", ok={"pow2_64"}), bool_arg("force"),
    ]),
    # PettingZoo wrapper ----------------------------------------------------------------
    Entry("UavParallelEnv", lambda case: (mcqr_env.UavParallelEnv, {"task": case.ctx.task, "config": CFG, "seed": 0,
                                                                     "render_mode": "ansi"}), [
        task_arg(), config_arg(), seed(), Arg("render_mode", "choice"),
    ]),
    Entry("parallel_env", lambda case: (mcqr_env.parallel_env, {"task": case.ctx.task, "config": CFG, "seed": 0,
                                                                 "render_mode": "ansi"}), [
        task_arg(), config_arg(), seed(), Arg("render_mode", "choice"),
    ]),
    Entry("UavParallelEnv.observation_space", lambda case: (pz(case).observation_space, {"agent": "uav_0"}), [Arg("agent", "choice")]),
    Entry("UavParallelEnv.action_space", lambda case: (pz(case).action_space, {"agent": "uav_0"}), [Arg("agent", "choice")]),
    Entry("UavParallelEnv.reset", lambda case: (pz(case).reset, {"seed": 1, "options": None}), [
        seed(), Arg("options", "mapping", ok=set(MAPPING)),
    ]),
    Entry("UavParallelEnv.step", lambda case: (pz(case).step, {"actions": {"uav_0": 0, "uav_1": 1}}), [
        Arg("actions", "array", values=dict(
            wrong_shape=const({"uav_0": 0}), wrong_dtype=const({"uav_0": 0.5, "uav_1": 1.5}),
            nan_entries=const({"uav_0": NAN, "uav_1": 0}), empty=const({})), extra={"not_dict": const(42)}),
    ]),
    Entry("UavParallelEnv.state", lambda case: (pz(case).state, {})),
    Entry("UavParallelEnv.render", lambda case: (pz(case).render, {})),
    Entry("UavParallelEnv.close", lambda case: (pz(case).close, {})),
]


#: Cases that reveal a real defect, left out of the parametrised cases: (what it does,
#: [(entry, argument, [classes])]). Each is in the suite's report with a reproduction.
DEFECT_FAMILIES: List[Tuple[str, List[Tuple[str, str, List[str]]]]] = [
]
DEFECTS: Dict[Tuple[str, str, str], str] = {
    (e, a, c): what for what, cases in DEFECT_FAMILIES for e, a, classes in cases for c in classes
}


def all_cases() -> List[Tuple[str, Entry, Arg, str, Factory]]:
    out = []
    for e in REGISTRY:
        for a in e.args:
            for c, f in a.classes().items():
                if (e.name, a.name, c) in DEFECTS:
                    continue
                out.append((f"{e.name}-{a.name}-{c}", e, a, c, f))
    return out


CASES = all_cases()
BY_NAME = {e.name: e for e in REGISTRY}


# --- fixtures ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ctx(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Ctx]:
    old = os.environ.get("MINARI_DATASETS_PATH")
    yield Ctx(tmp_path_factory.mktemp("hostile-shared"))
    if old is None:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    else:
        os.environ["MINARI_DATASETS_PATH"] = old


@pytest.fixture
def case(ctx: Ctx, tmp_path: Path) -> Iterator[Case]:
    old = os.environ.get("MINARI_DATASETS_PATH")
    c = Case(ctx, tmp_path)
    yield c
    c.cleanup()
    if old is None:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    else:
        os.environ["MINARI_DATASETS_PATH"] = old


_PROBED: List[str] = []


def count_report() -> List[str]:
    """The case count per hostile class (and per kind of argument)."""
    per_class = collections.Counter(c for _, _, _, c, _ in CASES)
    per_kind = collections.Counter(a.kind for _, _, a, _, _ in CASES)
    left_out = collections.Counter(c for _, _, c in DEFECTS)
    lines = [f"{PKG.__name__}: {len(CASES)} hostile cases over {len(REGISTRY)} registry entries "
             f"({len(DEFECTS)} more left out as {len(DEFECT_FAMILIES)} known defects)",
             "  per kind: " + ", ".join(f"{k} {n}" for k, n in sorted(per_kind.items())),
             "  per class (cases, +left out):"]
    for c in sorted(set(per_class) | set(left_out)):
        extra = f" +{left_out[c]}" if left_out[c] else ""
        lines.append(f"    {c:20s} {per_class[c]:4d}{extra}")
    return lines


class _CountReport:
    """Prints ``count_report()`` in the terminal summary, once per session."""

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        terminalreporter.section(f"{PKG.__name__} hostile cases")
        for line in count_report():
            terminalreporter.write_line(line)
        if PROBE:
            Path(os.environ.get("MCQR_HOSTILE_PROBE_OUT", "/tmp/hostile-probe.txt")).write_text("\n".join(_PROBED) + "\n")


@pytest.fixture(scope="session", autouse=True)
def _report_counts(request: pytest.FixtureRequest) -> None:
    name = f"hostile-count-report-{PKG.__name__}"
    if request.config.pluginmanager.get_plugin(name) is None:
        request.config.pluginmanager.register(_CountReport(), name)


# --- the tests --------------------------------------------------------------------------


def public_surface() -> Set[str]:
    """Every public callable of the package: module functions and classes (not the
    exception classes, not submodules), and the public methods the package's own classes
    define (inherited ones of other packages, e.g. PettingZoo's, excluded)."""
    out: Set[str] = set()
    for n in dir(PKG):
        if n.startswith("_"):
            continue
        obj = getattr(PKG, n)
        if inspect.ismodule(obj) or not callable(obj):
            continue
        if isinstance(obj, type) and issubclass(obj, BaseException):
            continue
        out.add(n)
        if not isinstance(obj, type):
            continue
        for m in dir(obj):
            if m.startswith("_"):
                continue
            owner = next((k for k in obj.__mro__ if m in vars(k)), None)
            if owner is None or not (owner.__module__ or "").startswith(PKG.__name__):
                continue
            raw = vars(owner)[m]
            if isinstance(raw, property) or type(raw).__name__ in ("getset_descriptor", "member_descriptor"):
                continue
            if callable(getattr(obj, m)):
                out.add(f"{n}.{m}")
    return out


def resolve(name: str) -> Any:
    obj: Any = PKG
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def test_the_registry_names_every_public_callable() -> None:
    surface = public_surface()
    names = [e.name for e in REGISTRY]
    assert len(names) == len(set(names)), "an entry is listed twice"
    missing = sorted(surface - set(names))
    assert not missing, f"public callables without a REGISTRY entry: {missing}"
    gone = sorted(set(names) - surface)
    assert not gone, f"REGISTRY entries naming nothing public: {gone}"


def signature_params(fn: Any) -> Optional[List[str]]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return None
    return [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")]


@pytest.mark.parametrize("entry", REGISTRY, ids=lambda e: e.name)
def test_the_registry_lists_every_argument(entry: Entry) -> None:
    if entry.no_constructor:
        return
    obj = resolve(entry.name)
    # A Python class: its __init__ (the pyo3 classes' signature is the class's own).
    params = signature_params(vars(obj)["__init__"] if isinstance(obj, type) and "__init__" in vars(obj) else obj)
    if params is None:
        pytest.skip(f"{entry.name} has no introspectable signature")
    listed = {a.name for a in entry.args} | set(entry.unlisted)
    missing = [p for p in params if p not in listed]
    assert not missing, f"{entry.name}: arguments without a kind in the REGISTRY: {missing}"
    if entry.unlisted:
        return  # a **kwargs entry lists some of its keywords
    extra = [a.name for a in entry.args if a.name not in params]
    assert not extra, f"{entry.name}: REGISTRY arguments the callable does not take: {extra}"


def test_known_defects_name_registry_cases() -> None:
    for (e, a, c) in DEFECTS:
        assert e in BY_NAME, e
        arg = next((x for x in BY_NAME[e].args if x.name == a), None)
        assert arg is not None, (e, a)
        assert c in arg.classes(), (e, a, c)


@pytest.mark.parametrize("entry", REGISTRY, ids=lambda e: e.name)
def test_the_baseline_call_is_valid(entry: Entry, case: Case) -> None:
    """Each case changes one argument of a call that works."""
    fn, kwargs = entry.baseline(case)
    out = guarded_call(fn, kwargs, case)
    if entry.no_constructor:
        assert isinstance(out.exc, TypeError), describe(out.exc)
        return
    assert out.exc is None, f"{entry.name} baseline: {describe(out.exc)}"


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_hostile_call(name: str, case: Case) -> None:
    _, entry, arg, cls, factory = next(c for c in CASES if c[0] == name)
    fn, kwargs = entry.baseline(case)
    case.baseline = (fn, kwargs)
    value = factory(case, kwargs.get(arg.name))
    extra: Dict[str, Any] = {}
    if isinstance(value, WithArgs):
        value, extra = value.value, value.extra
    kwargs = {**kwargs, **extra, arg.name: value}
    before = snapshot(case.dir)
    out = guarded_call(fn, kwargs, case)
    exc = out.exc
    if PROBE:
        _PROBED.append(f"PROBE {name}: {describe(exc)}" + (" [FIFO-BLOCKED]" if out.fifo_blocked else "")
                       + (f" [{out.seconds:.1f}s]" if out.seconds > 1 else ""))
        return
    assert not isinstance(exc, CallTimeout), f"{name}: hung ({exc})"
    assert not out.fifo_blocked, f"{name}: blocked reading a FIFO until it was unblocked from outside ({describe(exc)})"
    if exc is None:
        assert cls in arg.ok, f"{name}: the hostile value {value!r:.80} was accepted"
        return
    assert type(exc).__name__ != "PanicException", f"{name}: panicked: {describe(exc)}"
    assert isinstance(exc, Exception), f"{name}: raised a BaseException: {describe(exc)}"
    if cls == "raises" and arg.raises is not None:
        assert isinstance(exc, arg.raises), f"{name}: the callable's exception was replaced: {describe(exc)}"
    else:
        assert isinstance(exc, (PKG_ERROR, *TYPE_ERRORS)), f"{name}: not a clean refusal: {describe(exc)}"
        assert names_the_argument(exc, arg, value, cls), f"{name}: the error does not name `{arg.name}`: {describe(exc)}"
    if arg.kind == "callable" or isinstance(exc, RUN_FAILURES):
        return  # the user's callable failed, or the run diverged: its run record may stay
    after = snapshot(case.dir)
    assert after == before, f"{name}: the refused call left files behind: {sorted(set(after) ^ set(before))}"


def test_every_hostile_class_has_cases() -> None:
    """Every class of every kind some argument has is exercised (or left out as a defect)."""
    counts = collections.Counter(c for _, _, _, c, _ in CASES)
    used = {a.kind for e in REGISTRY for a in e.args}
    for kind, classes in KINDS.items():
        if kind not in used:
            continue
        for c in classes:
            assert counts[c] > 0 or any(k[2] == c for k in DEFECTS), f"class {c} of kind {kind} has no case"
