"""Lockstep stepping on worker processes with shared memory, against threads: is the GIL
what keeps two stepping threads from the two-core physics limit?

Threads share one interpreter, so the Python around each ``mj_step`` (~0.17 ms a Fetch
step) runs one thread at a time. ``ProcVecEnv`` below removes that: each forked worker
owns a slice of the envs and steps it with its own interpreter. Unlike gymnasium's
``AsyncVectorEnv`` (a pipe per env, every observation pickled: ~1.5 ms a step) the
actions, observations and flags live in shared memory and each worker gets one few-byte
command a step. Episodes are bit-identical to ``VecFetch``'s (checked here).

The variants alternate in blocks of 10 lockstep steps on their own envs (FetchPush-v4,
32 envs; a fresh episode every 150 steps), each variant's time summed over its blocks: a
paired comparison on this drifting VM.

Run:  python benchmarks/bench_procs.py [--blocks 60]
Writes benchmarks/results/bench_procs.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import struct
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robustcheck.envs import VecFetch, goal_task
from robustcheck.envs.task import GoalTask

_CMD = struct.Struct("<cq?")
"""A command: its letter (``r`` reset, ``s`` step, ``q`` quit), the active env count, the
step's ``flags``."""


class _Shared:
    """The arrays parent and workers share, one row per env."""

    def __init__(self, ctx: Any, n: int, task: GoalTask):
        def array(dtype: Any, *shape: int) -> np.ndarray:
            size = int(np.prod(shape)) * np.dtype(dtype).itemsize
            return np.frombuffer(ctx.RawArray("b", max(size, 1)), dtype=dtype,
                                 count=int(np.prod(shape))).reshape(shape)  # fmt: skip

        self.seeds = array(np.int64, n)
        self.actions = array(np.float32, n, task.action_dim)
        self.live = array(np.bool_, n)
        self.obs = array(np.float64, n, task.obs_dim)
        self.ag = array(np.float64, n, task.goal_dim)
        self.goal = array(np.float64, n, task.goal_dim)
        self.done = array(np.bool_, n)
        self.success = array(np.float32, n)


def _worker(task: GoalTask, lo: int, hi: int, shared: _Shared, conn: Any) -> None:
    """A worker's loop: make envs ``lo:hi`` and reset/step them on command."""
    try:
        vec = VecFetch(task, hi - lo, workers=1)
    except BaseException as e:
        conn.send_bytes(b"E" + f"{type(e).__name__}: {e}".encode())
        return
    conn.send_bytes(b"k")
    while True:
        try:
            letter, active, flags = _CMD.unpack(conn.recv_bytes())
        except (EOFError, OSError):  # the parent is gone
            return
        if letter == b"q":
            vec.close()
            return
        mine = slice(lo, lo + active)
        try:
            if letter == b"r":
                s, ag, g = vec.reset(shared.seeds[mine])
            else:
                s, ag, g, done, success = vec.step_live(
                    shared.actions[mine], shared.live[mine].copy(), flags=flags
                )
                shared.done[mine], shared.success[mine] = done, success
            shared.obs[mine], shared.ag[mine], shared.goal[mine] = s, ag, g
        except BaseException as e:
            conn.send_bytes(b"E" + f"{type(e).__name__}: {e}".encode())
            continue
        conn.send_bytes(b"k")


