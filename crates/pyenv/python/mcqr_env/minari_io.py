"""Minari interop: our datasets as single-agent Minari datasets, and back.

``export_minari(source, dataset_id)`` writes one dataset (an ``.mcap`` path, or the dict
``load_dataset`` returns or ``write_dataset`` takes) as a Minari dataset under
``MINARI_DATASETS_PATH`` (Minari's default: ``~/.minari/datasets``), in the **joint** view
that single-agent learners (d3rlpy's ``DiscreteCQL``, any Minari consumer) train on:

=====================  =============================================================
Minari                 from our rows (``agents`` agents, ``num_actions`` actions each)
=====================  =============================================================
observation            the agents' observations concatenated (agent 0 first):
                       ``Box(-inf, inf, (agents * obs_dim,), float32)``
action                 one ``Discrete(num_actions ** agents)`` index, agent 0 the most
                       significant digit: ``sum(a[i] * num_actions ** (agents-1-i))``
                       (a single ``Discrete``, not ``MultiDiscrete``: d3rlpy's discrete
                       algorithms take one integer action)
reward                 the shared reward
termination            ``done`` (our learners stop bootstrapping there)
truncation             the last row of a split that is not ``done``, and a row whose
                       ``next_obs`` is not the next row's ``obs`` (the episode is cut
                       there, as a Minari episode holds one observation per step + 1)
episodes               split at ``done``; the support split's episodes first, then the
                       query split's
infos["state"]         the global state, when the dataset has one (T + 1 rows)
=====================  =============================================================

The dataset's metadata holds the key ``"mcqr"`` (agents, obs_dim, state_dim,
num_actions, how many episodes each split has, and the dataset's ``meta``), so
``import_minari`` restores the splits and metadata exactly. What does not fit the format
is listed in the result's ``dropped`` (the UAV step info, the file-layout metadata).

``import_minari(dataset_id, agents=...)`` reads a Minari dataset with discrete actions
(``Discrete(n)`` factorised into ``agents`` actions of ``round(n ** (1/agents))`` each, or
``MultiDiscrete`` of equal sizes: one agent per component) into the dict that
``write_dataset`` takes, and writes it when ``out`` is given. Continuous actions are
refused (``ConfigError``, field ``action_space``).

>>> import os, tempfile, numpy as np, mcqr_env
>>> os.environ["MINARI_DATASETS_PATH"] = tempfile.mkdtemp()
>>> n = 8
>>> split = {"obs": np.zeros((n, 2, 3), np.float32), "next_obs": np.zeros((n, 2, 3), np.float32),
...          "actions": np.ones((n, 2), np.int64), "reward": -np.ones(n), "done": np.arange(n) % 4 == 3}
>>> meta = {"name": "train-000", "env": "toy", "behaviour": "random", "num_actions": 4}
>>> r = mcqr_env.export_minari({"support": split, "query": split, "meta": meta}, "toy/random-v0")
>>> (r["episodes"], r["steps"], r["action_space"])
(4, 16, 'Discrete(16)')
>>> back = mcqr_env.import_minari("toy/random-v0")
>>> back["support"]["actions"][0].tolist(), back["meta"]["num_actions"]
([1, 1], 4)
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from mcqr_env._native import ConfigError, DatasetError, FileError, ShapeError, load_dataset
from mcqr_env.datasets import _err, _prepared, write_dataset

__all__ = ["export_minari", "import_minari"]

PathLike = Union[str, "os.PathLike[str]"]

#: Version of the ``"mcqr"`` metadata key this module writes and reads.
_MCQR_KEY_VERSION = 1

#: The UAV step info columns: no Minari counterpart.
_STEP_INFO = ("power_w", "in_risk", "penalty", "served")

#: Fields of a loaded dataset's ``meta`` that describe our file, not the data.
_FILE_FIELDS = ("support_start", "query_start", "format_version", "crate_version")


def _minari() -> Any:
    try:
        import minari  # type: ignore[import-untyped,import-not-found]
    except ImportError:
        raise ImportError(
            "Minari interop needs the minari package: pip install 'mcqr-env[minari]'"
        ) from None
    return minari


def _generic_meta(meta: Mapping[str, Any], num_actions: int, dropped: List[str]) -> Dict[str, Any]:
    """``meta`` as a generic dataset's metadata (what ``write_dataset`` takes). A UAV
    dataset's origin (config, task, behaviour) becomes a generic one: env
    ``"mcqr_env.UavEnv"``, the config and task as the task's JSON."""
    if "env" in meta:
        out = {
            k: meta[k]
            for k in ("name", "env", "env_version", "task", "behaviour", "seed", "num_actions", "episode_len")
            if k in meta
        }
    else:
        behaviour = dict(meta.get("behaviour") or {})
        name = str(behaviour.pop("kind", "uav"))
        out = {
            "name": meta.get("name", "dataset"),
            "env": "mcqr_env.UavEnv",
            "env_version": str(meta.get("crate_version", "")),
            "task": {"config": meta.get("config"), "task": meta.get("task")},
            "behaviour": {"name": name, "settings": behaviour or None},
            "seed": meta.get("seed", 0),
        }
        dropped.append(
            "meta origin: the UAV config, task and behaviour are kept as a generic origin "
            "(env 'mcqr_env.UavEnv', task {'config', 'task'}), read back as generic data"
        )
    out["num_actions"] = num_actions
    present = [k for k in _FILE_FIELDS if k in meta]
    if present:
        dropped.append(f"meta {present}: the .mcap file's layout, rewritten by the writer")
    return out


