"""Env stepping on FetchPush-v4: threads against processes, fast against stock code, and
each as a fraction of the bare physics in the same run.

(1) stock envs stepped one after another (gymnasium-robotics' own code);
(2) VecFetch, fast observations and actions, 1 thread;
(3) VecFetch, fast observations and actions, 2 threads (mj_step releases the GIL);
(4) VecFetch, 2 threads, fast observations but the stock ``_set_action``/``_step_callback``;
(5) gymnasium AsyncVectorEnv, 2 worker processes (stock envs, IPC per step);
(6) the physics time inside the real episodes of (2): the 20 ``mj_step`` substeps alone;
(7) the physics limit, replayed: every env step's MuJoCo state (``mjSTATE_INTEGRATION``:
    qpos, qvel, warm start, ctrl, mocap) recorded in real 1-thread episodes, then the same
    20 substeps from each recorded state on 1 and on 2 threads (each thread its half of
    the envs; ``mj_step`` releases the GIL), in lockstep order as an evaluation steps. The
    same physics work as the episodes, nothing else around it: the fractions are of this
    measured limit, per thread count;
(8) the same replay with each env's whole episode at once (its data hot in cache): what
    physics alone could do if no policy had to act between steps.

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


def recorded_states(n: int, steps: int) -> tuple[VecFetch, list[list[np.ndarray]]]:
    """Real VecFetch episodes (1 thread, the actions of the other variants) with each
    env's MuJoCo state recorded before every physics step."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    v = VecFetch(ENV, n, workers=1)
    v.reset(list(range(n)))
    states: list[list[np.ndarray]] = [[] for _ in v.envs]
    for e, rec in zip(v.envs, states, strict=True):
        stock = e._mujoco_step

        def record(action, _stock=stock, _e=e, _rec=rec):
            st = np.empty(mujoco.mj_stateSize(_e.model, spec))
            mujoco.mj_getState(_e.model, _e.data, st, spec)
            _rec.append(st)
            _stock(action)

        e._mujoco_step = record
    acts = actions(n, steps)
    for t in range(steps):
        v.step(acts[t])
    return v, states


def physics_replay(
    v: VecFetch, states: list[list[np.ndarray]], threads: int, lockstep: bool = True
) -> float:
    """Env steps per second of the recorded physics alone, on ``threads`` threads. In
    ``lockstep`` order (what an evaluation does: every env one step, then the next step)
    each step touches every env's MuJoCo data in turn; otherwise each env runs its whole
    episode at once, its data hot in cache (faster, but no policy can step that way)."""
    import threading

    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    steps = len(states[0])

    def work(idx: range) -> None:
        envs = [(v.envs[i].model, v.envs[i].data, v.envs[i].n_substeps, states[i]) for i in idx]
        order = (
            [(e, t) for t in range(steps) for e in envs]
            if lockstep
            else [(e, t) for e in envs for t in range(steps)]
        )
        for (m, d, sub, st), t in order:
            mujoco.mj_setState(m, d, st[t], spec)
            mujoco.mj_step(m, d, nstep=sub)

    parts = [range(k, len(v.envs), threads) for k in range(threads)]
    pool = [threading.Thread(target=work, args=(p,)) for p in parts]
    t0 = time.perf_counter()
    for th in pool:
        th.start()
    for th in pool:
        th.join()
    return sum(len(s) for s in states) / (time.perf_counter() - t0)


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
    recorded = recorded_states(n, steps)
    variants = {
        "stock_sequential": lambda: stock_sequential(n, steps),
        "vecfetch_1_thread": lambda: vec(n, steps, 1),
        "vecfetch_2_threads": lambda: vec(n, steps, 2),
        "vecfetch_2_threads_stock_actions": lambda: vec(n, steps, 2, stock_actions=True),
        "async_2_processes": lambda: async_processes(n, steps // 4),
        "physics_in_episodes_1_thread": lambda: physics(n, steps),
        "physics_limit_1_thread": lambda: physics_replay(*recorded, 1),
        "physics_limit_2_threads": lambda: physics_replay(*recorded, 2),
        "physics_contiguous_1_thread": lambda: physics_replay(*recorded, 1, lockstep=False),
        "physics_contiguous_2_threads": lambda: physics_replay(*recorded, 2, lockstep=False),
    }
    runs: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(args.repeats):
        for k, fn in variants.items():
            runs[k].append(fn())
    med = {k: statistics.median(v) for k, v in runs.items()}
    base = med["stock_sequential"]
    limit = {1: med["physics_limit_1_thread"], 2: med["physics_limit_2_threads"]}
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
                "physics_2_threads_over_1": limit[2] / limit[1],
                "all_runs": runs,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