class ProcVecEnv:
    """``n`` envs of one goal task stepped in lockstep by ``workers`` forked processes
    (each stepping a contiguous slice), with ``VecFetch``'s ``reset``/``step``/``close``."""

    def __init__(self, task: GoalTask, n: int, workers: int):
        self.task = task
        self.n = n
        self.obs_dim, self.goal_dim, self.action_dim = task.obs_dim, task.goal_dim, task.action_dim
        self.workers = max(1, min(workers, n))
        ctx = mp.get_context("fork")
        self._shared = _Shared(ctx, n, task)
        bounds = np.linspace(0, n, self.workers + 1).round().astype(int)
        self._slices = list(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        for lo, hi in self._slices:
            ours, theirs = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(task, lo, hi, self._shared, theirs),
                            daemon=True, name=f"robustcheck-env-{lo}-{hi}")  # fmt: skip
            p.start()
            theirs.close()
            self._conns.append(ours)
            self._procs.append(p)
        self._active = n
        self._answers(range(self.workers))  # every worker has made its envs

    def _answers(self, which: Sequence[int] | range) -> None:
        """Wait for each worker in ``which`` to answer; raise the first error."""
        errors = []
        for k in which:
            try:
                reply = self._conns[k].recv_bytes()
            except (EOFError, OSError):
                reply = f"Ewas stopped (exit code {self._procs[k].exitcode})".encode()
            if reply != b"k":
                errors.append(reply[1:].decode(errors="replace"))
        if errors:
            raise RuntimeError(f"an env worker process failed: {errors[0]}")

    def _run(self, letter: bytes, flags: bool = False) -> None:
        busy = [k for k, (lo, _) in enumerate(self._slices) if lo < self._active]
        for k in busy:
            lo, hi = self._slices[k]
            self._conns[k].send_bytes(_CMD.pack(letter, min(hi, self._active) - lo, flags))
        self._answers(busy)

    def _view(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sh, k = self._shared, self._active
        return sh.obs[:k].copy(), sh.ag[:k].copy(), sh.goal[:k].copy()

    def reset(self, seeds: Sequence[int] | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reset the first ``len(seeds)`` envs, env ``i`` with ``seeds[i]``."""
        if len(seeds) > self.n:
            raise ValueError(f"{len(seeds)} seeds for {self.n} envs")
        self._active = len(seeds)
        self._shared.seeds[: self._active] = np.asarray(seeds, dtype=np.int64)
        self._run(b"r")
        return self._view()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step every active env with its row of ``actions``; returns ``(s, ag, g)``."""
        s, ag, g, _, _ = self.step_live(actions, np.ones(self._active, dtype=bool), flags=False)
        return s, ag, g

    def step_live(
        self, actions: np.ndarray, live: np.ndarray, flags: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``VecFetch.step_live``."""
        k = self._active
        self._shared.actions[:k] = np.asarray(actions, dtype=np.float32)[:k]
        self._shared.live[:k] = np.asarray(live[:k], dtype=bool)
        self._run(b"s", flags)
        s, ag, g = self._view()
        return s, ag, g, self._shared.done[:k].copy(), self._shared.success[:k].copy()

    def close(self) -> None:
        """Stop the workers (each closes its envs)."""
        for conn in self._conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send_bytes(_CMD.pack(b"q", 0, False))
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []


def paired(blocks: int, n: int = 32, steps: int = 10) -> dict[str, Any]:
    """env-steps/s of each variant over alternating blocks, and whether they agree."""
    task = goal_task("FetchPush-v4")
    variants: dict[str, Any] = {
        "threads_1": VecFetch(task, n, workers=1),
        "threads_2": VecFetch(task, n, workers=2),
        "processes_2": ProcVecEnv(task, n, 2),
    }
    rng = np.random.default_rng(0)
    spent = dict.fromkeys(variants, 0.0)
    same = True
    for block in range(blocks):
        if block % 15 == 0:
            for vec in variants.values():
                vec.reset(list(range(block, block + n)))
        acts = rng.uniform(-1, 1, (steps, n, 4)).astype(np.float32)
        last = {}
        for name, vec in variants.items():
            t0 = time.perf_counter()
            for a in acts:
                last[name] = vec.step(a)
            spent[name] += time.perf_counter() - t0
        same &= all(np.array_equal(x, y) for x, y in zip(last["threads_2"], last["processes_2"]))
    variants["processes_2"].close()
    out: dict[str, Any] = {k: blocks * steps * n / s for k, s in spent.items()}
    out["processes_over_threads"] = out["processes_2"] / out["threads_2"]
    out["bit_identical"] = bool(same)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=60)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results/bench_procs.json"))
    args = ap.parse_args()
    r = paired(args.blocks)
    print(f"threads 1: {r['threads_1']:.0f}, threads 2: {r['threads_2']:.0f}, processes 2: "
          f"{r['processes_2']:.0f} env-steps/s; processes/threads "
          f"{r['processes_over_threads']:.3f}; bit-identical: {r['bit_identical']}")  # fmt: skip
    Path(args.out).write_text(json.dumps(r, indent=1))


if __name__ == "__main__":
    main()