def _source(source: Any) -> Tuple[Dict[str, Any], Dict[str, Any], Dict[str, Any], List[str]]:
    """The support and query splits (checked, as the writer takes them), the generic meta,
    and what the export drops."""
    dropped: List[str] = []
    if isinstance(source, (str, os.PathLike)):
        source = load_dataset(source)
    if not isinstance(source, Mapping) or not {"support", "query", "meta"} <= set(source):
        raise _err(
            ConfigError,
            f"`source` must be an .mcap path or a dict with support, query and meta, got {type(source).__name__}",
            "source",
        )
    meta = source["meta"]
    if not isinstance(meta, Mapping):
        raise _err(ConfigError, f"`source['meta']` must be a dict, got {type(meta).__name__}", "meta")
    shape = source.get("shape")
    num_actions = (shape or {}).get("num_actions", meta.get("num_actions"))
    if num_actions is None:
        raise _err(ConfigError, "`meta` lacks `num_actions`", "num_actions")
    splits = {}
    step_info: List[str] = []
    for name in ("support", "query"):
        d = source[name]
        if not isinstance(d, Mapping):
            raise _err(ConfigError, f"`{name}` must be a dict of arrays, got {type(d).__name__}", name)
        step_info += [k for k in _STEP_INFO if k in d and k not in step_info]
        cols = {k: v for k, v in d.items() if k not in _STEP_INFO}
        # load_dataset gives UAV data an empty (n, 0) state: no state.
        if "state" in cols and np.asarray(cols["state"]).ndim == 2 and np.asarray(cols["state"]).shape[1] == 0:
            cols.pop("state")
            cols.pop("next_state", None)
        splits[name] = cols
    if step_info:
        dropped.append(f"UAV step info {step_info}: no Minari counterpart")
    m = _generic_meta(meta, int(num_actions), dropped)
    s, q, m_json = _prepared(splits["support"], splits["query"], m)
    return s, q, json.loads(m_json), dropped


