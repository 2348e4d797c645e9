"""A dataset written by `mcqr-cli collect` decodes in Python with only the PyPI
packages `mcap` and `mcap-protobuf-support`.

Run (after `cargo build --release -p mcqr-cli`):
    python -m pytest -W error crates/uav-env/tests/python
The CLI is taken from $MCQR_CLI, else release/mcqr-cli of the checkout's cargo target
directory: $CARGO_TARGET_DIR if set (relative to the checkout root if relative), else the
`target_directory` that `cargo metadata` reports, else target/.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from mcqr_mcap import read_dataset  # noqa: E402

ROOT = Path(__file__).resolve().parents[4]


def target_dir() -> Path:
    env = os.environ.get("CARGO_TARGET_DIR")
    if env:
        return ROOT / env  # an absolute $CARGO_TARGET_DIR replaces ROOT
    try:
        r = subprocess.run(
            ["cargo", "metadata", "--format-version", "1", "--no-deps"],
            cwd=ROOT, capture_output=True, text=True, timeout=60,
        )
        if r.returncode == 0:
            return Path(json.loads(r.stdout)["target_directory"])
    except (OSError, subprocess.TimeoutExpired, ValueError, KeyError):
        pass
    return ROOT / "target"


def cli() -> str:
    exe = os.environ.get("MCQR_CLI") or str(target_dir() / "release" / "mcqr-cli")
    if not Path(exe).is_file():
        pytest.fail(f"mcqr-cli not found at {exe}: run `cargo build --release -p mcqr-cli` or set MCQR_CLI")
    return exe


@pytest.fixture(scope="module")
def collection(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("collect")
    cfg = out / "tiny.json"
    cfg.write_text(json.dumps({"episode_len": 20, "uavs": 3, "devices": 4}))
    subprocess.run(
        [cli(), "collect", "--train-tasks", "2", "--test-tasks", "1", "--seed", "5",
         "--support", "130", "--query", "70", "--behaviour", "eps-det:0.2",
         "--config", str(cfg), "--out", str(out / "data")],
        check=True, capture_output=True, text=True,
    )
    return out / "data"


def test_the_readme_lines_decode_a_dataset(collection):
    # The few lines the README shows.
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(collection / "train" / "train-000.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        chunks = [msg for _, _, _, msg in reader.iter_decoded_messages(topics=["/dataset/transitions"])]
    assert meta["mcqr.dataset"]["format_version"] == "1"
    assert sum(c.rows for c in chunks if c.split == 1) == 130
    assert sum(c.rows for c in chunks if c.split == 2) == 70
    assert chunks[0].rows == 20  # one message per episode length of rows
    assert type(chunks[0]).DESCRIPTOR.full_name == "mcqr.dataset.v1.TransitionChunk"


def test_every_column_decodes_with_the_right_shape_and_values(collection):
    ds = read_dataset(str(collection / "train" / "train-001.mcap"))
    m = ds["meta"]["mcqr.dataset"]
    assert m["format"] == "mcqr-dataset" and m["schema"] == "mcqr.dataset.v1.TransitionChunk"
    assert (m["support_size"], m["query_size"], m["agents"], m["obs_dim"]) == ("130", "70", "3", "6")
    assert ds["config"]["episode_len"] == 20 and ds["config"]["uavs"] == 3
    assert ds["behaviour"] == {"kind": "eps-det", "epsilon": 0.2}
    assert len(ds["task"]["devices"]) == 4
    manifest = json.loads((collection / "tasks.json").read_text())
    assert manifest["train"][1]["task"] == ds["task"]
    assert int(m["seed"]) == manifest["train"][1]["seed"]

    s, q = ds["support"], ds["query"]
    assert s["obs"].shape == (130, 3, 6) and s["next_obs"].shape == (130, 3, 6)
    assert s["actions"].shape == (130, 3) and s["reward"].shape == (130,)
    assert q["obs"].shape == (70, 3, 6) and q["served"].shape == (70, 3)
    # Episodes of 20 steps, back to back: support rows 0..129, query rows 130..199.
    assert np.flatnonzero(s["done"]).tolist() == list(range(19, 130, 20))
    assert np.flatnonzero(q["done"]).tolist() == [9, 29, 49, 69]
    # Next observation of a row is the observation of the next row within an episode.
    cont = ~s["done"][:-1]
    assert np.array_equal(s["next_obs"][:-1][cont], s["obs"][1:][cont])
    # Values in range: actions < 5 (D + 1), served in -1..D-1, power only when serving.
    assert s["actions"].max() < 25 and s["served"].min() >= -1 and s["served"].max() < 4
    assert np.all((s["power_w"] > 0) == (s["served"] >= 0))
    assert np.all(s["reward"] < 0)
    assert not np.any(s["penalty"] & ~s["in_risk"])


def test_statistics_match_dataset_info(collection):
    path = collection / "test" / "test-000.mcap"
    info = json.loads(subprocess.run([cli(), "dataset", "info", "--json", str(path)],
                                     check=True, capture_output=True, text=True).stdout)
    ds = read_dataset(str(path))
    r = ds["support"]["reward"].astype(np.float64)
    returns = r[: 120].reshape(6, 20).sum(axis=1)
    assert info["support"]["episodes"] == 6
    assert info["support"]["mean_return"] == pytest.approx(returns.mean(), rel=1e-9)
    assert info["meta"]["task"] == ds["task"]
