"""Type stubs of the compiled module ``mcqr_env._native`` (checked with mypy.stubtest)."""

import os
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, TypedDict, Union, final

from typing_extensions import Self

import numpy as np
import numpy.typing as npt

__all__ = [
    "McqrError",
    "ConfigError",
    "TaskError",
    "ActionError",
    "ShapeError",
    "EpisodeOverError",
    "ParseError",
    "FileError",
    "DatasetError",
    "ConcurrencyError",
    "EnvConfig",
    "Task",
    "UavEnv",
    "StepInfo",
    "BatchEnv",
    "sample_tasks",
    "load_tasks",
    "save_tasks",
    "evaluate",
    "load_dataset",
    "collect_dataset",
    "collect_collection",
    "_write_generic",
    "_write_generic_collection",
    "score_policy",
    "score_baseline",
    "read_rows",
    "__version__",
]

__version__: str

_Path = Union[str, "os.PathLike[str]"]
_Actions = Union[Sequence[int], npt.NDArray[np.integer[Any]]]
_F32 = npt.NDArray[np.float32]
_F64 = npt.NDArray[np.float64]
_Bool = npt.NDArray[np.bool_]
_I32 = npt.NDArray[np.int32]

class McqrError(ValueError):
    """Base class of every mcqr_env error; ``field`` names the offending field or
    argument (or is None), ``path`` the file involved (or None)."""

    field: Optional[str]
    path: Optional[str]

class ConfigError(McqrError): ...
class TaskError(McqrError): ...
class ActionError(McqrError): ...
class ShapeError(McqrError): ...
class EpisodeOverError(McqrError): ...
class ParseError(McqrError): ...
class FileError(McqrError): ...
class DatasetError(McqrError): ...
class ConcurrencyError(McqrError): ...

@final
class EnvConfig:
    """Immutable configuration of the UAV network; every field defaults to the paper's
    value. Bad values raise ``ConfigError`` naming the field."""

    def __new__(cls, **fields: Any) -> Self: ...
    @staticmethod
    def paper() -> EnvConfig: ...
    @staticmethod
    def preset(name: str) -> EnvConfig: ...
    @staticmethod
    def from_dict(d: Dict[str, Any]) -> EnvConfig: ...
    @staticmethod
    def from_toml(text: str) -> EnvConfig: ...
    @staticmethod
    def from_json(text: str) -> EnvConfig: ...
    @staticmethod
    def from_file(path: _Path) -> EnvConfig: ...
    @classmethod
    def fields(cls) -> List[str]: ...
    def replace(self, **fields: Any) -> EnvConfig: ...
    def to_dict(self) -> Dict[str, Any]: ...
    def to_toml(self) -> str: ...
    def to_json(self) -> str: ...
    def save(self, path: _Path) -> None: ...
    @property
    def num_actions(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def grid(self) -> int: ...
    @property
    def cell_m(self) -> float: ...
    @property
    def devices(self) -> int: ...
    @property
    def uavs(self) -> int: ...
    @property
    def altitude_m(self) -> float: ...
    @property
    def move_cells(self) -> int: ...
    @property
    def episode_len(self) -> int: ...
    @property
    def aoi_max(self) -> int: ...
    @property
    def bandwidth_hz(self) -> float: ...
    @property
    def packet_bits(self) -> float: ...
    @property
    def noise_w(self) -> float: ...
    @property
    def gain_ref(self) -> float: ...
    @property
    def risk_w(self) -> int: ...
    @property
    def risk_h(self) -> int: ...
    @property
    def p_risk(self) -> float: ...
    @property
    def penalty(self) -> float: ...
    @property
    def fading(self) -> str: ...
    @property
    def p_max_w(self) -> float: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> Tuple[Any, Tuple[str]]: ...

@final
class Task:
    """One environment of the task distribution: device cells, risk-region origin and
    λ (``lambda`` in dicts and files), plus optional per-device AoI weights."""

    def __new__(
        cls,
        devices: Sequence[Sequence[int]],
        risk_origin: Sequence[int],
        lambda_: float,
        weights: Optional[Sequence[float]] = None,
    ) -> Self: ...
    @property
    def devices(self) -> List[Tuple[int, int]]: ...
    @property
    def risk_origin(self) -> Tuple[int, int]: ...
    @property
    def lambda_(self) -> float: ...
    @property
    def weights(self) -> Optional[List[float]]: ...
    def validate(self, config: Optional[EnvConfig] = None) -> None: ...
    def to_dict(self) -> Dict[str, Any]: ...
    @staticmethod
    def from_dict(d: Dict[str, Any]) -> Task: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str, config: Optional[EnvConfig] = None) -> Task: ...
    @staticmethod
    def from_file(path: _Path, config: Optional[EnvConfig] = None) -> Task: ...
    def save(self, path: _Path) -> None: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]: ...

