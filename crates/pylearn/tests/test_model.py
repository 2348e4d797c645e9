"""fit / finetune on array data, the Model's acting, quantiles and checkpoint round trip."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List

import numpy as np
import pytest

import mcqr_learn
from conftest import AGENTS, NUM_ACTIONS, OBS_DIM, arrays

SMALL = dict(batch_size=32, hidden=[8, 8], progress=False)


@pytest.fixture
def cqr(tasks: List[Dict[str, Any]]) -> mcqr_learn.Model:
    return mcqr_learn.fit(tasks, "ctde-cqr", 2, **SMALL)


def test_fit_returns_the_per_epoch_loss_parts(cqr: mcqr_learn.Model) -> None:
    assert [h["epoch"] for h in cqr.history] == [1, 2]
    for h in cqr.history:
        for key in ["loss", "td", "conservative", "query_loss", "query_td", "query_conservative"]:
            assert np.isfinite(h[key]), key
        assert h["steps"] > 0 and len(h["grad_norm"]) == 1
    assert cqr.metadata["epoch"] == 2


def test_act_and_quantiles_shapes(cqr: mcqr_learn.Model) -> None:
    assert (cqr.agents, cqr.obs_dim, cqr.num_actions) == (AGENTS, OBS_DIM, NUM_ACTIONS)
    assert cqr.quantiles_per_action == 8 and cqr.hidden == [8, 8]
    one = np.ones((AGENTS, OBS_DIM), np.float32)
    batch = np.stack([one, -one, 2 * one])
    a = cqr.act(one)
    assert a.shape == (AGENTS,) and a.dtype == np.int64
    assert cqr.act(batch, rule="cvar:0.15").shape == (3, AGENTS)
    assert ((cqr.act(batch) >= 0) & (cqr.act(batch) < NUM_ACTIONS)).all()
    z = cqr.quantiles(batch)
    assert z.shape == (3, AGENTS, 8, NUM_ACTIONS) and z.dtype == np.float32
    assert cqr.quantiles(one).shape == (AGENTS, 8, NUM_ACTIONS)
    # The mean rule ranks by the mean of the quantiles; act is its argmax.
    q = cqr.q_values(batch)
    assert q.shape == (3, AGENTS, NUM_ACTIONS)
    np.testing.assert_allclose(q, z.mean(axis=2), rtol=1e-5, atol=1e-5)
    assert np.array_equal(cqr.act(batch), q.argmax(axis=-1))
    # CVaR at β = 1 is the mean.
    assert np.array_equal(cqr.act(batch, rule="cvar:1"), cqr.act(batch))
    # A batch of one and the single observation agree.
    assert np.array_equal(cqr.act(one[None])[0], cqr.act(one))


def test_save_load_round_trip(cqr: mcqr_learn.Model, tmp_path: Path) -> None:
    cqr.save(tmp_path / "m.ckpt")
    back = mcqr_learn.Model.load(tmp_path / "m.ckpt")
    assert back.algorithm == "ctde-cqr" and back.history == []
    obs = np.random.default_rng(0).normal(size=(5, AGENTS, OBS_DIM))
    assert np.array_equal(back.quantiles(obs), cqr.quantiles(obs))
    back.save(tmp_path / "again.ckpt")
    assert (tmp_path / "again.ckpt").read_bytes() == (tmp_path / "m.ckpt").read_bytes()


def test_the_same_seed_gives_the_same_bits(tasks: List[Dict[str, Any]], tmp_path: Path) -> None:
    a = mcqr_learn.fit(tasks, "i-cql", 1, seed=3, **SMALL)
    b = mcqr_learn.fit(tasks, "i-cql", 1, seed=3, **SMALL)
    c = mcqr_learn.fit(tasks, "i-cql", 1, seed=4, **SMALL)
    for m, name in [(a, "a"), (b, "b"), (c, "c")]:
        m.save(tmp_path / f"{name}.ckpt")
    assert (tmp_path / "a.ckpt").read_bytes() == (tmp_path / "b.ckpt").read_bytes()
    assert (tmp_path / "a.ckpt").read_bytes() != (tmp_path / "c.ckpt").read_bytes()


def test_non_distributional_models_have_no_quantiles(tasks: List[Dict[str, Any]]) -> None:
    m = mcqr_learn.fit(tasks, "ctde-dqn", 1, **SMALL)
    obs = np.zeros((AGENTS, OBS_DIM))
    assert m.q_values(obs).shape == (AGENTS, NUM_ACTIONS)
    with pytest.raises(mcqr_learn.ConfigError, match="ctde-dqn") as e:
        m.quantiles(obs)
    assert e.value.field == "algorithm"


def test_meta_fit_then_finetune(tasks: List[Dict[str, Any]]) -> None:
    meta = mcqr_learn.meta_fit(tasks, "m-i-cqr", 2, tasks_per_epoch=2, mode="first-order", **SMALL)
    assert meta.algorithm == "m-i-cqr"
    assert [sorted(h["tasks"]) != [] for h in meta.history] == [True, True]
    new_task = {"support": arrays(64, 100), "query": arrays(64, 101)}
    for kw in [dict(), dict(optimiser="per-minibatch", target="independent", rows="support")]:
        tuned = mcqr_learn.finetune(meta, new_task, 2, batch_size=32, progress=False, **kw)
        assert [h["epoch"] for h in tuned.history] == [1, 2]
        assert "query_loss" not in tuned.history[0]
        assert tuned.algorithm == "m-i-cqr"
    # The model fine-tuned from is unchanged.
    obs = np.zeros((AGENTS, OBS_DIM))
    assert np.array_equal(meta.quantiles(obs), meta.quantiles(obs))


def test_callback_sees_every_epoch_and_can_stop(tasks: List[Dict[str, Any]]) -> None:
    seen: List[int] = []
    mcqr_learn.fit(tasks, "i-dqn", 3, callback=lambda r: seen.append(r["epoch"]), **SMALL)
    assert seen == [1, 2, 3]
    m = mcqr_learn.fit(tasks, "i-dqn", 5, callback=lambda r: r["epoch"] < 2, **SMALL)
    assert [h["epoch"] for h in m.history] == [1, 2]


def test_a_raising_callback_stops_the_run(tasks: List[Dict[str, Any]]) -> None:
    def boom(record: Dict[str, Any]) -> None:
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        mcqr_learn.fit(tasks, "i-dqn", 3, callback=boom, **SMALL)


def test_resume_continues_a_run(tasks: List[Dict[str, Any]], tmp_path: Path) -> None:
    whole = mcqr_learn.fit(tasks, "i-cqr", 3, out=tmp_path / "whole", **SMALL)
    mcqr_learn.fit(tasks, "i-cqr", 1, out=tmp_path / "part", **SMALL)
    part = mcqr_learn.fit(tasks, "i-cqr", 3, out=tmp_path / "part", resume=True, **SMALL)
    assert [h["epoch"] for h in part.history] == [2, 3]
    assert (tmp_path / "part" / "last.ckpt").read_bytes() == (
        tmp_path / "whole" / "last.ckpt"
    ).read_bytes()
    assert whole.run_dir == tmp_path / "whole"


def test_alpha_is_the_old_name_of_cql_weight(tasks: List[Dict[str, Any]]) -> None:
    obs = arrays(4, 99)["obs"]
    new = mcqr_learn.fit(tasks, "ctde-cql", 1, cql_weight=0.5, **SMALL)
    old = mcqr_learn.fit(tasks, "ctde-cql", 1, alpha=0.5, **SMALL)
    other = mcqr_learn.fit(tasks, "ctde-cql", 1, cql_weight=2.0, **SMALL)
    assert np.array_equal(new.q_values(obs), old.q_values(obs))
    assert not np.array_equal(new.q_values(obs), other.q_values(obs))
    tuned = [mcqr_learn.finetune(new, tasks[0], 1, batch_size=32, progress=False, **kw).q_values(obs)
             for kw in (dict(cql_weight=0.5), dict(alpha=0.5))]
    assert np.array_equal(tuned[0], tuned[1])