def _episodes(split: Dict[str, Any], num_actions: int) -> Tuple[List[Any], int]:
    """One split's rows as Minari episode buffers, and how many episodes were cut where
    rows do not chain."""
    from minari.data_collector import EpisodeBuffer  # type: ignore[import-untyped,import-not-found]

    obs, next_obs = split["obs"], split["next_obs"]
    n, agents, obs_dim = obs.shape
    joint = obs.reshape(n, agents * obs_dim)
    joint_next = next_obs.reshape(n, agents * obs_dim)
    radix = num_actions ** np.arange(agents - 1, -1, -1, dtype=np.int64)
    actions = split["actions"].astype(np.int64) @ radix
    done = split["done"]
    state: Optional[np.ndarray] = split.get("state")
    next_state: np.ndarray = split.get("next_state", np.zeros((n, 0), np.float32))
    chains = np.ones(n, dtype=bool)
    if n > 1:
        chains[:-1] = (joint_next[:-1] == joint[1:]).all(axis=1)
        if state is not None:
            chains[:-1] &= (next_state[:-1] == state[1:]).all(axis=1)
    chains[-1] = False
    ends = done | ~chains
    cuts = int((~chains[:-1] & ~done[:-1]).sum()) if n > 1 else 0
    out: List[Any] = []
    start = 0
    for e in np.flatnonzero(ends):
        end = int(e)
        rows = slice(start, end + 1)
        t = end + 1 - start
        terminations = np.zeros(t, dtype=bool)
        truncations = np.zeros(t, dtype=bool)
        terminations[-1] = bool(done[end])
        truncations[-1] = not done[end]
        infos = None
        if state is not None:
            infos = {"state": np.concatenate([state[rows], next_state[end : end + 1]])}
        out.append(
            EpisodeBuffer(
                observations=np.concatenate([joint[rows], joint_next[end : end + 1]]),
                actions=actions[rows],
                rewards=split["reward"][rows].astype(np.float64),
                terminations=terminations,
                truncations=truncations,
                infos=infos,
            )
        )
        start = end + 1
    return out, cuts


def _check_dataset_id(dataset_id: Any) -> None:
    """A Minari dataset id, ``(namespace/)name-vN``, else a ConfigError naming ``dataset_id``
    (never a path: ``..`` and absolute paths are not ids)."""
    from minari.dataset.minari_dataset import parse_dataset_id  # type: ignore[import-untyped,import-not-found]

    if not isinstance(dataset_id, str):
        raise _err(ConfigError, f"`dataset_id` must be a str, got {type(dataset_id).__name__}", "dataset_id")
    try:
        parse_dataset_id(dataset_id)
    except (TypeError, ValueError) as e:
        # minari's parser raises a TypeError for an id without `-vN`.
        raise _err(
            ConfigError,
            f"`dataset_id` = {dataset_id!r:.200}: not an id (namespace/)name-vN ({e})",
            "dataset_id",
        ) from None


