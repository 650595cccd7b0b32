"""Wall time for ``robustcheck fix`` to harden the FetchReach DDPG zoo agent on this machine.

The requirements are the zoo agent's failures at ε = 0.1 (the SCR attacks with the
negative tuples that break it) with ``min_return`` 25 (≈ 84 % of its clean return), on
the zoo's protocol (seeds 0-4 × 10 episodes); the fix uses its defaults (SCAA, 400
updates per epoch, stop once every requirement holds 5 % above its threshold
(``--stop-margin``, since session 12; the recorded 61 s run stopped at a bare pass, which
its first epoch cleared by far more) and the clean return is within 5 %). Needs the
agent's dataset (``.data/FetchReach-v4-random-s0``; regenerated from its recipe when
missing, which is timed separately).

Run:  python benchmarks/bench_fix.py [--threads 1]
Writes benchmarks/results/bench_fix.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from robustcheck.algos.rows import EpochRow
from robustcheck.fix import FixConfig, Requirement, fix_agent

AGENT = "FetchReach-v4/ddpg"
ATTACKS = [
    "scr-fgsm(eps=0.1, target=state, neg=s-g)",
    "scr-fgsm(eps=0.1, target=state, neg=-s-g)",
    "scr-pgd(eps=0.1, target=state, neg=s-g)",
    "scr-pgd(eps=0.1, target=state, neg=-s-g)",
]


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--min-return", type=float, default=25.0)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_fix.json"))
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    reqs = [Requirement(a, args.min_return, (0, 1, 2, 3, 4), 10) for a in ATTACKS]
    epochs: list[float] = []
    t_epoch = [time.perf_counter()]

    def on_epoch(done: int, total: int, row: EpochRow) -> None:
        now = time.perf_counter()
        epochs.append(now - t_epoch[0])
        t_epoch[0] = now
        print(
            f"epoch {done}: clean {row.eval_return:.2f}, worst attacked {min(row.req_returns):.2f}"
        )

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        outcome = fix_agent(
            AGENT, reqs, Path(tmp) / "hardened.safetensors", FixConfig(), on_epoch=on_epoch
        )
        wall = time.perf_counter() - t0
    print(
        f"{AGENT}: {outcome.status} in {wall:.0f} s ({outcome.epochs} epoch(s); "
        f"{args.threads} torch thread(s), env workers = cores)"
    )
    for b, a in zip(outcome.before, outcome.after):
        print(f"  {b.attack:<45} {b.mean:6.2f} → {a.mean:6.2f}")
    doc = {
        "agent": AGENT,
        "command": f"python benchmarks/bench_fix.py --threads {args.threads}",
        "threads": args.threads,
        "status": outcome.status,
        "wall_s": wall,
        "epochs": outcome.epochs,
        "epoch_wall_s": epochs,
        "before": {c.attack: c.mean for c in outcome.before},
        "after": {c.attack: c.mean for c in outcome.after},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
