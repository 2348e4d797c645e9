"""The M-CQR learners (Eldeeb & Alves) for Python: CQL + QR-DQN + VDN + MAML.

The learners are the Rust crate ``cqr-learn``, compiled into the private module
``mcqr_learn._native``: ``fit`` and ``meta_fit`` run the code of ``mcqr-cli train`` and
``mcqr-cli meta-train`` (the same data, settings and seed give the same checkpoint bytes),
``finetune`` the meta-test's fine-tune, and a ``Model`` acts greedily on the mean or the
CVaR of its quantiles and reads and writes the checkpoints the CLI reads. ``evaluate`` and
``grid`` score models (or any behaviour callable) on a PettingZoo ``ParallelEnv``, and
``summarize`` and ``compare`` give the crossed tasks × seeds intervals of ``mcqr-cli report``.

>>> import mcqr_learn
>>> model = mcqr_learn.fit("data", "ctde-cqr", epochs=20, progress=False)  # doctest: +SKIP
>>> model.act(obs, rule="cvar:0.15")  # doctest: +SKIP
array([3, 17])
"""

import ctypes
import platform
import sys


def _fixed_malloc_thresholds() -> None:
    """Fixes glibc malloc's mmap and trim thresholds, as ``mcqr-cli`` does first in ``main``.

    glibc adapts them to the order of the first frees; a learner step frees and re-allocates
    buffers of ≈ 0.3 MB, and under the adaptive thresholds those may go back to the kernel
    every step (page faults: ≈ 20% more CPU time per epoch than the CLI). Under 32 MB the heap
    serves every allocation, and up to 64 MB of free heap stays mapped. Elsewhere (not Linux
    with glibc) nothing is changed.
    """
    if not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc":
        return
    try:
        libc = ctypes.CDLL(None)
        m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
        libc.mallopt(m_mmap_threshold, 32 << 20)
        libc.mallopt(m_trim_threshold, 64 << 20)
    except (OSError, AttributeError):  # no mallopt: the allocator keeps its defaults
        pass


_fixed_malloc_thresholds()

from mcqr_learn._native import (  # noqa: E402 (after the allocator settings)
    CheckpointError,
    ConfigError,
    DataError,
    DivergedError,
    SCORE_KEYS,
    McqrLearnError,
    Model,
    RunError,
    ShapeError,
    Summary,
    __version__,
    cvar,
    finetune,
    fit,
    meta_fit,
)
from mcqr_learn.evaluate import (  # noqa: E402
    ROW_COLUMNS,
    UAV_ONLY_METRICS,
    compare,
    evaluate,
    grid,
    read_rows,
    summarize,
    write_rows,
)

#: The six plain algorithms ``fit`` trains.
PLAIN_ALGORITHMS = ("i-dqn", "ctde-dqn", "i-cql", "ctde-cql", "i-cqr", "ctde-cqr")
#: The four meta algorithms ``meta_fit`` trains.
META_ALGORITHMS = ("m-i-cql", "m-ctde-cql", "m-i-cqr", "m-ctde-cqr")

__all__ = [
    "META_ALGORITHMS",
    "PLAIN_ALGORITHMS",
    "ROW_COLUMNS",
    "SCORE_KEYS",
    "UAV_ONLY_METRICS",
    "CheckpointError",
    "ConfigError",
    "DataError",
    "DivergedError",
    "McqrLearnError",
    "Model",
    "RunError",
    "ShapeError",
    "Summary",
    "__version__",
    "compare",
    "cvar",
    "evaluate",
    "finetune",
    "fit",
    "grid",
    "meta_fit",
    "read_rows",
    "summarize",
    "write_rows",
]
