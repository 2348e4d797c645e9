"""The M-CQR learners (Eldeeb & Alves) for Python: CQL + QR-DQN + VDN + MAML.

The learners are the Rust crate ``cqr-learn``, compiled into the private module
``mcqr_learn._native``: ``fit`` and ``meta_fit`` run the code of ``mcqr-cli train`` and
``mcqr-cli meta-train`` (the same data, settings and seed give the same checkpoint bytes),
``finetune`` the meta-test's fine-tune, and a ``Model`` acts greedily on the mean or the
CVaR of its quantiles and reads and writes the checkpoints the CLI reads.

>>> import mcqr_learn
>>> model = mcqr_learn.fit("data", "ctde-cqr", epochs=20, progress=False)  # doctest: +SKIP
>>> model.act(obs, rule="cvar:0.15")  # doctest: +SKIP
array([3, 17])
"""

from mcqr_learn._native import (
    CheckpointError,
    ConfigError,
    DataError,
    DivergedError,
    McqrLearnError,
    Model,
    RunError,
    ShapeError,
    __version__,
    finetune,
    fit,
    meta_fit,
)

#: The six plain algorithms ``fit`` trains.
PLAIN_ALGORITHMS = ("i-dqn", "ctde-dqn", "i-cql", "ctde-cql", "i-cqr", "ctde-cqr")
#: The four meta algorithms ``meta_fit`` trains.
META_ALGORITHMS = ("m-i-cql", "m-ctde-cql", "m-i-cqr", "m-ctde-cqr")

__all__ = [
    "META_ALGORITHMS",
    "PLAIN_ALGORITHMS",
    "CheckpointError",
    "ConfigError",
    "DataError",
    "DivergedError",
    "McqrLearnError",
    "Model",
    "RunError",
    "ShapeError",
    "__version__",
    "finetune",
    "fit",
    "meta_fit",
]
