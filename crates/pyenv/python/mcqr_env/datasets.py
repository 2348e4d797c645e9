"""Datasets of any multi-agent environment with discrete actions, from Python.

``write_dataset`` writes one task's dataset from numpy arrays, ``DatasetWriter`` the same
episode by episode, and ``write_collection`` a whole collection directory
(``tasks.json`` + ``train/*.mcap`` + ``test/*.mcap``) that ``mcqr-cli train``,
``mcqr-cli meta-train`` and ``mcqr-cli dataset info`` read. The files are the MCAP
datasets of the UAV env with a generic origin (see ``load_dataset``).

A split is a dict of arrays, ``n`` rows of ``agents`` agents:

======================  ==========================  ======================
key                     shape                       dtype
======================  ==========================  ======================
``obs``, ``next_obs``   (n, agents, obs_dim)        float (stored float32)
``actions``             (n, agents)                 integer in 0..num_actions
``reward``              (n,)                        float, shared by the agents
``done``                (n,)                        bool, True at an episode's last step
``state``,              (n, state_dim), optional    float (the global state)
``next_state``
======================  ==========================  ======================

``meta`` names the dataset and its origin: ``name`` (the file stem, e.g.
``"train-000"``), ``env`` (e.g. ``"mpe2.simple_spread_v4"``), ``env_version``, ``task``
(any JSON value: the task's parameters), ``behaviour`` (a name, or
``{"name": ..., "settings": ...}``), ``seed``, ``num_actions`` and optionally
``episode_len``.

>>> import numpy as np, mcqr_env, tempfile, os
>>> n, agents, obs_dim = 8, 2, 3
>>> split = {"obs": np.zeros((n, agents, obs_dim), np.float32),
...          "actions": np.zeros((n, agents), np.int64), "reward": -np.ones(n),
...          "next_obs": np.zeros((n, agents, obs_dim), np.float32),
...          "done": np.arange(n) % 4 == 3}
>>> meta = {"name": "train-000", "env": "toy", "env_version": "1", "task": {"k": 1},
...         "behaviour": "random", "seed": 0, "num_actions": 2}
>>> path = os.path.join(tempfile.mkdtemp(), "train-000.mcap")
>>> mcqr_env.write_dataset(path, support=split, query=split, meta=meta)
>>> mcqr_env.load_dataset(path)["shape"]
{'agents': 2, 'num_actions': 2, 'obs_dim': 3, 'state_dim': 0}
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

import numpy as np

from mcqr_env._native import (
    ConfigError,
    DatasetError,
    ShapeError,
    _write_generic,
    _write_generic_collection,
)

PathLike = Union[str, "os.PathLike[str]"]
Split = Mapping[str, Any]

__all__ = ["DatasetWriter", "write_collection", "write_dataset"]


def _err(cls: type, message: str, field: Optional[str]) -> Exception:
    e = cls(message)
    e.field = field  # type: ignore[attr-defined]
    e.path = None  # type: ignore[attr-defined]
    return e


def _float_array(split: str, key: str, value: Any, ndim: int) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype.kind not in "fiu" or a.dtype.kind == "b":
        raise _err(
            ShapeError,
            f"`{split}.{key}` has dtype {a.dtype}; allowed: a real (float or integer) dtype",
            key,
        )
    if a.ndim != ndim:
        raise _err(
            ShapeError,
            f"`{split}.{key}` has shape {a.shape}; allowed: {ndim} dimensions",
            key,
        )
    return np.ascontiguousarray(a, dtype=np.float32)


def _split(split: str, d: Split, num_actions: int) -> Dict[str, Any]:
    """Checks one split dict's keys, shapes and dtypes; the arrays as the writer takes them."""
    if not isinstance(d, Mapping):
        raise _err(ConfigError, f"`{split}` must be a dict of arrays, got {type(d).__name__}", split)
    allowed = {"obs", "actions", "reward", "next_obs", "done", "state", "next_state"}
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise _err(
            ConfigError,
            f"`{split}` has unknown keys {unknown}; allowed: {sorted(allowed)}",
            unknown[0],
        )
    for key in ("obs", "actions", "reward", "next_obs", "done"):
        if key not in d:
            raise _err(ShapeError, f"`{split}` lacks `{key}`", key)
    obs = _float_array(split, "obs", d["obs"], 3)
    next_obs = _float_array(split, "next_obs", d["next_obs"], 3)
    n, agents, obs_dim = obs.shape
    if n == 0:
        raise _err(DatasetError, f"`{split}` is empty: each split needs at least 1 transition", split)
    if agents == 0 or obs_dim == 0:
        raise _err(
            ShapeError,
            f"`{split}.obs` has shape {obs.shape}; allowed: at least 1 agent and obs_dim ≥ 1",
            "obs",
        )
    if next_obs.shape != obs.shape:
        raise _err(
            ShapeError,
            f"`{split}.next_obs` has shape {next_obs.shape}, `obs` {obs.shape}; they must be equal",
            "next_obs",
        )
    actions = np.asarray(d["actions"])
    if actions.dtype.kind not in "iu":
        raise _err(ShapeError, f"`{split}.actions` has dtype {actions.dtype}; allowed: an integer dtype", "actions")
    if actions.shape != (n, agents):
        raise _err(ShapeError, f"`{split}.actions` has shape {actions.shape}; allowed: {(n, agents)}", "actions")
    bad = (actions < 0) | (actions >= num_actions)
    if bad.any():
        row, agent = (int(x) for x in np.argwhere(bad)[0])
        raise _err(
            ConfigError,
            f"`{split}.actions[{row}, {agent}]` = {int(actions[row, agent])}; allowed: 0..{num_actions} (`num_actions` = {num_actions})",
            "actions",
        )
    reward = _float_array(split, "reward", d["reward"], 1)
    if reward.shape != (n,):
        raise _err(ShapeError, f"`{split}.reward` has shape {reward.shape}; allowed: {(n,)}", "reward")
    done = np.asarray(d["done"])
    if done.dtype.kind not in "biu" or done.shape != (n,):
        raise _err(
            ShapeError,
            f"`{split}.done` has dtype {done.dtype} and shape {done.shape}; allowed: bool of shape {(n,)}",
            "done",
        )
    out: Dict[str, Any] = {
        "obs": obs,
        "next_obs": next_obs,
        "actions": np.ascontiguousarray(actions, dtype=np.uint32),
        "reward": reward,
        "done": np.ascontiguousarray(done != 0),
    }
    state, next_state = d.get("state"), d.get("next_state")
    if (state is None) != (next_state is None):
        raise _err(ShapeError, f"`{split}`: give both `state` and `next_state`, or neither", "state")
    if state is not None:
        s = _float_array(split, "state", state, 2)
        ns = _float_array(split, "next_state", next_state, 2)
        if s.shape[0] != n or s.shape[1] == 0 or ns.shape != s.shape:
            raise _err(
                ShapeError,
                f"`{split}.state` {s.shape} and `next_state` {ns.shape}; allowed: both ({n}, state_dim ≥ 1)",
                "state",
            )
        out["state"], out["next_state"] = s, ns
    for key in ("reward", "obs", "next_obs", "state", "next_state"):
        if key in out and not np.isfinite(out[key]).all():
            bad_at = np.argwhere(~np.isfinite(out[key]))[0]
            raise _err(
                DatasetError,
                f"`{split}.{key}` at {tuple(int(x) for x in bad_at)} is not finite; allowed: finite numbers",
                key,
            )
    return out


