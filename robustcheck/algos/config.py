"""Hyperparameters of offline training (:class:`TrainConfig`), importable without torch."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from robustcheck.errors import UsageError


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of offline training (defaults: the paper's table and GoFAR's)."""

    epochs: int = 100
    """Training epochs (each ends with a clean evaluation and a checkpoint)."""
    cycles: int = 20
    """Cycles per epoch; each ends with a soft update of the target networks."""
    batches: int = 20
    """Minibatch updates per cycle."""
    batch_size: int = 512
    """Transitions per minibatch."""
    lr_actor: float | None = None
    """Adam learning rate of the actor (and encoder); ``None``: the algorithm's default
    (GoFAR's code: 1e-3 for DDPG and GoFAR, 5e-4 for GCSL)."""
    lr_critic: float | None = None
    """Adam learning rate of the critic or value; ``None``: the algorithm's default."""
    gamma: float = 0.98
    """Discount factor."""
    polyak: float = 0.95
    """Target networks: ``θ' ← polyak·θ' + (1 − polyak)·θ`` once per cycle."""
    relabel: float | None = None
    """HER relabelling probability; ``None`` takes the algorithm's default."""
    action_l2: float = 1.0
    """Weight of the actor's action-magnitude penalty (DDPG)."""
    eval_episodes: int = 10
    """Clean evaluation episodes after each epoch."""
    seed: int = 0
    """Seed of weights, minibatch sampling and evaluation."""
    patience: int = 0
    """Early stopping: stop after this many epochs without a better clean evaluation
    return and keep the best epoch's weights (0: run every epoch, keep the last). The
    evaluation uses its own seed (10000 + seed), disjoint from the test seeds."""
    min_epochs: int = 0
    """Early stopping never stops before this many epochs: offline DDPG on the object
    tasks sits at the do-nothing return for its first 10-20 epochs, a plateau that is
    not convergence."""
    eval_critic_updates: int = 8000
    """For algorithms without a Q critic (GCSL, GoFAR): TD updates of the evaluation
    critic Q^π fitted after training, so SA attacks can be run on the agent."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Algorithm-specific settings (e.g. SimSR weight)."""

    def actor_lr(self, default: float) -> float:
        """``lr_actor``, or the algorithm's ``default`` when unset."""
        return default if self.lr_actor is None else self.lr_actor

    def critic_lr(self, default: float) -> float:
        """``lr_critic``, or the algorithm's ``default`` when unset."""
        return default if self.lr_critic is None else self.lr_critic

    def __post_init__(self) -> None:
        for name in ("epochs", "cycles", "batches", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise UsageError(f"--{name.replace('_', '-')} must be at least 1")
        for name in ("patience", "min_epochs", "eval_critic_updates"):
            if int(getattr(self, name)) < 0:
                raise UsageError(f"--{name.replace('_', '-')} must be ≥ 0 (0: off)")
        if self.relabel is not None and not 0.0 <= self.relabel <= 1.0:
            raise UsageError(f"--relabel must be in [0, 1], got {self.relabel}")
