"""M-CQR on an environment no one here wrote: mpe2's simple_spread, a task family of fixed
landmark layouts, from recording to the crossed comparison.

    python examples/mpe2_spread.py --size tiny --out runs/spread-tiny
    python examples/mpe2_spread.py --size full --out runs/spread

The chain, all through the Python packages:

1. **Tasks.** ``simple_spread_v4`` (N = 3 agents and landmarks, discrete actions, 25 cycles,
   the default ``local_ratio``) with the landmarks fixed per task at positions drawn from the
   task's seed (``FixedLayoutSpread``; the agents' starts still come from each episode's
   seed). Train tasks and unseen test tasks are different layouts.
2. **Behaviour.** A noisy heuristic (``Heuristic``): each agent heads for the nearest landmark
   not claimed by a closer agent (a greedy matching of agents to landmarks by distance, from
   the agent's own observation), and with probability ε takes a uniformly random action; ε
   cycles over 0.2 / 0.5 / 0.8 across the tasks.
3. **Data.** ``mcqr_env.record`` writes one dataset per task (support and query episodes).
4. **Learners.** ``meta_fit`` M-CTDE-CQR and M-I-CQR over the train tasks; ``fit`` the plain
   CTDE-CQR, I-CQR and CTDE-CQL on the pooled train tasks; each then ``finetune``\\ d on every
   test task's support split, per seed.
5. **Peers.** The behaviour policy itself, and, when ``d3rlpy`` imports, its ``DiscreteCQL``
   on the Minari export (``mcqr_env.export_minari``: the joint observation and one joint
   action of 5³): fitted on the pooled train tasks, then fitted further on each test task's
   support episodes, per seed, as the plain learners are (with as many gradient steps, up to a
   cap per size: d3rlpy is the slow part on a small CPU).
6. **Scores.** ``mcqr_learn.grid`` evaluates every algorithm on every test layout × seed
   cell (the same episode starts for every algorithm of a seed) and writes ``rows.csv``;
   ``summarize`` and ``compare`` give the crossed tasks × seeds 95% intervals by the rule of
   ``mcqr-cli report``. The table goes to stdout and ``table.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional

import numpy as np

import mcqr_env
import mcqr_learn

try:
    from mpe2 import simple_spread_v4
    from mpe2._mpe_utils.simple_env import make_env
    from mpe2.simple_spread.simple_spread import Scenario
    from pettingzoo.utils.conversions import parallel_wrapper_fn
except ImportError:  # pragma: no cover - said at start
    simple_spread_v4 = None

AGENTS = 3
NUM_ACTIONS = 5  # no_action, move_left, move_right, move_down, move_up
MAX_CYCLES = 25
#: Behaviour noise ε per task, cycled over the tasks.
EPSILONS = (0.2, 0.5, 0.8)
#: Task seeds: train layouts 0, 1, …; test layouts from 1000 on (never a train layout).
TEST_TASK_SEED = 1000
#: Seeds of the behaviour's action noise, per task (recording) and per evaluation seed.
RECORD_NOISE_SEED = 7_000
EVAL_NOISE_SEED = 9_000

SIZES: Dict[str, Dict[str, Any]] = {
    # Seconds: the chain runs, the numbers mean little.
    "tiny": dict(train_tasks=4, test_tasks=2, episodes=8, eval_episodes=5, seeds=2, meta_epochs=3,
                 plain_epochs=3, finetune_epochs=2, hidden=[64, 64], tasks_per_epoch=2, batch_size=32,
                 d3_max_steps=(100, 20)),
    # ≈ 12 minutes on 2 busy cores, d3rlpy included (≈ 20 of its steps per second there, so
    # it gets at most 1,500 + 150 steps, fewer than the learners' 5,000 + 320).
    "full": dict(train_tasks=8, test_tasks=6, episodes=40, eval_episodes=20, seeds=4, meta_epochs=40,
                 plain_epochs=40, finetune_epochs=20, hidden=[256, 256], tasks_per_epoch=4, batch_size=64,
                 d3_max_steps=(1500, 150)),
}


def layout(task_seed: int) -> List[List[float]]:
    """The task's landmark positions, uniform in [−0.9, 0.9]² (inside the scenario's [−1, 1]²)."""
    rng = np.random.default_rng(task_seed)
    return rng.uniform(-0.9, 0.9, size=(AGENTS, 2)).round(4).tolist()


if simple_spread_v4 is not None:

    class FixedLayoutScenario(Scenario):  # type: ignore[misc]
        """simple_spread's scenario with the landmarks at fixed positions: ``reset_world``
        draws everything as the original does (so an episode's seed still sets the agents'
        starts), then puts the landmarks at the task's layout."""

        def __init__(self, landmarks: np.ndarray) -> None:
            super().__init__()
            self.landmarks = landmarks

        def reset_world(self, world: Any, np_random: np.random.Generator) -> None:
            super().reset_world(world, np_random)
            for lm, p in zip(world.landmarks, self.landmarks):
                lm.state.p_pos = p.copy()

    class FixedLayoutSpread(simple_spread_v4.raw_env):  # type: ignore[misc,name-defined]
        """``simple_spread_v4.raw_env`` whose scenario is ``FixedLayoutScenario``."""

        def __init__(self, landmarks: Any, **kwargs: Any) -> None:
            super().__init__(**kwargs)
            self.scenario = FixedLayoutScenario(np.asarray(landmarks, dtype=np.float64))
            self.scenario.reset_world(self.world, self.np_random)

    _parallel_fixed = parallel_wrapper_fn(make_env(FixedLayoutSpread))


