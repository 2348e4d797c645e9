"""``scripts/run_seeds.py``: a plan run in rounds of seeds gives the bytes of one
uninterrupted ``mcqr-cli reproduce``; a round runs only its seeds' jobs and their
dependencies, and the last round adopts the recorded seeds.

Needs the ``mcqr-cli`` binary: ``MCQR_CLI`` (what ``scripts/test.sh`` passes), else the one
on ``PATH``."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
SCRIPT = ROOT / "scripts" / "run_seeds.py"


@pytest.fixture(scope="module")
def cli() -> str:
    path = os.environ.get("MCQR_CLI") or shutil.which("mcqr-cli")
    if path is None:
        pytest.skip("no mcqr-cli: set MCQR_CLI to the binary (scripts/test.sh does)")
    return path


def rounds(cli: str, *args: str) -> str:
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--cli", cli, *args], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def test_rounds_of_seeds_give_the_bytes_of_one_run(cli: str, tmp_path: Path) -> None:
    want, got, rec = tmp_path / "want", tmp_path / "got", tmp_path / "rec"
    subprocess.run([cli, "reproduce", "--preset", "tiny", "--jobs", "2", "--out", str(want)],
                   check=True, capture_output=True)
    subprocess.run([cli, "plan", "--preset", "tiny", "--out", str(got)], check=True,
                   capture_output=True)
    plan = str(got / "plan.json")
    first = rounds(cli, "--plan", plan, "--seeds", "0", "--rows-to", str(rec))
    # Only seed 0's evaluations (and what they need) ran: no seed-1 job, no report.
    assert "seed-1" not in first and "report" not in first, first
    assert (rec / "records.json").is_file()
    recorded = sorted(p.parent.name for p in rec.rglob("rows.json"))
    assert recorded and set(recorded) == {"seed-0"}, recorded
    # The last round, elsewhere (a new directory): seed 0 is adopted from the records.
    last_dir = tmp_path / "last"
    subprocess.run([cli, "plan", "--preset", "tiny", "--out", str(last_dir)], check=True,
                   capture_output=True)
    last = rounds(cli, "--plan", str(last_dir / "plan.json"), "--seeds", "all",
                  "--rows-from", str(rec))
    adopted = [l for l in last.splitlines() if l.endswith("adopted (1 s)") or ": adopted" in l]
    assert adopted and all("seed-0" in l for l in adopted), last
    assert "report: ran" in last, last
    for name in ["table1.csv", "claims.json", "rows.csv", "report.md"]:
        assert (last_dir / name).read_bytes() == (want / name).read_bytes(), name


def test_bad_seeds_are_named(cli: str, tmp_path: Path) -> None:
    subprocess.run([cli, "plan", "--preset", "tiny", "--out", str(tmp_path)], check=True,
                   capture_output=True)
    for bad in ["5", "x", "1-0"]:
        r = subprocess.run(
            [sys.executable, str(SCRIPT), "--cli", cli, "--plan", str(tmp_path / "plan.json"),
             "--seeds", bad],
            capture_output=True, text=True,
        )
        assert r.returncode != 0 and "--seeds" in r.stderr, (bad, r.stderr)
    assert json.loads((tmp_path / "plan.json").read_text())["config"]["name"] == "tiny"
