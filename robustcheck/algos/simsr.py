"""SimSR (Zang et al. 2022) on the policy encoder ψ, composed onto any algorithm.

The metric is the cosine distance ``M(x, y) = 1 − ψ(x)·ψ(y) / (|ψ(x)| |ψ(y)|)`` and ψ is
regressed onto the SimSR operator (the paper's Thm. 1), on pairs ``(i, π(i))`` of the
minibatch (``π`` a fixed rotation of the batch):

    M(⟨s_i, g_i⟩, ⟨s_j, g_j⟩) ← |r_i − r_j| + γ·M'(⟨s'_i, g_i⟩, ⟨s'_j, g_j⟩)

with ``M'`` taken through a target encoder (soft-updated per cycle). The first term is a
pluggable ``pair_term`` so SAR (the paper's Def. 5) replaces the reward difference without
a second copy of this loss.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from robustcheck.agent import GCAgent
from robustcheck.algos.base import Algorithm, Wrapper, soft_update
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.names import AlgoName
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.data.her import Batch


def bounded_scale(gamma: float) -> float:
    """The SimSR scale new trainings default to: ``1 − γ``. ψ is a ReLU layer, so the
    cosine distance lies in [0, 1]; with 0/1 rewards the operator's fixed point
    ``M = (1 − γ)|r_i − r_j| + γ M'`` stays in [0, 1] too (the bisimulation convention
    ``c_R = 1 − c_T``), where Thm. 1 as written (scale 1) asks for up to ``1 + γ`` and keeps
    pushing every pair apart. Measured on FetchPush GCSL-SimSR: clean 11.46 with scale 1,
    13.53 with 1 − γ (plain GCSL 14.73; agents/FINDINGS.md). A recorded config without a
    scale is a training from before this default: scale 1, the literal Thm. 1."""
    return 1.0 - gamma


def with_default_scale(algo: str, extra: Mapping[str, Any], gamma: float) -> dict[str, Any]:
    """``extra`` with :func:`bounded_scale` as ``simsr_scale`` for a SimSR algorithm whose
    settings name none (missing or ``None``): the one place new trainings (``train``,
    ``reproduce``) get that default."""
    out = dict(extra)
    if AlgoName.parse(algo).simsr and out.get("simsr_scale") is None:
        out["simsr_scale"] = bounded_scale(gamma)
    return out


PairTerm = Callable[[GCAgent, Batch, torch.Tensor], torch.Tensor]
"""``term(agent, batch, perm) -> (B,)``: the immediate difference between pairs."""


def cosine_distance(za: torch.Tensor, zb: torch.Tensor) -> torch.Tensor:
    """``1 − cos(za, zb)`` per row."""
    return 1.0 - (F.normalize(za, dim=-1, eps=1e-8) * F.normalize(zb, dim=-1, eps=1e-8)).sum(-1)


def reward_difference(agent: GCAgent, b: Batch, perm: torch.Tensor) -> torch.Tensor:
    """SimSR's immediate term ``|r_i − r_j|`` (0/1 rewards)."""
    r = b.r.squeeze(-1) + 1.0
    return (r - r[perm]).abs()


def simsr_loss(
    agent: GCAgent,
    target_encoder: nn.Module,
    b: Batch,
    gamma: float,
    pair_term: PairTerm = reward_difference,
    scale: float = 1.0,
) -> torch.Tensor:
    """Mean squared SimSR residual on the minibatch's pairs; ``scale`` multiplies the
    immediate term (1: the paper's Thm. 1)."""
    perm = torch.roll(torch.arange(len(b.s), device=b.s.device), 1)
    z = agent.encode(b.s, b.g)
    m = cosine_distance(z, z[perm])
    with torch.no_grad():
        z_next = target_encoder(agent.normalize(b.s2, b.g))
        target = scale * pair_term(agent, b, perm) + gamma * cosine_distance(z_next, z_next[perm])
    return (m - target).pow(2).mean()


