"""Goal-conditioned supervised learning (GCSL): regress the dataset action on
hindsight-relabelled goals (every goal relabelled; MSE, as GoFAR's implementation)."""

from __future__ import annotations

import torch

from robustcheck.agent import GCAgent
from robustcheck.algos.base import AlgorithmBase
from robustcheck.algos.config import TrainConfig
from robustcheck.data.her import Batch
from robustcheck.mlp import MLPAgent, policy_parameters


class GCSL(AlgorithmBase):
    """One GCSL update per minibatch (actor and encoder only), on a :class:`GCAgent` or
    any :class:`~robustcheck.mlp.MLPAgent` (behaviour cloning needs no critic)."""

    default_lr = 5e-4

    def __init__(self, agent: GCAgent | MLPAgent, cfg: TrainConfig):
        super().__init__()
        self.agent, self.cfg = agent, cfg
        params = policy_parameters(agent)
        self.actor_opt = torch.optim.Adam(params, lr=cfg.actor_lr(self.default_lr))

    def actor_loss(self, b: Batch) -> torch.Tensor:
        """Behaviour cloning toward the action that led to the relabelled goal."""
        return (self.agent.act(b.s, b.g) - b.a).pow(2).mean()

    def update(self, b: Batch) -> dict[str, float]:
        loss = self.actor_objective(b, lambda: self.actor_loss(b))
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return {"actor_loss": loss.item()}

    def modules(self) -> dict[str, torch.nn.Module]:
        return {"agent": self.agent}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt}
