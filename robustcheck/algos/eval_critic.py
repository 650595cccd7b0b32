"""Evaluation critic: ``Q^π(s, g, a)`` of a trained policy, for SA attacks on agents
whose algorithm has no action-value critic (GCSL: none; GoFAR: a state value V(s, g)).

It is DDPG's critic update with the actor frozen: TD on the dataset with HER-relabelled
goals, ``y = clip(r + γ Q'(s', g, π(s', g)), −1/(1−γ), 0)``. Reports name it, so a reader
knows which critic an SA attack used.
"""

from __future__ import annotations

from collections.abc import Callable

from robustcheck import seeding
from robustcheck.agent import Critic, GCAgent
from robustcheck.algos.base import device_of
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.ddpg import DDPG
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler
from robustcheck.mlp import MLPAgent


def fit_eval_critic(
    agent: GCAgent | MLPAgent,
    data: Transitions,
    cfg: TrainConfig,
    updates: int,
    progress: Callable[[int], None] | None = None,
    warm: bool = False,
) -> str:
    """Give ``agent`` a critic fitted to its own policy; returns a one-line description.

    ``warm`` continues from the critic the agent already has (after fine-tuning its policy:
    the old Q^π is a close start), else a fresh critic is fitted. An
    :class:`~robustcheck.mlp.MLPAgent` keeps its critics' layers (an SB3 agent's two
    Q-networks are refitted together, so its export stays an SB3 policy); one without
    critics gets a 3×256 ReLU Q-network (:meth:`~robustcheck.mlp.MLPAgent.fresh_critics`).
    The critic is fitted on the device the agent is on.
    """
    device = device_of(agent)
    if isinstance(agent, MLPAgent):
        if agent.critic is None or not warm:
            agent.fresh_critics()
    elif agent.critic is None or not warm:
        agent.critic = Critic(agent.obs_dim + agent.goal_dim, agent.action_dim, agent.normalize)
    agent.to(device)  # a fresh critic is made on the CPU: it joins the agent before DDPG's Adam
    td = DDPG(agent, cfg)
    seed = seeding.derive(seeding.TRAIN, cfg.seed, 3)
    sampler = HERSampler(data, relabel=0.5, seed=seed, device=device)
    per_cycle = max(1, cfg.batches)
    for i in range(updates):
        td.critic_step(sampler.sample(cfg.batch_size))
        if (i + 1) % per_cycle == 0:
            td.end_cycle()
            if progress is not None:
                progress(i + 1)
    start = "refitted from the previous one, " if warm else ""
    return f"evaluation critic Q^π (TD on the dataset, {start}{updates} updates, HER 0.5)"
