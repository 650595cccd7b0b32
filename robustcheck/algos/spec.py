"""What the training loop trains: an :class:`AlgorithmSpec`, a frozen description of an
algorithm (its class, the wrappers composed onto it and the settings the loop needs)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

from robustcheck.agent import GCAgent
from robustcheck.algos.base import Algorithm
from robustcheck.algos.config import TrainConfig


class Wrapping(Protocol):
    """Composes an algorithm onto a built one (SimSR, SAR, SCAA): frozen settings,
    called once per training."""

    def __call__(self, base: Algorithm, agent: GCAgent, cfg: TrainConfig) -> Algorithm: ...


@dataclass(frozen=True)
class AlgorithmSpec:
    """One trainable algorithm: what the loop builds and how it treats it.

    Example:
        >>> from robustcheck.algos.registry import BASE_SPECS
        >>> spec = BASE_SPECS["gcsl"]
        >>> spec.name, spec.default_relabel, spec.trains_critic
        ('gcsl', 1.0, False)
    """

    name: str
    """The name checkpoints record and a resumed training must match (``ddpg``,
    ``gofar-simsr+sar``, …; see :class:`~robustcheck.algos.names.AlgoName`)."""
    cls: Callable[[GCAgent, TrainConfig], Algorithm]
    """The base algorithm's class, built as ``cls(agent, cfg)``."""
    default_relabel: float
    """HER relabelling probability when the config leaves it unset."""
    trains_critic: bool
    """Whether the algorithm trains a Q critic of the agent; if not, the agent is built
    without one and gets an evaluation critic after training (for SA attacks)."""
    wrappers: tuple[Wrapping, ...] = ()
    """Composed onto the base algorithm in order (the last is the outermost)."""

    def build(self, agent: GCAgent, cfg: TrainConfig) -> Algorithm:
        """The algorithm, updating ``agent`` in place."""
        algo = self.cls(agent, cfg)
        for wrap in self.wrappers:
            algo = wrap(algo, agent, cfg)
        return algo

    def settled_epoch(self, cfg: TrainConfig) -> int:
        """The first epoch of a from-scratch training under ``cfg`` whose every update
        runs the whole algorithm: a wrapping with a schedule (the smoothness regulariser's
        ε ramp, ``ramp``) is not yet at full strength before it, so those epochs are not
        this algorithm's and early stopping neither keeps nor stops on them. 0 without a
        schedule; at most the last epoch (a run too short to settle keeps its last).

        Example:
            >>> from robustcheck.algos.registry import BASE_SPECS
            >>> from robustcheck.defenses.sareg import with_sareg
            >>> cfg, ddpg = TrainConfig(epochs=100), BASE_SPECS["ddpg"]
            >>> ddpg.settled_epoch(cfg), with_sareg(ddpg).settled_epoch(cfg)
            (0, 75)
        """
        # (a schedule is a ``ramp`` of fractions of the updates, SAReg's; the others
        # have none)
        end = max((float(getattr(w, "ramp", (0.0, 0.0))[1]) for w in self.wrappers), default=0.0)
        return min(math.ceil(end * cfg.epochs - 1e-9), max(cfg.epochs - 1, 0))

    def wrapped(self, name: str, wrapping: Wrapping) -> AlgorithmSpec:
        """This algorithm with ``wrapping`` composed onto it, named ``name``."""
        return replace(self, name=name, wrappers=(*self.wrappers, wrapping))
