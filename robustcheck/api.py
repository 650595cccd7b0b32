"""The faces of the library that take names: ``rc.evaluate("FetchReach-v4/ddpg", ...)``.

The core (:mod:`robustcheck.evaluation` and below) takes agent objects only; names of zoo
agents and checkpoint paths are resolved here, through an explicit :class:`Zoo`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from robustcheck import agents
from robustcheck.agent import Agent, LoadedAgent
from robustcheck.agent import with_critic as transferred
from robustcheck.attacks import Attack
from robustcheck.errors import UsageError
from robustcheck.evaluation import evaluate as evaluate_agent
from robustcheck.result import Result
from robustcheck.zoo import Zoo

AgentRef = Agent | LoadedAgent | str | Path
"""What the name-taking functions accept: an agent, a loaded agent, a zoo name, a
checkpoint path or a stable-baselines3 zip."""


def resolve_agent(
    ref: AgentRef,
    zoo: Zoo | str | Path | None = None,
    env_id: str | None = None,
    *,
    vecnormalize: str | Path | None = None,
    algo: str | None = None,
) -> LoadedAgent:
    """Whatever names an agent, as a :class:`LoadedAgent`: the one resolver every surface
    (CLI, plugin, ``rc.evaluate``, radius, fix) calls.

    * an agent object or a :class:`LoadedAgent` passes through;
    * a zoo name is loaded through ``zoo`` (a :class:`Zoo`, or a zoo directory searched
      first; default :meth:`Zoo.discover`);
    * a ``.safetensors`` path loads as a checkpoint of any architecture;
    * a stable-baselines3 ``.zip`` is converted on the fly
      (:func:`robustcheck.agents.from_sb3`): it needs ``env_id`` and takes
      ``vecnormalize`` and ``algo``. Its metadata records the zip's path and sha256.

    Raises :class:`~robustcheck.errors.UsageError` (one line, naming the fix) for an
    unknown name, a bad file, a zip without ``env_id``, or ``vecnormalize``/``algo``
    given for anything but a zip.

    Example:
        >>> resolve_agent("FetchReach-v4/ddpg").env_id
        'FetchReach-v4'
        >>> resolve_agent("model.zip", env_id="FetchReach-v4").sha256  # doctest: +SKIP
        '5be1…'
    """
    if isinstance(ref, (str, Path)):
        if agents.is_sb3_zip(ref) and Path(ref).is_file():  # a file: no zoo lookup needed
            return agents.load(ref, env_id, vecnormalize=vecnormalize, algo=algo)
        z = zoo if isinstance(zoo, Zoo) else Zoo.discover(zoo)  # (a path: that zoo first)
        if str(ref) not in z and agents.is_sb3_zip(ref):
            return agents.load(ref, env_id, vecnormalize=vecnormalize, algo=algo)
        given = [n for n, v in (("vecnormalize", vecnormalize), ("algo", algo)) if v is not None]
        if given:
            raise UsageError(
                f"{' and '.join(given)} apply to stable-baselines3 zips only, and {ref} is not one"
            )
        return z.load(ref)
    if vecnormalize is not None or algo is not None:
        raise UsageError("vecnormalize/algo apply to stable-baselines3 zips, not agent objects")
    return LoadedAgent.of(ref)


def evaluate(
    agent: AgentRef,
    env_id: str,
    attack: Attack | str | None = None,
    *,
    zoo: Zoo | str | Path | None = None,
    **options: Any,
) -> Result:
    """:func:`robustcheck.evaluation.evaluate` (same keyword ``options``: ``episodes``,
    ``seeds``, ``workers``, ``device``, …), taking zoo names, checkpoint paths and SB3 zips
    too (:func:`resolve_agent`; a zip is converted for ``env_id``). On the agent's own env
    id, ``env_kwargs`` defaults to the make kwargs it was trained with (as ``scan``'s).

    Example:
        >>> import robustcheck as rc
        >>> r = rc.evaluate("FetchReach-v4/ddpg", "FetchReach-v4", episodes=2)
        >>> r.agent, r.attack
        ('FetchReach-v4/ddpg', 'none')
    """
    loaded = resolve_agent(agent, zoo, env_id)
    options["env_kwargs"] = loaded.env_kwargs_on(env_id, options.get("env_kwargs"))
    return evaluate_agent(loaded, env_id, attack, **options)


def with_critic(
    agent: AgentRef,
    critic_of: AgentRef,
    *,
    zoo: Zoo | str | Path | None = None,
    env_id: str | None = None,
) -> LoadedAgent:
    """:func:`robustcheck.agent.with_critic` (SA attacks on ``agent`` through
    ``critic_of``'s critic), taking zoo names, checkpoint paths and SB3 zips (with
    ``env_id``) for either, as :func:`evaluate` does.

    Example:
        >>> import robustcheck as rc
        >>> rc.with_critic("FetchReach-v4/gcsl", "FetchReach-v4/ddpg").critic[:28]
        'critic of FetchReach-v4/ddpg'
    """
    return transferred(resolve_agent(agent, zoo, env_id), resolve_agent(critic_of, zoo, env_id))
