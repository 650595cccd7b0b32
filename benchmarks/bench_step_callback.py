"""The block-gripper step callback: MuJoCo's full ``mj_forward`` (the stock code's) against
the position stage only (``mj_kinematics`` + ``mj_comPos``, robustcheck's fast actions),
on FetchPush-v4, 32 envs, 1 and 2 threads.

Both give bit-identical episodes (``tests/test_envs.py``). This VM drifts by ±20 % within a
minute, so the two variants alternate in blocks of 10 lockstep steps on the same envs and
each variant's time is summed over its 20 blocks: a paired comparison, drift hits both.

Run:  python benchmarks/bench_step_callback.py [--blocks 40]
Writes benchmarks/results/bench_step_callback.json.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from robustcheck.envs import VecFetch

ENV = "FetchPush-v4"
FINGERS = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")


def full_forward(env: Any) -> Callable[[], None]:
    """The stock callback's writes and its ``mj_forward``, from cached addresses (so only
    the MuJoCo call differs from the fast one)."""
    import mujoco

    model, data = env.model, env.data
    adr = [int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)])
           for n in FINGERS]  # fmt: skip

    def callback() -> None:
        for a in adr:
            data.qpos[a : a + 1] = 0.0
        mujoco.mj_forward(model, data)

    return callback


def paired(workers: int, blocks: int, n: int = 32, steps: int = 10) -> dict[str, float]:
    """env-steps/s of each variant, alternating blocks of ``steps`` lockstep steps."""
    vec = VecFetch(ENV, n, workers=workers)
    variants = {
        "mj_forward": [full_forward(e) for e in vec.envs],
        "kinematics": [e._step_callback for e in vec.envs],
    }
    rng = np.random.default_rng(0)
    spent = dict.fromkeys(variants, 0.0)
    for block in range(blocks):
        if block % 10 == 0:  # a fresh episode every 50 steps per env, as evaluation runs
            vec.reset(list(range(block, block + n)))
        name = list(variants)[block % 2]
        for env, cb in zip(vec.envs, variants[name]):
            env._step_callback = cb
        acts = rng.uniform(-1, 1, (steps, n, 4)).astype(np.float32)
        t0 = time.perf_counter()
        for a in acts:
            vec.step(a)
        spent[name] += time.perf_counter() - t0
    vec.close()
    return {k: (blocks // 2) * steps * n / s for k, s in spent.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=40)
    ap.add_argument(
        "--out", default=str(Path(__file__).parent / "results/bench_step_callback.json")
    )
    args = ap.parse_args()
    out = {}
    for workers in (1, 2):
        r = paired(workers, args.blocks)
        r["ratio"] = r["kinematics"] / r["mj_forward"]
        out[f"{workers}_thread{'s' * (workers > 1)}"] = r
        print(f"{workers} thread(s): mj_forward {r['mj_forward']:.0f}, kinematics "
              f"{r['kinematics']:.0f} env-steps/s, ratio {r['ratio']:.3f}")  # fmt: skip
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
