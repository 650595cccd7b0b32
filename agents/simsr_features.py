"""How SimSR shapes the encoder ψ of the zoo's agents (a diagnostic for the README).

For each task, ψ(s, g) of every agent is computed on the states of 20 scripted-expert
episodes (seeds 50000-50019, disjoint from training and test seeds) and their goals. Two
numbers per agent: the mean cosine distance M between ψ of random pairs of those inputs
(SimSR's metric; ψ is a ReLU layer, so M ∈ [0, 1]) and the mean ± std of ‖ψ‖.

    python agents/simsr_features.py [ENV_ID ...]
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from robustcheck.algos import ALGOS
from robustcheck.algos.simsr import cosine_distance
from robustcheck.data.experts import EXPERTS
from robustcheck.envs import EPISODE_STEPS, FETCH_ENV_IDS, rollout
from robustcheck.zoo import Zoo


def features(env_id: str) -> list[tuple[str, float, float, float]]:
    """``(name, mean pairwise M, mean ‖ψ‖, std ‖ψ‖)`` for each zoo agent of ``env_id``."""
    ep = rollout(env_id, np.arange(20) + 50_000, lambda t, s, g, k: EXPERTS[env_id](s, g))
    s = torch.as_tensor(ep.obs[:, :-1].reshape(-1, ep.obs.shape[-1]), dtype=torch.float32)
    g = torch.as_tensor(np.repeat(ep.goal, EPISODE_STEPS, axis=0), dtype=torch.float32)
    pairs = torch.randperm(len(s), generator=torch.Generator().manual_seed(0))
    rows = []
    zoo = Zoo.discover()
    for algo in ALGOS:
        name = f"{env_id}/{algo}"
        if name not in zoo:
            continue
        with torch.no_grad():
            z = zoo.load(name).agent.encode(s, g)
        norm = z.norm(dim=-1)
        rows.append((name, cosine_distance(z, z[pairs]).mean().item(), norm.mean().item(),
                     norm.std().item()))  # fmt: skip
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)
    print("| agent | mean M(ψ_i, ψ_j) | ‖ψ‖ |\n|---|---|---|")
    for env in sys.argv[1:] or FETCH_ENV_IDS:
        for name, m, n, sd in features(env):
            print(f"| {name} | {m:.3f} | {n:.2f} ± {sd:.2f} |")
