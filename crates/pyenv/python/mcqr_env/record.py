"""Recording datasets from any PettingZoo ``ParallelEnv`` with ``Discrete`` action spaces.

``record(env_fn, tasks, behaviour, episodes=..., out=...)`` runs, for every task, the
user's behaviour policy (a callable: observation dict → action dict) for ``episodes``
support episodes and ``query_episodes`` query episodes, and writes a generic collection:
one MCAP file per task holding both splits (the format's rule: one file per task, with its
support and query split), under ``train/`` for ``tasks`` and ``test/`` for
``test_tasks``, then ``tasks.json``. ``mcqr-cli train`` and ``meta-train`` read it.

Per row: every agent's observation before and after the step, every agent's action, the
shared reward (the mean of the agents' rewards, or their sum), ``done`` at the episode's
last step, and the global state: ``env.state()`` when the env has one, else the agents'
observations concatenated (in ``possible_agents`` order).

Refused, with typed exceptions naming the field: action spaces that are not ``Discrete``
or differ in size between agents (``ConfigError``, field ``action_space``); agents that
change between steps or agents ending at different steps (``ShapeError``, ``agents``);
observations of another shape or a non-real dtype (``ShapeError``, ``obs``); non-finite
rewards (``DatasetError``, ``reward``); actions missing or out of range (``ActionError``,
``actions``); zero episodes (``ConfigError``, ``episodes``).
"""

from __future__ import annotations

from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

import numpy as np

from mcqr_env._native import ActionError, ConfigError, DatasetError, ShapeError
from mcqr_env.datasets import _err, write_collection

__all__ = ["record"]

Policy = Callable[[Dict[Any, np.ndarray]], Mapping[Any, Any]]


def _num_actions(env: Any, agents: Sequence[Any]) -> int:
    from gymnasium.spaces import Discrete

    sizes = []
    for a in agents:
        space = env.action_space(a)
        if not isinstance(space, Discrete) or int(space.start) != 0:
            raise _err(
                ConfigError,
                f"`action_space` of agent {a!r} is {space}; allowed: gymnasium.spaces.Discrete(n) starting at 0 (for mpe2, pass continuous_actions=False)",
                "action_space",
            )
        sizes.append(int(space.n))
    if len(set(sizes)) != 1:
        raise _err(
            ConfigError,
            f"`action_space` sizes differ between agents ({dict(zip(agents, sizes))}); allowed: one Discrete(n) for every agent",
            "action_space",
        )
    return sizes[0]


def _obs(obs: Mapping[Any, Any], agents: Sequence[Any], shape: Optional[tuple], when: str) -> np.ndarray:
    if set(obs) != set(agents):
        raise _err(
            ShapeError,
            f"{when}: observations for agents {sorted(map(str, obs))}, expected {sorted(map(str, agents))}; the agents must not change between steps",
            "agents",
        )
    rows = []
    for a in agents:
        o = np.asarray(obs[a])
        if o.dtype.kind not in "fiu":
            raise _err(ShapeError, f"{when}: observation of agent {a!r} has dtype {o.dtype}; allowed: a real dtype", "obs")
        o = o.reshape(-1) if o.ndim == 1 else o
        if o.ndim != 1:
            raise _err(ShapeError, f"{when}: observation of agent {a!r} has shape {o.shape}; allowed: a vector", "obs")
        rows.append(o.astype(np.float32))
    if len({r.shape for r in rows}) != 1:
        raise _err(
            ShapeError,
            f"{when}: observation shapes differ between agents ({[r.shape for r in rows]}); allowed: one obs_dim for every agent",
            "obs",
        )
    out = np.stack(rows)
    if shape is not None and out.shape != shape:
        raise _err(ShapeError, f"{when}: observations of shape {out.shape}, earlier steps {shape}", "obs")
    return out


def _state(env: Any, obs: np.ndarray) -> np.ndarray:
    try:
        s = env.state()
    except (NotImplementedError, AttributeError):
        return obs.reshape(-1).copy()
    s = np.asarray(s)
    if s.dtype.kind not in "fiu":
        raise _err(ShapeError, f"`env.state()` has dtype {s.dtype}; allowed: a real dtype", "state")
    return s.reshape(-1).astype(np.float32)


