"""Type stubs of the compiled module ``mcqr_learn._native`` (import ``mcqr_learn``)."""

import os
import pathlib
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
#: The scores of the UAV network's rows, in their order.
SCORE_KEYS: List[str]

PathLike = Union[str, "os.PathLike[str]"]
#: A task's data: a dataset file, a dict from ``mcqr_env.load_dataset`` (``support``,
#: ``query``, ``meta``), ``{"support": arrays, "query": arrays}``, or one dict of arrays
#: (``obs``, ``actions``, ``reward``, ``next_obs``, ``done``; both splits).
TaskLike = Union[PathLike, Mapping[str, Any]]
#: ``fit``'s and ``meta_fit``'s data: a collection directory (its train tasks), one task,
#: or a list of tasks.
DataLike = Union[PathLike, Mapping[str, Any], Sequence[TaskLike]]
#: One epoch's record: ``epoch``, ``loss``, ``td``, ``conservative``, ``query_loss``,
#: ``query_td``, ``query_conservative`` (not for a fine-tune), ``grad_norm``, ``steps``,
#: ``tasks``.
EpochRecord = Dict[str, Any]
#: Called after every epoch with its record; returning ``False`` stops the run there.
Callback = Callable[[EpochRecord], Optional[bool]]

class McqrLearnError(ValueError):
    """Base class of every mcqr_learn error."""

    field: Optional[str]
    path: Optional[str]

class ConfigError(McqrLearnError):
    """A setting or argument is out of its allowed range."""

class DataError(McqrLearnError):
    """Training data are unusable (files, empty splits, shapes, actions, values)."""

class CheckpointError(McqrLearnError):
    """A checkpoint cannot be read or does not fit the data."""

class ShapeError(McqrLearnError):
    """Observations do not have the shape the networks take."""

class DivergedError(McqrLearnError):
    """Training stopped on a non-finite loss, gradient or weight."""

class RunError(McqrLearnError):
    """The run directory cannot be used."""

class Model:
    """Trained networks of every agent and the algorithm that trained them."""

    @staticmethod
    def load(path: PathLike) -> "Model": ...
    def save(self, path: PathLike) -> None: ...
    def act(self, obs: npt.ArrayLike, rule: str = "mean") -> npt.NDArray[np.int64]: ...
    def q_values(self, obs: npt.ArrayLike, rule: str = "mean") -> npt.NDArray[np.float32]: ...
    def quantiles(self, obs: npt.ArrayLike) -> npt.NDArray[np.float32]: ...
    @property
    def algorithm(self) -> str: ...
    @property
    def agents(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def num_actions(self) -> int: ...
    @property
    def quantiles_per_action(self) -> int: ...
    @property
    def hidden(self) -> List[int]: ...
    @property
    def metadata(self) -> Any: ...
    @property
    def history(self) -> List[EpochRecord]: ...
    @property
    def run_dir(self) -> Optional[pathlib.Path]: ...

class Summary:
    """Mean and 95% interval of μ under the crossed tasks × seeds rule (``mcqr-cli report``'s)."""

    @property
    def mean(self) -> float: ...
    @property
    def ci95(self) -> float: ...
    @property
    def lo(self) -> float: ...
    @property
    def hi(self) -> float: ...
    @property
    def p_value(self) -> float: ...
    @property
    def df(self) -> float: ...
    @property
    def tasks(self) -> int: ...
    @property
    def seeds(self) -> int: ...
    @property
    def n(self) -> int: ...
    @property
    def dropped(self) -> int: ...
    @property
    def rule(self) -> str: ...
    @property
    def design(self) -> str: ...
    def basis(self) -> str: ...
    def format(self, digits: int = 3) -> str: ...

#: A cell of the crossed design: (task_index, seed, value).
Cell = Tuple[int, int, float]

def summarize(cells: Sequence[Cell], *, interval: str = "banerjee") -> Summary: ...
def paired_difference(a: Sequence[Cell], b: Sequence[Cell], *, interval: str = "banerjee") -> Summary: ...
def cvar(returns: Sequence[float], cvar_level: float = 0.15, *, beta: Optional[float] = None) -> float: ...
def fit(
    data: DataLike,
    algo: str = "ctde-cqr",
    epochs: Optional[int] = None,
    *,
    lr: Optional[float] = None,
    batch_size: Optional[int] = None,
    seed: Optional[int] = None,
    hidden: Optional[Sequence[int]] = None,
    convention: str = "paper",
    cql_weight: Optional[float] = None,
    td_loss: Optional[str] = None,
    num_actions: Optional[int] = None,
    out: Optional[PathLike] = None,
    resume: bool = False,
    progress: bool = True,
    callback: Optional[Callback] = None,
    alpha: Optional[float] = None,
) -> Model: ...
def meta_fit(
    tasks: DataLike,
    algo: str = "m-ctde-cqr",
    epochs: Optional[int] = None,
    *,
    mode: str = "fd-hvp",
    budget: str = "whole-set",
    outer_loss: str = "adapted",
    tasks_per_epoch: Optional[int] = None,
    inner_steps: Optional[int] = None,
    inner_lr: Optional[float] = None,
    meta_lr: Optional[float] = None,
    batch_size: Optional[int] = None,
    fd_eps: Optional[float] = None,
    seed: Optional[int] = None,
    hidden: Optional[Sequence[int]] = None,
    convention: str = "paper",
    cql_weight: Optional[float] = None,
    td_loss: Optional[str] = None,
    num_actions: Optional[int] = None,
    out: Optional[PathLike] = None,
    resume: bool = False,
    progress: bool = True,
    callback: Optional[Callback] = None,
    alpha: Optional[float] = None,
) -> Model: ...
def finetune(
    model: Model,
    data: DataLike,
    epochs: Optional[int] = None,
    *,
    seed: Optional[int] = None,
    lr: Optional[float] = None,
    batch_size: Optional[int] = None,
    convention: str = "paper",
    cql_weight: Optional[float] = None,
    td_loss: Optional[str] = None,
    optimiser: str = "one",
    target: str = "copy",
    rows: str = "support-query",
    num_actions: Optional[int] = None,
    progress: bool = True,
    callback: Optional[Callback] = None,
    alpha: Optional[float] = None,
) -> Model: ...
