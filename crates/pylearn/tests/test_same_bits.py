"""`fit` and `meta_fit` are `mcqr-cli train` and `mcqr-cli meta-train`: the same collection,
settings and seed give run directories whose files are the same bytes (all but
`profile.json`, which records the run's CPU time), and each side reads the other's
checkpoints."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Dict, List

import numpy as np
import pytest

import mcqr_learn

#: Files of a run directory that must agree byte for byte.
SAME = ["config.json", "status.json", "metrics.jsonl", "last.ckpt", "best.ckpt"]


def files(run: Path) -> Dict[str, bytes]:
    """Every file of a run directory but its profile, by relative path."""
    return {
        str(p.relative_to(run)): p.read_bytes()
        for p in sorted(run.rglob("*"))
        if p.is_file() and p.name != "profile.json"
    }


def assert_same_run(a: Path, b: Path) -> None:
    fa, fb = files(a), files(b)
    for name in SAME:
        assert name in fa and name in fb, name
    assert sorted(fa) == sorted(fb)
    differing = [n for n in fa if fa[n] != fb[n]]
    assert differing == [], f"files differ: {differing}"


def run_cli(cli: str, args: List[str]) -> None:
    subprocess.run([cli, *args, "--quiet"], check=True, capture_output=True)


@pytest.mark.parametrize("algo", ["ctde-cqr", "i-cql", "i-dqn"])
def test_fit_is_mcqr_cli_train(cli: str, collection: Path, tmp_path: Path, algo: str) -> None:
    # α only where there is a conservative term (the CLI refuses a flag with no effect).
    alpha = ["--cql-weight", "0.5"] if "dqn" not in algo else []
    settings = ["--algo", algo, "--epochs", "2", "--lr", "3e-4", "--batch-size", "32",
                "--seed", "11", "--hidden", "16,16", *alpha]
    run_cli(cli, ["train", "--data", str(collection), *settings, "--out", str(tmp_path / "cli")])
    model = mcqr_learn.fit(
        collection, algo, 2, lr=3e-4, batch_size=32, seed=11, hidden=[16, 16],
        out=tmp_path / "py", progress=False, **({"cql_weight": 0.5} if alpha else {}),
    )
    assert_same_run(tmp_path / "cli", tmp_path / "py")
    assert model.run_dir == tmp_path / "py"
    # The model is the run's last θ: saving it writes last.ckpt's bytes.
    model.save(tmp_path / "saved.ckpt")
    assert (tmp_path / "saved.ckpt").read_bytes() == (tmp_path / "cli" / "last.ckpt").read_bytes()
    # The history is metrics.jsonl's.
    lines = (tmp_path / "cli" / "metrics.jsonl").read_text().splitlines()
    assert [h["epoch"] for h in model.history] == [1, 2]
    import json

    first = json.loads(lines[0])
    # (f32 values: metrics.jsonl writes the shortest decimal that reads back as the same f32)
    assert np.float32(model.history[0]["loss"]) == np.float32(first["support"]["total"])
    assert np.float32(model.history[0]["query_loss"]) == np.float32(first["query"]["total"])
    assert np.float32(model.history[0]["td"]) == np.float32(first["support"]["td"])


def test_fit_without_out_gives_the_same_model(cli: str, collection: Path, tmp_path: Path) -> None:
    run_cli(cli, ["train", "--data", str(collection), "--algo", "i-cqr", "--epochs", "1",
                  "--batch-size", "40", "--hidden", "8", "--out", str(tmp_path / "cli")])
    model = mcqr_learn.fit(collection, "i-cqr", 1, batch_size=40, hidden=[8], progress=False)
    assert model.run_dir is None
    model.save(tmp_path / "m.ckpt")
    assert (tmp_path / "m.ckpt").read_bytes() == (tmp_path / "cli" / "last.ckpt").read_bytes()


@pytest.mark.parametrize(
    "algo,mode,budget,outer",
    [("m-ctde-cqr", "fd-hvp", "whole-set", "adapted"),
     ("m-i-cql", "first-order", "per-query-minibatch", "initial")],
)
def test_meta_fit_is_mcqr_cli_meta_train(
    cli: str, collection: Path, tmp_path: Path, algo: str, mode: str, budget: str, outer: str
) -> None:
    # ε₀ only for the finite-difference mode (the CLI refuses a flag with no effect).
    fd = mode == "fd-hvp"
    cql = algo.endswith("cql")
    run_cli(cli, ["meta-train", "--data", str(collection), "--algo", algo, "--mode", mode,
                  "--budget", budget, "--outer-loss", outer, "--epochs", "2",
                  "--tasks-per-epoch", "2", "--inner-steps", "2", "--inner-lr", "2e-3",
                  "--meta-lr", "5e-4", "--batch-size", "32", *(["--fd-eps", "2e-3"] if fd else []),
                  "--seed", "4", "--hidden", "16", "--convention", "dabney",
                  *(["--td-loss", "huber"] if cql else []), "--out", str(tmp_path / "cli")])
    mcqr_learn.meta_fit(
        collection, algo, 2, mode=mode, budget=budget, outer_loss=outer, tasks_per_epoch=2,
        inner_steps=2, inner_lr=2e-3, meta_lr=5e-4, batch_size=32, seed=4, hidden=[16],
        convention="dabney", out=tmp_path / "py", progress=False,
        **({"fd_eps": 2e-3} if fd else {}), **({"td_loss": "huber"} if cql else {}),
    )
    assert_same_run(tmp_path / "cli", tmp_path / "py")


def test_a_python_checkpoint_initialises_mcqr_cli_eval(
    cli: str, collection: Path, tmp_path: Path
) -> None:
    model = mcqr_learn.fit(collection, "ctde-cqr", 1, batch_size=32, hidden=[16],
                           progress=False)
    (tmp_path / "init").mkdir()
    model.save(tmp_path / "init" / "model.ckpt")
    subprocess.run(
        [cli, "eval", "--data", str(collection), "--init", str(tmp_path / "init"),
         "--algo", "ctde-cqr", "--finetune-epochs", "1", "--episodes", "1",
         "--out", str(tmp_path / "eval")],
        check=True,
        capture_output=True,
    )
    assert any((tmp_path / "eval").iterdir())


def test_a_cli_run_loads_in_python(cli: str, collection: Path, tmp_path: Path) -> None:
    run_cli(cli, ["train", "--data", str(collection), "--algo", "ctde-cqr", "--epochs", "1",
                  "--batch-size", "32", "--hidden", "16", "--out", str(tmp_path / "run")])
    by_dir = mcqr_learn.Model.load(tmp_path / "run")
    by_file = mcqr_learn.Model.load(tmp_path / "run" / "last.ckpt")
    assert by_dir.algorithm == "ctde-cqr" and by_dir.agents == 2
    obs = np.zeros((3, by_dir.agents, by_dir.obs_dim), np.float32)
    assert np.array_equal(by_dir.quantiles(obs), by_file.quantiles(obs))
    assert by_dir.quantiles(obs).shape == (3, 2, 8, by_dir.num_actions)


def test_finetune_on_a_test_task(collection: Path) -> None:
    model = mcqr_learn.fit(collection, "ctde-cql", 1, batch_size=32, hidden=[16],
                           progress=False)
    test_file = sorted((collection / "test").glob("*.mcap"))[0]
    tuned = mcqr_learn.finetune(model, test_file, 2, batch_size=32, progress=False)
    assert [h["epoch"] for h in tuned.history] == [1, 2]
    assert tuned.algorithm == "ctde-cql"
