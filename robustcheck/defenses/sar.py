"""Sensitivity-Aware Regulariser (the paper's Def. 5) as SimSR's immediate term.

SimSR's ``|r_i − r_j|`` is almost always 0 under sparse rewards; SAR replaces it with the
difference of the pairs' local Lipschitz ratios of the metric, on states and (weighted by
β) on goals:

    |M(x_i, x_i + δ_si)/‖δ_si‖ − M(x_j, x_j + δ_sj)/‖δ_sj‖| + β |… same for goals …|

with δ drawn uniformly in the ε-ball of the normalised input (the threat model's ball).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from robustcheck.agent import GCAgent
from robustcheck.algos.simsr import SimSR, cosine_distance
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.data.her import Batch


@dataclass(frozen=True)
class SARTerm:
    """The SAR pair term (a :data:`~robustcheck.algos.simsr.PairTerm`)."""

    beta: float = 1.0
    """Weight of the goal sensitivity term against the state one."""
    eps: float = 0.1
    """Radius of the uniform perturbations δ, in the normalised input space."""

    def __call__(self, agent: GCAgent, b: Batch, perm: torch.Tensor) -> torch.Tensor:
        eps, beta = self.eps, self.beta
        _, s_std, _, g_std = agent.input_stats()
        with torch.no_grad():
            z = agent.encode(b.s, b.g)
            d_s = (torch.rand_like(b.s) * 2 - 1) * eps * s_std
            d_g = (torch.rand_like(b.g) * 2 - 1) * eps * g_std
            # sensitivity per sample, with δ measured in the normalised space
            sens_s = cosine_distance(z, agent.encode(b.s + d_s, b.g)) / (d_s / s_std).norm(dim=-1)
            sens_g = cosine_distance(z, agent.encode(b.s, b.g + d_g)) / (d_g / g_std).norm(dim=-1)
        return (sens_s - sens_s[perm]).abs() + beta * (sens_g - sens_g[perm]).abs()


def sar_term(beta: float = 1.0, eps: float = 0.1) -> SARTerm:
    """The SAR pair term with trade-off ``beta`` and perturbation radius ``eps``."""
    return SARTerm(beta, eps)


def with_sar(
    spec: AlgorithmSpec, beta: float = 1.0, weight: float = 1.0, eps: float = 0.1
) -> AlgorithmSpec:
    """``spec`` plus SimSR whose immediate term is SAR (the hardened SimSR), named
    ``<name>-simsr+sar``; ``spec`` is a base algorithm (SAR replaces SimSR's term)."""
    return spec.wrapped(f"{spec.name}-simsr+sar", SimSR(weight, pair_term=SARTerm(beta, eps)))
