"""Training speed: minibatch updates per second of each algorithm (batch 512), on
FetchPush-v4-shaped random data, measured side by side in one run.

Every configuration is built once; then ``--rounds`` rounds each time ``--updates``
updates of every configuration at every torch thread count in turn, and the median round
counts. Interleaving keeps the machine's drift out of the ratios (SCAA and SAReg step
time over the plain step time; 2 torch threads over 1). SAReg is timed at its full ε
(no ramp), the most it costs.

Run:  python benchmarks/bench_train.py [--updates 50] [--rounds 5] [--threads 1,2]
                                       [--only ddpg,gcsl,gofar,ddpg+sareg,...]
                                       [--device cpu|cuda|cuda:N]
Writes benchmarks/results/bench_train.json (``--out`` elsewhere). ``--device cuda`` times
the updates on a GPU (networks and minibatches there, as ``robustcheck train --device``);
every number in benchmarks/README.md is a CPU one.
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
from robustcheck.algos import ALGOS, BASE_ALGOS, DEFENDED, TrainConfig
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.algos.training import fit_normalizer
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler
from robustcheck.defenses.registry import get_algorithm
from robustcheck.defenses.sareg import SAReg
from robustcheck.defenses.scaa import DEFAULT_ATTACK, TWINS, with_scaa
from robustcheck.errors import UsageError
from robustcheck.evaluation import check_device


def fake_push_data(n: int = 200, T: int = 50) -> Transitions:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n, T + 1, 25))
    ag = rng.normal(size=(n, T + 1, 3)) * 0.1
    g = np.repeat(rng.normal(size=(n, 1, 3)) * 0.1, T, axis=1)
    return Transitions(obs, ag, g, rng.uniform(-1, 1, (n, T, 4)).astype(np.float32))


def timed_updates(
    spec: AlgorithmSpec,
    data: Transitions,
    updates: int,
    cfg: TrainConfig,
    device: torch.device | str = "cpu",
) -> Callable[[], float]:
    """A function running ``updates`` updates of a freshly built algorithm on ``device``
    (built as ``train`` builds it: on the CPU, then moved); returns seconds."""
    device = torch.device(device)
    torch.manual_seed(0)
    agent = GCAgent(25, 3, 4, critic=spec.trains_critic)
    sampler = HERSampler(data, spec.default_relabel, seed=0, device=device)
    fit_normalizer(agent, data, sampler, 0)
    algo = spec.build(agent.to(device), cfg)
    batches = [sampler.sample(cfg.batch_size) for _ in range(updates)]
    for b in batches[:3]:
        algo.update(b)

    def run() -> float:
        t0 = time.perf_counter()
        for b in batches:
            algo.update(b)
        if device.type == "cuda":
            torch.cuda.synchronize(device)  # count the queued kernels, not just their launch
        return time.perf_counter() - t0

    return run


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--updates", type=int, default=50, help="updates per timed round")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median counts)")
    p.add_argument(
        "--threads", default="1,2", help="torch thread counts, comma-separated (default 1,2)"
    )
    p.add_argument(
        "--only",
        default=None,
        help="comma-separated configurations to time (default: all; e.g. "
        "ddpg,gcsl,gofar,ddpg+sareg,gcsl+sareg,gofar+sareg for the SAReg ratios alone)",
    )
    p.add_argument("--device", default="cpu", help="torch device (default cpu; cuda, cuda:N)")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_train.json"))
    args = p.parse_args()
    try:
        device = check_device(args.device)
    except UsageError as e:
        p.error(str(e))
    threads = [int(t) for t in args.threads.split(",")]
    data, cfg = fake_push_data(), TrainConfig()
    # the paper's defended algorithms (SCAA on a base, SAR on a SimSR agent); the combined
    # names (ARTs) cost their parts' sum
    paper = [
        n
        for n in DEFENDED
        if n.count("+") == 1 and not n.endswith("-simsr+scaa") and "sareg" not in n
    ]
    factories = {name: get_algorithm(name) for name in ALGOS + tuple(paper)}
    # SCAA's two batch layouts: B/2 clean + B/2 twins (the default) and B + B twins.
    for base in BASE_ALGOS:
        for twins in TWINS:
            factories[f"{base}+scaa[{twins}]"] = with_scaa(
                get_algorithm(base), DEFAULT_ATTACK, twins
            )
    # SAReg at its full ε from the first update (its default ramp would leave it off for
    # the first half of a 40,000-update training: nothing to time)
    for base in BASE_ALGOS:
        factories[f"{base}+sareg"] = get_algorithm(f"{base}+sareg", sareg=SAReg(ramp=(0.0, 0.0)))
    if args.only:
        keep = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in keep if n not in factories]
        if unknown:
            p.error(f"unknown configuration(s) {unknown}: choose from {', '.join(factories)}")
        factories = {n: factories[n] for n in keep}
    runs = {
        name: timed_updates(f, data, args.updates, cfg, device) for name, f in factories.items()
    }
    times: dict[int, dict[str, list[float]]] = {t: {name: [] for name in runs} for t in threads}
    for _ in range(args.rounds):
        for t in threads:
            torch.set_num_threads(t)
            for name, run in runs.items():
                times[t][name].append(run())
    rates = {
        t: {name: args.updates / statistics.median(ts) for name, ts in times[t].items()}
        for t in threads
    }
    for name in runs:
        cells = "  ".join(f"{rates[t][name]:6.1f} ({t} thr)" for t in threads)
        print(f"{name:>20}: {cells} updates/s (batch {cfg.batch_size}, {device})")
    ratios: dict[str, dict[str, float]] = {}
    sareg_ratios: dict[str, dict[str, float]] = {}
    for t in threads:
        ratios[str(t)] = {}
        sareg_ratios[str(t)] = {}
        for base in BASE_ALGOS:
            for twins in TWINS:
                name = f"{base}+scaa[{twins}]"
                if base not in runs or name not in runs:
                    continue
                ratio = rates[t][base] / rates[t][name]
                ratios[str(t)][name] = ratio
                print(
                    f"{t} thread(s): SCAA ({twins:>6} batch) step time / plain step time, "
                    f"{base:>5}: {ratio:.2f}x  (target ≤ 2.5x)"
                )
            if base in runs and f"{base}+sareg" in runs:
                ratio = rates[t][base] / rates[t][f"{base}+sareg"]
                sareg_ratios[str(t)][f"{base}+sareg"] = ratio
                print(
                    f"{t} thread(s): SAReg step time / plain step time, {base:>5}: "
                    f"{ratio:.2f}x  (target ≤ 2.5x)"
                )
    speedup = {}
    if len(threads) > 1:
        lo, hi = min(threads), max(threads)
        speedup = {name: rates[hi][name] / rates[lo][name] for name in runs}
        for name in ALGOS:
            if name in runs:
                print(f"{name:>20}: {hi} threads / {lo}: {speedup[name]:.2f}x updates/s")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps(
            {
                "threads": threads,
                "device": str(device),
                "batch_size": cfg.batch_size,
                "updates": args.updates,
                "rounds": args.rounds,
                "updates_per_s": {str(t): r for t, r in rates.items()},
                "scaa_step_time_ratio": ratios,
                "sareg_step_time_ratio": sareg_ratios,
                "thread_speedup": speedup,
                "command": "python benchmarks/bench_train.py "
                f"--updates {args.updates} --rounds {args.rounds} --threads {args.threads}"
                + (f" --only {args.only}" if args.only else "")
                + (f" --device {args.device}" if device.type != "cpu" else ""),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