def _episode(
    env: Any,
    behaviour: Policy,
    agents: Sequence[Any],
    num_actions: int,
    seed: int,
    reward: str,
    max_steps: int,
    rows: Dict[str, list],
    shapes: Dict[str, Optional[tuple]],
) -> None:
    obs_d, _ = env.reset(seed=seed)
    obs = _obs(obs_d, agents, shapes["obs"], "reset")
    shapes["obs"] = obs.shape
    state = _state(env, obs)
    for t in range(max_steps):
        acts = behaviour(dict(obs_d))
        if not isinstance(acts, Mapping) or set(acts) != set(agents):
            raise _err(
                ActionError,
                f"the behaviour returned {acts!r}; allowed: a dict with an action for every agent {list(agents)}",
                "actions",
            )
        a = []
        for ag in agents:
            v = acts[ag]
            iv = int(v)
            if iv != v or not 0 <= iv < num_actions:
                raise _err(ActionError, f"action of agent {ag!r} = {v!r}; allowed: an integer in 0..{num_actions}", "actions")
            a.append(iv)
        next_d, rew_d, term_d, trunc_d, _ = env.step({ag: a[k] for k, ag in enumerate(agents)})
        next_obs = _obs(next_d, agents, shapes["obs"], f"step {t}")
        if set(rew_d) != set(agents):
            raise _err(ShapeError, f"step {t}: rewards for {sorted(map(str, rew_d))}; the agents must not change between steps", "agents")
        rs = np.asarray([float(rew_d[ag]) for ag in agents])
        if not np.isfinite(rs).all():
            raise _err(DatasetError, f"step {t}: rewards {rs.tolist()}; allowed: finite numbers", "reward")
        ends = [bool(term_d.get(ag, False)) or bool(trunc_d.get(ag, False)) for ag in agents]
        if any(ends) and not all(ends):
            raise _err(
                ShapeError,
                f"step {t}: agents {[ag for ag, e in zip(agents, ends) if e]} ended and others did not; allowed: every agent ends at the same step",
                "agents",
            )
        done = all(ends) or t == max_steps - 1
        next_state = _state(env, next_obs)
        if shapes["state"] is None:
            shapes["state"] = state.shape
        if state.shape != shapes["state"] or next_state.shape != shapes["state"]:
            raise _err(ShapeError, f"step {t}: global state of shape {next_state.shape}, earlier {shapes['state']}", "state")
        rows["obs"].append(obs)
        rows["next_obs"].append(next_obs)
        rows["actions"].append(a)
        rows["reward"].append(rs.mean() if reward == "mean" else rs.sum())
        rows["done"].append(done)
        rows["state"].append(state)
        rows["next_state"].append(next_state)
        if done:
            return
        obs_d, obs, state = next_d, next_obs, next_state


def _split(
    env: Any, behaviour: Policy, agents: Sequence[Any], num_actions: int, seeds: Sequence[int], reward: str,
    max_steps: int, shapes: Dict[str, Optional[tuple]],
) -> Dict[str, Any]:
    rows: Dict[str, list] = {k: [] for k in ("obs", "next_obs", "actions", "reward", "done", "state", "next_state")}
    for s in seeds:
        _episode(env, behaviour, agents, num_actions, s, reward, max_steps, rows, shapes)
    return {
        "obs": np.stack(rows["obs"]),
        "next_obs": np.stack(rows["next_obs"]),
        "actions": np.asarray(rows["actions"], dtype=np.int64),
        "reward": np.asarray(rows["reward"], dtype=np.float64),
        "done": np.asarray(rows["done"], dtype=bool),
        "state": np.stack(rows["state"]),
        "next_state": np.stack(rows["next_state"]),
    }


MAX_EPISODES = 1_000_000
"""Most episodes of one split of one task (a bound, so a mistyped count is refused, not run)."""
MAX_STEPS = 10_000_000
"""Most steps of one episode."""


