"""Env stepping on FetchPush-v4: threads against processes, fast against stock code, and
each as a fraction of the bare physics in the same run.

(1) stock envs stepped one after another (gymnasium-robotics' own code);
(2) VecFetch, fast observations and actions, 1 thread;
(3) VecFetch, fast observations and actions, 2 threads (mj_step releases the GIL);
(4) VecFetch, 2 threads, fast observations but the stock ``_set_action``/``_step_callback``;
(5) gymnasium AsyncVectorEnv, 2 worker processes (stock envs, IPC per step);
(6) the physics limit: the time of the 20 ``mj_step`` substeps alone, measured inside the
    real episodes of (2); on 2 threads the limit is taken as twice that (perfect scaling:
    an upper bound, so the 2-thread fractions are lower bounds).

Run:  python benchmarks/bench_vec.py [--envs 32] [--steps 100] [--repeats 3]
Writes benchmarks/results/bench_vec.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from robustcheck.envs import VecFetch, import_gym, make_env

ENV = "FetchPush-v4"


def actions(n: int, steps: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-1, 1, (steps, n, 4)).astype(np.float32)


def stock_sequential(n: int, steps: int) -> float:
    envs = [make_env(ENV, fast=False) for _ in range(n)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
    acts = actions(n, steps)
    t0 = time.perf_counter()
    for t in range(steps):
        for i, e in enumerate(envs):
            e.step(acts[t, i])
    return n * steps / (time.perf_counter() - t0)


def vec(n: int, steps: int, workers: int, stock_actions: bool = False) -> float:
    v = VecFetch(ENV, n, workers=workers)
    if stock_actions:
        for e in v.envs:  # back to the class's own _set_action and _step_callback
            del e.__dict__["_set_action"], e.__dict__["_step_callback"]
    v.reset(list(range(n)))
    acts = actions(n, steps)
    t0 = time.perf_counter()
    for t in range(steps):
        v.step(acts[t])
    rate = n * steps / (time.perf_counter() - t0)
    v.close()
    return rate


def physics(n: int, steps: int) -> float:
    """The physics limit: env steps per second of the ``mj_step`` substeps alone, timed
    inside real VecFetch episodes on 1 thread (the same states, actions and contacts as
    ``vecfetch_1_thread``; everything around the physics left out)."""
    v = VecFetch(ENV, n, workers=1)
    spent = [0.0]
    for e in v.envs:
        stock = e._mujoco_step

        def timed(action, _stock=stock):
            t0 = time.perf_counter()
            _stock(action)
            spent[0] += time.perf_counter() - t0

        e._mujoco_step = timed
    v.reset(list(range(n)))
    acts = actions(n, steps)
    for t in range(steps):
        v.step(acts[t])
    v.close()
    return n * steps / spent[0]


def async_processes(n: int, steps: int, workers: int = 2) -> float:
    """AsyncVectorEnv with ``workers`` processes, each stepping n/workers envs in turn."""
    gym = import_gym()
    per = n // workers
    venv = gym.vector.AsyncVectorEnv([lambda: gym.make(ENV) for _ in range(workers)])
    # AsyncVectorEnv runs one env per process; step it n/workers times per "vector step"
    # so the same number of env steps is done as in the other variants.
    venv.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (steps * per, workers, 4)).astype(np.float32)
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    rate = workers * len(acts) / (time.perf_counter() - t0)
    venv.close()
    return rate


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--envs", type=int, default=32)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_vec.json"))
    args = p.parse_args()
    n, steps = args.envs, args.steps
    variants = {
        "stock_sequential": lambda: stock_sequential(n, steps),
        "vecfetch_1_thread": lambda: vec(n, steps, 1),
        "vecfetch_2_threads": lambda: vec(n, steps, 2),
        "vecfetch_2_threads_stock_actions": lambda: vec(n, steps, 2, stock_actions=True),
        "async_2_processes": lambda: async_processes(n, steps // 4),
        "physics_1_thread": lambda: physics(n, steps),
    }
    runs: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(args.repeats):
        for k, fn in variants.items():
            runs[k].append(fn())
    med = {k: statistics.median(v) for k, v in runs.items()}
    base = med["stock_sequential"]
    # two threads can at best run the physics twice as fast (mj_step releases the GIL)
    limit = {1: med["physics_1_thread"], 2: 2 * med["physics_1_thread"]}
    fractions = {}
    for k, v in med.items():
        threads = 1 if "1_thread" in k or k == "stock_sequential" else 2
        fractions[k] = v / limit[threads]
        print(
            f"{k:>32}: {v:7.0f} env-steps/s  ×{v / base:4.2f} of stock  "
            f"{fractions[k]:4.2f} of the {threads}-thread physics  (runs: "
            f"{', '.join(f'{x:.0f}' for x in runs[k])})"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps(
            {
                "env": ENV,
                "envs": n,
                "steps": steps,
                "steps_per_s": med,
                "fraction_of_physics": fractions,
                "all_runs": runs,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