def _meta(meta: Mapping[str, Any]) -> Dict[str, Any]:
    """The metadata dict checked (keys, types) and normalised."""
    if not isinstance(meta, Mapping):
        raise _err(ConfigError, f"`meta` must be a dict, got {type(meta).__name__}", "meta")
    allowed = {"name", "env", "env_version", "task", "behaviour", "seed", "num_actions", "episode_len"}
    unknown = sorted(set(meta) - allowed)
    if unknown:
        raise _err(ConfigError, f"`meta` has unknown keys {unknown}; allowed: {sorted(allowed)}", unknown[0])
    for key in ("name", "env", "behaviour", "num_actions"):
        if key not in meta:
            raise _err(ConfigError, f"`meta` lacks `{key}`", key)
    for key in ("name", "env", "env_version"):
        v = meta.get(key, "")
        if not isinstance(v, str) or (key != "env_version" and not v.strip()):
            raise _err(ConfigError, f"`meta[{key!r}]` = {v!r}; allowed: a non-empty string", key)
    b = meta["behaviour"]
    if isinstance(b, str):
        b = {"name": b, "settings": None}
    if not isinstance(b, Mapping) or not isinstance(b.get("name"), str) or not b["name"].strip():
        raise _err(
            ConfigError,
            f"`meta['behaviour']` = {b!r}; allowed: a name or {{'name': str, 'settings': any}}",
            "behaviour",
        )
    out = dict(meta)
    out["behaviour"] = {"name": b["name"], "settings": b.get("settings")}
    out.setdefault("env_version", "")
    out.setdefault("task", None)
    out.setdefault("seed", 0)
    for key, low in (("num_actions", 1), ("seed", 0), ("episode_len", 1)):
        v = out.get(key)
        if key == "episode_len" and v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < low:
            raise _err(ConfigError, f"`meta[{key!r}]` = {v!r}; allowed: an integer ≥ {low}", key)
        out[key] = int(v)
    try:
        json.dumps(out["task"], allow_nan=False)
        json.dumps(out["behaviour"]["settings"], allow_nan=False)
    except (TypeError, ValueError) as e:
        raise _err(ConfigError, f"`meta`: task and behaviour settings must be JSON values ({e})", "task") from None
    return out


