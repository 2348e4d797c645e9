"""No pyo3 PanicException reaches a user; bad buffers, threads, actions
and arguments get McqrError subclasses naming what is wrong."""

from __future__ import annotations

import threading
import time
from typing import List

import numpy as np
import pytest

import mcqr_env
from mcqr_env import BatchEnv, EnvConfig


@pytest.mark.parametrize("name", ["obs", "rewards", "final_obs", "served"])
def test_resized_output_buffer_is_a_shape_error(name: str) -> None:
    b = BatchEnv(4, seed=0)
    arr = getattr(b, name)
    arr.resize((1,), refcheck=False)
    with pytest.raises(mcqr_env.ShapeError) as e:
        b.step(np.zeros((4, 2), dtype=np.int64))
    assert e.value.field == name and name in str(e.value) and isinstance(e.value, ValueError)
    with pytest.raises(mcqr_env.ShapeError):
        b.reset()


@pytest.mark.parametrize("name, dtype", [("obs", np.int32), ("rewards", np.int64), ("served", np.float32)])
def test_output_buffer_with_another_dtype_is_a_shape_error(name: str, dtype: type) -> None:
    b = BatchEnv(4, seed=0)
    getattr(b, name).dtype = dtype
    with pytest.raises(mcqr_env.ShapeError) as e:
        b.step(np.zeros((4, 2), dtype=np.int64))
    assert e.value.field == name and "dtype" in str(e.value)


def test_one_env_used_from_two_threads_is_a_clear_error() -> None:
    b = BatchEnv(20_000, seed=0)
    actions = np.zeros((20_000, 2), dtype=np.int64)
    errors: List[BaseException] = []
    stop = time.monotonic() + 20

    def worker() -> None:
        while time.monotonic() < stop and not errors:
            try:
                b.step(actions)
            except BaseException as e:  # noqa: BLE001 - recorded for the assertion
                errors.append(e)

    threads = [threading.Thread(target=worker) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors, "the two threads never overlapped"
    e = errors[0]
    assert isinstance(e, mcqr_env.ConcurrencyError), repr(e)
    assert "not shared across threads" in str(e)
    # The env still works from one thread afterwards.
    b.step(actions)


def test_huge_action_names_the_action_and_its_range() -> None:
    env = mcqr_env.UavEnv(seed=0)
    with pytest.raises(mcqr_env.ActionError) as e:
        env.step([2**63, 0])
    msg = str(e.value)
    assert str(2**63) in msg and "uav 0" in msg and "0..55" in msg
    b = BatchEnv(2, seed=0)
    with pytest.raises(mcqr_env.ActionError) as e:
        b.step(np.array([[2**64 - 1, 0], [0, 0]], dtype=np.uint64))
    assert str(2**64 - 1) in str(e.value) and "env 0, uav 0" in str(e.value) and "0..55" in str(e.value)
    # numpy turns this nested list into floats: an ActionError about the dtype.
    with pytest.raises(mcqr_env.ActionError):
        b.step([[2**63, 0], [0, 0]])


@pytest.mark.parametrize("field, value, allowed", [
    ("uavs", -1, "1..=1000"), ("grid", -5, "1..=10000"), ("devices", 2**40, "1..=10000"),
])
def test_negative_config_ints_name_the_field_and_its_real_range(field: str, value: int, allowed: str) -> None:
    with pytest.raises(mcqr_env.ConfigError) as e:
        EnvConfig(**{field: value})
    assert e.value.field == field and allowed in str(e.value) and str(value) in str(e.value)


def test_states_out_of_another_dtype_names_the_expected_dtype() -> None:
    b = BatchEnv(3, seed=0)
    with pytest.raises(mcqr_env.ShapeError) as e:
        b.states(out=np.zeros((3, b.state_dim), dtype=np.float64))
    assert e.value.field == "out" and "float32" in str(e.value) and "float64" in str(e.value)
    with pytest.raises(mcqr_env.ShapeError) as e:
        b.states(out=np.zeros((b.state_dim, 3), dtype=np.float32).T)
    assert "contiguous" in str(e.value)
    with pytest.raises(mcqr_env.ShapeError):
        b.states(out=[[0.0]])  # type: ignore[arg-type]
    out = np.zeros((3, b.state_dim), dtype=np.float32)
    assert b.states(out=out) is out


def test_collect_dataset_support_zero_names_support(tmp_path) -> None:  # type: ignore[no-untyped-def]
    task = mcqr_env.sample_tasks(1)[0]
    for field in ["support", "query"]:
        with pytest.raises(mcqr_env.ConfigError) as e:
            mcqr_env.collect_dataset(tmp_path / "x.mcap", task, **{field: 0})
        assert e.value.field == field and field in str(e.value)
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("kind", ["UavEnv", "BatchEnv"])
def test_a_call_into_a_busy_env_is_a_concurrency_error(kind: str) -> None:
    # Deterministic form of two threads meeting inside one env: the actions object calls
    # back into the env while the env is converting it (the env's lock is held).
    env = mcqr_env.UavEnv(seed=0) if kind == "UavEnv" else BatchEnv(1, seed=0)
    seen: List[BaseException] = []

    class Sneaky:
        def __array__(self, dtype=None, copy=None):  # type: ignore[no-untyped-def]
            try:
                env.t
            except BaseException as e:  # noqa: BLE001 - recorded for the assertion
                seen.append(e)
            return np.zeros((2,) if kind == "UavEnv" else (1, 2), dtype=np.int64)

    env.step(Sneaky())  # type: ignore[arg-type]
    assert len(seen) == 1 and isinstance(seen[0], mcqr_env.ConcurrencyError), seen
    assert "not shared across threads" in str(seen[0])
    assert int(np.max(env.t)) == 1  # the step itself went through