def make_env_of(task: Mapping[str, Any]) -> Any:
    """The PettingZoo ParallelEnv of one task (``task["landmarks"]``)."""
    return _parallel_fixed(landmarks=task["landmarks"], N=AGENTS, max_cycles=MAX_CYCLES, continuous_actions=False)


class Heuristic:
    """Each agent heads for the landmark a greedy matching gives it (pairs of agent and
    landmark taken nearest first, each agent and landmark once), reading everything from
    its own observation ``[vel, pos, landmarks − pos, others − pos, comm]``; with
    probability ``eps`` a uniformly random action instead."""

    def __init__(self, eps: float, seed: int) -> None:
        self.eps = eps
        self.rng = np.random.default_rng(seed)

    def reseed(self, eps: float, seed: int) -> None:
        self.eps = eps
        self.rng = np.random.default_rng(seed)

    @staticmethod
    def target(o: np.ndarray) -> np.ndarray:
        vel = o[0:2]
        lms = o[4:4 + 2 * AGENTS].reshape(AGENTS, 2)             # landmark − me
        others = o[4 + 2 * AGENTS:4 + 4 * AGENTS - 2].reshape(AGENTS - 1, 2)  # other − me
        pos = np.vstack([np.zeros(2), others])                     # me first
        d = np.linalg.norm(lms[None, :, :] - pos[:, None, :], axis=2)  # (agent, landmark)
        taken_a, taken_l = set(), set()
        for flat in np.argsort(d, axis=None, kind="stable"):
            a, lm = divmod(int(flat), AGENTS)
            if a in taken_a or lm in taken_l:
                continue
            if a == 0:
                return lms[lm] - 0.3 * vel
            taken_a.add(a)
            taken_l.add(lm)
        return np.zeros(2)

    def action(self, o: np.ndarray) -> int:
        if self.rng.random() < self.eps:
            return int(self.rng.integers(NUM_ACTIONS))
        dx, dy = self.target(np.asarray(o, dtype=np.float64))
        if max(abs(dx), abs(dy)) < 0.05:
            return 0
        if abs(dx) >= abs(dy):
            return 2 if dx > 0 else 1
        return 4 if dy > 0 else 3

    def __call__(self, obs: Mapping[Any, np.ndarray]) -> Dict[Any, int]:
        return {a: self.action(o) for a, o in obs.items()}


def tasks_of(n: int, first_seed: int) -> List[Dict[str, Any]]:
    return [
        {"layout_seed": first_seed + k, "landmarks": layout(first_seed + k), "eps": EPSILONS[k % len(EPSILONS)]}
        for k in range(n)
    ]


