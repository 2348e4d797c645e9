"""score_policy / score_baseline: Table I scoring of Python policies on a collection's test
tasks, through the same protocol (tasks, job seeds, episodes) as `mcqr-cli eval`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List

import numpy as np
import pytest

import mcqr_env
from mcqr_env import BatchEnv, EnvConfig
from typed_keys import typed_dict_keys

CFG = EnvConfig(episode_len=20)


@pytest.fixture(scope="module")
def collection(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("collection") / "data"
    mcqr_env.collect_collection(
        out, train_tasks=1, test_tasks=3, behaviour="det", seed=4, support=40, query=20, config=CFG
    )
    return out


def test_det_through_python_equals_the_rust_protocol(collection: Path, tmp_path: Path) -> None:
    rust = mcqr_env.score_baseline("det", collection, episodes=4, seeds=2, seed=3)
    assert [(r["task_index"], r["seed"]) for r in rust] == [
        (0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)
    ]
    manifest = json.loads((collection / "tasks.json").read_text())
    tasks = [e["task"] for e in manifest["test"]]
    # A Python callable that computes det's actions itself, in numpy, from the
    # observations alone (det ignores risk): it must reproduce det's rows exactly.
    order = iter([k for k in range(3) for _ in range(2)])
    state: Dict[str, Any] = {"t": CFG.episode_len}
    calls: List[Any] = []

    def policy(obs: np.ndarray) -> np.ndarray:
        calls.append(obs.shape)
        if state["t"] == CFG.episode_len:
            state["t"] = 0
            state["task"] = tasks[next(order)]
        state["t"] += 1
        return det_numpy(state["task"], obs)

    # Its rows are det's under a label of its own (the report's own labels are refused).
    rows = mcqr_env.score_policy(policy, collection, algo="det (numpy)", episodes=4, seeds=2, seed=3)
    assert relabelled(rows, "det") == rust
    # Called once per env step, all episodes of a (task, seed) job batched.
    assert len(calls) == 3 * 2 * CFG.episode_len and set(calls) == {(4, 2, 12)}
    # The rows file round-trips and records the manifest's hash.
    out = tmp_path / "rows.json"
    mcqr_env.score_policy(policy_again(tasks), collection, algo="det (numpy)", episodes=4, seeds=2,
                          seed=3, out=out)
    f = mcqr_env.read_rows(out)
    assert f["format"] == "mcqr-score-rows" and f["version"] == 1 and f["algo"] == "det (numpy)"
    same_rows(relabelled(f["rows"], "det"), rust)
    import hashlib
    assert f["data_manifest_sha256"] == hashlib.sha256((collection / "tasks.json").read_bytes()).hexdigest()
    with pytest.raises(mcqr_env.FileError) as e:
        mcqr_env.score_baseline("det", collection, episodes=2, seeds=1, out=out)
    assert e.value.field == "out" and "force=True" in str(e.value)
    mcqr_env.score_baseline("det", collection, episodes=2, seeds=1, out=out, force=True)
    assert len(mcqr_env.read_rows(out)["rows"]) == 3


def relabelled(rows: List[Dict[str, Any]], algo: str) -> List[Dict[str, Any]]:
    """The rows under another `algo` label."""
    return [{**r, "algo": algo} for r in rows]


def test_the_reports_own_labels_are_refused(collection: Path) -> None:
    # An outside policy's rows under a baseline's or a learner's label (or a learner's CVaR
    # rows) would be read as that evaluation's; a label of its own that names one is fine.
    for label in ["det", "RW", "random", "I-CQR", "m-ctde-cqr", "CTDE-CQR (CVaR 0.15)"]:
        with pytest.raises(mcqr_env.ConfigError) as e:
            mcqr_env.score_policy(lambda obs: np.zeros(obs.shape[:2], dtype=np.int64), collection,
                                  algo=label, episodes=1, seeds=1)
        assert e.value.field == "algo" and "report's own" in str(e.value), label
    rows = mcqr_env.score_policy(lambda obs: np.zeros(obs.shape[:2], dtype=np.int64), collection,
                                 algo="I-CQL (torch)", episodes=1, seeds=1, max_tasks=1)
    assert {r["algo"] for r in rows} == {"I-CQL (torch)"}


def same_rows(a: List[Dict[str, Any]], b: List[Dict[str, Any]]) -> None:
    """Equal rows, floats to 1 ulp: serde_json's float parser (without its
    float_roundtrip feature) may round the last bit of a number read back from a file."""
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            if isinstance(x[k], float):
                assert x[k] == pytest.approx(y[k], rel=1e-15, abs=0), k
            else:
                assert x[k] == y[k], k


def det_numpy(task: Dict[str, Any], obs: np.ndarray) -> np.ndarray:
    """The paper's det policy (uav_env::DetPolicy) in numpy."""
    grid, mv = CFG.grid, CFG.move_cells
    devices = np.array(task["devices"])
    agents = obs.shape[1]
    owned: List[List[int]] = [[] for _ in range(agents)]
    for d, (x, _) in enumerate(devices):
        owned[min(x * agents // grid, agents - 1)].append(d)
    owned = [o if o else list(range(len(devices))) for o in owned]
    out = np.zeros(obs.shape[:2], dtype=np.int64)
    for n in range(obs.shape[0]):
        for i in range(agents):
            x, y = int(obs[n, i, 0]), int(obs[n, i, 1])
            aoi = obs[n, i, 2:]
            target = owned[i][0]
            for d in owned[i]:
                if aoi[d] > aoi[target]:
                    target = d
            tx, ty = devices[target]
            moves = [(x, y), (min(x + mv, grid - 1), y), (max(x - mv, 0), y),
                     (x, min(y + mv, grid - 1)), (x, max(y - mv, 0))]
            dist = [(nx - tx) ** 2 + (ny - ty) ** 2 for nx, ny in moves]
            out[n, i] = target * 5 + int(np.argmin(dist))
    return out


def test_per_unit_factories_get_the_unit_and_its_train_seed(collection: Path) -> None:
    manifest = json.loads((collection / "tasks.json").read_text())
    tasks = [e["task"] for e in manifest["test"]]
    units: List[Any] = []

    def factory(k: int, s: int, train_seed: int) -> Any:
        units.append((k, s, train_seed))
        return lambda obs: det_numpy(tasks[k], obs)

    rows = mcqr_env.score_policy(factory, collection, algo="det (numpy)", episodes=4, seeds=2,
                                 seed=3, per_unit=True)
    same_rows(relabelled(rows, "det"),
              mcqr_env.score_baseline("det", collection, episodes=4, seeds=2, seed=3))
    assert [(k, s) for k, s, _ in units] == [(k, s) for k in range(3) for s in range(2)]
    assert len({t for _, _, t in units}) == 6
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.score_policy(lambda k, s, t: 3, collection, algo="x", per_unit=True)
    assert "must return a callable" in str(e.value)
    # The old name still works, alone.
    again = mcqr_env.score_policy(factory, collection, algo="det (numpy)", episodes=4, seeds=2,
                                  seed=3, per_job=True)
    same_rows(again, rows)
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.score_policy(factory, collection, algo="x", per_unit=True, per_job=True)
    assert e.value.field == "per_job" and "give per_unit alone" in str(e.value)


def policy_again(tasks: List[Dict[str, Any]]) -> Any:
    order = iter([k for k in range(3) for _ in range(2)])
    state: Dict[str, Any] = {"t": CFG.episode_len}

    def policy(obs: np.ndarray) -> np.ndarray:
        if state["t"] == CFG.episode_len:
            state["t"] = 0
            state["task"] = tasks[next(order)]
        state["t"] += 1
        return det_numpy(state["task"], obs)

    return policy


def test_rows_have_the_cli_fields(collection: Path) -> None:
    rows = mcqr_env.score_baseline("random", collection, episodes=3, seeds=1, max_tasks=2)
    assert len(rows) == 2 and rows[0]["algo"] == "RW" and rows[0]["epoch"] == 0
    assert set(rows[0]) == typed_dict_keys("_ScoreRow")
    assert rows[0]["loss"] is None and rows[1]["task"] == "test-001"


def test_bad_calls_name_the_argument(collection: Path, tmp_path: Path) -> None:
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.score_baseline("det", collection, max_tasks=4)
    assert e.value.field == "max_tasks" and "1..=3" in str(e.value)
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.score_baseline("det", collection, seeds=0)
    assert e.value.field == "seeds"
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.score_policy("det", collection, algo="x")  # type: ignore[arg-type]
    assert e.value.field == "policy" and "score_baseline" in str(e.value)
    with pytest.raises(mcqr_env.ConfigError) as e:
        mcqr_env.score_baseline("greedy", collection)
    assert e.value.field == "baseline"
    with pytest.raises(mcqr_env.DatasetError) as d:
        mcqr_env.score_baseline("det", tmp_path)
    assert "not a finished collection" in str(d.value)

    def broken(obs: np.ndarray) -> np.ndarray:
        raise KeyError("policy bug")

    with pytest.raises(KeyError, match="policy bug"):
        mcqr_env.score_policy(broken, collection, algo="broken", episodes=2, seeds=1)

    def wrong_shape(obs: np.ndarray) -> np.ndarray:
        return np.zeros(3, dtype=np.int64)

    with pytest.raises(mcqr_env.ActionError):
        mcqr_env.score_policy(wrong_shape, collection, algo="w", episodes=2, seeds=1)


def test_a_tampered_collection_is_refused(collection: Path, tmp_path: Path) -> None:
    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(collection, copy)
    f = copy / "test" / "test-001.mcap"
    b = bytearray(f.read_bytes())
    b[len(b) // 2] ^= 1
    f.write_bytes(bytes(b))
    with pytest.raises(mcqr_env.DatasetError) as e:
        mcqr_env.score_baseline("det", copy, episodes=2, seeds=1)
    assert "test-001.mcap" in str(e.value) and "sha256" in str(e.value)
    # Only the scored tasks are checked.
    assert mcqr_env.score_baseline("det", copy, episodes=2, seeds=1, max_tasks=1)


def test_collect_collection(tmp_path: Path) -> None:
    out = tmp_path / "c"
    m = mcqr_env.collect_collection(out, train_tasks=1, test_tasks=1, behaviour="random",
                                    support=10, query=10, config=CFG, collection_penalty=1100)
    assert m["complete"] and m["version"] == 2 and m["collection_penalty"] == 1100
    ds = mcqr_env.load_dataset(out / m["test"][0]["file"])
    assert ds["meta"]["collection_penalty"] == 1100 and ds["config"].penalty == 300
    with pytest.raises(mcqr_env.FileError) as e:
        mcqr_env.collect_collection(out, train_tasks=1, test_tasks=1, support=10, query=10)
    assert e.value.field == "out"
    with pytest.raises(mcqr_env.ConfigError) as c:
        mcqr_env.collect_collection(out, test_tasks=0, force=True)
    assert c.value.field == "test_tasks"
    # A collection penalty under which a reward would not be finite is refused, naming it,
    # before anything is written.
    fresh = tmp_path / "huge"
    with pytest.raises(mcqr_env.ConfigError) as h:
        mcqr_env.collect_collection(fresh, train_tasks=1, test_tasks=1, behaviour="random",
                                    support=10, query=10, config=CFG, collection_penalty=1e39)
    assert h.value.field == "collection_penalty"
    assert not (fresh / "tasks.json").exists()