@final
class StepInfo:
    """Per-step diagnostics, one entry per UAV."""

    @property
    def power_w(self) -> _F64: ...
    @property
    def in_risk(self) -> _Bool: ...
    @property
    def penalty(self) -> _Bool: ...
    @property
    def served(self) -> _I32: ...
    @property
    def lost(self) -> _Bool: ...
    @property
    def aoi_mean(self) -> float: ...
    @property
    def t(self) -> int: ...
    def to_dict(self) -> Dict[str, Any]: ...

@final
class UavEnv:
    """The UAV network for one task; ``step`` returns
    ``(obs, reward, terminated, truncated, info)``."""

    def __new__(
        cls, task: Optional[Task] = None, config: Optional[EnvConfig] = None, seed: int = ...
    ) -> Self: ...
    @property
    def config(self) -> EnvConfig: ...
    @property
    def task(self) -> Task: ...
    @property
    def num_agents(self) -> int: ...
    @property
    def agents(self) -> List[str]: ...
    @property
    def num_actions(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def episode_len(self) -> int: ...
    @property
    def t(self) -> int: ...
    @property
    def uav_cells(self) -> List[Tuple[int, int]]: ...
    @property
    def aoi(self) -> List[int]: ...
    def reset(self, seed: Optional[int] = None) -> Tuple[_F32, StepInfo]: ...
    def reset_to(self, cells: Sequence[Tuple[int, int]], seed: int = ...) -> Tuple[_F32, StepInfo]: ...
    def step(self, actions: _Actions) -> Tuple[_F32, float, bool, bool, StepInfo]: ...
    def observe(self) -> _F32: ...
    def state(self) -> _F32: ...
    def snapshot(self) -> str: ...
    def restore(self, snapshot: str) -> None: ...

@final
class BatchEnv:
    """``n`` environments stepped per call into preallocated numpy arrays (overwritten
    in place), with auto-reset; the GIL is released while stepping."""

    def __new__(
        cls,
        n: int,
        tasks: Union[Task, Sequence[Task], None] = None,
        seed: int = ...,
        config: Optional[EnvConfig] = None,
        task_seed: Optional[int] = None,
    ) -> Self: ...
    def reset(self, seed: Optional[int] = None) -> _F32: ...
    def step(self, actions: _Actions) -> Tuple[_F32, _F64, _Bool]: ...
    def states(self, out: Optional[_F32] = None) -> _F32: ...
    def __len__(self) -> int: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def num_agents(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def num_actions(self) -> int: ...
    @property
    def config(self) -> EnvConfig: ...
    @property
    def tasks(self) -> List[Task]: ...
    @property
    def t(self) -> npt.NDArray[np.uint32]: ...
    @property
    def obs(self) -> _F32: ...
    @property
    def final_obs(self) -> _F32: ...
    @property
    def rewards(self) -> _F64: ...
    @property
    def dones(self) -> _Bool: ...
    @property
    def power_w(self) -> _F64: ...
    @property
    def in_risk(self) -> _Bool: ...
    @property
    def penalty(self) -> _Bool: ...
    @property
    def served(self) -> _I32: ...
    @property
    def aoi_mean(self) -> _F64: ...

class _UavMetrics(TypedDict):
    power_dbm: Optional[float]
    power_dbm_mean_of_tx: Optional[float]
    power_dbm_all_steps: Optional[float]
    transmissions: int
    tx_per_step: float
    violation_pct: float
    penalties: int

class _Metrics(TypedDict):
    episodes: int
    returns: _F64
    mean_return: float
    normalized_return: float
    cvar_alpha: float
    cvar: float
    normalized_cvar: float
    aoi: float
    power_dbm: Optional[float]
    power_dbm_mean_of_tx: Optional[float]
    power_dbm_all_steps: Optional[float]
    tx_per_step: float
    violation_pct: float
    per_uav: List[_UavMetrics]

# Functional form: `lambda` is a keyword.
_ScoreRow = TypedDict(
    "_ScoreRow",
    {
        "algo": str,
        "task": str,
        "task_index": int,
        "lambda": float,
        "seed": int,
        "epoch": int,
        "loss": Optional[float],
        "mean_return": float,
        "normalized_return": float,
        "cvar": float,
        "normalized_cvar": float,
        "aoi": float,
        "power_dbm": Optional[float],
        "violation_pct": float,
        "power_dbm_mean_of_tx": Optional[float],
        "power_dbm_all_steps": Optional[float],
        "tx_per_step": float,
    },
)

class _RowsFile(TypedDict):
    format: str
    version: int
    algo: str
    data_manifest_sha256: str
    rows: List[_ScoreRow]

class _SplitColumns(TypedDict):
    obs: _F32
    actions: npt.NDArray[np.int64]
    reward: _F32
    next_obs: _F32
    done: _Bool
    state: _F32
    next_state: _F32

class _Split(_SplitColumns, total=False):
    # The UAV step info: in UAV datasets only.
    power_w: _F32
    in_risk: _Bool
    penalty: _Bool
    served: _I32

class _Dataset(TypedDict):
    support: _Split
    query: _Split
    meta: Dict[str, Any]
    shape: Dict[str, int]
    config: Optional[EnvConfig]
    task: Optional[Task]

_Policy = Union[str, Callable[[_F32], _Actions]]

def sample_tasks(n: int, seed: int = ..., config: Optional[EnvConfig] = None) -> List[Task]: ...
def load_tasks(path: _Path, config: Optional[EnvConfig] = None) -> List[Task]: ...
def save_tasks(path: _Path, tasks: Sequence[Task]) -> None: ...
def evaluate(
    policy: _Policy,
    task: Task,
    episodes: int = ...,
    seed: int = ...,
    cvar_level: Optional[float] = None,
    config: Optional[EnvConfig] = None,
    *,
    alpha: Optional[float] = None,
) -> _Metrics: ...
def load_dataset(path: _Path) -> _Dataset: ...
def _write_generic(
    path: _Path,
    support: Dict[str, Any],
    query: Dict[str, Any],
    meta: str,
    force: bool = False,
) -> None: ...
def _write_generic_collection(
    out: _Path,
    train: Sequence[Tuple[Dict[str, Any], Dict[str, Any], str]],
    test: Sequence[Tuple[Dict[str, Any], Dict[str, Any], str]],
    force: bool = False,
) -> Any: ...
def collect_dataset(
    path: _Path,
    task: Task,
    behaviour: str = "det",
    seed: int = ...,
    support: int = ...,
    query: int = ...,
    config: Optional[EnvConfig] = None,
    name: Optional[str] = None,
    force: bool = False,
) -> None: ...
def collect_collection(
    out: _Path,
    *,
    train_tasks: int = ...,
    test_tasks: int = ...,
    behaviour: str = "eps-det:0.3",
    seed: int = ...,
    support: int = ...,
    query: int = ...,
    config: Optional[EnvConfig] = None,
    collection_penalty: Optional[float] = None,
    force: bool = False,
) -> Dict[str, Any]: ...
def score_policy(
    policy: Union[Callable[[_F32], _Actions], Callable[[int, int, int], Callable[[_F32], _Actions]]],
    data_dir: _Path,
    *,
    algo: str,
    episodes: int = ...,
    seeds: int = ...,
    seed: int = ...,
    cvar_level: Optional[float] = None,
    out: Optional[_Path] = None,
    max_tasks: Optional[int] = None,
    force: bool = False,
    per_unit: bool = False,
    alpha: Optional[float] = None,
    per_job: Optional[bool] = None,
) -> List[_ScoreRow]: ...
def score_baseline(
    baseline: str,
    data_dir: _Path,
    *,
    episodes: int = ...,
    seeds: int = ...,
    seed: int = ...,
    cvar_level: Optional[float] = None,
    out: Optional[_Path] = None,
    max_tasks: Optional[int] = None,
    force: bool = False,
    algo: Optional[str] = None,
    alpha: Optional[float] = None,
) -> List[_ScoreRow]: ...
def read_rows(path: _Path) -> _RowsFile: ...