def cpu_name() -> str:
    info: Dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            k, _, v = line.partition(":")
            info.setdefault(k.strip(), v.strip())
    except OSError:
        return platform.processor() or "unknown CPU"
    return f"{info.get('model name', 'unknown CPU')} (family {info.get('cpu family', '?')}, model {info.get('model', '?')}), {os.cpu_count()} logical cores"


# ---------------------------------------------------------------------------------------------
# d3rlpy's DiscreteCQL on the joint view (skipped when d3rlpy does not import)


def d3rlpy_or_none() -> Any:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import d3rlpy
        import minari  # noqa: F401
    except ImportError as e:
        print(f"d3rlpy's DiscreteCQL skipped: {e.name} is not installed (pip install d3rlpy 'mcqr-env[minari]')")
        return None
    return d3rlpy


def joint_dataset(d3rlpy: Any, files: List[Path], dataset_root: Path, first_episodes: Optional[int]) -> Any:
    """The tasks' datasets exported to Minari (joint view) as one d3rlpy MDPDataset; with
    ``first_episodes``, only each file's first that many episodes (its support split)."""
    import minari

    obs, act, rew, term, trunc = [], [], [], [], []
    for f in files:
        ds_id = f"spread/{f.stem}-v0"
        os.environ["MINARI_DATASETS_PATH"] = str(dataset_root)
        mcqr_env.export_minari(f, ds_id, force=True)
        eps = list(minari.load_dataset(ds_id).iterate_episodes())
        for e in eps[:first_episodes]:
            obs.append(e.observations[:-1])
            act.append(e.actions)
            rew.append(e.rewards)
            term.append(e.terminations)
            trunc.append(e.truncations)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return d3rlpy.dataset.MDPDataset(
            np.concatenate(obs).astype(np.float32), np.concatenate(act), np.concatenate(rew).astype(np.float32),
            np.concatenate(term).astype(np.float32), np.concatenate(trunc).astype(np.float32),
            action_space=d3rlpy.constants.ActionSpace.DISCRETE, action_size=NUM_ACTIONS**AGENTS,
        )


def joint_policy(cql: Any) -> Callable[[Mapping[Any, np.ndarray]], Dict[Any, int]]:
    """The obs dict → action dict of a joint-action learner: agent 0 the most significant
    base-5 digit, as ``export_minari`` encodes it."""

    def act(obs: Mapping[Any, np.ndarray]) -> Dict[Any, int]:
        agents = sorted(obs, key=lambda a: int(str(a).rsplit("_", 1)[-1]))
        x = np.concatenate([np.asarray(obs[a], np.float32) for a in agents])[None]
        j = int(cql.predict(x)[0])
        out = {}
        for a in reversed(agents):
            j, out[a] = divmod(j, NUM_ACTIONS)
        return out

    return act