def _int_in(name: str, value: Any, low: int, high: int) -> int:
    """``value`` as an int in ``low..=high``, else a ConfigError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise _err(ConfigError, f"`{name}` = {value!r}; allowed: an integer in {low}..={high}", name)
    return int(value)


def record(
    env_fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    behaviour: Policy,
    *,
    episodes: int,
    out: Any,
    env_name: str,
    env_version: str = "",
    query_episodes: Optional[int] = None,
    test_tasks: Sequence[Any] = (),
    behaviour_name: str = "custom",
    behaviour_settings: Any = None,
    seed: int = 0,
    reward: str = "mean",
    max_steps: int = 100_000,
    force: bool = False,
) -> Dict[str, Any]:
    """Records a generic collection into directory ``out`` and returns its manifest.

    ``env_fn(task)`` makes the ``ParallelEnv`` of one task (``task``: any JSON value, e.g.
    the landmark layout, recorded as the dataset's task). For each task, support episodes
    are reset with seeds ``seed + k`` and query episodes ``seed + episodes + k`` (so a
    seeded behaviour and env give the same bytes). ``reward``: ``"mean"`` or ``"sum"`` of
    the agents' rewards. ``max_steps`` caps an episode (its last row is then ``done``).
    """
    episodes = _int_in("episodes", episodes, 1, MAX_EPISODES)
    q_eps = _int_in("query_episodes", episodes if query_episodes is None else query_episodes, 1, MAX_EPISODES)
    max_steps = _int_in("max_steps", max_steps, 1, MAX_STEPS)
    seed = _int_in("seed", seed, 0, 2**64 - 1)
    if reward not in ("mean", "sum"):
        raise _err(ConfigError, f"`reward` = {reward!r}; allowed: 'mean', 'sum'", "reward")
    if not callable(env_fn):
        raise _err(ConfigError, f"`env_fn` = {env_fn!r}; allowed: a callable task → ParallelEnv", "env_fn")
    for name, value in (("tasks", tasks), ("test_tasks", test_tasks)):
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
            raise _err(ConfigError, f"`{name}` = {value!r:.80}; allowed: a list of tasks (JSON values)", name)
    if not tasks:
        raise _err(ConfigError, "`tasks` is empty; allowed: at least 1 train task", "tasks")
    if not callable(behaviour):
        raise _err(ConfigError, "`behaviour` must be a callable: observation dict → action dict", "behaviour")
    for name, value in (("env_name", env_name), ("behaviour_name", behaviour_name)):
        if not isinstance(value, str) or not value:
            raise _err(ConfigError, f"`{name}` = {value!r:.80}; allowed: a non-empty str", name)
    if not isinstance(env_version, str):
        raise _err(ConfigError, f"`env_version` = {env_version!r:.80}; allowed: a str", "env_version")

    shapes: Dict[str, Optional[tuple]] = {"obs": None, "state": None}

    def one(split: str, k: int, task: Any) -> Dict[str, Any]:
        env = env_fn(task)
        missing = [m for m in ("possible_agents", "reset", "step") if not hasattr(env, m)]
        if missing:
            raise _err(
                ConfigError,
                f"`env_fn` returned {env!r:.80}, which has no {', '.join(missing)}; allowed: a callable task → ParallelEnv",
                "env_fn",
            )
        try:
            agents = list(env.possible_agents)
            if not agents:
                raise _err(ShapeError, "`possible_agents` is empty; allowed: at least 1 agent", "agents")
            num_actions = _num_actions(env, agents)
            sup = _split(env, behaviour, agents, num_actions, range(seed, seed + episodes), reward, max_steps, shapes)
            qry = _split(
                env, behaviour, agents, num_actions, range(seed + episodes, seed + episodes + q_eps), reward,
                max_steps, shapes,
            )
        finally:
            close = getattr(env, "close", None)
            if callable(close):
                close()
        meta = {
            "name": f"{split}-{k:03d}",
            "env": env_name,
            "env_version": env_version,
            "task": task,
            "behaviour": {"name": behaviour_name, "settings": behaviour_settings},
            "seed": seed,
            "num_actions": num_actions,
        }
        return {"support": sup, "query": qry, "meta": meta}

    train: List[Dict[str, Any]] = [one("train", k, t) for k, t in enumerate(tasks)]
    test: List[Dict[str, Any]] = [one("test", k, t) for k, t in enumerate(test_tasks)]
    return write_collection(out, train=train, test=test, force=force)