def _prepared(support: Split, query: Split, meta: Mapping[str, Any]) -> tuple:
    m = _meta(meta)
    s = _split("support", support, m["num_actions"])
    q = _split("query", query, m["num_actions"])
    if s["obs"].shape[1:] != q["obs"].shape[1:] or ("state" in s) != ("state" in q) or (
        "state" in s and s["state"].shape[1] != q["state"].shape[1]
    ):
        raise _err(
            ShapeError,
            f"`support` and `query` differ in shape: obs {s['obs'].shape[1:]} vs {q['obs'].shape[1:]}",
            "obs",
        )
    return s, q, json.dumps(m, allow_nan=False)


def write_dataset(
    path: PathLike,
    *,
    support: Split,
    query: Split,
    meta: Mapping[str, Any],
    force: bool = False,
) -> None:
    """Writes one task's dataset (support and query split) to ``path`` atomically.

    Raises ``ShapeError`` (wrong shapes or dtypes), ``ConfigError`` (bad ``meta``, actions
    out of range), ``DatasetError`` (empty splits, non-finite values), ``FileError``
    (``path`` exists and not ``force``). Nothing is left at ``path`` on failure.
    """
    s, q, m = _prepared(support, query, meta)
    _write_generic(path, s, q, m, force)


def write_collection(
    out: PathLike,
    *,
    train: Sequence[Mapping[str, Any]],
    test: Sequence[Mapping[str, Any]] = (),
    force: bool = False,
) -> Dict[str, Any]:
    """Writes a generic collection into directory ``out``: each dataset (a dict with
    ``support``, ``query`` and ``meta``, as ``write_dataset`` takes them) as
    ``train/NAME.mcap`` or ``test/NAME.mcap``, then the manifest ``tasks.json`` with every
    file's SHA-256 and size. Every dataset has the same env, behaviour and shape; names
    are unique. Returns the manifest as a dict."""

    def each(split: str, items: Sequence[Mapping[str, Any]]) -> List[tuple]:
        if isinstance(items, (str, bytes, Mapping)) or not isinstance(items, Sequence):
            raise _err(ConfigError, f"`{split}` = {items!r:.80}; allowed: a list of datasets", split)
        out_list = []
        for k, d in enumerate(items):
            if not isinstance(d, Mapping) or not {"support", "query", "meta"} <= set(d):
                raise _err(ConfigError, f"`{split}[{k}]` must be a dict with support, query and meta", split)
            out_list.append(_prepared(d["support"], d["query"], d["meta"]))
        return out_list

    return _write_generic_collection(out, each("train", train), each("test", test), force)


