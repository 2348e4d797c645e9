"""Hostile inputs for every public callable of mcqr_learn, by construction.

The harness (`crates/pyenv/tests/hostile_harness.py`, shared with the other package's suite)
gives the hostile values per kind and the guarded call. A REGISTRY lists every public
callable of the package (module functions, constructors, methods) with one valid baseline call and the kind of each argument. Every registry
entry × argument × hostile value of that argument's kind is one case: the baseline is
called with that one argument replaced, and the outcome must be a clean refusal: an
exception of the package's own hierarchy (``McqrLearnError``: ``ConfigError``,
``DataError``, ``CheckpointError``, ``ShapeError``, ``DivergedError``, ``RunError``) or a
``TypeError``/``ValueError``/``OverflowError`` for a value of the wrong Python type, whose
``field`` (or, without one, whose message or pyo3's "while processing" note) names the
argument; never a pyo3 ``PanicException`` (nor any other ``BaseException`` that is not an
``Exception``), never a hang (each call runs under ``signal.alarm``; a FIFO is unblocked
from outside and a call that waited on it fails; a hard ``faulthandler`` backstop ends a
call stuck in native code), and nothing left behind in the case's directory (the output
path included) after a refusal. Values that are valid for an argument (e.g. ``seed =
2**64 - 1``) are listed in the argument's ``ok`` set: those may succeed, or fail cleanly.

``test_the_registry_names_every_public_callable`` introspects ``mcqr_learn`` so that a new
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
import sys
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Optional, Set, Tuple

import numpy as np
import pytest

import mcqr_learn
from conftest import AGENTS, NUM_ACTIONS, OBS_DIM, arrays
from conftest import task as synthetic_task

# The harness both packages' suites share lives beside the env package's tests.
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pyenv" / "tests"))
from hostile_harness import (  # noqa: E402
    Arg,
    Boom,
    CallTimeout,
    Case,
    Entry,
    Factory,
    INF,
    KINDS,
    NAN,
    PATH_KINDS,
    PROBE,
    READ_PATH,
    TYPE_ERRORS,
    WithArgs,
    _devzero,
    _dir_here,
    _empty_file,
    _garbage,
    _truncated,
    const,
    describe,
    guarded_call,
    names_the_argument,
    snapshot,
)

PKG = mcqr_learn
PKG_ERROR: type = mcqr_learn.McqrLearnError
#: Clean refusals of a value of the wrong Python type (pyo3's own conversions).
#: Failures of a run that started (not refusals): what the run recorded may stay.
RUN_FAILURES: Tuple[type, ...] = (mcqr_learn.DivergedError,)


# --- the shared inputs ---------------------------------------------------------------------

#: Small learners keep every call cheap: one epoch of a few minibatches of 8 rows.
ROWS = 32
SMALL: Dict[str, Any] = dict(batch_size=8, hidden=[8], progress=False)


def data1() -> List[Dict[str, Any]]:
    return [synthetic_task(0, ROWS)]


def data3() -> List[Dict[str, Any]]:
    return [synthetic_task(k, ROWS) for k in range(3)]


class ToyEnv:
    """A two-agent ParallelEnv: observation (5,) per agent, Discrete(4) actions, reward per
    agent = its action + the task's offset; episodes of 3 steps."""

    metadata = {"name": "toy"}

    def __init__(self, offset: float = 0.0) -> None:
        self.possible_agents = ["a_0", "a_1"]
        self.agents: List[str] = []
        self.offset = offset
        self.t = 0

    def _obs(self) -> Dict[str, np.ndarray]:
        return {a: np.array([self.t, 0, self.offset, 0, 1], np.float32) for a in self.agents}

    def reset(self, seed: Any = None, options: Any = None) -> Any:
        self.agents = self.possible_agents[:]
        self.t = 0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: Dict[str, int]) -> Any:
        self.t += 1
        rew = {a: float(actions[a]) + self.offset for a in self.agents}
        done = self.t >= 3
        obs = self._obs()
        term = {a: done for a in self.agents}
        trunc = {a: False for a in self.agents}
        if done:
            self.agents = []
        return obs, rew, term, trunc, {a: {} for a in obs}


def env_fn(task: Dict[str, Any]) -> ToyEnv:
    return ToyEnv(task["offset"])


TASKS = [{"offset": 0.0}, {"offset": -1.0}]


def const_policy(obs: Dict[str, Any]) -> Dict[str, int]:
    return {a: 1 for a in obs}


def noop(*args: Any) -> None:
    return None


