"""Decode an M-CQR dataset (.mcap) with only the PyPI packages `mcap` and
`mcap-protobuf-support` (plus numpy): no M-CQR code involved.

    >>> from mcqr_mcap import read_dataset
    >>> ds = read_dataset("out/train/train-000.mcap")
    >>> ds["meta"]["mcqr.task"]["lambda"], ds["support"]["obs"].shape
"""

from __future__ import annotations

import json

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

TOPIC = "/dataset/transitions"
SCHEMA = "mcqr.dataset.v1.TransitionChunk"
SPLITS = {1: "support", 2: "query"}
# column -> (dtype, per-agent?, has obs_dim axis?)
COLUMNS = {
    "obs": (np.float32, True, True),
    "actions": (np.uint32, True, False),
    "reward": (np.float32, False, False),
    "next_obs": (np.float32, True, True),
    "done": (np.bool_, False, False),
    "power_w": (np.float32, True, False),
    "in_risk": (np.bool_, True, False),
    "penalty": (np.bool_, True, False),
    "served": (np.int32, True, False),
}


def read_dataset(path: str) -> dict:
    """Returns {"meta": {record: {key: value}}, "config": dict, "task": dict,
    "behaviour": dict, "support": {column: ndarray}, "query": {column: ndarray}}.
    Per-agent columns have shape (rows, agents[, obs_dim])."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        parts = {name: {c: [] for c in COLUMNS} for name in SPLITS.values()}
        shape = {}
        for schema, _channel, _message, chunk in reader.iter_decoded_messages(topics=[TOPIC]):
            assert schema.name == SCHEMA, schema.name
            split = parts[SPLITS[chunk.split]]
            shape[SPLITS[chunk.split]] = (chunk.agents, chunk.obs_dim)
            for c, (dtype, _, _) in COLUMNS.items():
                split[c].append(np.asarray(getattr(chunk, c), dtype=dtype))
    ds = {
        "meta": meta,
        "config": json.loads(meta["mcqr.env_config"]["json"]),
        "task": json.loads(meta["mcqr.task"]["json"]),
        "behaviour": json.loads(meta["mcqr.behaviour"]["json"]),
    }
    for name, cols in parts.items():
        agents, obs_dim = shape.get(name, (int(meta["mcqr.dataset"]["agents"]), int(meta["mcqr.dataset"]["obs_dim"])))
        out = {}
        for c, (dtype, per_agent, has_obs) in COLUMNS.items():
            flat = np.concatenate(cols[c]) if cols[c] else np.zeros(0, dtype=dtype)
            tail = (agents, obs_dim) if has_obs else (agents,) if per_agent else ()
            out[c] = flat.reshape((-1, *tail))
        ds[name] = out
    return ds
