#!/usr/bin/env python3
"""Runs a plan seed by seed: the evaluation jobs of the chosen seeds and every job they
depend on, nothing else, with N workers.

    python3 scripts/run_seeds.py --plan DIR/plan.json --seeds 0-3 [--workers 2]
        [--rows-to REC] [--rows-from REC] [--cli PATH]

A run too long for one sitting goes on in rounds: each round runs a few seeds (their test
and train collections, meta-trainings and evaluation seeds) and copies each finished
evaluation seed's rows and marker under REC (`mcqr-cli job --rows-to`), to commit them; a
later round, on any machine, runs the next seeds. Seeds are independent units of the
design, so no round recomputes another round's seeds. The final round runs `--seeds all`
with `--rows-from REC`: every recorded seed is adopted once its inputs are recomputed and
their SHA-256 equal the recorded ones, and the report job runs last.

Jobs run through `mcqr-cli job` (skipped when finished and verified, so an interrupted
round is resumed by running it again); dependencies first, the longest remaining chain of
work first among the ready ones (the plan's priorities). Exit status 0 when every selected
job finished, 1 when one failed (the others already running are let finish).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Set


def parse_seeds(text: str, count: int) -> List[int]:
    if text == "all":
        return list(range(count))
    out: List[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part.strip())
        if not m:
            raise SystemExit(f"--seeds {text!r}: expected `all`, `K`, `A-B` or a comma list of them")
        a = int(m.group(1))
        b = int(m.group(2) or a)
        if b < a or b >= count:
            raise SystemExit(f"--seeds {text!r}: seeds are 0..{count - 1} in this plan")
        out.extend(range(a, b + 1))
    return sorted(set(out))


def selected_jobs(plan: dict, seeds: List[int], everything: bool) -> List[dict]:
    jobs = {j["id"]: j for j in plan["jobs"]}
    if everything:
        return plan["jobs"]
    wanted: Set[str] = set()
    stack = [
        j["id"]
        for j in plan["jobs"]
        if j["id"].startswith("eval/") and int(j["id"].rsplit("seed-", 1)[1]) in seeds
    ]
    while stack:
        i = stack.pop()
        if i in wanted:
            continue
        wanted.add(i)
        stack.extend(jobs[i]["deps"])
    return [j for j in plan["jobs"] if j["id"] in wanted]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plan", required=True, type=Path)
    ap.add_argument("--seeds", required=True, help="`all`, `K`, `A-B`, or a comma list")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rows-to", type=Path)
    ap.add_argument("--rows-from", type=Path)
    ap.add_argument("--cli", default=os.environ.get("MCQR_CLI", "mcqr-cli"))
    args = ap.parse_args()
    if args.workers < 1:
        raise SystemExit(f"--workers {args.workers}: must be ≥ 1")
    plan = json.loads(args.plan.read_text())
    seeds_count = plan["config"]["meta_test"]["seeds"]
    seeds = parse_seeds(args.seeds, seeds_count)
    todo = selected_jobs(plan, seeds, args.seeds == "all")
    ids = {j["id"] for j in todo}
    done: Set[str] = set()
    failed: List[str] = []
    running: Dict[str, subprocess.Popen] = {}
    started: Dict[str, float] = {}
    logs: Dict[str, tuple] = {}
    print(f"{len(todo)} jobs for seed(s) {args.seeds} of {args.plan}", flush=True)
    extra: List[str] = []
    if args.rows_to:
        extra += ["--rows-to", str(args.rows_to)]
    if args.rows_from:
        extra += ["--rows-from", str(args.rows_from)]
    while len(done) + len(failed) < len(todo):
        ready = [
            j
            for j in todo
            if j["id"] not in done
            and j["id"] not in running
            and j["id"] not in failed
            and all(d in done for d in j["deps"] if d in ids)
        ]
        ready.sort(key=lambda j: -j["priority_s"])
        while ready and len(running) < args.workers and not failed:
            j = ready.pop(0)
            cmd = [args.cli, "job", "--plan", str(args.plan), "--id", j["id"], "--json"] + extra
            # Output to files, not pipes: a job that writes more than a pipe holds would
            # block on it while this loop only polls.
            out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
            logs[j["id"]] = (out, err)
            running[j["id"]] = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
            started[j["id"]] = time.time()
        if not running:
            break
        time.sleep(0.5)
        for i, p in list(running.items()):
            if p.poll() is None:
                continue
            p.wait()
            del running[i]
            out_f, err_f = logs.pop(i)
            out_f.seek(0)
            err_f.seek(0)
            out, err = out_f.read(), err_f.read()
            out_f.close()
            err_f.close()
            took = time.time() - started[i]
            if p.returncode == 0:
                done.add(i)
                last = out.strip().splitlines()[-1] if out.strip() else "{}"
                outcome = json.loads(last).get("outcome", "?")
                print(f"[{len(done)}/{len(todo)}] {i}: {outcome} ({took:.0f} s)", flush=True)
            else:
                failed.append(i)
                print(f"FAILED {i} ({took:.0f} s):\n{err.strip()}", flush=True)
    if failed:
        print(f"{len(failed)} job(s) failed: {', '.join(failed)}", flush=True)
        return 1
    print(f"done: {len(done)} jobs", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
