"""Offline DDPG + HER (the "DDPG" baseline of GoFAR and the paper).

Critic: ``y = clip(r + γ Q'(s', g, π'(s', g)), −1/(1−γ), 0)``, MSE to ``Q(s, g, a)``.
Actor: ``−Q(s, g, π(s, g)) + λ·mean(π²)``. Targets soft-updated once per cycle. HER
relabels half of the goals with future achieved goals.

It fine-tunes any :class:`~robustcheck.mlp.MLPAgent` with critics too (an imported
SB3 TD3/SAC actor-critic): every critic is trained toward one target,
``y = clip(r + γ min_j Q'_j(s', g, π'(s', g)), −1/(1−γ), 0)`` (TD3's clipped double-Q,
the loss summed over critics as SB3 does; a TQC critic's quantiles are averaged into its
Q), and the actor ascends critic 0, the one attacks use.
"""

from __future__ import annotations

import copy

import torch

from robustcheck.agent import GCAgent
from robustcheck.algos.base import AlgorithmBase, soft_update
from robustcheck.algos.config import TrainConfig
from robustcheck.data.her import Batch
from robustcheck.mlp import MLPAgent, policy_parameters


class DDPG(AlgorithmBase):
    """One DDPG+HER update per minibatch on a :class:`GCAgent` or an
    :class:`~robustcheck.mlp.MLPAgent` with critics (actor and every critic)."""

    default_lr = 1e-3

    def __init__(self, agent: GCAgent | MLPAgent, cfg: TrainConfig):
        super().__init__()
        assert agent.critic is not None, "DDPG needs an agent with a critic"
        self.agent, self.cfg = agent, cfg
        self.target = copy.deepcopy(agent)
        self.target.requires_grad_(False)
        self.actor_params = policy_parameters(agent)
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=cfg.actor_lr(self.default_lr))
        self.critic_opt = torch.optim.Adam(
            agent.critic.parameters(), lr=cfg.critic_lr(self.default_lr)
        )
        self.clip_return = 1.0 / (1.0 - cfg.gamma)

    def critic_loss(self, b: Batch) -> torch.Tensor:
        """TD loss of the critic on a minibatch (summed over an MLPAgent's critics)."""
        if isinstance(self.agent, MLPAgent) and isinstance(self.target, MLPAgent):
            return self._critics_loss(self.agent, self.target, b)
        assert self.agent.critic is not None and self.target.critic is not None
        with torch.no_grad():
            q_next = self.target.critic(b.s2, b.g, self.target.act(b.s2, b.g))
            y = (b.r + self.cfg.gamma * q_next).clamp(-self.clip_return, 0.0)
        return (self.agent.critic(b.s, b.g, b.a) - y).pow(2).mean()

    def _critics_loss(self, agent: MLPAgent, target: MLPAgent, b: Batch) -> torch.Tensor:
        """Every critic toward the clipped double-Q target of the target networks."""
        with torch.no_grad():
            q_next = torch.stack(target.q_all(b.s2, b.g, target.act(b.s2, b.g))).amin(0)
            y = (b.r + self.cfg.gamma * q_next).clamp(-self.clip_return, 0.0)
        losses = [(q - y).pow(2).mean() for q in agent.q_all(b.s, b.g, b.a)]
        return torch.stack(losses).sum()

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

    def warm_up(self, b: Batch) -> dict[str, float]:
        """An :class:`~robustcheck.mlp.MLPAgent`'s critics are fitted first, the actor
        frozen: an imported critic (SAC's soft Q, another γ, no clipping) must become
        this algorithm's Q of the policy before the actor ascends it. A GCAgent's critic
        is DDPG's own already: nothing to warm up."""
        if not isinstance(self.agent, MLPAgent):
            return {}
        return {"critic_loss": self.critic_step(b)}

    def end_cycle(self) -> None:
        soft_update(self.target, self.agent, self.cfg.polyak)

    def modules(self) -> dict[str, torch.nn.Module]:
        return {"agent": self.agent, "target": self.target}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt, "critic": self.critic_opt}
