"""The reproduction's plan run on a local Ray cluster (``python -m
mcqr_env.ray``) gives the bytes of ``mcqr-cli reproduce``, also when a worker dies mid-job;
bad input (missing binary, unreachable address, a plan of another config) is a clear
error that writes nothing.

Needs the ``ray`` extra (``pip install './crates/pyenv[ray]'``; skipped, saying so, only
when ``ray`` is not installed) and the ``mcqr-cli`` binary: ``MCQR_CLI`` (what
``scripts/test.sh`` passes), else the one on ``PATH``.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path
from typing import Dict, List

import pytest

if importlib.util.find_spec("ray") is None:
    pytest.skip(
        "ray is not installed: pip install './crates/pyenv[ray]' to test the Ray executor",
        allow_module_level=True,
    )


@pytest.fixture(scope="module")
def cli() -> str:
    path = os.environ.get("MCQR_CLI") or shutil.which("mcqr-cli")
    if path is None:
        pytest.skip("no mcqr-cli: set MCQR_CLI to the binary (scripts/test.sh does)")
    assert os.access(path, os.X_OK), f"MCQR_CLI={path} is not an executable"
    return path


def ray_reproduce(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mcqr_env.ray", "reproduce", "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=600,
    )


def outputs(root: Path) -> Dict[str, bytes]:
    """Every file under ``root`` but the markers (they hold seconds), job locks and the
    stage profile's files (CPU seconds)."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
        and p.name not in ("stage.json", "profile.json")
        and p.suffix != ".lock"
        and "profile" not in p.relative_to(root).parts[:-1]
    }


def killing_cli(tmp: Path, cli: str, job: str) -> Path:
    """A stand-in for mcqr-cli that, the first time it runs ``job``, starts it, then
    SIGKILLs the Ray worker that called it (its parent) and the job mid-way."""
    flag = tmp / "killed-once"
    wrapper = tmp / "mcqr-cli-killer"
    wrapper.write_text(
        f"""#!/bin/sh
if [ "$1" = job ] && [ "$5" = "{job}" ] && [ ! -e "{flag}" ]; then
  touch "{flag}"
  "{cli}" "$@" &
  sleep 0.05
  kill -9 $PPID $!
  exit 1
fi
exec "{cli}" "$@"
"""
    )
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    return wrapper


def test_two_workers_with_a_killed_worker_give_the_bytes_of_reproduce(
    tmp_path: Path, cli: str
) -> None:
    want_dir = tmp_path / "reproduce"
    r = subprocess.run(
        [cli, "reproduce", "--preset", "tiny", "--jobs", "2", "--out", str(want_dir)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    want = outputs(want_dir)
    assert "table1.csv" in want and "data/train/train-000.mcap" in want

    job = "meta/m-ctde-cqr/seed-1"
    killer = killing_cli(tmp_path, cli, job)
    out = tmp_path / "ray"
    summary = tmp_path / "summary.json"
    r = ray_reproduce(
        "--preset", "tiny", "--out", str(out), "--workers", "2", "--cli", str(killer),
        "--summary", str(summary),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "killed-once").exists(), "the worker was killed"
    # The retried job ran again, or found the killed run's outputs finished and verified.
    assert re.search(r"ray reproduce: 58 jobs \([01] reused\)", r.stdout), r.stdout
    got = outputs(out)
    assert sorted(got) == sorted(want)
    differ: List[str] = [k for k in want if want[k] != got[k]]
    assert differ == [], f"differ from reproduce: {differ}"

    # A rerun finds every job finished and verified.
    r = ray_reproduce("--preset", "tiny", "--out", str(out), "--workers", "2", "--cli", cli)
    assert r.returncode == 0, r.stderr
    assert "58 jobs (58 reused)" in r.stdout, r.stdout


def test_bad_input_is_a_clear_error_that_writes_nothing(tmp_path: Path, cli: str) -> None:
    out = tmp_path / "out"
    r = ray_reproduce("--preset", "tiny", "--out", str(out), "--cli", str(tmp_path / "nope"))
    assert r.returncode == 2
    assert f"--cli {tmp_path / 'nope'}: not an executable file" in r.stderr, r.stderr
    assert not out.exists()

    r = ray_reproduce("--preset", "tiny", "--out", str(out), "--cli", cli,
                      "--address", "127.0.0.1:9")
    assert r.returncode == 2
    assert "--address 127.0.0.1:9: cannot reach a Ray head there" in r.stderr, r.stderr
    assert "ray start --head" in r.stderr
    assert not out.exists()

    # A directory that holds the plan of another config.
    subprocess.run([cli, "plan", "--preset", "quick", "--out", str(out)], check=True,
                   capture_output=True)
    before = outputs(out)
    r = ray_reproduce("--preset", "tiny", "--out", str(out), "--cli", cli)
    assert r.returncode == 2
    assert "holds the plan of another config" in r.stderr, r.stderr
    assert outputs(out) == before


def test_a_worker_without_the_binary_names_the_option(tmp_path: Path) -> None:
    # What a task raises on a node that lacks the binary (the driver checks its own).
    from mcqr_env.ray import PlanError, _run_job

    with pytest.raises(PlanError, match=r"--cli /nonexistent/mcqr-cli: no such binary on node"):
        _run_job("/nonexistent/mcqr-cli", str(tmp_path / "plan.json"), "report")


def test_submission_order_puts_dependencies_first_and_long_chains_early() -> None:
    from mcqr_env.ray import _submission_order

    # The plan records each job's priority: its cost plus its heaviest dependent's.
    jobs = [
        {"id": "a", "deps": [], "cost_s": 1.0, "priority_s": 12.0},
        {"id": "b", "deps": [], "cost_s": 5.0, "priority_s": 6.0},
        {"id": "c", "deps": ["a"], "cost_s": 10.0, "priority_s": 11.0},
        {"id": "d", "deps": ["b", "c"], "cost_s": 1.0, "priority_s": 1.0},
    ]
    # a heads the longest chain (1 + 10 + 1), then c (ready after a) outranks b, d last.
    assert [j["id"] for j in _submission_order(jobs)] == ["a", "c", "b", "d"]
