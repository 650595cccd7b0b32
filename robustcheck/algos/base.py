"""What an algorithm is to the training loop: the :class:`Algorithm` protocol, the
defaults of its optional hooks (:class:`AlgorithmBase`) and the base of algorithms
composed onto another (:class:`Wrapper`: SimSR, SCAA)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import torch
from torch import nn

from robustcheck.data.her import Batch

ActorTerm = Callable[[Batch], torch.Tensor]
"""A loss term added to an algorithm's actor loss on a minibatch (SimSR's joint loss)."""


class Algorithm(Protocol):
    """One offline GCRL algorithm, as the training loop sees it."""

    @property
    def default_lr(self) -> float:
        """Adam learning rate when the config leaves it unset (GoFAR's code)."""
        ...

    def update(self, b: Batch) -> dict[str, float]:
        """One gradient step on a minibatch; returns scalar losses for the log."""
        ...

    def end_cycle(self) -> None:
        """Called after each cycle (soft target updates)."""
        ...

    def modules(self) -> dict[str, nn.Module]:
        """Every module with state to save for resuming (agent, targets, …)."""
        ...

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser, for resuming."""
        ...

    def trainer_modules(self) -> dict[str, nn.Module]:
        """Networks the agent does not carry but fine-tuning needs (GoFAR's value and
        discriminator), saved in its checkpoints; empty for most algorithms."""
        ...

    def warm_up(self, b: Batch) -> dict[str, float]:
        """One step fitting :meth:`trainer_modules` with the policy frozen, for fine-tuning
        from a checkpoint that does not carry them."""
        ...

    def add_actor_term(self, term: ActorTerm) -> None:
        """Add ``term`` to the loss of every actor step from now on."""
        ...


class AlgorithmBase:
    """Base of the algorithms (DDPG, GCSL, GoFAR): the optional hooks' defaults."""

    default_lr: float = 1e-3
    """Adam learning rate when the config leaves it unset."""

    def __init__(self) -> None:
        self.actor_terms: list[ActorTerm] = []

    def update(self, b: Batch) -> dict[str, float]:
        raise NotImplementedError

    def modules(self) -> dict[str, nn.Module]:
        raise NotImplementedError

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        raise NotImplementedError

    def end_cycle(self) -> None:
        """Nothing to do after a cycle (no target networks)."""

    def trainer_modules(self) -> dict[str, nn.Module]:
        """No networks beyond the agent's."""
        return {}

    def warm_up(self, b: Batch) -> dict[str, float]:
        """Nothing to warm up (no :meth:`trainer_modules`)."""
        return {}

    def add_actor_term(self, term: ActorTerm) -> None:
        self.actor_terms.append(term)

    def actor_objective(self, b: Batch, own: Callable[[], torch.Tensor]) -> torch.Tensor:
        """``own()`` (the algorithm's actor loss) plus every added term on ``b``.

        The added terms are computed before ``own()``, so the autograd graph is built in
        the order the joint SimSR loss has always used (bit-identical weights).
        """
        terms = [term(b) for term in self.actor_terms]
        loss = own()
        for t in terms:
            loss = loss + t
        return loss


class Wrapper:
    """Base of algorithms composed onto another (SimSR, SCAA): everything not overridden
    is the base algorithm's."""

    def __init__(self, base: Algorithm):
        self.base = base

    @property
    def default_lr(self) -> float:
        return self.base.default_lr

    def update(self, b: Batch) -> dict[str, float]:
        return self.base.update(b)

    def end_cycle(self) -> None:
        self.base.end_cycle()

    def modules(self) -> dict[str, nn.Module]:
        return self.base.modules()

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return self.base.optimizers()

    def trainer_modules(self) -> dict[str, nn.Module]:
        return self.base.trainer_modules()

    def warm_up(self, b: Batch) -> dict[str, float]:
        return self.base.warm_up(b)

    def add_actor_term(self, term: ActorTerm) -> None:
        self.base.add_actor_term(term)


def device_of(module: nn.Module) -> torch.device:
    """Where ``module``'s parameters live. An algorithm builds the networks it adds (GoFAR's
    value, an evaluation critic) on the CPU, so their initial weights are the same on every
    device, and moves them here, beside its agent, before its optimisers take them."""
    return next(module.parameters()).device


def soft_update(target: nn.Module, source: nn.Module, polyak: float) -> None:
    """``θ' ← polyak·θ' + (1 − polyak)·θ``; buffers (normaliser stats) are copied."""
    with torch.no_grad():
        for tp, p in zip(target.parameters(), source.parameters()):
            tp.mul_(polyak).add_(p, alpha=1 - polyak)
        for tb, b in zip(target.buffers(), source.buffers()):
            tb.copy_(b)


def trainer_state(algo: Algorithm) -> dict[str, torch.Tensor]:
    """The algorithm's :meth:`~Algorithm.trainer_modules`, flattened for a checkpoint."""
    mods = algo.trainer_modules()
    return {f"{n}.{k}": v for n, m in mods.items() for k, v in m.state_dict().items()}


def load_trainer_state(algo: Algorithm, tensors: dict[str, torch.Tensor]) -> bool:
    """Restore :meth:`~Algorithm.trainer_modules` from checkpoint tensors; False if the
    algorithm has none or they do not fit (another algorithm's networks)."""
    mods = algo.trainer_modules()
    if not mods:
        return False
    try:
        for name, mod in mods.items():
            prefix = name + "."
            mod.load_state_dict(
                {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
            )
    except RuntimeError:
        return False  # another algorithm's networks: fall back to the warm-up
    return True
