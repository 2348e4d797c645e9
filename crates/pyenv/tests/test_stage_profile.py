"""`bench/stage_profile.py` on the committed copy of the paper-scale run
(`docs/results/paper-table1`, its job profiles under `profiles/`) recomputes the cost table of
RESULTS.md; a directory that is not a run is refused with status 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
SCRIPT = ROOT / "bench" / "stage_profile.py"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=ROOT
    )


def test_the_committed_paper_table1_profiles_give_the_results_table() -> None:
    r = run("docs/results/paper-table1", "--peak-gflops", "78.4", "--markdown")
    assert r.returncode == 0, r.stderr
    rows = {
        line.split(" | ")[0].lstrip("| "): line
        for line in r.stdout.splitlines()
        if line.startswith("| ")
    }
    # The numbers RESULTS.md states for the run: 110 collection tasks, 1.019 PFLOP and
    # 23,339 s of CPU in all, the fine-tune 15,019 s of it at 59% of the nominal peak.
    assert "| 110 tasks | 1.306e+14 | 4311.0 |" in rows["collect: dqn"]
    assert "| 15018.8 | 64.4 | 46.5 | 59% |" in rows["fine-tune (Table I / Fig. 1)"]
    assert "| 1.019e+15 | 23339.1 | 100 | 43.6 | 56% |" in rows["total"]
    assert len([s for s in rows if s.startswith("meta-train: ")]) == 4


def test_a_directory_without_a_run_is_refused(tmp_path: Path) -> None:
    r = run(str(tmp_path))
    assert r.returncode == 2
    assert "not a reproduce directory" in r.stderr
    (tmp_path / "config.toml").write_text("")
    r = run(str(tmp_path))
    assert r.returncode == 2
    assert "no profile.json below it" in r.stderr
