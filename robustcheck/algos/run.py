"""One training in progress (:class:`TrainRun`): what the loop hands its callbacks and
its checkpointer."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import torch

from robustcheck.agent import GCAgent
from robustcheck.algos.base import Algorithm
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.rows import EpochRow
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler


class FinalSaver(Protocol):
    """Writes a finished run's checkpoint (the
    :class:`~robustcheck.algos.checkpointer.Checkpointer`)."""

    def save_final(self, run: TrainRun) -> None: ...


@dataclass
class TrainRun:
    """Everything of one training that callbacks and the checkpointer read or change."""

    spec: AlgorithmSpec
    """What is trained."""
    algo: Algorithm
    """The algorithm built on :attr:`agent`."""
    agent: GCAgent
    """The agent being trained."""
    data: Transitions
    """The offline dataset."""
    cfg: TrainConfig
    """The hyperparameters."""
    sampler: HERSampler
    """The minibatch sampler (its state is part of a resume)."""
    meta: dict[str, Any]
    """The metadata every checkpoint of this run carries."""
    checkpoint: FinalSaver | None = None
    """Where the run is saved (``None``: in memory only)."""
    warm_started: bool = False
    """Whether :attr:`agent` started from a trained one (fine-tuning)."""
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    """Where the networks and minibatches live (the evaluations run there too)."""
    log: list[EpochRow] = field(default_factory=list)
    """One row per epoch done."""
    final: EpochRow | None = None
    """The row the finished checkpoint reports as its ``final`` (the kept epoch's)."""

    def save(self) -> None:
        """Write the finished checkpoint again (after a callback changed the agent)."""
        if self.checkpoint is not None:
            self.checkpoint.save_final(self)
