"""Semi-Contrastive Adversarial Augmentation (the paper's Alg. 1), for any algorithm.

Each minibatch is augmented with its SCR-PGD adversarial twin — ``(V(s), V(g))`` computed
by the *same* attack code evaluation uses, against the current encoder — and the base
algorithm updates once on the doubled batch, so its critic and actor losses average over
clean and adversarial inputs. Nothing of DDPG, GCSL or GoFAR is copied.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from robustcheck.agent import GCAgent
from robustcheck.algos.common import Algorithm, TrainConfig
from robustcheck.attacks import SCRPGD, Attack
from robustcheck.data.her import Batch

DEFAULT_ATTACK = SCRPGD(eps=0.1, target="state", neg="-s+g")
"""The paper's training attack (§Effectiveness of ARTs: ``<−s, g>``, state, ε = 0.1)."""


def augment(agent: GCAgent, b: Batch, attack: Attack) -> Batch:
    """``b`` followed by its adversarial twin (inputs perturbed, everything else equal)."""
    s_adv, g_adv = attack.perturb(agent, b.s, b.g)
    twin = b._replace(s=s_adv, g=g_adv)
    return Batch(*(torch.cat([x, y]) for x, y in zip(b, twin)))


class WithSCAA:
    """Any :class:`~robustcheck.algos.common.Algorithm`, trained on SCR-augmented batches."""

    def __init__(
        self, base: Algorithm, agent: GCAgent, cfg: TrainConfig, attack: Attack = DEFAULT_ATTACK
    ):
        self.base, self.agent, self.attack = base, agent, attack
        self.name = f"{base.name}+scaa"
        self.default_relabel = base.default_relabel

    def update(self, b: Batch) -> dict[str, float]:
        return self.base.update(augment(self.agent, b, self.attack))

    def end_cycle(self) -> None:
        self.base.end_cycle()

    def modules(self) -> dict[str, nn.Module]:
        return self.base.modules()

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return self.base.optimizers()


def with_scaa(base_factory: Any, attack: Attack = DEFAULT_ATTACK) -> Any:
    """A factory ``(agent, cfg) -> WithSCAA(base_factory(agent, cfg))`` keeping the base
    algorithm's class attributes."""

    def factory(agent: GCAgent, cfg: TrainConfig) -> WithSCAA:
        return WithSCAA(base_factory(agent, cfg), agent, cfg, attack)

    for attr in ("default_relabel", "trains_critic"):
        setattr(factory, attr, getattr(base_factory, attr))
    factory.name = f"{getattr(base_factory, 'name', 'algo')}+scaa"  # type: ignore[attr-defined]
    return factory
