"""Sensitivity-Aware Regulariser (the paper's Def. 5) as SimSR's immediate term.

SimSR's ``|r_i − r_j|`` is almost always 0 under sparse rewards; SAR replaces it with the
difference of the pairs' local Lipschitz ratios of the metric, on states and (weighted by
β) on goals:

    |M(x_i, x_i + δ_si)/‖δ_si‖ − M(x_j, x_j + δ_sj)/‖δ_sj‖| + β |… same for goals …|

with δ drawn uniformly in the ε-ball of the normalised input (the threat model's ball).
"""

from __future__ import annotations

from typing import Any

import torch

from robustcheck.agent import GCAgent
from robustcheck.algos.simsr import PairTerm, WithSimSR, cosine_distance
from robustcheck.data.her import Batch


def sar_term(beta: float = 1.0, eps: float = 0.1) -> PairTerm:
    """The SAR pair term with trade-off ``beta`` and perturbation radius ``eps``."""

    def term(agent: GCAgent, b: Batch, perm: torch.Tensor) -> torch.Tensor:
        _, s_std, _, g_std = agent.input_stats()
        with torch.no_grad():
            z = agent.encode(b.s, b.g)
            d_s = (torch.rand_like(b.s) * 2 - 1) * eps * s_std
            d_g = (torch.rand_like(b.g) * 2 - 1) * eps * g_std
            # sensitivity per sample, with δ measured in the normalised space
            sens_s = cosine_distance(z, agent.encode(b.s + d_s, b.g)) / (d_s / s_std).norm(dim=-1)
            sens_g = cosine_distance(z, agent.encode(b.s, b.g + d_g)) / (d_g / g_std).norm(dim=-1)
        return (sens_s - sens_s[perm]).abs() + beta * (sens_g - sens_g[perm]).abs()

    return term


def with_sar(base_factory: Any, beta: float = 1.0, weight: float = 1.0, eps: float = 0.1) -> Any:
    """A factory for ``base + SimSR`` whose immediate term is SAR (the hardened SimSR)."""

    def factory(agent: GCAgent, cfg: Any) -> WithSimSR:
        return WithSimSR(
            base_factory(agent, cfg),
            agent,
            cfg,
            weight=weight,
            pair_term=sar_term(beta, eps),
            label="simsr+sar",
        )

    for attr in ("default_relabel", "trains_critic"):
        setattr(factory, attr, getattr(base_factory, attr))
    factory.name = f"{getattr(base_factory, 'name', 'algo')}-simsr+sar"  # type: ignore[attr-defined]
    return factory
