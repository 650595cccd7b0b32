"""Making a Fetch env from its MJCF file against copying a made one
(``robustcheck.envs.fetch.fresh_copy``, what ``GoalTask.make`` does for the Fetch v4 ids).

Compiling the model is most of ``gym.make``'s time; a copy takes the compiled model
(``mj_copyModel``) and the state after ``_env_setup`` (``mj_copyData``). Both give
bit-identical episodes (``tests/test_envs.py``). The two alternate, ``--rounds`` of each
per id; medians.

Run:  python benchmarks/bench_env_make.py [--rounds 20]
Writes benchmarks/results/bench_env_make.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from robustcheck.envs import FAST_OBS_IDS, import_gym
from robustcheck.envs.fetch import fresh_copy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results/bench_env_make.json"))
    args = ap.parse_args()
    gym = import_gym()
    out = {}
    for env_id in FAST_OBS_IDS:
        template = gym.make(env_id).unwrapped
        made, copied = [], []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            gym.make(env_id).unwrapped.close()
            t1 = time.perf_counter()
            fresh_copy(template)
            t2 = time.perf_counter()
            made.append(t1 - t0)
            copied.append(t2 - t1)
        m, c = statistics.median(made) * 1e3, statistics.median(copied) * 1e3
        out[env_id] = {"make_ms": m, "copy_ms": c, "ratio": m / c}
        print(f"{env_id:26s} make {m:5.1f} ms  copy {c:4.1f} ms  ×{m / c:.1f}")
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