def export_minari(
    source: Any,
    dataset_id: str,
    *,
    force: bool = False,
    author: Optional[str] = None,
    author_email: Optional[str] = None,
    code_permalink: Optional[str] = None,
    description: Optional[str] = None,
    data_format: str = "hdf5",
) -> Dict[str, Any]:
    """Writes ``source`` (an ``.mcap`` path, or a dict with ``support``, ``query`` and
    ``meta``) as the Minari dataset ``dataset_id`` (``(namespace/)name-vN``) in the joint
    view (module doc). Returns ``{"dataset_id", "path", "episodes", "steps",
    "action_space", "observation_space", "dropped"}``: ``dropped`` lists, one line each,
    what the Minari dataset does not hold.

    Raises ``FileError`` (``dataset_id`` exists and not ``force``), ``ConfigError``
    (malformed ``dataset_id``; a joint action space over 2**62), and the writer's errors for
    bad arrays. Nothing is left under the dataset's directory on failure.
    """
    minari = _minari()
    from gymnasium.spaces import Box, Discrete

    if not isinstance(force, bool):
        raise _err(ConfigError, f"`force` = {force!r:.80}; allowed: True or False", "force")
    for name, value in (
        ("author", author),
        ("author_email", author_email),
        ("code_permalink", code_permalink),
        ("description", description),
    ):
        if value is not None and not isinstance(value, str):
            raise _err(ConfigError, f"`{name}` = {value!r:.80}; allowed: a str or None", name)
    try:  # the storage formats this minari has
        from minari.dataset._storages import _registry as _storages  # type: ignore[import-untyped,import-not-found]

        formats = tuple(sorted(_storages))
    except ImportError:
        formats = ("arrow", "hdf5")
    if not isinstance(data_format, str) or data_format not in formats:
        raise _err(
            ConfigError,
            f"`data_format` = {data_format!r:.80}; allowed: {', '.join(map(repr, formats))}",
            "data_format",
        )
    from minari.storage.datasets_root_dir import get_dataset_path  # type: ignore[import-untyped,import-not-found]

    _check_dataset_id(dataset_id)
    s, q, meta, dropped = _source(source)
    agents, obs_dim = s["obs"].shape[1:]
    num_actions = meta["num_actions"]
    if num_actions**agents > 2**62:
        raise _err(
            ConfigError,
            f"`actions`: the joint action space has {num_actions}**{agents} actions; allowed: at most 2**62",
            "actions",
        )
    state_dim = s["state"].shape[1] if "state" in s else 0
    sup, sup_cuts = _episodes(s, num_actions)
    qry, qry_cuts = _episodes(q, num_actions)
    if sup_cuts or qry_cuts:
        dropped.append(
            f"done: {sup_cuts + qry_cuts} rows whose next_obs (or next_state) is not the next row's "
            "end a Minari episode there (truncated); they read back as done"
        )
    target = get_dataset_path(dataset_id)
    if os.path.exists(target):
        if not force:
            raise _err(
                FileError,
                f"`dataset_id` = {dataset_id!r} already exists at {target}; pass force=True to overwrite it",
                "dataset_id",
            )
        shutil.rmtree(target)
    obs_space = Box(-np.inf, np.inf, (agents * obs_dim,), np.float32)
    act_space = Discrete(num_actions**agents)
    behaviour = meta["behaviour"]["name"]
    try:
        with warnings.catch_warnings():
            # Minari nags about every optional metadata field left out (author, eval env…).
            warnings.simplefilter("ignore", UserWarning)
            ds = minari.create_dataset_from_buffers(
                dataset_id,
                sup + qry,
                observation_space=obs_space,
                action_space=act_space,
                algorithm_name=behaviour,
                author=author,
                author_email=author_email,
                code_permalink=code_permalink,
                description=description
                or f"{meta['env']} ({agents} agents, joint observation and action) exported by mcqr_env",
                data_format=data_format,
            )
            ds.storage.update_metadata(
                {
                    "mcqr": {
                        "version": _MCQR_KEY_VERSION,
                        "agents": int(agents),
                        "obs_dim": int(obs_dim),
                        "state_dim": int(state_dim),
                        "num_actions": int(num_actions),
                        "joint_action": "discrete, agent 0 most significant",
                        "splits": {"support": len(sup), "query": len(qry)},
                        "meta": meta,
                    }
                }
            )
    except BaseException:
        shutil.rmtree(target, ignore_errors=True)
        raise
    return {
        "dataset_id": dataset_id,
        "path": str(target),
        "episodes": len(sup) + len(qry),
        "steps": int(len(s["reward"]) + len(q["reward"])),
        "action_space": f"Discrete({num_actions**agents})",
        "observation_space": f"Box(-inf, inf, ({agents * obs_dim},), float32)",
        "dropped": dropped,
    }


def _factor(n: int, agents: int) -> int:
    """The per-agent action count k with k ** agents == n."""
    k = max(1, int(round(n ** (1.0 / agents))))
    for c in (k - 1, k, k + 1):
        if c >= 1 and c**agents == n:
            return c
    raise _err(
        ConfigError,
        f"`agents` = {agents}: the action space Discrete({n}) is not Discrete(k ** {agents}) for an integer k",
        "agents",
    )


