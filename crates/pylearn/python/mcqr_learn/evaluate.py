"""Evaluation on the user's environment, and the crossed statistics of the experiment.

``evaluate(policy, env_fn, tasks, episodes=..., seed=...)`` runs a fitted ``Model`` (or any
behaviour callable: observation dict → action dict, e.g. a behaviour policy or a peer
library's agent) greedily for ``episodes`` episodes on each task of a PettingZoo
``ParallelEnv`` and gives per task the mean return, CVaR_β of the episode returns and the
returns themselves. A return is the sum over steps of the shared reward, which is the mean
(or the sum) of the agents' rewards: what ``mcqr_env.record`` stores as a dataset's reward.

``grid(algorithms, env_fn, tasks, seeds, ...)`` evaluates every algorithm on every
(task, seed) cell and gives the rows (``write_rows`` writes them as CSV, ``read_rows``
reads them, ``mcqr-cli report``'s ``rows.csv`` included). ``summarize(rows, algo)`` is one
algorithm's mean with its 95% interval and ``compare(rows, a, b)`` the paired difference
a − b, both by the crossed tasks × seeds rule ``mcqr-cli report`` applies
(``mcqr_exp::stats``, Banerjee's t²-weighted sum by default).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import stat
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from mcqr_learn._native import SCORE_KEYS, ConfigError, DataError, Model, Summary, cvar, paired_difference, summarize as _summarize

__all__ = [
    "ROW_COLUMNS",
    "UAV_ONLY_METRICS",
    "compare",
    "cvar",
    "evaluate",
    "grid",
    "read_rows",
    "summarize",
    "write_rows",
]

#: The columns ``grid`` writes, in order.
ROW_COLUMNS = (
    "algo",
    "acting",
    "task",
    "task_index",
    "seed",
    "epoch",
    "episodes",
    "mean_return",
    "cvar",
    "cvar_level",
)
#: The metrics only the UAV network's evaluation records (``mcqr-cli report``'s rows): its
#: scores (``SCORE_KEYS``, as the Rust library declares them) that generic rows lack.
UAV_ONLY_METRICS = tuple(k for k in SCORE_KEYS if k not in ROW_COLUMNS)
#: The columns ``summarize`` and ``compare`` read as numbers besides the metrics.
_INT_COLUMNS = ("task_index", "seed", "epoch", "episodes")

Policy = Union[Model, Callable[[Dict[Any, np.ndarray]], Mapping[Any, Any]]]
Row = Dict[str, Any]


#: Columns read by their new name: the CVaR level was ``cvar_beta``.
_OLD_COLUMNS = {"cvar_beta": "cvar_level"}

#: The default CVaR level α of the returns (the paper's).
CVAR_LEVEL = 0.15


def _cvar_level(cvar_level: Optional[float], cvar_beta: Optional[float]) -> float:
    """The CVaR level α of the returns as given: ``cvar_level``, or ``cvar_beta``, its old
    name (not both; ``CVAR_LEVEL`` when neither), in (0, 1]; errors name the argument given."""
    if cvar_level is not None and cvar_beta is not None:
        raise _err(ConfigError, "`cvar_beta` is the old name of `cvar_level`: give cvar_level alone", "cvar_beta")
    name, value = ("cvar_beta", cvar_beta) if cvar_beta is not None else ("cvar_level", cvar_level)
    if value is None:
        return CVAR_LEVEL
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and 0.0 < value <= 1.0):
        raise _err(ConfigError, f"`{name}` = {value!r}; allowed: a level in (0, 1]", name)
    return float(value)


def _err(cls: type, message: str, field: str) -> Exception:
    e = cls(message)
    e.field = field
    e.path = None
    return e


MAX_EPISODES = 100_000
"""Most episodes per task of one evaluation (as a run's `meta_test.episodes`)."""


INT64_MAX = 2**63 - 1
"""Largest integer a row's integer column holds."""


def _check_int(name: str, value: Any, low: int, high: int = INT64_MAX) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        bound = f"≥ {low}" if high == INT64_MAX else f"in {low}..={high}"
        raise _err(ConfigError, f"`{name}` = {value!r}; allowed: an integer {bound}", name)
    return int(value)


def _check_list(name: str, value: Any) -> List[Any]:
    """``value`` as a list (it must be a sequence, not a string or mapping), else a ConfigError naming ``name``."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)):
        raise _err(ConfigError, f"`{name}` = {value!r:.80}; allowed: a list", name)
    return list(value)


def _check_callable(name: str, value: Any, what: str) -> Any:
    if not callable(value):
        raise _err(ConfigError, f"`{name}` = {value!r:.80}; allowed: a callable {what}", name)
    return value


def _make_env(env_fn: Callable[[Any], Any], task: Any) -> Any:
    """``env_fn(task)``, refused (field ``env_fn``) unless it is a ParallelEnv-like object."""
    env = env_fn(task)
    missing = [m for m in ("possible_agents", "reset", "step") if not hasattr(env, m)]
    if missing:
        _close(env)
        raise _err(
            ConfigError,
            f"`env_fn` returned {env!r:.80}, which has no {', '.join(missing)}; allowed: a callable task → ParallelEnv",
            "env_fn",
        )
    return env


def _obs_matrix(obs: Mapping[Any, Any], agents: Sequence[Any]) -> np.ndarray:
    return np.stack([np.asarray(obs[a], dtype=np.float32).reshape(-1) for a in agents])


def _run_model(
    model: Model, envs: List[Any], seeds: List[int], rule: str, reward: str, max_steps: int
) -> List[float]:
    """Runs one episode in each env side by side, acting on all live ones in one batch."""
    agents = list(envs[0].possible_agents)
    if len(agents) != model.agents:
        raise _err(
            ConfigError,
            f"the env has {len(agents)} agents ({agents}), the model {model.agents}; allowed: the agents the model was fitted on",
            "env_fn",
        )
    obs = [env.reset(seed=s)[0] for env, s in zip(envs, seeds)]
    returns = [0.0] * len(envs)
    live = list(range(len(envs)))
    for _ in range(max_steps):
        if not live:
            break
        acts = model.act(np.stack([_obs_matrix(obs[i], agents) for i in live]), rule=rule)
        still = []
        for row, i in enumerate(live):
            nxt, rew, term, trunc, _ = envs[i].step({a: int(acts[row, k]) for k, a in enumerate(agents)})
            rs = [float(rew[a]) for a in agents]
            returns[i] += sum(rs) / len(rs) if reward == "mean" else sum(rs)
            ended = any(bool(term.get(a, False)) or bool(trunc.get(a, False)) for a in agents)
            if not ended and nxt:
                obs[i] = nxt
                still.append(i)
        live = still
    return returns


def _run_callable(
    policy: Callable[[Dict[Any, np.ndarray]], Mapping[Any, Any]], env: Any, seed: int, reward: str, max_steps: int
) -> float:
    agents = list(env.possible_agents)
    obs, _ = env.reset(seed=seed)
    total = 0.0
    for _ in range(max_steps):
        acts = policy(dict(obs))
        if not isinstance(acts, Mapping) or set(acts) != set(agents):
            raise _err(
                ConfigError,
                f"the policy returned {acts!r}; allowed: a dict with an action for every agent {agents}",
                "policy",
            )
        obs, rew, term, trunc, _ = env.step({a: int(acts[a]) for a in agents})
        rs = [float(rew[a]) for a in agents]
        total += sum(rs) / len(rs) if reward == "mean" else sum(rs)
        if not obs or any(bool(term.get(a, False)) or bool(trunc.get(a, False)) for a in agents):
            break
    return total


def _close(env: Any) -> None:
    close = getattr(env, "close", None)
    if callable(close):
        close()


def evaluate(
    policy: Union[Policy, Sequence[Policy]],
    env_fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    *,
    episodes: int,
    seed: int = 0,
    rule: str = "mean",
    cvar_level: Optional[float] = None,
    reward: str = "mean",
    max_steps: int = 100_000,
    batch: int = 32,
    cvar_beta: Optional[float] = None,
) -> List[Dict[str, Any]]:
    """Scores ``policy`` on each task: ``episodes`` episodes of ``env_fn(task)``.

    ``policy``: a ``Model`` (acting greedily on the mean or ``"cvar:β"`` of its quantiles,
    ``rule``), a callable (observation dict → action dict; ``rule`` does not apply), or a
    list of either with one per task (e.g. the model fine-tuned on each task). Episode
    ``k`` of every task is reset with seed ``seed + k``, so two policies evaluated with one
    seed meet the same starts. ``reward``: the shared reward per step, ``"mean"`` (as
    ``mcqr_env.record`` stores it) or ``"sum"`` of the agents' rewards. A ``Model`` runs
    ``batch`` episodes side by side (one ``act`` call per step for all of them).

    Returns one dict per task: ``task``, ``task_index``, ``mean_return``, ``cvar`` (CVaR_α:
    the mean of the worst ⌈α·n⌉ of the n returns, α = ``cvar_level``), ``cvar_level``,
    ``episodes`` and ``returns`` (float64 array, episode order). ``cvar_beta`` is the old
    name of ``cvar_level``.
    """
    cvar_level = _cvar_level(cvar_level, cvar_beta)
    episodes = _check_int("episodes", episodes, 1, MAX_EPISODES)
    seed = _check_int("seed", seed, 0)
    max_steps = _check_int("max_steps", max_steps, 1)
    batch = _check_int("batch", batch, 1)
    if reward not in ("mean", "sum"):
        raise _err(ConfigError, f"`reward` = {reward!r}; allowed: 'mean', 'sum'", "reward")
    _check_callable("env_fn", env_fn, "task → ParallelEnv")
    tasks = _check_list("tasks", tasks)
    if not tasks:
        raise _err(ConfigError, "`tasks` is empty; allowed: at least 1 task", "tasks")
    if isinstance(policy, Model) or callable(policy):
        policies: List[Any] = [policy] * len(tasks)
    else:
        policies = _check_list("policy", policy)
        if len(policies) != len(tasks):
            raise _err(
                ConfigError,
                f"`policy` is a list of {len(policies)}; allowed: one Model or callable, or one per task ({len(tasks)})",
                "policy",
            )
    for p in policies:
        if not (isinstance(p, Model) or callable(p)):
            raise _err(
                ConfigError,
                f"`policy` holds {type(p).__name__}; allowed: a mcqr_learn.Model or a callable (observation dict → action dict)",
                "policy",
            )
    if isinstance(policies[0], Model):
        policies[0].act(np.zeros((policies[0].agents, policies[0].obs_dim), np.float32), rule=rule)  # checks `rule`

    out = []
    for ti, (task, pol) in enumerate(zip(tasks, policies)):
        returns: List[float] = []
        if isinstance(pol, Model):
            envs = [_make_env(env_fn, task) for _ in range(min(batch, episodes))]
            try:
                for start in range(0, episodes, len(envs)):
                    n = min(len(envs), episodes - start)
                    seeds = [seed + start + k for k in range(n)]
                    returns += _run_model(pol, envs[:n], seeds, rule, reward, max_steps)
            finally:
                for env in envs:
                    _close(env)
        else:
            env = _make_env(env_fn, task)
            try:
                returns = [_run_callable(pol, env, seed + k, reward, max_steps) for k in range(episodes)]
            finally:
                _close(env)
        out.append(
            {
                "task": task,
                "task_index": ti,
                "mean_return": float(np.mean(returns)),
                "cvar": cvar(returns, float(cvar_level)),
                "cvar_level": float(cvar_level),
                "episodes": episodes,
                "returns": np.asarray(returns, dtype=np.float64),
            }
        )
    return out


def grid(
    algorithms: Mapping[str, Callable[[int, Any, int], Union[Policy, Sequence[Policy]]]],
    env_fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    seeds: Sequence[int],
    *,
    episodes: int,
    rule: str = "mean",
    cvar_level: Optional[float] = None,
    epoch: int = 0,
    eval_seed: Callable[[int], int] = lambda s: 1_000_000 + 10_000 * s,
    reward: str = "mean",
    max_steps: int = 100_000,
    out: Optional[Union[str, "os.PathLike[str]"]] = None,
    progress: Optional[Callable[[str], None]] = None,
    cvar_beta: Optional[float] = None,
) -> List[Row]:
    """Evaluates every algorithm on every task × seed cell and returns the rows.

    ``algorithms``: label → ``make(task_index, task, seed)`` giving the policy of that cell
    (a ``Model``, e.g. the one fine-tuned on that task from that seed's meta-learned θ, or
    a callable). Every algorithm of a seed meets the same episode starts
    (``eval_seed(seed) + k``), so differences between algorithms are paired within a cell.
    ``epoch``: the fine-tune epochs the policies had, written to each row; ``acting`` is
    ``rule`` for a ``Model`` and ``"callable"`` for a callable. ``out``: also
    writes the rows there as CSV (``write_rows``). ``progress(label)`` is called per cell.
    ``cvar_beta`` is the old name of ``cvar_level``.
    """
    cvar_level = _cvar_level(cvar_level, cvar_beta)
    tasks = _check_list("tasks", tasks)
    if not tasks:
        raise _err(ConfigError, "`tasks` is empty; allowed: at least 1 task", "tasks")
    seeds = [_check_int("seeds", s, 0) for s in _check_list("seeds", seeds)]
    episodes = _check_int("episodes", episodes, 1, MAX_EPISODES)
    epoch = _check_int("epoch", epoch, 0)
    _check_callable("env_fn", env_fn, "task → ParallelEnv")
    _check_callable("eval_seed", eval_seed, "seed → episode seed")
    if progress is not None:
        _check_callable("progress", progress, "label → None")
    if not isinstance(algorithms, Mapping) or not all(isinstance(k, str) for k in algorithms):
        raise _err(ConfigError, f"`algorithms` = {algorithms!r:.80}; allowed: a dict label → make(task_index, task, seed)", "algorithms")
    for k, make in algorithms.items():
        _check_callable("algorithms", make, f"make(task_index, task, seed) for {k!r}")
    if out is not None:
        _out_file("out", out)
    if not seeds:
        raise _err(ConfigError, "`seeds` is empty; allowed: at least 1 seed", "seeds")
    if not algorithms:
        raise _err(ConfigError, "`algorithms` is empty; allowed: label → make(task_index, task, seed)", "algorithms")
    rows: List[Row] = []
    for algo, make in algorithms.items():
        for s in seeds:
            for ti, task in enumerate(tasks):
                if progress is not None:
                    progress(f"{algo} task {ti} seed {s}")
                pol = make(ti, task, s)
                (score,) = evaluate(
                    pol, env_fn, [task], episodes=episodes, seed=eval_seed(s), rule=rule,
                    cvar_level=cvar_level, reward=reward, max_steps=max_steps,
                )
                rows.append(
                    {
                        "algo": algo,
                        "acting": rule if isinstance(pol, Model) else "callable",
                        "task": task,
                        "task_index": ti,
                        "seed": s,
                        "epoch": epoch,
                        "episodes": score["episodes"],
                        "mean_return": score["mean_return"],
                        "cvar": score["cvar"],
                        "cvar_level": score["cvar_level"],
                    }
                )
    if out is not None:
        write_rows(rows, out)
    return rows


MAX_ROWS_BYTES = 1 << 30
"""Largest rows CSV ``read_rows`` reads (1 GiB)."""


def _path_arg(name: str, path: Any) -> str:
    """``path`` as a path string, else a ConfigError naming ``name`` (an int would be a file descriptor)."""
    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise _err(ConfigError, f"`{name}` = {path!r}; allowed: a path (str or os.PathLike)", name)
    text = os.fspath(path)
    if not isinstance(text, str) or not text or "\0" in text:
        raise _err(ConfigError, f"`{name}` = {path!r}; allowed: a non-empty path without NUL", name)
    return text


def _out_file(name: str, path: Any) -> str:
    """An output file path (not a directory), else a ConfigError naming ``name``."""
    target = _path_arg(name, path)
    if os.path.isdir(target):
        raise _err(ConfigError, f"`{name}` = {target!r} is a directory; give a file path", name)
    return target


def _row_list(rows: Any) -> List[Row]:
    """``rows`` as a list of row dicts, else a ConfigError naming ``rows``."""
    try:
        out = list(rows)
    except TypeError:
        raise _err(ConfigError, f"`rows` = {rows!r:.80}; allowed: a rows CSV path or a list of row dicts", "rows") from None
    for k, r in enumerate(out):
        if not isinstance(r, Mapping):
            raise _err(ConfigError, f"`rows[{k}]` = {r!r:.80}; allowed: a dict of a row's columns", "rows")
    return out


def write_rows(rows: Iterable[Row], path: Union[str, "os.PathLike[str]"]) -> None:
    """Writes rows as CSV (``ROW_COLUMNS`` first, then any other keys in first-seen order;
    a task that is not a string is written as JSON), through a temporary file renamed over
    ``path`` once whole: a failed write leaves nothing."""
    target = _out_file("path", path)
    rows = _row_list(rows)
    columns = list(ROW_COLUMNS)
    for r in rows:
        columns += [k for k in r if k not in columns and k != "returns"]
    tmp = f"{target}.tmp"
    try:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: (v if isinstance(v, str) or k != "task" else json.dumps(v)) for k, v in r.items()})
        os.replace(tmp, target)
    except OSError as e:
        if os.path.isfile(tmp):
            os.remove(tmp)
        raise _err(DataError, f"`path` = {target!r}: cannot write the rows ({e.strerror or e})", "path") from None


def read_rows(path: Union[str, "os.PathLike[str]"]) -> List[Row]:
    """Reads a rows CSV (``write_rows``'s, or ``mcqr-cli report``'s ``rows.csv``): integer
    columns as ``int``, other numeric cells as ``float``, the rest as strings."""
    target = _path_arg("path", path)
    try:
        # Opened without blocking (a FIFO would wait for a writer), then what was opened is checked.
        fd = os.open(target, os.O_RDONLY | os.O_NONBLOCK)
        with open(fd, "rb") as f:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise _err(DataError, f"`path` = {target!r} is not a regular file (a directory, FIFO or device)", "path")
            if st.st_size > MAX_ROWS_BYTES:
                raise _err(DataError, f"`path` = {target!r}: {st.st_size} bytes, more than a rows file's {MAX_ROWS_BYTES}", "path")
            text = f.read(MAX_ROWS_BYTES + 1).decode("utf-8")
    except OSError as e:
        raise _err(DataError, f"`path` = {target!r}: cannot read the rows ({e.strerror or e})", "path") from None
    except UnicodeDecodeError as e:
        raise _err(DataError, f"`path` = {target!r}: not UTF-8 text at byte {e.start}: not a rows CSV", "path") from None
    out = []
    reader = csv.DictReader(io.StringIO(text, newline=""))
    for r in reader:
        if None in r or any(v is None for v in r.values()):
            raise _err(DataError, f"`path` = {target!r}: line {reader.line_num} has {'more' if None in r else 'fewer'} cells than the header (a damaged rows CSV)", "path")
        row: Row = {}
        for k, v in r.items():
            k = _OLD_COLUMNS.get(k, k)
            if k in _INT_COLUMNS and v not in ("", None):
                try:
                    row[k] = int(v)
                except ValueError:
                    raise _err(DataError, f"`path` = {target!r}: line {reader.line_num}: `{k}` = {v!r} is not an integer", "path") from None
                continue
            try:
                row[k] = float(v) if k not in ("algo", "acting", "task", "eval") else v
            except (TypeError, ValueError):
                row[k] = v
        out.append(row)
    return out


def _rows(rows: Union[str, "os.PathLike[str]", Iterable[Row]]) -> List[Row]:
    if isinstance(rows, (str, os.PathLike)):
        return read_rows(rows)
    return _row_list(rows)


def _value(row: Row, metric: str) -> float:
    v = row.get(metric)
    if v in (None, ""):
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        raise _err(ConfigError, f"`metric` {metric!r} holds {v!r} in a row of {row.get('algo')!r}; allowed: a numeric column", "metric")


def _cells(rows: List[Row], algo: str, metric: str, epoch: Optional[int], acting: Optional[str]) -> List[Tuple[int, int, float]]:
    if not rows:
        raise _err(ConfigError, "`rows` is empty; allowed: the rows of an evaluation (grid, read_rows)", "rows")
    if not any(metric in r for r in rows):
        if metric in UAV_ONLY_METRICS:
            raise _err(
                ConfigError,
                f"`metric` = {metric!r} is UAV-only (only the UAV network's evaluation records it); these rows have {sorted(rows[0])}; allowed here: mean_return, cvar",
                "metric",
            )
        raise _err(ConfigError, f"`metric` = {metric!r} is no column of the rows; allowed: {sorted(k for k in rows[0] if k not in ('algo', 'acting', 'task', 'eval'))}", "metric")
    mine = [r for r in rows if r.get("algo") == algo]
    if not mine:
        raise _err(ConfigError, f"no row of algorithm {algo!r}; the rows hold {sorted({str(r.get('algo')) for r in rows})}", "algo")
    if acting is not None:
        mine = [r for r in mine if r.get("acting") == acting]
    if epoch is not None:
        mine = [r for r in mine if int(r.get("epoch", -1)) == epoch]
    if not mine:
        raise _err(ConfigError, f"no row of {algo!r} with epoch = {epoch!r} and acting = {acting!r}", "epoch" if epoch is not None else "acting")
    if metric in UAV_ONLY_METRICS and all(math.isnan(_value(r, metric)) for r in mine):
        raise _err(ConfigError, f"`metric` = {metric!r} is UAV-only, and the rows of {algo!r} have no value of it (data of another env)", "metric")
    seen: Dict[Tuple[int, int], Row] = {}
    for r in mine:
        key = (int(r["task_index"]), int(r["seed"]))
        if key in seen:
            varying = [c for c in ("epoch", "acting", "eval", "lambda") if c in r and r.get(c) != seen[key].get(c)]
            raise _err(
                ConfigError,
                f"{algo!r} has more than one row for task_index {key[0]}, seed {key[1]} (they differ in {varying or 'nothing'}); pass epoch= or acting= to pick one",
                varying[0] if varying else "rows",
            )
        seen[key] = r
    return [(t, s, _value(r, metric)) for (t, s), r in sorted(seen.items())]


def summarize(
    rows: Union[str, "os.PathLike[str]", Iterable[Row]],
    algo: str,
    metric: str = "mean_return",
    *,
    epoch: Optional[int] = None,
    acting: Optional[str] = None,
    interval: str = "banerjee",
) -> Summary:
    """One algorithm's mean of ``metric`` over its (task, seed) cells with the 95% interval
    of the crossed rule (``interval``: banerjee, the default, satterthwaite or quadrature)."""
    rows = _rows(rows)
    return _summarize(_cells(rows, algo, metric, epoch, acting), interval=interval)


def compare(
    rows: Union[str, "os.PathLike[str]", Iterable[Row]],
    a: str,
    b: str,
    metric: str = "mean_return",
    *,
    epoch: Optional[int] = None,
    acting: Optional[str] = None,
    interval: str = "banerjee",
) -> Summary:
    """The paired difference a − b of ``metric`` over the (task_index, seed) cells both
    algorithms have, with the 95% interval of the crossed tasks × seeds rule that
    ``mcqr-cli report`` applies (``mcqr_exp::stats::paired``). UAV-only metrics (AoI,
    power, violations) raise a ``ConfigError`` saying so on rows of other environments."""
    rows = _rows(rows)
    return paired_difference(
        _cells(rows, a, metric, epoch, acting), _cells(rows, b, metric, epoch, acting), interval=interval
    )
