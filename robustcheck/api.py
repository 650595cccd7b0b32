"""The faces of the library that take names: ``rc.evaluate("FetchReach-v4/ddpg", ...)``.

The core (:mod:`robustcheck.evaluation` and below) takes agent objects only; names of zoo
agents and checkpoint paths are resolved here, through an explicit :class:`Zoo`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from robustcheck.agent import Agent, LoadedAgent
from robustcheck.attacks import Attack
from robustcheck.evaluation import Result
from robustcheck.evaluation import evaluate as evaluate_agent
from robustcheck.zoo import Zoo

AgentRef = Agent | LoadedAgent | str | Path
"""What the name-taking functions accept: an agent, a loaded agent, a zoo name or a path."""


def resolve_agent(agent: AgentRef, zoo: Zoo | None = None) -> LoadedAgent:
    """A zoo name or checkpoint path loaded (through ``zoo``, default
    :meth:`Zoo.discover`); agent objects pass through as :class:`LoadedAgent`."""
    if isinstance(agent, (str, Path)):
        return (zoo or Zoo.discover()).load(agent)
    return LoadedAgent.of(agent)


def evaluate(
    agent: AgentRef,
    env_id: str,
    attack: Attack | str | None = None,
    *,
    zoo: Zoo | None = None,
    **options: Any,
) -> Result:
    """:func:`robustcheck.evaluation.evaluate` (same keyword ``options``: ``episodes``,
    ``seeds``, ``workers``, ``device``, …), taking zoo names and checkpoint paths too.

    Example:
        >>> import robustcheck as rc
        >>> r = rc.evaluate("FetchReach-v4/ddpg", "FetchReach-v4", episodes=2)
        >>> r.agent, r.attack
        ('FetchReach-v4/ddpg', 'none')
    """
    return evaluate_agent(resolve_agent(agent, zoo), env_id, attack, **options)