class DatasetWriter:
    """Writes a dataset episode by episode: ``add_step`` per environment step,
    ``end_episode`` after each episode, ``close`` to write the file. Atomic: nothing is at
    ``path`` until ``close`` succeeds, and nothing is written when the ``with`` block
    raises or the writer is never closed.

    >>> import numpy as np, mcqr_env, tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "d.mcap")
    >>> meta = {"name": "d", "env": "toy", "behaviour": "random", "num_actions": 3}
    >>> with mcqr_env.DatasetWriter(path, meta=meta) as w:
    ...     for split in ("support", "query"):
    ...         for t in range(4):
    ...             w.add_step(np.zeros((2, 5)), [0, 2], -1.0, np.ones((2, 5)), split=split)
    ...         w.end_episode(split)
    >>> mcqr_env.load_dataset(path)["support"]["done"].tolist()
    [False, False, False, True]
    """

    def __init__(self, path: PathLike, *, meta: Mapping[str, Any], force: bool = False) -> None:
        self._path = path
        self._meta = _meta(meta)
        self._force = force
        self._rows: Dict[str, Dict[str, list]] = {
            s: {k: [] for k in ("obs", "actions", "reward", "next_obs", "done", "state", "next_state")}
            for s in ("support", "query")
        }
        self._shape: Optional[tuple] = None
        self._closed = False

    def add_step(
        self,
        obs: Any,
        actions: Any,
        reward: float,
        next_obs: Any,
        *,
        split: str = "support",
        done: bool = False,
        state: Any = None,
        next_state: Any = None,
    ) -> None:
        """Appends one step: per-agent ``obs`` and ``next_obs`` (agents, obs_dim), per-agent
        ``actions`` (agents,), the shared ``reward``; ``done`` marks the episode's last step
        (or call ``end_episode``). Every step has the first step's shapes."""
        if self._closed:
            raise _err(DatasetError, "the writer is closed", "add_step")
        if split not in self._rows:
            raise _err(ConfigError, f"`split` = {split!r}; allowed: 'support', 'query'", "split")
        o = _float_array(split, "obs", obs, 2)
        if 0 in o.shape:
            raise _err(ShapeError, f"`obs` has shape {o.shape}; allowed: (agents ≥ 1, obs_dim ≥ 1)", "obs")
        no = _float_array(split, "next_obs", next_obs, 2)
        if no.shape != o.shape:
            raise _err(ShapeError, f"`next_obs` has shape {no.shape}; allowed: {o.shape}, the shape of `obs`", "next_obs")
        if (state is None) != (next_state is None):
            raise _err(ShapeError, "give both `state` and `next_state`, or neither", "state")
        st = None if state is None else _float_array(split, "state", state, 1)
        nst = None if next_state is None else _float_array(split, "next_state", next_state, 1)
        if st is not None and nst is not None:
            if st.shape[0] == 0:
                raise _err(ShapeError, f"`state` has shape {st.shape}; allowed: (state_dim ≥ 1,)", "state")
            if nst.shape != st.shape:
                raise _err(
                    ShapeError, f"`next_state` has shape {nst.shape}; allowed: {st.shape}, the shape of `state`",
                    "next_state",
                )
        shape = (o.shape, None if st is None else st.shape)
        if self._shape is None:
            self._shape = shape
        if shape != self._shape:
            raise _err(
                ShapeError,
                f"step of obs {o.shape} (state {None if st is None else st.shape}); the first step had obs {self._shape[0]} (state {self._shape[1]}): agents and shapes must not change between steps",
                "obs",
            )
        for key, arr in (("obs", o), ("next_obs", no), ("state", st), ("next_state", nst)):
            if arr is not None and not np.isfinite(arr).all():
                raise _err(DatasetError, f"`{key}` has a non-finite entry; allowed: finite numbers", key)
        a = np.asarray(actions)
        if a.dtype.kind not in "iu":
            raise _err(ShapeError, f"`actions` has dtype {a.dtype}; allowed: an integer dtype", "actions")
        if a.shape != (o.shape[0],):
            raise _err(ShapeError, f"`actions` has shape {a.shape}; allowed: ({o.shape[0]},), one per agent", "actions")
        n_act = self._meta["num_actions"]
        if ((a < 0) | (a >= n_act)).any():
            raise _err(
                ConfigError, f"`actions` = {a.tolist()}; allowed: 0..{n_act} (`num_actions` = {n_act})", "actions"
            )
        if isinstance(reward, (bool, np.bool_)) or not isinstance(reward, (int, float, np.integer, np.floating)):
            raise _err(ConfigError, f"`reward` = {reward!r:.80}; allowed: a finite number", "reward")
        r = float(reward)
        if not np.isfinite(r):
            raise _err(DatasetError, f"`reward` = {r}; allowed: a finite number", "reward")
        if not isinstance(done, (bool, np.bool_)):
            raise _err(ConfigError, f"`done` = {done!r:.80}; allowed: True or False", "done")
        rows = self._rows[split]
        rows["obs"].append(o)
        rows["next_obs"].append(no)
        rows["actions"].append(a.astype(np.int64))
        rows["reward"].append(r)
        rows["done"].append(bool(done))
        rows["state"].append(st)
        rows["next_state"].append(nst)

    def end_episode(self, split: str = "support") -> None:
        """Marks the last step added to ``split`` as the end of its episode."""
        if split not in self._rows:
            raise _err(ConfigError, f"`split` = {split!r}; allowed: 'support', 'query'", "split")
        done = self._rows[split]["done"]
        if not done:
            raise _err(DatasetError, f"`{split}` has no step to end an episode at", "split")
        done[-1] = True

    def _arrays(self, split: str) -> Dict[str, Any]:
        rows = self._rows[split]
        if not rows["reward"]:
            raise _err(DatasetError, f"`{split}` is empty: each split needs at least 1 transition", split)
        out: Dict[str, Any] = {
            "obs": np.stack(rows["obs"]),
            "next_obs": np.stack(rows["next_obs"]),
            "actions": np.stack(rows["actions"]),
            "reward": np.asarray(rows["reward"], dtype=np.float64),
            "done": np.asarray(rows["done"], dtype=bool),
        }
        if rows["state"][0] is not None:
            out["state"] = np.stack(rows["state"])
            out["next_state"] = np.stack(rows["next_state"])
        return out

    def close(self) -> None:
        """Writes the file (atomically); the writer cannot be used afterwards."""
        if self._closed:
            return
        self._closed = True
        write_dataset(
            self._path,
            support=self._arrays("support"),
            query=self._arrays("query"),
            meta=self._meta,
            force=self._force,
        )

    def discard(self) -> None:
        """Drops every step; nothing is written."""
        self._closed = True

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.discard()