def _mcqr_env() -> Any:
    try:
        import mcqr_env
    except ImportError:
        pytest.skip("mcqr_env (the dataset writer) is not installed")
    return mcqr_env


def _meta(name: str) -> Dict[str, Any]:
    return {"name": name, "env": "synthetic", "behaviour": "random", "num_actions": NUM_ACTIONS}


def _split(rows: int, seed: int) -> Dict[str, Any]:
    a = arrays(rows, seed)
    a["reward"] = a["reward"].astype(np.float64)
    return a


class Ctx:
    """The module's shared, read-only inputs (built once)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.cql = mcqr_learn.fit(data1(), "i-cql", 1, **SMALL)
        self.cqr = mcqr_learn.fit(data1(), "i-cqr", 1, **SMALL)
        self.ckpt = root / "m.ckpt"
        self.cqr.save(self.ckpt)
        self.rows = mcqr_learn.grid(
            {"a": lambda ti, task, s: self.cqr, "b": lambda ti, task, s: const_policy}, env_fn, TASKS, [0, 1],
            episodes=2, max_steps=5)
        self.rows_csv = root / "rows.csv"
        mcqr_learn.write_rows(self.rows, self.rows_csv)
        self.summary = mcqr_learn.summarize(self.rows, "a")
        self._files: Optional[Tuple[Path, Path]] = None

    def files(self) -> Tuple[Path, Path]:
        """A dataset file and a collection of 2 train tasks (written by mcqr_env)."""
        if self._files is None:
            env = _mcqr_env()
            mcap = self.root / "d.mcap"
            env.write_dataset(mcap, support=_split(ROWS, 0), query=_split(ROWS // 2, 1), meta=_meta("train-000"))
            coll = self.root / "coll"
            env.write_collection(coll, train=[
                {"support": _split(ROWS, 2 * k), "query": _split(ROWS // 2, 2 * k + 1), "meta": _meta(f"train-{k:03d}")}
                for k in range(2)])
            self._files = (mcap, coll)
        return self._files


def collection_variant(case: Case, change: Callable[[Dict[str, Any], Path], None]) -> Path:
    """A copy of the shared collection with its manifest changed by ``change``."""
    d = case.path("coll-variant")
    shutil.copytree(case.ctx.files()[1], d, ignore=shutil.ignore_patterns(".collect.lock"))
    m = json.loads((d / "tasks.json").read_text())
    change(m, d)
    (d / "tasks.json").write_text(json.dumps(m))
    return d


def _dotdot_entry(case: Case, base: Any) -> Path:
    def change(m: Dict[str, Any], d: Path) -> None:
        # The file exists (one directory up) and its hash is right: only `..` is wrong.
        entry = m["train"][0]
        shutil.copy(d / entry["file"], d.parent / "outside.mcap")
        entry["file"] = "../outside.mcap"

    return collection_variant(case, change)


def _truncated_member(case: Case, base: Any) -> Path:
    def change(m: Dict[str, Any], d: Path) -> None:
        for e in m["train"]:
            p = d / e["file"]
            p.write_bytes(p.read_bytes()[: e["bytes"] // 2])

    return collection_variant(case, change)


def _with_split(change: Callable[[Dict[str, Any]], None]) -> Factory:
    def make(case: Case, base: Any) -> Any:
        t = synthetic_task(0, ROWS)
        change(t["support"])
        return [t]

    return make


def _nan_reward(s: Dict[str, Any]) -> None:
    s["reward"][3] = np.nan


def _mcap_file(make: Factory) -> Factory:
    return lambda case, base: make(case, case.ctx.files()[0])


#: What fit, meta_fit and finetune train on: arrays, dataset files, collection directories.
DATA: Dict[str, Factory] = {
    "wrong_shape": _with_split(lambda s: s.update(obs=np.zeros((ROWS, OBS_DIM), np.float32))),
    "wrong_dtype": _with_split(lambda s: s.update(actions=np.zeros((ROWS, AGENTS)) + 0.5)),
    "nan_entries": _with_split(_nan_reward),
    "empty": _with_split(lambda s: s.update({k: np.asarray(v)[:0] for k, v in s.items()})),
    "empty_seq": const([]),
    "not_data": const(42),
    "missing": lambda case, base: case.path("missing.mcap"),
    "dir": lambda case, base: _dir_here(case, base),
    "fifo": lambda case, base: case.fifo(),
    "devzero": _devzero,
    "empty_file": _mcap_file(_empty_file),
    "garbage": _mcap_file(_garbage),
    "truncated": _mcap_file(_truncated),
    "dotdot": _dotdot_entry,
    "truncated_member": _truncated_member,
}
KINDS["data"] = DATA
PATH_KINDS.add("data")


def _rows_file(make: Factory) -> Factory:
    return lambda case, base: make(case, case.ctx.rows_csv)


#: Rows to summarise: a list of rows, or a rows CSV to read.
ROWS_ARG: Dict[str, Factory] = {
    **{k: v for k, v in READ_PATH.items()},
    "empty_file": _rows_file(_empty_file),
    "garbage": _rows_file(_garbage),
    "truncated": _rows_file(_truncated),
    "empty_seq": const([]),
    "bad_item": const([42]),
    "nan_entries": lambda case, base: [{**r, "mean_return": float("nan")} for r in case.ctx.rows],
}
ROWS_ARG["missing"] = lambda case, base: case.path("missing.csv")
KINDS["rows"] = ROWS_ARG
PATH_KINDS.add("rows")


def _foreign_dir(case: Case, base: Any) -> Path:
    p = case.path("foreign")
    p.mkdir()
    (p / "notes.txt").write_text("not a run\n")
    return p


def _escaping_state(case: Case, base: Any) -> WithArgs:
    """A run directory whose state/LATEST leads out of it (`..`), resumed."""
    run = case.path("run-escape")
    fn, kwargs = case.baseline
    fn(**{**kwargs, "out": run})  # the run of the baseline's own settings
    outside = case.path("outside-state")
    shutil.copytree(next((run / "state").glob("epoch-*")), outside)
    (run / "state" / "LATEST").write_text("../../outside-state\n")
    return WithArgs(run, {"resume": True, "epochs": 2})


def run_out(**kw: Any) -> Arg:
    # A run directory: created (parents included) when new; a state to resume is named by
    # `resume` when it is bad.
    return Arg("out", "write_dir", ok={"out_missing_parent"}, aliases={"resume"},
               extra={"out_foreign_dir": _foreign_dir, "dotdot": _escaping_state}, **kw)


def seed(name: str = "seed", **kw: Any) -> Arg:
    return Arg(name, "seed", ok={"seed_max"} | kw.pop("ok", set()), **kw)


def count(name: str, **kw: Any) -> Arg:
    return Arg(name, "count", **kw)


def bool_arg(name: str) -> Arg:
    return Arg(name, "bool")


HIDDEN = Arg("hidden", "sequence", extra={
    "nan_width": const([NAN]), "neg_width": const([-8]), "zero_width": const([0]), "huge_width": const([2**64]),
    "too_many_layers": const([8] * 17), "too_big": const([65536] * 16), "str_width": const(["8"]),
}, ok={"bad_item"})  # [42]: one layer of 42 units
RULE_EXTRA: Dict[str, Factory] = {
    "cvar_nan": const("cvar:nan"), "cvar_zero": const("cvar:0"), "cvar_neg": const("cvar:-1"),
    "cvar_inf": const("cvar:inf"), "cvar_huge": const("cvar:1e300"),
}


def obs_arg() -> Arg:
    return Arg("obs", "array", ok={"empty"}, values=dict(
        wrong_shape=const(np.zeros((AGENTS + 1, OBS_DIM))),
        wrong_dtype=const(np.array([["a"] * OBS_DIM] * AGENTS)),
        nan_entries=const(np.full((AGENTS, OBS_DIM), NAN)),
        empty=const(np.zeros((0, AGENTS, OBS_DIM), np.float32)),
    ), extra={"not_array": const(object())})


def fit_args(data: str) -> List[Arg]:
    return [
        Arg(data, "data"), Arg("algo", "choice"), count("epochs"), Arg("lr", "real"), count("batch_size"),
        # Huge but finite learning rates and CQL weights are valid settings: they diverge
        # (DivergedError naming the rate) or train.
        seed(), HIDDEN, Arg("convention", "choice"), Arg("cql_weight", "real", ok={"zero", "pow2_64"}), Arg("td_loss", "choice"),
        # `alpha`, the old name of `cql_weight`: beside the baseline's `cql_weight`, refused naming `alpha`
        Arg("alpha", "real"),
        count("num_actions"),
    ]


def model_call(case: Case, name: str) -> Callable[..., Any]:
    return getattr(case.ctx.cqr, name)


REGISTRY: List[Entry] = [
    Entry("fit", lambda case: (mcqr_learn.fit, {
        "data": data1(), "algo": "i-cql", "epochs": 1, "lr": 1e-3, "batch_size": 8, "seed": 0, "hidden": [8],
        "convention": "paper", "cql_weight": 0.5, "td_loss": "huber", "num_actions": NUM_ACTIONS, "out": case.path("run"),
        "resume": False, "progress": False, "callback": noop}), [
        *fit_args("data"), run_out(), bool_arg("resume"), bool_arg("progress"),
        Arg("callback", "callable", raises=Boom, ok={"bad_return"}),
    ]),
    Entry("meta_fit", lambda case: (mcqr_learn.meta_fit, {
        "tasks": data3(), "algo": "m-i-cql", "epochs": 1, "mode": "fd-hvp", "budget": "whole-set",
        "outer_loss": "adapted", "tasks_per_epoch": 2, "inner_steps": 1, "inner_lr": 1e-3, "meta_lr": 1e-3,
        "batch_size": 8, "fd_eps": 1e-3, "seed": 0, "hidden": [8], "convention": "paper", "cql_weight": 0.5,
        "td_loss": "huber", "num_actions": NUM_ACTIONS, "out": case.path("run"), "resume": False, "progress": False,
        "callback": noop}), [
        *[a for a in fit_args("tasks") if a.name != "lr"], Arg("mode", "choice"), Arg("budget", "choice"),
        Arg("outer_loss", "choice"), count("tasks_per_epoch"), count("inner_steps"),
        Arg("inner_lr", "real", ok={"zero", "pow2_64"}),  # 0: no adaptation (first-order MAML's limit)
        Arg("meta_lr", "real", ok={"pow2_64"}), Arg("fd_eps", "real"), run_out(), bool_arg("resume"), bool_arg("progress"),
        Arg("callback", "callable", raises=Boom, ok={"bad_return"}),
    ]),
    Entry("finetune", lambda case: (mcqr_learn.finetune, {
        "model": case.ctx.cql, "data": data1()[0], "epochs": 1, "seed": 0, "lr": 1e-3, "batch_size": 8,
        "convention": "paper", "cql_weight": 0.5, "td_loss": "huber", "optimiser": "one", "target": "copy",
        "rows": "support-query", "num_actions": NUM_ACTIONS, "progress": False, "callback": noop}), [
        Arg("model", "object", values={"wrong_object": lambda case, base: case.ctx.summary}),
        Arg("data", "data"), Arg("epochs", "nonneg"), seed(), Arg("lr", "real"), count("batch_size"),
        Arg("convention", "choice"), Arg("cql_weight", "real", ok={"zero", "pow2_64"}), Arg("td_loss", "choice"),
        # `alpha`, the old name of `cql_weight`: beside the baseline's `cql_weight`, refused naming `alpha`
        Arg("alpha", "real"),
        Arg("optimiser", "choice"), Arg("target", "choice"), Arg("rows", "choice"), count("num_actions"),
        bool_arg("progress"), Arg("callback", "callable", raises=Boom, ok={"bad_return"}),
    ]),
    Entry("Model", lambda case: (mcqr_learn.Model, {}), no_constructor=True),
    Entry("Model.load", lambda case: (mcqr_learn.Model.load, {"path": case.ctx.ckpt}), [Arg("path", "read_path")]),
    Entry("Model.save", lambda case: (case.ctx.cqr.save, {"path": case.path("m.ckpt")}), [Arg("path", "write_path")]),
    Entry("Model.act", lambda case: (model_call(case, "act"), {"obs": np.zeros((AGENTS, OBS_DIM)), "rule": "mean"}), [
        obs_arg(), Arg("rule", "choice", extra=RULE_EXTRA),
    ]),
    Entry("Model.q_values", lambda case: (model_call(case, "q_values"), {"obs": np.zeros((AGENTS, OBS_DIM)),
                                                                         "rule": "cvar:0.5"}), [
        obs_arg(), Arg("rule", "choice", extra=RULE_EXTRA),
    ]),
    Entry("Model.quantiles", lambda case: (model_call(case, "quantiles"), {"obs": np.zeros((AGENTS, OBS_DIM))}), [obs_arg()]),
    Entry("Summary", lambda case: (mcqr_learn.Summary, {}), no_constructor=True),
    Entry("Summary.basis", lambda case: (case.ctx.summary.basis, {})),
    Entry("Summary.format", lambda case: (case.ctx.summary.format, {"digits": 3}), [
        Arg("digits", "nonneg", extra={"digits_65536": const(65536), "usize_max": const(2**64 - 1)}),
    ]),
    Entry("cvar", lambda case: (mcqr_learn.cvar, {"returns": [1.0, -2.0, 3.0], "cvar_level": 0.5}), [
        Arg("returns", "array", values=dict(wrong_shape=const([[1.0, 2.0]]), wrong_dtype=const(["a", "b"]),
                                            nan_entries=const([NAN, 1.0]), empty=const([])),
            extra={"inf_entries": const([INF, 1.0])}),
        Arg("cvar_level", "real"), Arg("beta", "real"),  # beta: the old name, refused beside cvar_level
    ]),
    Entry("summarize", lambda case: (mcqr_learn.summarize, {
        "rows": case.ctx.rows, "algo": "a", "metric": "mean_return", "epoch": 0, "acting": "mean",
        "interval": "banerjee"}), [
        Arg("rows", "rows", ok={"nan_entries"}), Arg("algo", "choice"), Arg("metric", "choice"),
        Arg("epoch", "nonneg"), Arg("acting", "choice"), Arg("interval", "choice"),
    ]),
    Entry("compare", lambda case: (mcqr_learn.compare, {
        "rows": case.ctx.rows, "a": "a", "b": "b", "metric": "mean_return", "epoch": 0, "acting": None,
        "interval": "banerjee"}), [
        Arg("rows", "rows", ok={"nan_entries"}), Arg("a", "choice"), Arg("b", "choice"), Arg("metric", "choice"),
        Arg("epoch", "nonneg"), Arg("acting", "choice"), Arg("interval", "choice"),
    ]),
    Entry("evaluate", lambda case: (mcqr_learn.evaluate, {
        "policy": case.ctx.cqr, "env_fn": env_fn, "tasks": TASKS[:1], "episodes": 2, "seed": 0, "rule": "mean",
        "cvar_level": 0.5, "reward": "mean", "max_steps": 10, "batch": 2}), [
        Arg("policy", "callable", raises=Boom), Arg("env_fn", "callable", raises=Boom),
        Arg("tasks", "sequence", skip={"bad_item": "tasks are opaque values handed to env_fn"}),
        count("episodes"),
        # The seeds go to the user's env (seed + k): any integer ≥ 0 is one.
        seed(ok={"seed_2_64", "seed_huge"}), Arg("rule", "choice", extra=RULE_EXTRA),
        Arg("cvar_level", "real"), Arg("cvar_beta", "real"), Arg("reward", "choice"), count("max_steps", ok={"pow2_64"}),
        count("batch", ok={"pow2_64"}),
    ]),
    Entry("grid", lambda case: (mcqr_learn.grid, {
        "algorithms": {"a": lambda ti, task, s: case.ctx.cqr}, "env_fn": env_fn, "tasks": TASKS[:1], "seeds": [0],
        "episodes": 1, "rule": "mean", "cvar_level": 0.5, "epoch": 0, "eval_seed": lambda s: s, "reward": "mean",
        "max_steps": 10, "out": case.path("rows.csv"), "progress": noop}), [
        Arg("algorithms", "mapping"), Arg("env_fn", "callable", raises=Boom),
        Arg("tasks", "sequence", skip={"bad_item": "tasks are opaque values handed to env_fn"}),
        Arg("seeds", "sequence", ok={"bad_item"}, extra={"neg_seed": const([-1]), "nan_seed": const([NAN])}),
        count("episodes"), Arg("rule", "choice", extra=RULE_EXTRA), Arg("cvar_level", "real"), Arg("cvar_beta", "real"),
        Arg("epoch", "nonneg"), Arg("eval_seed", "callable", raises=Boom, aliases={"seed"}), Arg("reward", "choice"),
        count("max_steps", ok={"pow2_64"}), Arg("out", "write_path"),
        Arg("progress", "callable", raises=Boom, ok={"bad_return"}),
    ]),
    Entry("write_rows", lambda case: (mcqr_learn.write_rows, {"rows": case.ctx.rows, "path": case.path("rows.csv")}), [
        Arg("rows", "sequence", ok={"empty_seq"}), Arg("path", "write_path"),
    ]),
    Entry("read_rows", lambda case: (mcqr_learn.read_rows, {"path": case.ctx.rows_csv}), [
        # An empty file is a CSV without rows: [].
        Arg("path", "read_path", ok={"empty_file"}, values={
            "empty_file": _rows_file(_empty_file), "garbage": _rows_file(_garbage), "truncated": _rows_file(_truncated)}),
    ]),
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
def ctx(tmp_path_factory: pytest.TempPathFactory) -> Ctx:
    return Ctx(tmp_path_factory.mktemp("hostile-shared"))


@pytest.fixture
def case(ctx: Ctx, tmp_path: Path) -> Iterator[Case]:
    c = Case(ctx, tmp_path)
    yield c
    c.cleanup()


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
