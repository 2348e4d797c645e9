"""M-CQR's UAV-assisted IoT network (Eldeeb & Alves) for Python.

The environment is the Rust crate ``uav-env``, compiled into the private module
``mcqr_env._native``; this package re-exports it with type stubs and adds a PettingZoo
``ParallelEnv`` wrapper.

>>> import mcqr_env
>>> task = mcqr_env.sample_tasks(1, seed=7)[0]
>>> env = mcqr_env.UavEnv(task, seed=42)
>>> obs, info = env.reset(seed=42)
>>> obs.shape
(2, 12)
>>> obs, reward, terminated, truncated, info = env.step([0, 0])
>>> bool(reward < 0)
True
"""

from mcqr_env._native import (
    ActionError,
    BatchEnv,
    ConcurrencyError,
    ConfigError,
    DatasetError,
    EnvConfig,
    EpisodeOverError,
    FileError,
    McqrError,
    ParseError,
    ShapeError,
    StepInfo,
    Task,
    TaskError,
    UavEnv,
    __version__,
    collect_collection,
    collect_dataset,
    evaluate,
    load_dataset,
    load_tasks,
    read_rows,
    sample_tasks,
    save_tasks,
    score_baseline,
    score_policy,
)
from mcqr_env.datasets import DatasetWriter, write_collection, write_dataset
from mcqr_env.minari_io import export_minari, import_minari
from mcqr_env.parallel import UavParallelEnv, parallel_env
from mcqr_env.record import record

#: The paper's configuration (Eldeeb & Alves §IV); ``EnvConfig`` is immutable.
PAPER: EnvConfig = EnvConfig.paper()

__all__ = [
    "PAPER",
    "ActionError",
    "BatchEnv",
    "ConcurrencyError",
    "ConfigError",
    "DatasetError",
    "DatasetWriter",
    "EnvConfig",
    "EpisodeOverError",
    "FileError",
    "McqrError",
    "ParseError",
    "ShapeError",
    "StepInfo",
    "Task",
    "TaskError",
    "UavEnv",
    "UavParallelEnv",
    "__version__",
    "collect_collection",
    "collect_dataset",
    "evaluate",
    "export_minari",
    "import_minari",
    "load_dataset",
    "load_tasks",
    "parallel_env",
    "read_rows",
    "record",
    "sample_tasks",
    "save_tasks",
    "score_baseline",
    "score_policy",
    "write_collection",
    "write_dataset",
]