# ---------------------------------------------------------------------------------------------


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", choices=sorted(SIZES), default="tiny", help="tiny: a smoke run (≤ 2 min); full: the worked example's run")
    ap.add_argument("--out", type=Path, required=True, help="directory for the datasets, rows.csv and table.md (replaced)")
    ap.add_argument("--no-d3rlpy", action="store_true", help="leave d3rlpy's DiscreteCQL out even when it imports")
    args = ap.parse_args(argv)
    if simple_spread_v4 is None:
        print("mpe2 is not installed: pip install mpe2", file=sys.stderr)
        return 2
    size = SIZES[args.size]
    start = time.time()
    out: Path = args.out
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    train_tasks = tasks_of(size["train_tasks"], 0)
    test_tasks = tasks_of(size["test_tasks"], TEST_TASK_SEED)
    seeds = list(range(size["seeds"]))

    # 1–3. Record the train and test layouts under the noisy heuristic (ε per task).
    behaviour = Heuristic(0.0, 0)

    def record_env(task: Mapping[str, Any]) -> Any:
        behaviour.reseed(task["eps"], RECORD_NOISE_SEED + task["layout_seed"])  # record calls this once per task
        return make_env_of(task)

    mcqr_env.record(
        record_env, train_tasks, behaviour, test_tasks=test_tasks, episodes=size["episodes"], out=out / "data",
        env_name="mpe2.simple_spread_v4", behaviour_name="greedy-matching-eps",
        behaviour_settings={"eps": list(EPSILONS)}, seed=0,
    )
    train_files = sorted((out / "data" / "train").glob("*.mcap"))
    test_files = sorted((out / "data" / "test").glob("*.mcap"))
    print(f"recorded {len(train_files)} train and {len(test_files)} test layouts, "
          f"{size['episodes'] * MAX_CYCLES} support + {size['episodes'] * MAX_CYCLES} query rows each ({time.time() - start:.0f} s)")

    # 4. Meta-train, train, and fine-tune every learner on every test layout, per seed.
    common = dict(hidden=size["hidden"], batch_size=size["batch_size"], progress=False)
    tuned: Dict[str, Dict[tuple, mcqr_learn.Model]] = {}
    for s in seeds:
        bases = {
            "m-ctde-cqr": mcqr_learn.meta_fit(train_files, "m-ctde-cqr", size["meta_epochs"], seed=s,
                                             tasks_per_epoch=size["tasks_per_epoch"], **common),
            "m-i-cqr": mcqr_learn.meta_fit(train_files, "m-i-cqr", size["meta_epochs"], seed=s,
                                          tasks_per_epoch=size["tasks_per_epoch"], **common),
        }
        for algo in ("ctde-cqr", "i-cqr", "ctde-cql"):
            bases[algo] = mcqr_learn.fit(train_files, algo, size["plain_epochs"], seed=s, **common)
        for algo, base in bases.items():
            for ti, f in enumerate(test_files):
                tuned.setdefault(algo, {})[(ti, s)] = mcqr_learn.finetune(
                    base, f, size["finetune_epochs"], seed=s, rows="support", batch_size=size["batch_size"],
                    progress=False,
                )
        print(f"seed {s}: 5 learners trained and fine-tuned on {len(test_files)} test layouts ({time.time() - start:.0f} s)")

    algorithms: Dict[str, Callable[[int, Any, int], Any]] = {
        "behaviour": lambda ti, task, s: Heuristic(task["eps"], EVAL_NOISE_SEED + 100 * s + ti),
    }
    for algo in tuned:
        algorithms[algo] = lambda ti, task, s, algo=algo: tuned[algo][(ti, s)]

    # 5. d3rlpy's DiscreteCQL on the same data, joint view.
    d3rlpy = None if args.no_d3rlpy else d3rlpy_or_none()
    if d3rlpy is not None:
        minari_root = Path(tempfile.mkdtemp(prefix="minari-"))
        try:
            pooled = joint_dataset(d3rlpy, train_files, minari_root, None)
            supports = [joint_dataset(d3rlpy, [f], minari_root, size["episodes"]) for f in test_files]
        finally:
            shutil.rmtree(minari_root, ignore_errors=True)
        # As many gradient steps as the plain learners take (epochs × minibatches per epoch), at
        # most `d3_max_steps`; its target network is copied every 200 steps (d3rlpy's default,
        # 8,000, is more than the steps it gets here).
        rows_per_task = size["episodes"] * MAX_CYCLES
        d3_steps = min(size["plain_epochs"] * -(-len(train_files) * rows_per_task // size["batch_size"]),
                       size["d3_max_steps"][0])
        d3_finetune_steps = min(size["finetune_epochs"] * -(-rows_per_task // size["batch_size"]),
                                size["d3_max_steps"][1])
        d3: Dict[tuple, Any] = {}
        fit_kw = dict(show_progress=False, logger_adapter=d3rlpy.logging.NoopAdapterFactory(), save_interval=10**9)
        for s in seeds:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                d3rlpy.seed(s)
                base = d3rlpy.algos.DiscreteCQLConfig(batch_size=size["batch_size"], target_update_interval=200).create(device=False)
                base.fit(pooled, n_steps=d3_steps, n_steps_per_epoch=d3_steps, **fit_kw)
                path = out / f"d3rlpy-seed-{s}.d3"
                base.save(str(path))
                for ti, sup in enumerate(supports):
                    d3rlpy.seed(s)
                    cql = d3rlpy.load_learnable(str(path), device=False)
                    cql.fit(sup, n_steps=d3_finetune_steps, n_steps_per_epoch=d3_finetune_steps, **fit_kw)
                    d3[(ti, s)] = joint_policy(cql)
        algorithms["d3rlpy-discrete-cql"] = lambda ti, task, s: d3[(ti, s)]
        print(f"d3rlpy {d3rlpy.__version__}: DiscreteCQL fitted ({d3_steps} steps) and fine-tuned ({d3_finetune_steps} steps per test layout) ({time.time() - start:.0f} s)")

    # 6. Evaluate every algorithm on every test layout × seed, then the crossed statistics.
    rows = mcqr_learn.grid(algorithms, make_env_of, test_tasks, seeds, episodes=size["eval_episodes"],
                           epoch=size["finetune_epochs"], out=out / "rows.csv")
    wall = time.time() - start
    table = render(rows, list(algorithms), size, args, wall)
    print(table)
    (out / "table.md").write_text(table)
    (out / "tasks.json").write_text(json.dumps({"train": train_tasks, "test": test_tasks}, indent=1))
    return 0


def render(rows: List[Dict[str, Any]], algos: List[str], size: Dict[str, Any], args: Any, wall: float) -> str:
    seeds, tasks = size["seeds"], size["test_tasks"]
    lines = [
        f"mpe2 simple_spread_v4 (N = {AGENTS}, {MAX_CYCLES} cycles, discrete actions), fixed landmark layouts: "
        f"{size['train_tasks']} train, {tasks} unseen test layouts × {seeds} seeds × {size['eval_episodes']} episodes; "
        f"`python examples/mpe2_spread.py --size {args.size}`",
        f"CPU: {cpu_name()}; wall time {wall / 60:.1f} min",
        f"Return: the sum over {MAX_CYCLES} steps of the agents' mean reward; CVaR: the mean of the worst 15% of a cell's episode returns. "
        "Each value: mean ± the 95% half-width of the crossed tasks × seeds interval (rule banerjee, `mcqr-cli report`'s).",
        "",
        "| algorithm | mean return | CVaR 15% |",
        "|---|---|---|",
    ]
    for a in algos:
        r, c = mcqr_learn.summarize(rows, a, "mean_return"), mcqr_learn.summarize(rows, a, "cvar")
        lines.append(f"| {a} | {r.format(2)} | {c.format(2)} |")
    pairs = [("m-ctde-cqr", "ctde-cqr"), ("m-i-cqr", "i-cqr"), ("ctde-cqr", "behaviour"), ("i-cqr", "behaviour"),
             ("m-ctde-cqr", "behaviour"), ("m-i-cqr", "behaviour"), ("ctde-cqr", "ctde-cql")]
    if "d3rlpy-discrete-cql" in algos:
        pairs.append(("ctde-cqr", "d3rlpy-discrete-cql"))
    lines += ["", "Paired differences a − b over the (test layout, seed) cells, crossed 95% interval:", "",
              "| a − b | return | p | CVaR 15% | p | cells |", "|---|---|---|---|---|---|"]
    for a, b in pairs:
        r, c = mcqr_learn.compare(rows, a, b, "mean_return"), mcqr_learn.compare(rows, a, b, "cvar")
        if a.startswith("m-") and b in ("ctde-cqr", "i-cqr") and r.seeds < 3:
            # The meta treatment is made once per seed: no interval with fewer than 3 (as `report`).
            lines.append(f"| {a} − {b} | {r.mean:+.2f} (needs ≥ 3 seeds) | – | {c.mean:+.2f} (needs ≥ 3 seeds) | – | {r.basis()} |")
            continue
        lines.append(f"| {a} − {b} | {r.format(2)} | {r.p_value:.3f} | {c.format(2)} | {c.p_value:.3f} | {r.basis()} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
