"""Each bad input raises the right exception, naming the argument (design §7)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable, Dict, List

import numpy as np
import pytest

import mcqr_learn
from conftest import AGENTS, OBS_DIM, arrays, task

SMALL = dict(batch_size=32, hidden=[8], progress=False)


def test_the_hierarchy() -> None:
    for e in [mcqr_learn.ConfigError, mcqr_learn.DataError, mcqr_learn.CheckpointError,
              mcqr_learn.ShapeError, mcqr_learn.DivergedError, mcqr_learn.RunError]:
        assert issubclass(e, mcqr_learn.McqrLearnError)
    assert issubclass(mcqr_learn.McqrLearnError, ValueError)


#: (keyword arguments of fit, the field the error names, text in the message).
FIT_CONFIG = [
    (dict(algo="m-ctde-cqr"), "algo", "i-dqn, ctde-dqn"),
    (dict(algo="ppo"), "algo", "ppo"),
    (dict(epochs=0), "epochs", "1..="),
    (dict(epochs=-3), "epochs", "1..="),
    (dict(epochs=2.5), "epochs", "integer"),
    (dict(lr=-1.0), "lr", "lr"),
    (dict(lr="fast"), "lr", "number"),
    (dict(batch_size=0), "batch_size", "1..="),
    (dict(batch_size=10_000), "batch_size", "smallest support or query split"),
    (dict(seed=-1), "seed", "0..="),
    (dict(hidden=[]), "hidden", "1 to 16"),
    (dict(hidden=[0]), "hidden", "1..=65536"),
    (dict(hidden=[8, -2]), "hidden", "1..=65536"),
    (dict(convention="mine"), "convention", "paper, dabney, authors"),
    (dict(algo="i-cql", td_loss="l1"), "td_loss", "squared, huber"),
    (dict(cql_weight=-1.0), "cql_weight", "cql_weight"),
    (dict(algo="i-dqn", cql_weight=0.5), "cql_weight", "no effect"),
    # `alpha`, its old name, is named as given
    (dict(alpha=-1.0), "alpha", "alpha"),
    (dict(algo="i-dqn", alpha=0.5), "alpha", "no effect"),
    (dict(alpha=0.5, cql_weight=0.5), "alpha", "old name of cql_weight"),
    (dict(algo="ctde-cqr", td_loss="huber"), "td_loss", "no effect"),
]


@pytest.mark.parametrize("kwargs,field,text", FIT_CONFIG)
def test_fit_settings(tasks: List[Dict[str, Any]], kwargs: Dict[str, Any], field: str,
                      text: str) -> None:
    args = {**SMALL, **kwargs}
    algo = args.pop("algo", "i-cqr")
    epochs = args.pop("epochs", 1)
    with pytest.raises(mcqr_learn.ConfigError, match=text) as e:
        mcqr_learn.fit(tasks, algo, epochs, **args)
    assert e.value.field == field


#: (keyword arguments of meta_fit, the field, text in the message).
META_CONFIG = [
    (dict(algo="ctde-cqr"), "algo", "m-i-cql"),
    (dict(mode="third-order"), "mode", "first-order, fd-hvp"),
    (dict(budget="all"), "budget", "whole-set, minibatch, per-query-minibatch"),
    (dict(outer_loss="theta"), "outer_loss", "adapted"),
    (dict(tasks_per_epoch=0), "tasks_per_epoch", "tasks_per_epoch"),
    (dict(tasks_per_epoch=4), "tasks_per_epoch", "tasks_per_epoch"),
    (dict(inner_steps=0), "inner_steps", "inner_steps"),
    (dict(inner_lr=-1e-3), "inner_lr", "inner_lr"),
    (dict(meta_lr=0.0), "meta_lr", "meta_lr"),
    (dict(fd_eps=0.0, mode="fd-hvp"), "fd_eps", "fd_eps"),
    (dict(fd_eps=1e-3, mode="first-order"), "fd_eps", "no effect"),
    (dict(algo="m-i-cqr", td_loss="huber"), "td_loss", "no effect"),
]


@pytest.mark.parametrize("kwargs,field,text", META_CONFIG)
def test_meta_fit_settings(tasks: List[Dict[str, Any]], kwargs: Dict[str, Any], field: str,
                           text: str) -> None:
    args = {**SMALL, "tasks_per_epoch": 2, **kwargs}
    algo = args.pop("algo", "m-i-cql")
    with pytest.raises(mcqr_learn.ConfigError, match=text) as e:
        mcqr_learn.meta_fit(tasks, algo, 1, **args)
    assert e.value.field == field


def with_split(change: Callable[[Dict[str, Any]], None]) -> Dict[str, Any]:
    t = task(0)
    change(t["support"])
    return t


#: (data, the field, text in the message).
BAD_DATA: List[Any] = [
    ([], "data", "empty list"),
    ("/nonexistent/file.mcap", "data", "file.mcap"),
    (42, "data", "int"),
    (with_split(lambda s: s.update(obs=np.zeros((0, AGENTS, OBS_DIM)))), "obs", "0 rows"),
    (with_split(lambda s: s.update(obs=np.zeros((96, OBS_DIM)))), "obs", "shape"),
    (with_split(lambda s: s.pop("reward")), "reward", "no 'reward'"),
    (with_split(lambda s: s.update(actions=-np.ones((96, AGENTS), int))), "actions", "0..num_actions"),
    (with_split(lambda s: s.update(actions=np.full((96, AGENTS), 9))), "data", "out of range"),
    (with_split(lambda s: s.update(actions=np.zeros((96, AGENTS)) + 0.5)), "actions", "dtype"),
    (with_split(lambda s: s.update(done=np.full(96, 2))), "done", "0 or 1"),
    (with_split(lambda s: s["reward"].__setitem__(3, np.nan)), "data", "finite"),
    ([task(0), {**task(1), "support": arrays(96, 1) | {"obs": np.zeros((96, 3, OBS_DIM), np.float32), "next_obs": np.zeros((96, 3, OBS_DIM), np.float32), "actions": np.zeros((96, 3), int)}}], "data", "one shape"),
]


@pytest.mark.parametrize("data,field,text", BAD_DATA)
def test_bad_data(data: Any, field: str, text: str) -> None:
    with pytest.raises(mcqr_learn.DataError, match=text) as e:
        mcqr_learn.fit(data, "i-dqn", 1, **{**SMALL, "batch_size": 8})
    assert e.value.field == field


def test_arrays_need_the_number_of_actions() -> None:
    with pytest.raises(mcqr_learn.ConfigError, match="num_actions") as e:
        mcqr_learn.fit(arrays(64, 0), "i-dqn", 1, **SMALL)
    assert e.value.field == "num_actions"
    m = mcqr_learn.fit(arrays(64, 0), "i-dqn", 1, num_actions=4, **SMALL)
    assert m.num_actions == 4


@pytest.fixture
def model(tasks: List[Dict[str, Any]]) -> mcqr_learn.Model:
    return mcqr_learn.fit(tasks, "i-cqr", 1, **SMALL)


@pytest.mark.parametrize(
    "rule,text",
    [("median", "mean, cvar"), ("cvar:0", r"\(0, 1\]"), ("cvar:1.5", r"\(0, 1\]"),
     ("cvar:abc", r"\(0, 1\]"), ("cvar:", r"\(0, 1\]"), ("", "mean, cvar")],
)
def test_rule_parse_errors(model: mcqr_learn.Model, rule: str, text: str) -> None:
    obs = np.zeros((AGENTS, OBS_DIM))
    for call in [model.act, model.q_values]:
        with pytest.raises(mcqr_learn.ConfigError, match=text) as e:
            call(obs, rule=rule)
        assert e.value.field == "rule"


@pytest.mark.parametrize(
    "obs", [np.zeros((OBS_DIM,)), np.zeros((AGENTS + 1, OBS_DIM)), np.zeros((3, AGENTS, OBS_DIM + 1)),
            np.zeros((1, 1, AGENTS, OBS_DIM)), np.array([["a"] * OBS_DIM] * AGENTS),
            np.full((AGENTS, OBS_DIM), np.inf)],
)
def test_bad_observations(model: mcqr_learn.Model, obs: Any) -> None:
    for call in [model.act, model.q_values, model.quantiles]:
        with pytest.raises(mcqr_learn.ShapeError) as e:
            call(obs)
        assert e.value.field == "obs"


def test_checkpoint_errors(model: mcqr_learn.Model, tmp_path: Path) -> None:
    with pytest.raises(mcqr_learn.CheckpointError, match="missing.ckpt") as e:
        mcqr_learn.Model.load(tmp_path / "missing.ckpt")
    assert e.value.field == "path"
    (tmp_path / "foreign.ckpt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(mcqr_learn.CheckpointError, match="MCQRCKPT"):
        mcqr_learn.Model.load(tmp_path / "foreign.ckpt")
    model.save(tmp_path / "m.ckpt")
    raw = bytearray((tmp_path / "m.ckpt").read_bytes())
    raw[-1] ^= 0xFF
    (tmp_path / "bad.ckpt").write_bytes(bytes(raw))
    with pytest.raises(mcqr_learn.CheckpointError, match="checksum"):
        mcqr_learn.Model.load(tmp_path / "bad.ckpt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(mcqr_learn.CheckpointError, match="no \\*.ckpt") as e:
        mcqr_learn.Model.load(tmp_path / "empty")
    # The run directory is named as this call's argument, not as a command line's flag.
    assert str(e.value).startswith("path "), str(e.value)
    assert "--init" not in str(e.value)


def test_finetune_refuses_data_of_another_shape(model: mcqr_learn.Model) -> None:
    other = {k: v for k, v in arrays(64, 0).items()}
    other["obs"] = np.zeros((64, AGENTS, OBS_DIM + 2), np.float32)
    other["next_obs"] = other["obs"]
    with pytest.raises(mcqr_learn.CheckpointError, match=f"obs_dim {OBS_DIM + 2}.*obs_dim {OBS_DIM}") as e:
        mcqr_learn.finetune(model, other, 1, batch_size=8, progress=False)
    assert e.value.field == "data"


@pytest.mark.parametrize(
    "kwargs,field",
    [(dict(optimiser="sgd"), "optimiser"), (dict(target="fresh"), "target"),
     (dict(rows="query"), "rows"), (dict(epochs=-1), "epochs"), (dict(batch_size=1000), "batch_size")],
)
def test_finetune_settings(model: mcqr_learn.Model, kwargs: Dict[str, Any], field: str) -> None:
    args = {"batch_size": 8, "progress": False, **kwargs}
    epochs = args.pop("epochs", 1)
    with pytest.raises(mcqr_learn.ConfigError) as e:
        mcqr_learn.finetune(model, arrays(64, 0), epochs, **args)
    assert e.value.field == field


def test_a_run_directory_is_not_overwritten(tasks: List[Dict[str, Any]], tmp_path: Path) -> None:
    mcqr_learn.fit(tasks, "i-dqn", 1, out=tmp_path / "run", **SMALL)
    with pytest.raises(mcqr_learn.RunError) as e:
        mcqr_learn.fit(tasks, "i-dqn", 1, out=tmp_path / "run", **SMALL)
    assert e.value.field == "out"


def test_divergence_names_the_learning_rate(tasks: List[Dict[str, Any]]) -> None:
    huge = [task(0)]
    huge[0]["support"]["reward"] = np.full(96, 3e38, np.float32)
    with pytest.raises(mcqr_learn.DivergedError, match="lr") as e:
        mcqr_learn.fit(huge, "i-dqn", 3, lr=1e3, **{**SMALL, "batch_size": 16})
    assert e.value.field == "lr"


#: A child process's code: each computing call under the kernel `MCQR_KERNEL` names.
KERNEL_CHILD = """
import sys
import mcqr_learn
from conftest import task
calls = {
    "fit": lambda: mcqr_learn.fit([task(0)], "i-cqr", 1, hidden=[8], batch_size=16),
    "meta_fit": lambda: mcqr_learn.meta_fit([task(0), task(1)], "m-i-cqr", 1, hidden=[8],
                                            batch_size=16, inner_steps=1),
}
for name, call in calls.items():
    try:
        call()
    except mcqr_learn.ConfigError as e:
        print(name, e.field, str(e))
    else:
        print(name, "accepted")
"""


@pytest.mark.parametrize("value,text", [("fastest", "no such kernel"),
                                        ("neon", "cannot run")])
def test_an_unknown_or_unavailable_kernel_is_refused_naming_the_variable(value: str,
                                                                          text: str) -> None:
    # The kernel is resolved once per process, so each value gets a fresh interpreter.
    if value == "neon" and platform.machine() not in ("x86_64", "AMD64"):
        pytest.skip("neon runs on this CPU")
    env = {**os.environ, "MCQR_KERNEL": value}
    run = subprocess.run([sys.executable, "-c", KERNEL_CHILD], env=env, text=True,
                         capture_output=True, cwd=Path(__file__).parent, timeout=120)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert [line.split()[:2] for line in lines] == [["fit", "MCQR_KERNEL"],
                                                    ["meta_fit", "MCQR_KERNEL"]], run.stdout
    assert all(text in line and "allowed here: auto, " in line for line in lines), run.stdout
