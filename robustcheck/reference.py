"""Reference rollouts beside an attacked evaluation: the do-nothing floor, and the
clean-rollout statistics an agent without a normaliser has its ``norm``-space ε measured
in."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from robustcheck import seeding
from robustcheck.agent import Agent, InputStats, LoadedAgent, WithInputStats, check_finite
from robustcheck.envs import ActFn, EnvLike, goal_task, rollout
from robustcheck.errors import UsageError


def do_nothing_return(env_id: EnvLike, *, episodes: int = 10, seeds: Sequence[int] = (0,)) -> float:
    """Mean discounted return of zero actions on the same test episodes as
    :func:`~robustcheck.evaluation.evaluate`: the floor an attack can push an agent down
    to without making it undo luck (object tasks start some episodes with the object
    already at its goal).

    Example:
        >>> import robustcheck as rc
        >>> rc.evaluation.do_nothing_return("FetchPush-v4", seeds=[0, 1, 2, 3, 4])  # doctest: +SKIP
        3.179...
    """
    task = goal_task(env_id)
    ep_seeds = np.concatenate([seeding.episode_seeds(s, episodes) for s in seeds])
    eps = rollout(task, ep_seeds, lambda t, s, g, k: np.zeros((len(s), task.action_dim)))
    return float(eps.returns.mean())


STATS_SEED = 9_999
"""Evaluation seed of the clean rollouts that measure an agent's input statistics
(disjoint from the test seeds 0-4, the selection seeds 100-104 and training's 10000+)."""
STATS_EPISODES = 10
"""Clean episodes behind :func:`rollout_stats` (500 states)."""


def clean_act(agent: Agent | LoadedAgent, where: str) -> ActFn:
    """The agent's unperturbed actions as a :func:`~robustcheck.envs.rollout` step function
    (NaN or inf refused at its step; ``where`` says which rollouts in that message)."""
    loaded = LoadedAgent.of(agent)
    raw = loaded.agent

    def act(t: int, s: np.ndarray, g: np.ndarray, slots: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            a = raw.act(torch.as_tensor(s, dtype=torch.float32),
                        torch.as_tensor(g, dtype=torch.float32)).numpy()  # fmt: skip
        check_finite(a, loaded.name, f"at step {t} {where}")
        return a

    return act


def rollout_stats(
    agent: Agent | LoadedAgent,
    env_id: EnvLike,
    *,
    episodes: int = STATS_EPISODES,
    seed: int = STATS_SEED,
) -> InputStats:
    """Per-dimension mean and std of the states and goals the agent sees in its own clean,
    seeded rollouts: the ``norm`` space of an agent without a normaliser (deterministic)."""
    ep_seeds = seeding.episode_seeds(seed, episodes)
    eps = rollout(env_id, ep_seeds, clean_act(agent, "of its clean rollouts"))
    states, goals = eps.states_and_goals()
    s, g = torch.as_tensor(states), torch.as_tensor(goals)
    source = f"clean rollouts of the agent ({episodes} episodes, seed {seed})"
    return InputStats.from_data(s, g, source)


def with_input_stats(
    agent: Agent | LoadedAgent, env_id: EnvLike, stats: InputStats | None = None
) -> LoadedAgent:
    """The agent with the statistics its ``norm``-space ε is measured in, their source in
    ``meta["stats_source"]``: its own normaliser's; else ``stats``; else
    :func:`rollout_stats` on ``env_id``."""
    loaded = LoadedAgent.of(agent)
    own = InputStats.own(loaded.agent)
    if own is not None:
        if stats is not None and stats.source != own.source:
            raise UsageError(
                f"{loaded.name} normalises its input itself ({own.source}): its ε is measured "
                f"in those units, not in {stats.source}; drop stats="
            )
        return LoadedAgent(loaded.agent, {**loaded.meta, "stats_source": own.source})
    stats = stats if stats is not None else rollout_stats(loaded, env_id)
    wrapped = WithInputStats(loaded.agent, stats)
    return LoadedAgent(wrapped, {**loaded.meta, "stats_source": stats.source})
