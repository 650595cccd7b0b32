"""Semi-Contrastive Adversarial Augmentation (the paper's Alg. 1), for any algorithm.

Each minibatch is augmented with its SCR-PGD adversarial twin — ``(V(s), V(g))`` computed
by the *same* attack code evaluation uses, against the current encoder — and the base
algorithm updates once on clean + adversarial inputs, so its critic and actor losses
average over both (Alg. 1's ϱ̂ and φ̂). Nothing of DDPG, GCSL or GoFAR is copied.

Two choices Alg. 1 leaves open, made here:

* **Several attacks** (e.g. one per negative tuple): the twins are split between them, one
  batched attack call per attack on its share of the rows, so adding a tuple costs
  nothing extra.
* **Batch size** (``twins``): ``"double"`` updates on the B clean rows plus their B twins
  (2B rows); ``"same"`` (default) draws the usual B rows as B/2 clean rows plus their B/2
  twins, so the base update costs what a plain one does and SCAA's overhead is only the
  attack. ``benchmarks/bench_train.py`` measures both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from robustcheck.agent import GCAgent
from robustcheck.algos.base import Algorithm, Wrapper
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.attacks import SCRPGD, Attack
from robustcheck.data.her import Batch

DEFAULT_ATTACK = SCRPGD(eps=0.1, target="state", neg="-s+g")
"""The paper's training attack (§Effectiveness of ARTs: ``<−s, g>``, state, ε = 0.1)."""

TWINS = ("same", "double")


def _as_list(attacks: Attack | Sequence[Attack]) -> list[Attack]:
    return [attacks] if isinstance(attacks, Attack) else list(attacks)


def augment(agent: GCAgent, b: Batch, attack: Attack | Sequence[Attack]) -> Batch:
    """``b`` followed by its adversarial twin (inputs perturbed, everything else equal).

    With several attacks, consecutive slices of the twin come from each attack in turn.
    """
    attacks = _as_list(attack)
    n = len(b.s)
    bounds = [round(i * n / len(attacks)) for i in range(len(attacks) + 1)]
    s_parts, g_parts = [], []
    for atk, lo, hi in zip(attacks, bounds[:-1], bounds[1:]):
        if hi > lo:
            s_adv, g_adv = atk.perturb(agent, b.s[lo:hi], b.g[lo:hi])
            s_parts.append(s_adv)
            g_parts.append(g_adv)
    twin = b._replace(s=torch.cat(s_parts), g=torch.cat(g_parts))
    return Batch(*(torch.cat([x, y]) for x, y in zip(b, twin)))


def _head(b: Batch, n: int) -> Batch:
    return Batch(*(x[:n] for x in b))


class WithSCAA(Wrapper):
    """Any :class:`~robustcheck.algos.base.Algorithm`, trained on SCR-augmented batches."""

    def __init__(
        self,
        base: Algorithm,
        agent: GCAgent,
        cfg: TrainConfig,
        attack: Attack | Sequence[Attack] = DEFAULT_ATTACK,
        twins: str = "same",
    ):
        _check_twins(twins)
        super().__init__(base)
        self.agent, self.attacks, self.twins = agent, _as_list(attack), twins

    def update(self, b: Batch) -> dict[str, float]:
        if self.twins == "same":
            b = _head(b, max(1, len(b.s) // 2))
        return self.base.update(augment(self.agent, b, self.attacks))


def _check_twins(twins: str) -> None:
    if twins not in TWINS:
        raise ValueError(f"twins must be one of {TWINS}, got {twins!r}")


@dataclass(frozen=True)
class SCAA:
    """The :class:`WithSCAA` wrapping of an :class:`~robustcheck.algos.spec.AlgorithmSpec`."""

    attacks: tuple[Attack, ...] = (DEFAULT_ATTACK,)
    """The attacks making the adversarial twins (their rows split evenly)."""
    twins: str = "same"
    """Batch layout: ``same`` (B/2 clean + B/2 twins) or ``double`` (B + B)."""

    def __post_init__(self) -> None:
        _check_twins(self.twins)

    def __call__(self, base: Algorithm, agent: GCAgent, cfg: TrainConfig) -> WithSCAA:
        return WithSCAA(base, agent, cfg, self.attacks, self.twins)


def with_scaa(
    spec: AlgorithmSpec, attack: Attack | Sequence[Attack] = DEFAULT_ATTACK, twins: str = "same"
) -> AlgorithmSpec:
    """``spec`` trained on SCR-augmented batches, named ``<name>+scaa``."""
    return spec.wrapped(f"{spec.name}+scaa", SCAA(tuple(_as_list(attack)), twins))
