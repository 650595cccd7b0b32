"""Offline DDPG + HER (the "DDPG" baseline of GoFAR and the paper).

Critic: ``y = clip(r + γ Q'(s', g, π'(s', g)), −1/(1−γ), 0)``, MSE to ``Q(s, g, a)``.
Actor: ``−Q(s, g, π(s, g)) + λ·mean(π²)``. Targets soft-updated once per cycle. HER
relabels half of the goals with future achieved goals.
"""

from __future__ import annotations

import copy

import torch

from robustcheck.agent import GCAgent
from robustcheck.algos.base import AlgorithmBase, soft_update
from robustcheck.algos.config import TrainConfig
from robustcheck.data.her import Batch


class DDPG(AlgorithmBase):
    """One DDPG+HER update per minibatch on a :class:`GCAgent` (actor and critic)."""

    default_lr = 1e-3

    def __init__(self, agent: GCAgent, cfg: TrainConfig):
        super().__init__()
        assert agent.critic is not None, "DDPG needs an agent with a critic"
        self.agent, self.cfg = agent, cfg
        self.target = copy.deepcopy(agent)
        self.target.requires_grad_(False)
        self.actor_params = [*agent.encoder.parameters(), *agent.actor.parameters()]
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=cfg.actor_lr(self.default_lr))
        self.critic_opt = torch.optim.Adam(
            agent.critic.parameters(), lr=cfg.critic_lr(self.default_lr)
        )
        self.clip_return = 1.0 / (1.0 - cfg.gamma)

    def critic_loss(self, b: Batch) -> torch.Tensor:
        """TD loss of the critic on a minibatch."""
        assert self.agent.critic is not None and self.target.critic is not None
        with torch.no_grad():
            q_next = self.target.critic(b.s2, b.g, self.target.act(b.s2, b.g))
            y = (b.r + self.cfg.gamma * q_next).clamp(-self.clip_return, 0.0)
        return (self.agent.critic(b.s, b.g, b.a) - y).pow(2).mean()

    def actor_loss(self, b: Batch) -> torch.Tensor:
        """Deterministic policy-gradient loss with GoFAR's action-magnitude penalty."""
        assert self.agent.critic is not None
        pi = self.agent.act(b.s, b.g)
        return -self.agent.critic(b.s, b.g, pi).mean() + self.cfg.action_l2 * pi.pow(2).mean()

    def critic_step(self, b: Batch) -> float:
        """One Adam step on the critic's TD loss."""
        loss = self.critic_loss(b)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return loss.item()

    def update(self, b: Batch) -> dict[str, float]:
        critic_loss = self.critic_step(b)
        actor_loss = self.actor_objective(b, lambda: self.actor_loss(b))
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        return {"critic_loss": critic_loss, "actor_loss": actor_loss.item()}

    def end_cycle(self) -> None:
        soft_update(self.target, self.agent, self.cfg.polyak)

    def modules(self) -> dict[str, torch.nn.Module]:
        return {"agent": self.agent, "target": self.target}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt, "critic": self.critic_opt}