class WithSimSR(Wrapper):
    """Any :class:`~robustcheck.algos.base.Algorithm` plus a SimSR step on ψ per update.

    The base algorithm updates as usual; then one extra Adam step moves the encoder along
    ``weight · L_SimSR``. ``cfg.extra["simsr_scale"]`` scales the immediate term: the
    commands record :func:`bounded_scale` (1 − γ) unless told otherwise; a config without
    it (a training from before that default) means 1, the paper's Thm. 1 as written.

    ``cfg.extra["simsr_joint"]``: instead of its own Adam step, ``weight · L_SimSR`` is
    added to the base algorithm's actor loss (:meth:`~Algorithm.add_actor_term`: every
    base steps its actor and ψ on one loss), so one optimiser sees both and ``weight`` is
    a real trade-off. A separate Adam step is scale-invariant: its size does not depend on
    ``weight``.
    """

    def __init__(
        self,
        base: Algorithm,
        agent: GCAgent,
        cfg: TrainConfig,
        weight: float = 1.0,
        pair_term: PairTerm = reward_difference,
    ):
        super().__init__(base)
        self.agent, self.cfg = agent, cfg
        self.weight, self.pair_term = weight, pair_term
        self.scale = float(cfg.extra.get("simsr_scale", 1.0))
        self.target_encoder = copy.deepcopy(agent.encoder).requires_grad_(False)
        self.joint = bool(cfg.extra.get("simsr_joint", False))
        self.encoder_opt: torch.optim.Optimizer | None = None
        self._joint_loss = 0.0
        if self.joint:
            base.add_actor_term(self._joint_term)
        else:
            lr = cfg.actor_lr(base.default_lr)
            self.encoder_opt = torch.optim.Adam(agent.encoder.parameters(), lr=lr)

    def _joint_term(self, b: Batch) -> torch.Tensor:
        sim = self.loss(b)
        self._joint_loss = sim.item()
        return sim

    def loss(self, b: Batch) -> torch.Tensor:
        """``weight · L_SimSR`` on the minibatch."""
        return self.weight * simsr_loss(
            self.agent, self.target_encoder, b, self.cfg.gamma, self.pair_term, self.scale
        )

    def update(self, b: Batch) -> dict[str, float]:
        out = self.base.update(b)
        if self.encoder_opt is None:  # joint: the base's actor step took the SimSR loss
            return {**out, "simsr_loss": self._joint_loss}
        loss = self.loss(b)
        self.encoder_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.encoder_opt.step()
        return {**out, "simsr_loss": loss.item()}

    def end_cycle(self) -> None:
        self.base.end_cycle()
        soft_update(self.target_encoder, self.agent.encoder, self.cfg.polyak)

    def modules(self) -> dict[str, nn.Module]:
        return {**self.base.modules(), "simsr_target_encoder": self.target_encoder}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        own = {"simsr_encoder": self.encoder_opt} if self.encoder_opt is not None else {}
        return {**self.base.optimizers(), **own}


@dataclass(frozen=True)
class SimSR:
    """The :class:`WithSimSR` wrapping of an :class:`~robustcheck.algos.spec.AlgorithmSpec`."""

    weight: float = 1.0
    """Weight of the SimSR loss (matters only with ``simsr_joint``)."""
    pair_term: PairTerm = reward_difference
    """The immediate difference between pairs (SAR replaces it)."""

    def __call__(self, base: Algorithm, agent: GCAgent, cfg: TrainConfig) -> WithSimSR:
        return WithSimSR(base, agent, cfg, weight=self.weight, pair_term=self.pair_term)


def with_simsr(spec: AlgorithmSpec, weight: float = 1.0) -> AlgorithmSpec:
    """``spec`` with a SimSR loss on its encoder, named ``<name>-simsr``."""
    return spec.wrapped(f"{spec.name}-simsr", SimSR(weight))