def import_minari(
    dataset_id: str,
    *,
    agents: Optional[int] = None,
    query_episodes: Optional[int] = None,
    out: Optional[PathLike] = None,
    name: Optional[str] = None,
    force: bool = False,
) -> Dict[str, Any]:
    """Reads the Minari dataset ``dataset_id`` into ``{"support", "query", "meta",
    "dropped"}`` (the first three as ``write_dataset`` takes them), and writes it to
    ``out`` when given.

    ``agents`` factorises a ``Discrete(n)`` action into ``agents`` digits of base
    ``round(n ** (1/agents))`` (agent 0 the most significant, as ``export_minari`` writes)
    and splits the observation into ``agents`` equal parts; a dataset ``export_minari``
    wrote knows its agents, and a ``MultiDiscrete`` action has one agent per component.
    Default 1 for other datasets. Splits: as exported, or else the last
    ``query_episodes`` episodes (default: half, rounded down) are the query split.

    Raises ``ConfigError`` (continuous or non-integer action spaces: field
    ``action_space``; ``agents`` that do not divide the spaces), ``ShapeError``
    (observation spaces other than a flat ``Box``: field ``observation_space``),
    ``DatasetError`` (fewer than 2 episodes, non-finite values), ``FileError``
    (``dataset_id`` not found; ``out`` exists and not ``force``).
    """
    if out is not None and not isinstance(out, (str, os.PathLike)):
        raise _err(ConfigError, f"`out` = {out!r:.80}; allowed: None, a str or an os.PathLike", "out")
    minari = _minari()
    from gymnasium.spaces import Box, Discrete, MultiDiscrete

    # An id, as export_minari takes it: never a path (`..`, absolute) out of MINARI_DATASETS_PATH.
    _check_dataset_id(dataset_id)
    try:
        ds = minari.load_dataset(dataset_id)
    except FileNotFoundError as e:
        raise _err(FileError, f"`dataset_id` = {dataset_id!r}: {e}", "dataset_id") from None
    except ValueError as e:
        raise _err(ConfigError, f"`dataset_id` = {dataset_id!r}: {e}", "dataset_id") from None
    mcqr = ds.storage.metadata.get("mcqr")
    if mcqr is not None and (not isinstance(mcqr, Mapping) or mcqr.get("version") != _MCQR_KEY_VERSION):
        raise _err(
            DatasetError,
            f"`mcqr` metadata of {dataset_id!r} is {mcqr!r:.80}; allowed: version {_MCQR_KEY_VERSION}",
            "mcqr",
        )
    dropped: List[str] = []
    act, obs_space = ds.action_space, ds.observation_space

    if isinstance(act, MultiDiscrete):
        nvec = np.asarray(act.nvec).reshape(-1)
        if len(set(nvec.tolist())) != 1 or np.any(np.asarray(act.start) != 0):
            raise _err(
                ConfigError,
                f"`action_space` is {act}; allowed: MultiDiscrete of equal sizes starting at 0 (one agent per component)",
                "action_space",
            )
        if agents is not None and agents != len(nvec):
            raise _err(ConfigError, f"`agents` = {agents}; the MultiDiscrete action has {len(nvec)} components", "agents")
        n_agents, num_actions = len(nvec), int(nvec[0])
    elif isinstance(act, Discrete):
        if int(act.start) != 0:
            raise _err(ConfigError, f"`action_space` is {act}; allowed: Discrete(n) starting at 0", "action_space")
        known = None if mcqr is None else int(mcqr["agents"])
        if agents is not None and known is not None and agents != known:
            raise _err(ConfigError, f"`agents` = {agents}; the dataset was exported with {known} agents", "agents")
        n_agents = agents if agents is not None else (known or 1)
        if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
            raise _err(ConfigError, f"`agents` = {agents!r}; allowed: an integer ≥ 1", "agents")
        num_actions = _factor(int(act.n), n_agents)
    else:
        raise _err(
            ConfigError,
            f"`action_space` is {act}; allowed: Discrete or MultiDiscrete (continuous actions cannot be read as discrete ones)",
            "action_space",
        )
    if not isinstance(obs_space, Box) or obs_space.shape is None or len(obs_space.shape) != 1:
        raise _err(
            ShapeError,
            f"`observation_space` is {obs_space}; allowed: a flat Box (the agents' observations concatenated)",
            "observation_space",
        )
    joint_dim = int(obs_space.shape[0])
    if joint_dim % n_agents:
        raise _err(
            ConfigError,
            f"`agents` = {n_agents} does not divide the observation length {joint_dim}",
            "agents",
        )
    obs_dim = joint_dim // n_agents
    radix = num_actions ** np.arange(n_agents - 1, -1, -1, dtype=np.int64)

    episodes = list(ds.iterate_episodes())
    if len(episodes) < 2:
        raise _err(
            DatasetError,
            f"`episodes`: {dataset_id!r} has {len(episodes)} episode(s); allowed: at least 2 (a support and a query split)",
            "episodes",
        )
    state_dim = 0 if mcqr is None else int(mcqr["state_dim"])
    info_keys = sorted({k for e in episodes for k in (e.infos or {})} - ({"state"} if state_dim else set()))
    if info_keys:
        dropped.append(f"infos {info_keys}: no column in our format")
    if any(bool(e.truncations[-1]) and not bool(e.terminations[-1]) for e in episodes) and mcqr is None:
        dropped.append("truncations: an episode ending by truncation or by termination both read as done")
    if mcqr is None:
        dropped.append("episode ids, seeds and options; the Minari metadata (author, env spec, scores)")

    def rows(eps: Sequence[Any]) -> Dict[str, Any]:
        obs, next_obs, actions, reward, done, state, next_state = [], [], [], [], [], [], []
        for e in eps:
            o = np.asarray(e.observations, dtype=np.float64)
            t = len(e.rewards)
            if o.shape != (t + 1, joint_dim):
                raise _err(
                    ShapeError,
                    f"`observations` of episode {e.id} have shape {o.shape}; allowed: ({t + 1}, {joint_dim})",
                    "observations",
                )
            a = np.asarray(e.actions)
            if a.dtype.kind not in "iu":
                raise _err(ConfigError, f"`action_space`: episode {e.id} has actions of dtype {a.dtype}", "action_space")
            if a.ndim == 1:
                a = (a.astype(np.int64)[:, None] // radix) % num_actions
            obs.append(o[:-1].reshape(t, n_agents, obs_dim))
            next_obs.append(o[1:].reshape(t, n_agents, obs_dim))
            actions.append(a.reshape(t, n_agents))
            reward.append(np.asarray(e.rewards, dtype=np.float64))
            d = np.zeros(t, dtype=bool)
            d[-1] = True
            done.append(d)
            if state_dim:
                st = np.asarray(e.infos["state"], dtype=np.float64)
                state.append(st[:-1])
                next_state.append(st[1:])
        out: Dict[str, Any] = {
            "obs": np.concatenate(obs),
            "next_obs": np.concatenate(next_obs),
            "actions": np.concatenate(actions),
            "reward": np.concatenate(reward),
            "done": np.concatenate(done),
        }
        if state_dim:
            out["state"], out["next_state"] = np.concatenate(state), np.concatenate(next_state)
        return out

    if mcqr is not None:
        n_support = int(mcqr["splits"]["support"])
        meta = dict(mcqr["meta"])
        if query_episodes is not None:
            raise _err(ConfigError, "`query_episodes`: the dataset was exported with its splits; leave it None", "query_episodes")
    else:
        q = len(episodes) // 2 if query_episodes is None else query_episodes
        if isinstance(q, bool) or not isinstance(q, int) or not 1 <= q < len(episodes):
            raise _err(
                ConfigError,
                f"`query_episodes` = {q!r}; allowed: 1..{len(episodes) - 1} ({len(episodes)} episodes)",
                "query_episodes",
            )
        n_support = len(episodes) - q
        md = ds.storage.metadata
        meta = {
            "name": dataset_id.replace("/", "-"),
            "env": f"minari:{dataset_id}",
            "env_version": str(md.get("minari_version", "")),
            "task": None,
            "behaviour": {"name": str(md.get("algorithm_name") or "unknown"), "settings": None},
            "seed": 0,
        }
    meta["num_actions"] = num_actions
    if name is not None:
        meta["name"] = name
    result: Dict[str, Any] = {
        "support": rows(episodes[:n_support]),
        "query": rows(episodes[n_support:]),
        "meta": meta,
        "dropped": dropped,
    }
    # The writer's checks (shapes, finite values, action ranges) run on import too.
    _prepared(result["support"], result["query"], meta)
    if out is not None:
        write_dataset(out, support=result["support"], query=result["query"], meta=meta, force=force)
    return result
