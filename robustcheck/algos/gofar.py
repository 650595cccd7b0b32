"""GoFAR (Ma et al. 2022): goal-conditioned f-advantage regression, χ² divergence.

* Discriminator ``c(ag, g)`` separates goal-reaching pairs ``(g, g)`` from dataset pairs
  ``(ag, g)`` (BCE + gradient penalty); its logit ``log c − log(1 − c)`` is the reward.
* Value ``V(s, g)``: ``(1 − γ)·V(s0, g) + mean((e + 1)²)`` with the TD error
  ``e = r + γ V'(s', g) − V(s, g)`` (target ``V'`` soft-updated per cycle).
* Policy: weighted regression ``mean(relu(e + 1) · ||π(s, g) − a||²)``.

No hindsight relabelling (GoFAR's default). The value network stays with the trainer;
the agent keeps only its actor. SA attacks on GoFAR agents use an evaluation critic
fitted after training (:mod:`robustcheck.algos.eval_critic`).
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

from robustcheck.agent import HIDDEN, GCAgent, mlp
from robustcheck.algos.base import AlgorithmBase, device_of, soft_update
from robustcheck.algos.config import TrainConfig
from robustcheck.data.her import Batch
from robustcheck.mlp import MLPAgent, policy_parameters


class Discriminator(nn.Module):
    """``c(ag, g)`` on normalised goals: 3×256 tanh MLP → logit."""

    def __init__(self, goal_dim: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(2 * goal_dim, HIDDEN),
            nn.Tanh(),
            nn.Linear(HIDDEN, HIDDEN),
            nn.Tanh(),
            nn.Linear(HIDDEN, HIDDEN),
            nn.Tanh(),
            nn.Linear(HIDDEN, 1),
        )

    def forward(self, ag_norm: torch.Tensor, g_norm: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([ag_norm, g_norm], -1))

    def reward(self, ag_norm: torch.Tensor, g_norm: torch.Tensor) -> torch.Tensor:
        """``log c − log(1 − c)`` = the logit itself."""
        with torch.no_grad():
            return self(ag_norm, g_norm)


class GoFAR(AlgorithmBase):
    """One discriminator, value and policy update per minibatch."""

    default_lr = 1e-3
    disc_lr = 5e-4
    disc_grad_penalty = 0.01

    def __init__(self, agent: GCAgent | MLPAgent, cfg: TrainConfig):
        super().__init__()
        self.agent, self.cfg = agent, cfg
        # V takes the agent's normalised input: concat(norm s, norm g), or an MLPAgent's
        # features (e.g. SB3's [achieved_goal, desired_goal, observation])
        in_dim = agent.in_dim if isinstance(agent, MLPAgent) else agent.obs_dim + agent.goal_dim
        device = device_of(agent)
        self.value = mlp([in_dim, HIDDEN, HIDDEN, HIDDEN, 1]).to(device)
        self.value_target = copy.deepcopy(self.value).requires_grad_(False)
        self.disc = Discriminator(agent.goal_dim).to(device)
        params = policy_parameters(agent)
        self.actor_opt = torch.optim.Adam(params, lr=cfg.actor_lr(self.default_lr))
        self.value_opt = torch.optim.Adam(
            self.value.parameters(), lr=cfg.critic_lr(self.default_lr)
        )
        self.disc_opt = torch.optim.Adam(self.disc.parameters(), lr=self.disc_lr)

    def v(self, net: nn.Module, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return net(self.agent.normalize(s, g))

    def disc_loss(self, b: Batch) -> torch.Tensor:
        """BCE of (g, g) vs (ag, g) with a gradient penalty on mixed pairs."""
        gn, agn = self.agent.g_norm(b.g), self.agent.g_norm(b.ag)
        pos, neg = self.disc(gn, gn), self.disc(agn, gn)
        bce = F.binary_cross_entropy_with_logits(
            pos, torch.ones_like(pos)
        ) + F.binary_cross_entropy_with_logits(neg, torch.zeros_like(neg))
        alpha = torch.rand(len(gn), 1, device=gn.device)
        mix = (alpha * torch.cat([gn, gn], -1) + (1 - alpha) * torch.cat([agn, gn], -1)).detach()
        mix.requires_grad_(True)
        (grad,) = torch.autograd.grad(self.disc.net(mix).sum(), mix, create_graph=True)
        return bce + self.disc_grad_penalty * (grad.norm(dim=-1) - 1).pow(2).mean()

    def td_error(self, b: Batch) -> torch.Tensor:
        """``e = r + γ V'(s', g) − V(s, g)`` with the discriminator reward."""
        r = self.disc.reward(self.agent.g_norm(b.ag), self.agent.g_norm(b.g))
        with torch.no_grad():
            target = r + self.cfg.gamma * self.v(self.value_target, b.s2, b.g)
        return target - self.v(self.value, b.s, b.g)

    def actor_loss(self, b: Batch, e: torch.Tensor | None = None) -> torch.Tensor:
        """χ²-weighted regression toward the dataset action."""
        if e is None:
            e = self.td_error(b)
        w = torch.relu(e.detach() + 1)
        return (w * (self.agent.act(b.s, b.g) - b.a).pow(2)).mean()

    def disc_step(self, b: Batch) -> float:
        """One Adam step of the discriminator."""
        d_loss = self.disc_loss(b)
        self.disc_opt.zero_grad(set_to_none=True)
        d_loss.backward()
        self.disc_opt.step()
        return d_loss.item()

    def value_loss(self, b: Batch, e: torch.Tensor) -> torch.Tensor:
        """χ² dual: ``(1 − γ)·V(s0, g) + mean((e + 1)²)``."""
        return (1 - self.cfg.gamma) * self.v(self.value, b.s0, b.g).mean() + (e + 1).pow(2).mean()

    def warm_up(self, b: Batch) -> dict[str, float]:
        """Discriminator and value steps with the policy frozen: when fine-tuning an agent
        whose checkpoint carries no value network, the regression weights come from a
        value fitted to the data first."""
        d_loss = self.disc_step(b)
        v_loss = self.value_loss(b, self.td_error(b))
        self.value_opt.zero_grad(set_to_none=True)
        v_loss.backward()
        self.value_opt.step()
        return {"disc_loss": d_loss, "value_loss": v_loss.item()}

    def update(self, b: Batch) -> dict[str, float]:
        d_loss = self.disc_step(b)
        e = self.td_error(b)
        v_loss = self.value_loss(b, e)
        a_loss = self.actor_objective(b, lambda: self.actor_loss(b, e))
        self.actor_opt.zero_grad(set_to_none=True)
        a_loss.backward()
        self.actor_opt.step()
        self.value_opt.zero_grad(set_to_none=True)
        v_loss.backward()
        self.value_opt.step()
        return {
            "disc_loss": d_loss,
            "value_loss": v_loss.item(),
            "actor_loss": a_loss.item(),
        }

    def end_cycle(self) -> None:
        soft_update(self.value_target, self.value, self.cfg.polyak)

    def modules(self) -> dict[str, nn.Module]:
        return {
            "agent": self.agent,
            "value": self.value,
            "value_target": self.value_target,
            "disc": self.disc,
        }

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt, "value": self.value_opt, "disc": self.disc_opt}

    def trainer_modules(self) -> dict[str, nn.Module]:
        """Networks the agent does not carry but fine-tuning needs (saved in checkpoints)."""
        return {"value": self.value, "value_target": self.value_target, "disc": self.disc}
