"""The Ray executor of a reproduction plan: ``python -m mcqr_env.ray reproduce``.

``mcqr-cli plan`` writes the reproduction as a graph of deterministic jobs
(``DIR/plan.json``: each job's inputs, outputs, dependencies, estimated cost and
``num_cpus``). This module submits every job as a Ray task that runs ``mcqr-cli job
--plan DIR/plan.json --id ID`` on its worker, with the task's dependencies as Ray object
references and its ``num_cpus``, shows a progress bar over jobs, retries a job whose
worker died (or whose ``mcqr-cli`` process was killed), and ends with the report job.
Every job is idempotent and writes atomically, so a retried job gives the same bytes, and
the whole run gives the bytes of ``mcqr-cli reproduce``.

Without ``--address`` a local Ray with ``--workers`` CPUs is started (the embedded
default). On a cluster (``ray start --head`` on one node, ``ray start --address
HEAD:6379`` on the others, then ``--address HEAD:6379`` or ``auto`` on the head):

* ``DIR`` must be on a filesystem every node mounts at the same path (jobs hand their
  outputs to each other through it: datasets, checkpoints, rows);
* every node needs the same ``mcqr-cli`` binary at the path given by ``--cli`` (default:
  the one on the driver's ``PATH``) — a job refuses a plan built by another version —
  and the same Python environment with ``mcqr-env[ray]`` (as Ray itself requires).

Needs the ``ray`` extra: ``pip install './crates/pyenv[ray]'``.
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

__all__ = ["PlanError", "JobKilled", "resolve_cli", "reproduce", "run_plan", "main"]


class PlanError(ValueError):
    """Bad input to the executor (binary, address, plan); the message names the option."""


class JobKilled(RuntimeError):
    """``mcqr-cli job`` died from a signal (killed, out of memory): the job is retried."""


def resolve_cli(cli: Optional[str]) -> str:
    """The absolute path of the ``mcqr-cli`` binary: ``cli``, or the one on ``PATH``."""
    path = cli if cli is not None else shutil.which("mcqr-cli")
    if path is None:
        raise PlanError(
            "--cli: no `mcqr-cli` on PATH; build it (`cargo build --release -p mcqr-cli`) "
            "and pass --cli target/release/mcqr-cli"
        )
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise PlanError(f"--cli {path}: not an executable file (the mcqr-cli binary)")
    return os.path.abspath(path)


def _check_address(address: Optional[str]) -> Optional[str]:
    """``None`` for a local Ray; otherwise the address, after checking that it answers."""
    if address is None or address in ("", "local"):
        return None
    if address == "auto":
        return address
    hostport = address[len("ray://") :] if address.startswith("ray://") else address
    host, _, port = hostport.rpartition(":")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=5).close()
    except (OSError, ValueError) as e:
        raise PlanError(
            f"--address {address}: cannot reach a Ray head there ({e}); start one with "
            "`ray start --head` and pass its HOST:PORT (default port 6379), `auto` on a "
            "node of the cluster, or leave --address out for a local Ray"
        ) from None
    return address


def _make_plan(cli: str, out: Path, preset: Optional[str], config: Optional[str]) -> Path:
    """Writes ``out/plan.json`` with ``mcqr-cli plan`` (which refuses a plan of another
    config there); returns its path."""
    args = [cli, "plan", "--out", str(out)]
    args += ["--config", config] if config else ["--preset", preset or "quick"]
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode != 0:
        raise PlanError(f"mcqr-cli plan: {r.stderr.strip()}")
    return out / "plan.json"


def _die_with_parent() -> None:
    """In the ``mcqr-cli job`` child: SIGKILL it when its worker dies (Linux
    ``PR_SET_PDEATHSIG``), so a retried job never runs beside an orphan of itself."""
    import ctypes

    ctypes.CDLL(None).prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL


def _run_job(cli: str, plan: str, job_id: str, *_deps: Any) -> Tuple[str, float, float, bool]:
    """One job on a worker: (id, seconds of the job itself, seconds of the task, reused).

    ``_deps`` are the results of the job's dependencies: passing them makes Ray start
    this task only after they finished.
    """
    t = time.perf_counter()
    try:
        r = subprocess.run(
            [cli, "job", "--plan", plan, "--id", job_id, "--json"],
            capture_output=True,
            text=True,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,
        )
    except FileNotFoundError:
        raise PlanError(
            f"--cli {cli}: no such binary on node {socket.gethostname()}; every node "
            "needs the same mcqr-cli at this path"
        ) from None
    if r.returncode < 0:
        raise JobKilled(f"job {job_id}: mcqr-cli was killed by signal {-r.returncode}")
    if r.returncode != 0:
        raise RuntimeError(f"job {job_id} failed (exit {r.returncode}): {r.stderr.strip()}")
    lines = r.stdout.strip().splitlines()
    try:
        outcome = json.loads(lines[-1])
    except (IndexError, ValueError):
        raise RuntimeError(
            f"job {job_id}: mcqr-cli job --json printed no outcome line: {r.stdout!r}"
        ) from None
    reused = outcome["outcome"] in ("reused", "adopted")
    return job_id, float(outcome["seconds"]), time.perf_counter() - t, reused


def _submission_order(jobs: List[Dict[str, Any]]) -> List[Dict[str, Any]]:
    """The jobs dependencies first, among ready ones the highest ``priority_s`` first:
    the longest chain of estimated costs from the job on, which the plan records (what
    the local executor uses too)."""
    index = {j["id"]: k for k, j in enumerate(jobs)}
    level = [j["priority_s"] for j in jobs]
    missing = [len(j["deps"]) for j in jobs]
    dependents: List[List[int]] = [[] for _ in jobs]
    for k, j in enumerate(jobs):
        for d in j["deps"]:
            dependents[index[d]].append(k)
    ready = [(-level[k], k) for k in range(len(jobs)) if missing[k] == 0]
    heapq.heapify(ready)
    order = []
    while ready:
        _, k = heapq.heappop(ready)
        order.append(jobs[k])
        for m in dependents[k]:
            missing[m] -= 1
            if missing[m] == 0:
                heapq.heappush(ready, (-level[m], m))
    return order


class _Bar:
    """A progress bar over jobs on stderr (one line per job when it is not a terminal)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.enabled = total, 0, enabled
        self.tty = sys.stderr.isatty()

    def step(self, what: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        width = 30
        fill = width * self.done // max(self.total, 1)
        line = f"[{'=' * fill}{' ' * (width - fill)}] {self.done}/{self.total} jobs  {what}"
        if self.tty:
            sys.stderr.write("\r\x1b[K" + line)
            if self.done == self.total:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


def run_plan(
    plan: Path,
    cli: str,
    address: Optional[str] = None,
    workers: Optional[int] = None,
    retries: int = 3,
    progress: bool = True,
) -> Dict[str, Any]:
    """Runs every job of ``plan`` (a ``plan.json``) on Ray; returns a summary: wall
    seconds (``ray_init_s`` of them starting or joining Ray), the sum of the jobs' own
    seconds (``job_s``, as ``mcqr-cli job`` measures them) and of their tasks' (``task_s``:
    the ``mcqr-cli job`` process as the worker sees it), per-job times, how many were
    reused.

    ``address``: a running cluster (``HOST:PORT``, ``auto``); ``None`` starts a local Ray
    with ``workers`` CPUs (default: all). A job failing for a reason other than a dead
    worker or a killed process stops the run with its error.
    """
    import ray  # type: ignore[import-not-found,import-untyped,unused-ignore]  # the top-level package

    cli = resolve_cli(cli)
    address = _check_address(address)
    jobs = json.loads(plan.read_text())["jobs"]
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    started = time.perf_counter()
    if address is None:
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    else:
        try:
            ray.init(address=address, log_to_driver=False)
        except ConnectionError as e:
            raise PlanError(f"--address {address}: {e}") from None
    init_s = time.perf_counter() - started
    try:
        # Ray's typing says `retry_exceptions: bool`; it takes a list of types too (its docs).
        remote: Any = ray.remote
        task = remote(max_retries=retries, retry_exceptions=[JobKilled])(_run_job)
        refs: Dict[str, Any] = {}
        for j in _submission_order(jobs):
            refs[j["id"]] = task.options(num_cpus=j["num_cpus"], name=j["id"]).remote(
                cli, str(plan.resolve()), j["id"], *[refs[d] for d in j["deps"]]
            )
        bar = _Bar(len(jobs), progress)
        pending = list(refs.values())
        times: Dict[str, Dict[str, Any]] = {}
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                job_id, job_s, task_s, reused = ray.get(ready[0])
            except ray.exceptions.RayError as e:
                # A job's own error (RayTaskError wraps it), or a worker that kept dying.
                cause = getattr(e, "cause", None)
                for r in pending:
                    ray.cancel(r, force=True)
                if isinstance(cause, PlanError):
                    raise PlanError(str(cause)) from None
                raise RuntimeError(str(cause if isinstance(cause, Exception) else e)) from None
            times[job_id] = {"job_s": job_s, "task_s": task_s, "reused": reused}
            bar.step(job_id)
    finally:
        ray.shutdown()
    wall = time.perf_counter() - started
    ran = [t for t in times.values() if not t["reused"]]
    return {
        "plan": str(plan),
        "workers": workers,
        "address": address or "local",
        "jobs": len(jobs),
        "reused": len(jobs) - len(ran),
        "wall_s": wall,
        "ray_init_s": init_s,
        "job_s_sum": sum(t["job_s"] for t in ran),
        "task_s_sum": sum(t["task_s"] for t in ran),
        "times": times,
    }


def reproduce(
    out: Path,
    cli: Optional[str] = None,
    preset: Optional[str] = None,
    config: Optional[str] = None,
    address: Optional[str] = None,
    workers: Optional[int] = None,
    retries: int = 3,
    progress: bool = True,
) -> Dict[str, Any]:
    """Plans the reproduction of ``preset`` (or the TOML ``config``) into ``out`` with
    ``mcqr-cli plan`` and runs it on Ray ([`run_plan`]). Nothing is written before the
    binary and the address are checked."""
    cli = resolve_cli(cli)
    _check_address(address)
    if workers is not None and workers < 1:
        raise PlanError(f"--workers {workers}: must be ≥ 1")
    plan = _make_plan(cli, Path(out), preset, config)
    return run_plan(plan, cli, address, workers, retries, progress)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m mcqr_env.ray reproduce …``; returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m mcqr_env.ray", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="plan the reproduction and run its jobs on Ray")
    src = r.add_mutually_exclusive_group()
    src.add_argument("--preset", help="tiny | quick (default) | medium | paper")
    src.add_argument("--config", help="a TOML config (any preset field)")
    r.add_argument("--out", required=True, help="output directory (shared by every node)")
    r.add_argument("--address", help="Ray cluster (HOST:PORT or auto); default: a local Ray")
    r.add_argument("--workers", type=int, help="CPUs of the local Ray (default: all)")
    r.add_argument("--cli", help="path of mcqr-cli on every node (default: the one on PATH)")
    r.add_argument("--retries", type=int, default=3, help="retries of a job whose worker died")
    r.add_argument("--summary", help="write the timing summary (JSON) to this file")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    try:
        s = reproduce(
            Path(a.out), a.cli, a.preset, a.config, a.address, a.workers, a.retries, not a.quiet
        )
    except PlanError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if a.summary:
        Path(a.summary).write_text(json.dumps(s, indent=2) + "\n")
    ran = s["jobs"] - s["reused"]
    overhead = (s["wall_s"] * (a.workers or os.cpu_count() or 1) - s["job_s_sum"]) / max(ran, 1)
    print(
        f"ray reproduce: {s['jobs']} jobs ({s['reused']} reused) in {s['wall_s']:.1f} s wall; "
        f"jobs' own time {s['job_s_sum']:.1f} s; overhead ≈ {overhead:.2f} core-s per job; "
        f"see {Path(a.out) / 'report.md'}"
    )
    return 0


if __name__ == "__main__":
    # Run the importable module's main, so that Ray workers import the task function and
    # the exception types from `mcqr_env.ray` rather than from a pickled `__main__`.
    from mcqr_env.ray import main as _main

    sys.exit(_main())
