"""Training speed: minibatch updates per second of each algorithm (batch 512), on
FetchPush-v4-shaped random data, measured side by side in one run.

Every configuration is built once; then ``--rounds`` rounds each time ``--updates``
updates of every configuration in turn, and the median round counts. Interleaving keeps
the machine's drift out of the ratios (SCAA step time over the plain step time).

Run:  python benchmarks/bench_train.py [--updates 50] [--rounds 5] [--threads 1]
Writes benchmarks/results/bench_train.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from robustcheck.agent import GCAgent
from robustcheck.algos import ALGOS, BASE_ALGOS, DEFENDED, get_algorithm
from robustcheck.algos.common import TrainConfig, fit_normalizer
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler
from robustcheck.defenses.scaa import DEFAULT_ATTACK, TWINS, with_scaa


def fake_push_data(n: int = 200, T: int = 50) -> Transitions:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n, T + 1, 25))
    ag = rng.normal(size=(n, T + 1, 3)) * 0.1
    g = np.repeat(rng.normal(size=(n, 1, 3)) * 0.1, T, axis=1)
    return Transitions(obs, ag, g, rng.uniform(-1, 1, (n, T, 4)).astype(np.float32))


def timed_updates(
    factory: object, data: Transitions, updates: int, cfg: TrainConfig
) -> Callable[[], float]:
    """A function running ``updates`` updates of a freshly built algorithm; returns seconds."""
    torch.manual_seed(0)
    agent = GCAgent(25, 3, 4, critic=bool(getattr(factory, "trains_critic", True)))
    sampler = HERSampler(data, getattr(factory, "default_relabel", 0.5), seed=0)
    fit_normalizer(agent, data, sampler, 0)
    algo = factory(agent, cfg)  # type: ignore[operator]
    batches = [sampler.sample(cfg.batch_size) for _ in range(updates)]
    for b in batches[:3]:
        algo.update(b)

    def run() -> float:
        t0 = time.perf_counter()
        for b in batches:
            algo.update(b)
        return time.perf_counter() - t0

    return run


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--updates", type=int, default=50)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_train.json"))
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    data, cfg = fake_push_data(), TrainConfig()
    # the paper's defended algorithms (SCAA on a base, SAR on a SimSR agent); the combined
    # names (ARTs) cost their parts' sum
    paper = [n for n in DEFENDED if n.count("+") == 1 and not n.endswith("-simsr+scaa")]
    factories: dict[str, object] = {name: get_algorithm(name) for name in ALGOS + tuple(paper)}
    # SCAA's two batch layouts: B/2 clean + B/2 twins (the default) and B + B twins.
    for base in BASE_ALGOS:
        for twins in TWINS:
            factories[f"{base}+scaa[{twins}]"] = with_scaa(
                get_algorithm(base), DEFAULT_ATTACK, twins
            )
    runs = {name: timed_updates(f, data, args.updates, cfg) for name, f in factories.items()}
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, run in runs.items():
            times[name].append(run())
    rates = {name: args.updates / statistics.median(t) for name, t in times.items()}
    for name, r in rates.items():
        print(
            f"{name:>20}: {r:6.1f} updates/s "
            f"(batch {cfg.batch_size}, {args.threads} torch thread(s))"
        )
    ratios = {}
    for base in BASE_ALGOS:
        for twins in TWINS:
            ratio = rates[base] / rates[f"{base}+scaa[{twins}]"]
            ratios[f"{base}+scaa[{twins}]"] = ratio
            print(
                f"SCAA ({twins:>6} batch) step time / plain step time, {base:>5}: {ratio:.2f}x"
                "  (target ≤ 2.5x)"
            )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps(
            {
                "threads": args.threads,
                "batch_size": cfg.batch_size,
                "updates": args.updates,
                "rounds": args.rounds,
                "updates_per_s": rates,
                "scaa_step_time_ratio": ratios,
                "command": "python benchmarks/bench_train.py "
                f"--updates {args.updates} --rounds {args.rounds} --threads {args.threads}",
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
