"""Evaluation on a user's ParallelEnv and the crossed statistics: CVaR as design §2 defines
it, returns summed as the recorder stores rewards, a Model batched over episodes acting as
it does one episode at a time, the rows file, and `compare`/`summarize` giving what
`mcqr-cli report` gives on its own rows (the committed report's claims.json)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Dict, List

import numpy as np
import pytest

import mcqr_learn

from conftest import task as synthetic_task

REPO = Path(__file__).resolve().parents[3]
REPORT = REPO / "docs" / "results" / "ablation-authors" / "default"


class ToyEnv:
    """A two-agent ParallelEnv: observation (5,) per agent (the step and the agent's last
    action), Discrete(4) actions, reward per agent = its action + the task's offset; the
    episode ends after 3 + (reset seed mod 3) steps."""

    metadata = {"name": "toy"}

    def __init__(self, offset: float = 0.0) -> None:
        self.possible_agents = ["a_0", "a_1"]
        self.agents: List[str] = []
        self.offset = offset
        self.t = 0
        self.length = 3

    def _obs(self, last: Dict[str, int]) -> Dict[str, np.ndarray]:
        return {a: np.array([self.t, last.get(a, 0), self.offset, 0, 1], np.float32) for a in self.agents}

    def reset(self, seed: Any = None, options: Any = None) -> Any:
        self.agents = self.possible_agents[:]
        self.t = 0
        self.length = 3 + (seed or 0) % 3
        return self._obs({}), {a: {} for a in self.agents}

    def step(self, actions: Dict[str, int]) -> Any:
        self.t += 1
        rew = {a: float(actions[a]) + self.offset for a in self.agents}
        done = self.t >= self.length
        obs = self._obs(actions)
        term = {a: done for a in self.agents}
        trunc = {a: False for a in self.agents}
        if done:
            self.agents = []
        return obs, rew, term, trunc, {a: {} for a in obs}


def env_fn(task: Dict[str, Any]) -> ToyEnv:
    return ToyEnv(task["offset"])


TASKS = [{"offset": 0.0}, {"offset": -1.0}, {"offset": 0.5}]


def spec_cvar(returns: List[float], beta: float) -> float:
    """design §2: the mean of the worst ⌈β·n⌉ of n returns."""
    k = max(1, math.ceil(beta * len(returns) - 1e-9))
    return float(np.mean(sorted(returns)[:k]))


@pytest.fixture(scope="module")
def model() -> mcqr_learn.Model:
    rng = np.random.default_rng(0)

    def split(n: int) -> Dict[str, Any]:
        return {
            "obs": rng.normal(size=(n, 2, 5)).astype(np.float32),
            "actions": rng.integers(0, 4, size=(n, 2)),
            "reward": rng.normal(size=n).astype(np.float32),
            "next_obs": rng.normal(size=(n, 2, 5)).astype(np.float32),
            "done": rng.random(n) < 0.1,
        }

    return mcqr_learn.fit({"support": split(64), "query": split(32), "num_actions": 4}, "ctde-cqr", 1,
                          batch_size=16, hidden=[16], progress=False)


# --- CVaR -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "returns, beta",
    [([1, 2, 3, 4, 5, 6, 7], 0.15), (list(range(100)), 0.15), ([3.0], 0.15), ([5, -1, 2], 1.0), ([2, 1], 0.5),
     (list(range(20)), 0.15)],
)
def test_cvar_is_the_mean_of_the_worst_share(returns: List[float], beta: float) -> None:
    assert mcqr_learn.cvar([float(r) for r in returns], beta) == pytest.approx(spec_cvar(returns, beta), abs=0)


@pytest.mark.parametrize("returns, level, field", [([], 0.15, "returns"), ([1.0], 0.0, "cvar_level"),
                                                   ([1.0], 1.5, "cvar_level"), ([1.0, math.nan], 0.15, "returns")])
def test_cvar_refuses_bad_input(returns: List[float], level: float, field: str) -> None:
    with pytest.raises(mcqr_learn.ConfigError) as e:
        mcqr_learn.cvar(returns, level)
    assert e.value.field == field


def test_old_names_of_the_cvar_level_are_read_and_named() -> None:
    returns = [float(r) for r in range(20)]
    assert mcqr_learn.cvar(returns, beta=0.3) == mcqr_learn.cvar(returns, cvar_level=0.3)
    for kwargs, field in [(dict(beta=0.0), "beta"), (dict(beta=0.3, cvar_level=0.3), "beta")]:
        with pytest.raises(mcqr_learn.ConfigError) as e:
            mcqr_learn.cvar(returns, **kwargs)
        assert e.value.field == field
    old = mcqr_learn.evaluate(constant(1), env_fn, TASKS[:1], episodes=2, cvar_beta=0.5)
    new = mcqr_learn.evaluate(constant(1), env_fn, TASKS[:1], episodes=2, cvar_level=0.5)
    assert old[0]["cvar"] == new[0]["cvar"] and old[0]["cvar_level"] == 0.5
    with pytest.raises(mcqr_learn.ConfigError) as e:
        mcqr_learn.evaluate(constant(1), env_fn, TASKS[:1], episodes=2, cvar_beta=0.5, cvar_level=0.15)
    assert e.value.field == "cvar_beta"


# --- evaluate -------------------------------------------------------------------------------


def constant(action: int) -> Any:
    return lambda obs: {a: action for a in obs}


def test_a_callable_scores_the_summed_mean_reward() -> None:
    scores = mcqr_learn.evaluate(constant(2), env_fn, TASKS, episodes=6, seed=1)
    assert [s["task_index"] for s in scores] == [0, 1, 2]
    for s, t in zip(scores, TASKS):
        lengths = [3 + (1 + k) % 3 for k in range(6)]  # episode k is reset with seed 1 + k
        want = [(2 + t["offset"]) * n for n in lengths]
        assert s["returns"].tolist() == pytest.approx(want)
        assert s["mean_return"] == pytest.approx(np.mean(want))
        assert s["cvar"] == pytest.approx(spec_cvar(want, 0.15))
        assert s["task"] is t and s["episodes"] == 6 and s["cvar_level"] == 0.15
    summed = mcqr_learn.evaluate(constant(2), env_fn, TASKS[:1], episodes=6, seed=1, reward="sum")
    assert summed[0]["mean_return"] == pytest.approx(2 * scores[0]["mean_return"])


def test_a_model_batched_acts_as_one_episode_at_a_time(model: mcqr_learn.Model) -> None:
    def by_hand(task: Dict[str, Any], seed: int, rule: str) -> float:
        env = env_fn(task)
        obs, _ = env.reset(seed=seed)
        total = 0.0
        while True:
            a = model.act(np.stack([obs[x] for x in env.possible_agents]), rule=rule)
            obs, rew, term, _, _ = env.step({x: int(a[k]) for k, x in enumerate(env.possible_agents)})
            total += float(np.mean([rew[x] for x in env.possible_agents]))
            if all(term.values()):
                return total

    for rule in ("mean", "cvar:0.25"):
        batched = mcqr_learn.evaluate(model, env_fn, TASKS, episodes=7, seed=3, rule=rule, batch=4)
        one = mcqr_learn.evaluate(model, env_fn, TASKS, episodes=7, seed=3, rule=rule, batch=1)
        for b, o, t in zip(batched, one, TASKS):
            assert b["returns"].tolist() == o["returns"].tolist()
            assert b["returns"].tolist() == pytest.approx([by_hand(t, 3 + k, rule) for k in range(7)])


def test_one_policy_per_task(model: mcqr_learn.Model) -> None:
    scores = mcqr_learn.evaluate([constant(0), model, constant(3)], env_fn, TASKS, episodes=2)
    assert scores[0]["mean_return"] == pytest.approx(np.mean([0.0 * 3, 0.0 * 4]))
    assert scores[2]["mean_return"] == pytest.approx(np.mean([3.5 * 3, 3.5 * 4]))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(episodes=0), "episodes"),
        (dict(episodes=2, seed=-1), "seed"),
        (dict(episodes=2, cvar_level=0.0), "cvar_level"),
        (dict(episodes=2, cvar_beta=0.0), "cvar_beta"),
        (dict(episodes=2, reward="max"), "reward"),
        (dict(episodes=2, policy=[constant(0)]), "policy"),
        (dict(episodes=2, policy=[1, 2, 3]), "policy"),
        (dict(episodes=2, tasks=[]), "tasks"),
        (dict(episodes=2, policy=lambda obs: {"a_0": 1}), "policy"),
    ],
)
def test_evaluate_refuses_bad_input(kwargs: Dict[str, Any], field: str) -> None:
    policy = kwargs.pop("policy", constant(1))
    tasks = kwargs.pop("tasks", TASKS)
    with pytest.raises(mcqr_learn.ConfigError) as e:
        mcqr_learn.evaluate(policy, env_fn, tasks, **kwargs)
    assert e.value.field == field


def test_a_model_of_another_agent_count_is_refused() -> None:
    three = mcqr_learn.fit(synthetic_task(0) | {"support": _three_agents(64), "query": _three_agents(32)},
                           "i-cqr", 1, batch_size=16, hidden=[8], progress=False)
    with pytest.raises(mcqr_learn.ConfigError, match="agents") as e:
        mcqr_learn.evaluate(three, env_fn, TASKS, episodes=1)
    assert e.value.field == "env_fn"


def _three_agents(n: int) -> Dict[str, Any]:
    rng = np.random.default_rng(n)
    return {"obs": rng.normal(size=(n, 3, 5)).astype(np.float32), "actions": rng.integers(0, 4, (n, 3)),
            "reward": rng.normal(size=n).astype(np.float32), "next_obs": rng.normal(size=(n, 3, 5)).astype(np.float32),
            "done": np.zeros(n, bool)}


# --- grid, rows, compare --------------------------------------------------------------------


def banerjee(cells: Dict[tuple, float]) -> tuple:
    """The crossed interval by hand (S ≤ T): x̄ ± √(t²_{T−1}·max(MS_T − MS_E, 0)/(TS) + t²_{S−1}·MS_S/(TS))."""
    tasks = sorted({t for t, _ in cells})
    seeds = sorted({s for _, s in cells})
    x = np.array([[cells[(t, s)] for s in seeds] for t in tasks])
    T, S = x.shape
    m = x.mean()
    ms_t = S * ((x.mean(1) - m) ** 2).sum() / (T - 1)
    ms_s = T * ((x.mean(0) - m) ** 2).sum() / (S - 1)
    ms_e = ((x - x.mean(1, keepdims=True) - x.mean(0, keepdims=True) + m) ** 2).sum() / ((T - 1) * (S - 1))
    t975 = {1: 12.706204736174698, 2: 4.302652729911275, 3: 3.182446305284263}
    half = math.sqrt(t975[T - 1] ** 2 * max(ms_t - ms_e, 0) / (T * S) + t975[S - 1] ** 2 * ms_s / (T * S))
    return m, half


def test_grid_writes_rows_that_compare_reads(tmp_path: Path, model: mcqr_learn.Model) -> None:
    noisy = lambda ti, task, s: (lambda obs, r=np.random.default_rng(10 * s + ti): {a: int(r.integers(4)) for a in obs})
    algorithms = {"noisy": noisy, "three": lambda ti, task, s: constant(3), "model": lambda ti, task, s: model}
    rows = mcqr_learn.grid(algorithms, env_fn, TASKS, [0, 1, 2], episodes=4, epoch=5, out=tmp_path / "rows.csv")
    assert len(rows) == 3 * 3 * 3
    assert list(rows[0])[: len(mcqr_learn.ROW_COLUMNS)] == list(mcqr_learn.ROW_COLUMNS)
    assert {r["acting"] for r in rows if r["algo"] == "model"} == {"mean"}
    assert {r["acting"] for r in rows if r["algo"] == "three"} == {"callable"}
    back = mcqr_learn.read_rows(tmp_path / "rows.csv")
    assert [(r["algo"], r["task_index"], r["seed"], r["epoch"]) for r in back] == [
        (r["algo"], r["task_index"], r["seed"], r["epoch"]) for r in rows]
    assert [r["mean_return"] for r in back] == [r["mean_return"] for r in rows]
    assert json.loads(back[0]["task"]) == TASKS[0]

    cell = lambda algo, metric: {(r["task_index"], r["seed"]): r[metric] for r in rows if r["algo"] == algo}
    for metric in ("mean_return", "cvar"):
        a, b = cell("three", metric), cell("noisy", metric)
        diff = mcqr_learn.compare(tmp_path / "rows.csv", "three", "noisy", metric)
        m, half = banerjee({k: a[k] - b[k] for k in a})
        assert (diff.tasks, diff.seeds, diff.n, diff.dropped, diff.rule) == (3, 3, 9, 0, "banerjee")
        assert diff.mean == pytest.approx(m, rel=1e-12) and diff.ci95 == pytest.approx(half, rel=1e-9)
        one = mcqr_learn.summarize(rows, "noisy", metric)
        m, half = banerjee(b)
        assert one.mean == pytest.approx(m, rel=1e-12) and one.ci95 == pytest.approx(half, rel=1e-9)
        assert 0 <= diff.p_value <= 1 and diff.lo < diff.mean < diff.hi
    # seed s's episodes are reset with eval_seed(s) + k (1_000_000 + 10_000·s + k by default)
    for (t, s), v in cell("three", "mean_return").items():
        lengths = [3 + (1_000_000 + 10_000 * s + k) % 3 for k in range(4)]
        assert v == pytest.approx((3 + TASKS[t]["offset"]) * np.mean(lengths))
    other = mcqr_learn.compare(rows, "three", "noisy", interval="satterthwaite")
    assert other.rule == "satterthwaite"


def test_compare_refuses_what_it_cannot_compare(tmp_path: Path) -> None:
    rows = mcqr_learn.grid({"x": lambda ti, t, s: constant(1), "y": lambda ti, t, s: constant(2)}, env_fn, TASKS, [0, 1],
                           episodes=2)
    for metric in ("aoi", "power_dbm", "violation_pct", "normalized_return"):
        with pytest.raises(mcqr_learn.ConfigError, match="UAV-only") as e:
            mcqr_learn.compare(rows, "x", "y", metric)
        assert e.value.field == "metric"
    cases = [
        (dict(a="x", b="nope"), "algo"),
        (dict(a="x", b="y", metric="speed"), "metric"),
        (dict(a="x", b="y", interval="bootstrap"), "interval"),
        (dict(a="x", b="y", epoch=3), "epoch"),
    ]
    for kwargs, field in cases:
        with pytest.raises(mcqr_learn.ConfigError) as e:
            mcqr_learn.compare(rows, **kwargs)
        assert e.value.field == field, kwargs
    twice = rows + [dict(r, epoch=9) for r in rows]
    with pytest.raises(mcqr_learn.ConfigError, match="epoch=") as e:
        mcqr_learn.compare(twice, "x", "y")
    assert e.value.field == "epoch"
    assert mcqr_learn.compare(twice, "x", "y", epoch=9).mean == mcqr_learn.compare(rows, "x", "y").mean
    with pytest.raises(mcqr_learn.ConfigError):
        mcqr_learn.compare([], "x", "y")


@pytest.mark.skipif(not (REPORT / "rows.csv").exists(), reason="the committed report's rows are not in this checkout")
def test_compare_gives_what_the_report_gives_on_its_rows() -> None:
    """`mcqr-cli report`'s claims.json against `compare` on the same report's rows.csv."""
    claims = json.loads((REPORT / "claims.json").read_text())
    metric_column = {"normalized-return": "normalized_return", "normalized-cvar": "normalized_cvar",
                     "violation-pct": "violation_pct", "aoi": "aoi", "power-dbm": "power_dbm"}
    checked = 0
    for claim in claims:
        for part in claim["parts"]:
            if part["measure"].get("kind") != "at-epoch" or part["metric"] not in metric_column:
                continue
            d = part["diff"]
            got = mcqr_learn.compare(REPORT / "rows.csv", part["a"], part["b"], metric_column[part["metric"]],
                                     epoch=part["measure"]["epoch"])
            assert (got.tasks, got.seeds, got.n, got.dropped, got.rule) == (d["tasks"], d["seeds"], d["n"], d["dropped"], d["rule"])
            assert got.mean == pytest.approx(d["mean"], rel=1e-9, abs=1e-12)
            assert got.ci95 == pytest.approx(d["ci95"], rel=1e-9)
            if part.get("p_value") is not None:
                assert got.p_value == pytest.approx(part["p_value"], rel=1e-6)
            checked += 1
    assert checked >= 5
