"""How the lockstep stepper shares a step's envs among its threads: fixed halves (each
thread its ``np.array_split`` chunk, the pool's threads only; robustcheck before session
12) against one shared queue (each thread, the caller included, takes the next env; now),
on FetchPush-v4, 32 envs, 2 threads.

A lockstep step waits for its slowest thread, and an env in contact with the object costs
more physics than a free one, so fixed halves leave a thread idle at the end of most
steps. Both give the same episodes (every env's step is its own). The variants alternate
in blocks of 10 steps on the same envs (this VM drifts by ±20 % within a minute).

Run:  python benchmarks/bench_lockstep.py [--blocks 60]
Writes benchmarks/results/bench_lockstep.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

import robustcheck.envs.vec as vec_module
from robustcheck.envs import VecFetch

ENV = "FetchPush-v4"


def halves(pool: ThreadPoolExecutor, workers: int) -> Callable[..., list[Any]]:
    """The former ``VecGoalEnv._map``: fixed chunks, one per pool thread."""

    def _map(self: Any, fn: Callable[[int], Any], idx: Sequence[int]) -> list[Any]:
        chunks = np.array_split(np.asarray(idx), min(workers, len(idx)))
        interval = sys.getswitchinterval()
        sys.setswitchinterval(vec_module._SWITCH_INTERVAL)
        try:
            parts = pool.map(lambda c: [fn(int(i)) for i in c], chunks)
            return [o for part in parts for o in part]
        finally:
            sys.setswitchinterval(interval)

    return _map


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=60)
    default = Path(__file__).parent / "results/bench_lockstep.json"
    ap.add_argument("--out", default=str(default))
    args = ap.parse_args()
    n, workers = 32, 2
    vec = VecFetch(ENV, n, workers=workers)
    pool = ThreadPoolExecutor(workers)
    variants = {"fixed halves": halves(pool, workers), "shared queue": vec_module.VecGoalEnv._map}
    rng = np.random.default_rng(0)
    spent = dict.fromkeys(variants, 0.0)
    for block in range(args.blocks):
        if block % 10 == 0:  # a fresh episode every 50 steps, as evaluation runs
            vec.reset(list(range(block, block + n)))
        name = list(variants)[block % 2]
        vec_module.VecGoalEnv._map = variants[name]  # type: ignore[method-assign]
        acts = rng.uniform(-1, 1, (10, n, 4)).astype(np.float32)
        t0 = time.perf_counter()
        for a in acts:
            vec.step(a)
        spent[name] += time.perf_counter() - t0
    vec_module.VecGoalEnv._map = variants["shared queue"]  # type: ignore[method-assign]
    vec.close()
    pool.shutdown()
    rates = {k: (args.blocks // 2) * 10 * n / s for k, s in spent.items()}
    rates["ratio"] = rates["shared queue"] / rates["fixed halves"]
    print(", ".join(f"{k} {v:.0f} env-steps/s" for k, v in rates.items() if k != "ratio"),
          f"ratio {rates['ratio']:.3f}")  # fmt: skip
    Path(args.out).write_text(json.dumps(rates, indent=1))


if __name__ == "__main__":
    main()
