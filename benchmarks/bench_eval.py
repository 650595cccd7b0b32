"""Evaluation throughput on FetchPush-v4 with a random-weight agent, side by side:

(a) the batched evaluator, clean;
(b) the batched evaluator under SCR-PGD-10 (one batched attack call per step);
(c) a naive loop: one stock env, batch-1 torch calls each step, under the same attack
    (the way paper repos evaluate).

Run:  python benchmarks/bench_eval.py [--episodes 64] [--naive-episodes 8] [--repeats 3]
Prints env-steps/s of each and the ratios (b)/(a) and (b)/(c); writes
benchmarks/results/bench_eval.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

import robustcheck as rc
from robustcheck.agent import GCAgent
from robustcheck.attacks import parse
from robustcheck.envs import EPISODE_STEPS, import_gym

ENV = "FetchPush-v4"
ATTACK = "scr-pgd(eps=0.1, target=state, neg=-s-g)"


def random_agent() -> GCAgent:
    torch.manual_seed(0)
    agent = GCAgent(25, 3, 4)
    agent.eval()
    return agent


def naive(agent: GCAgent, episodes: int) -> float:
    """Steps/s of a one-env, batch-1 loop with the attack each step."""
    attack = parse(ATTACK)
    env = import_gym().make(ENV)
    t0 = time.perf_counter()
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        for _ in range(EPISODE_STEPS):
            s = torch.as_tensor(obs["observation"], dtype=torch.float32)[None]
            g = torch.as_tensor(obs["desired_goal"], dtype=torch.float32)[None]
            sa, ga = attack.perturb(agent, s, g)
            with torch.no_grad():
                a = agent.act(sa, ga)[0].numpy()
            obs, *_ = env.step(a)
    return episodes * EPISODE_STEPS / (time.perf_counter() - t0)


def batched(agent: GCAgent, episodes: int, attack: str | None) -> float:
    r = rc.evaluate(agent, ENV, attack, episodes=episodes, seeds=[0], wave=episodes)
    return episodes * EPISODE_STEPS / r.wall_s


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--naive-episodes", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_eval.json"))
    args = p.parse_args()
    agent = random_agent()
    batched(agent, 8, None)  # warm up: build the env pool
    runs: dict[str, list[float]] = {"clean": [], "scr_pgd": [], "naive": []}
    for _ in range(args.repeats):  # interleaved, so drift hits all three alike
        runs["clean"].append(batched(agent, args.episodes, None))
        runs["scr_pgd"].append(batched(agent, args.episodes, ATTACK))
        runs["naive"].append(naive(agent, args.naive_episodes))
    med = {k: statistics.median(v) for k, v in runs.items()}
    result = {
        "env": ENV,
        "attack": ATTACK,
        "episodes": args.episodes,
        "naive_episodes": args.naive_episodes,
        "repeats": args.repeats,
        "steps_per_s": med,
        "all_runs": runs,
        "ratio_attacked_over_clean": med["scr_pgd"] / med["clean"],
        "ratio_attacked_over_naive": med["scr_pgd"] / med["naive"],
        "machine": {
            "cpus": __import__("os").cpu_count(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "processor": platform.processor() or platform.machine(),
        },
    }
    for k, v in med.items():
        print(f"{k:>8}: {v:8.0f} env-steps/s  (runs: {', '.join(f'{x:.0f}' for x in runs[k])})")
    print(f"(b)/(a) attacked/clean = {result['ratio_attacked_over_clean']:.2f}   (target ≥ 0.9)")
    print(f"(b)/(c) attacked/naive = {result['ratio_attacked_over_naive']:.2f}   (target ≥ 3)")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    _ = np  # numpy imported for the env stack


if __name__ == "__main__":
    main()
