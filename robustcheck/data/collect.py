"""Offline dataset collection on any goal env: random-policy episodes, noisy episodes of a
trained agent, and (Fetch only) scripted-expert ones.

Every random stream is a pure function of the collection seed and the episode index
(per-episode streams, :mod:`robustcheck.seeding`), so a dataset is regenerated exactly
from its recipe whatever the wave size or thread count.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import shlex
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch

from robustcheck import seeding
from robustcheck.agent import Agent, LoadedAgent
from robustcheck.data.experts import get_expert
from robustcheck.envs import EnvLike, Episodes, goal_task, rollout
from robustcheck.errors import UsageError

POLICIES = ("random", "agent")


def expert_episodes(fraction: float, episodes: int) -> int:
    """How many of ``episodes`` the scripted expert collects at share ``fraction`` (the
    first ones): ``round(F·N)``.

    Example:
        >>> expert_episodes(0.1, 2000), expert_episodes(0.1, 4)
        (200, 0)
    """
    return round(fraction * episodes)


def check_expert_share(
    env_id: str, fraction: float, episodes: int, episodes_flag: str = "--episodes"
) -> None:
    """Refuse an expert share the data cannot hold: an env without a scripted expert, or a
    share that rounds to no expert episode (the data would be named ``mixed<F>`` and hold
    none); ``episodes_flag`` is how the caller's command names the episode count."""
    if fraction <= 0:
        return
    get_expert(env_id)
    if expert_episodes(fraction, episodes) == 0:
        raise UsageError(
            f"an expert share of {fraction:g} of {episodes} episodes is no expert episode: "
            f"give {episodes_flag} {math.ceil(1 / fraction)} or more, or --expert-fraction 0"
        )


"""What drives the non-expert episodes: a uniform random policy over the action box, or a
trained agent with Gaussian action noise."""


def collect(
    env_id: EnvLike,
    episodes: int,
    *,
    expert_fraction: float = 0.0,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    policy: Agent | LoadedAgent | None = None,
    noise: float = 0.0,
    env_kwargs: Mapping[str, Any] | None = None,
    expert_noise: float = 0.0,
    expert_random: float = 0.0,
) -> Episodes:
    """Collect ``episodes`` episodes on any goal env: the first ``round(F·N)`` by the
    scripted expert (the Fetch tasks only), the rest by a uniform random policy over the
    action space, or, with ``policy``, by that agent with ``N(0, noise²)`` added to each
    action (clipped to the action bounds). Episodes last the env's horizon, or less where
    the env ends them. Deterministic for a seed (per-episode streams).

    ``expert_noise`` and ``expert_random`` make the expert explore the way a trained
    DDPG+HER agent collecting data does (HER's ``noise_eps`` and ``random_eps``): each
    expert action gets ``N(0, expert_noise²)`` added (clipped to the bounds), then is
    replaced, with probability ``expert_random`` per step, by a uniform random action.

    Example:
        >>> eps = collect("PointMaze_UMaze-v3", 2, seed=0)
        >>> eps.obs.shape, eps.actions.shape
        ((2, 301, 4), (2, 300, 2))
    """
    task = goal_task(env_id, env_kwargs)
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise UsageError(f"--episodes must be an integer ≥ 1, got {episodes!r}")
    if not 0.0 <= expert_fraction <= 1.0 or expert_fraction != expert_fraction:
        raise UsageError(f"--expert-fraction must be in [0, 1], got {expert_fraction}")
    if not (noise == noise and 0.0 <= noise < float("inf")):
        raise UsageError(f"--noise must be a finite number ≥ 0, got {noise}")
    check_expert_exploration(expert_fraction, expert_noise, expert_random)
    if noise and policy is None:
        raise UsageError("--noise is the noise added to an agent's actions: give --policy agent")
    check_expert_share(task.env_id, expert_fraction, episodes)
    n_expert = expert_episodes(expert_fraction, episodes)
    expert = get_expert(task.env_id) if n_expert else None
    agent = None
    if policy is not None:
        agent = LoadedAgent.of(policy).agent
        have = (agent.obs_dim, agent.goal_dim, agent.action_dim)
        want = (task.obs_dim, task.goal_dim, task.action_dim)
        if have != want:
            raise UsageError(
                f"the collecting agent's (obs, goal, action) dims are {have}, {task.label}'s "
                f"are {want}: collect with an agent of this env"
            )
    seeds = np.array([seeding.derive(seeding.DATA, seed, i) for i in range(episodes)])
    T, dim = task.horizon, task.action_dim
    low, high = task.action_low, task.action_high
    unit = bool(np.all(low == -1.0) and np.all(high == 1.0))
    random_actions = seeding.uniform_table(seeds, seeding.NOISE, (T, dim))
    if not unit:  # the box [low, high] (the Fetch tasks' is [−1, 1]: their draws stay as they were)
        random_actions = (low + (random_actions + 1.0) / 2.0 * (high - low)).astype(np.float32)
    gauss = None
    if agent is not None and noise:
        gauss = np.stack(
            [
                np.random.default_rng(seeding.derive(seeding.DATA, seeding.NOISE, int(s)))
                .normal(0.0, noise, (T, dim))
                .astype(np.float32)
                for s in seeds
            ]
        )
    is_expert = np.arange(episodes) < n_expert
    explore = _expert_exploration(seeds[:n_expert], (T, dim), expert_noise, expert_random)

    def act(t: int, s: np.ndarray, g: np.ndarray, slots: np.ndarray) -> np.ndarray:
        a = random_actions[slots, t]
        if agent is not None:
            with torch.no_grad():
                a = agent.act(
                    torch.as_tensor(s, dtype=torch.float32), torch.as_tensor(g, dtype=torch.float32)
                ).numpy()
            if gauss is not None:
                a = np.clip(a + gauss[slots, t], low, high).astype(np.float32)
        if expert is not None and is_expert[slots].any():
            rows = is_expert[slots]
            a = a.copy()
            e = expert(s[rows], g[rows])
            if explore is not None:  # (expert episodes come first: their slot is their row)
                gauss_e, pick = explore[0][slots[rows], t], explore[1][slots[rows], t]
                e = np.clip(e + gauss_e, low, high).astype(np.float32)
                e[pick] = random_actions[slots[rows], t][pick]
            a[rows] = e
        return a

    return rollout(task, seeds, act, workers=workers, progress=progress)


def check_expert_exploration(expert_fraction: float, noise: float, random_p: float) -> None:
    """A :class:`UsageError` unless ``noise`` (finite, ≥ 0) and ``random_p`` (in [0, 1])
    are valid and, when used, there are expert episodes for them to change."""
    if not (noise == noise and 0.0 <= noise < float("inf")):
        raise UsageError(f"--expert-noise must be a finite number ≥ 0, got {noise}")
    if not 0.0 <= random_p <= 1.0 or random_p != random_p:
        raise UsageError(f"--expert-random must be in [0, 1], got {random_p}")
    if (noise or random_p) and not expert_fraction:
        raise UsageError(
            "--expert-noise and --expert-random change the scripted expert's episodes: "
            "give --expert-fraction > 0"
        )


def _expert_exploration(
    seeds: np.ndarray, shape: tuple[int, int], noise: float, random_p: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Per expert episode (its own stream): the Gaussian action noise ``(T, dim)`` and the
    steps ``(T,)`` whose action is replaced by the random one; ``None`` without either."""
    if not (noise or random_p) or not len(seeds):
        return None
    gauss, pick = [], []
    for s in seeds:
        rng = np.random.default_rng(seeding.derive(seeding.DATA, seeding.EXPERT, int(s)))
        gauss.append(rng.normal(0.0, noise, shape).astype(np.float32))
        pick.append(rng.uniform(size=shape[0]) < random_p)
    return np.stack(gauss), np.stack(pick)


_RECIPE_FLAGS = {
    "--env": "env_id", "--episodes": "episodes", "--expert-fraction": "expert_fraction",
    "--expert-noise": "expert_noise", "--expert-random": "expert_random", "--seed": "seed",
    "--agent": "agent", "--noise": "noise", "--env-kwargs": "env_kwargs",
}  # fmt: skip
"""The ``collect`` flags that decide what data is made (``--out`` and the like do not)."""


def _full_flag(word: str) -> str:
    """The recipe flag ``word`` abbreviates, as argparse reads a unique prefix; else
    ``word``. Sound for any command ``collect`` accepted: none of its other flags is a
    prefix of a recipe flag (tested against its parser), so a prefix of exactly one recipe
    flag that argparse took can only have meant that flag."""
    if not word.startswith("--") or word in _RECIPE_FLAGS:
        return word
    (*match,) = (f for f in _RECIPE_FLAGS if f.startswith(word))
    return match[0] if len(match) == 1 else word


_RECIPE_DEFAULTS = {"expert_fraction": "0", "expert_noise": "0", "expert_random": "0"}
"""What ``collect`` makes when these flags are left out (its argparse defaults)."""


def command_recipe(command: str | None, with_defaults: bool = False) -> dict[str, str]:
    """The data-deciding flags of a recorded ``robustcheck collect`` command (a zoo
    entry's ``collect_command``), by :func:`recipe` field; numbers written canonically
    (``0.30`` → ``0.3``). Reads ``--flag value``, ``--flag=value`` and argparse's unique
    abbreviations (``--expert-f``). Empty for no command. ``with_defaults``: the flags
    left out as ``collect`` reads them (``--expert-fraction 0`` written or not is one
    recipe: what two commands are compared by).

    Example:
        >>> command_recipe("robustcheck collect --env FetchPush-v4 --expert-f=0.30 "
        ...                "--out /tmp/x")
        {'env_id': 'FetchPush-v4', 'expert_fraction': '0.3'}
        >>> r = command_recipe("robustcheck collect --env FetchReach-v4", with_defaults=True)
        >>> r["expert_fraction"], r["expert_noise"], r["env_id"]
        ('0', '0', 'FetchReach-v4')
    """
    words: list[str] = []
    for w in shlex.split(command or ""):
        words += w.split("=", 1) if w.startswith("--") and "=" in w else [w]
    out = dict(_RECIPE_DEFAULTS) if with_defaults and words else {}
    for flag, value in itertools.pairwise(_full_flag(w) for w in words):
        if flag in _RECIPE_FLAGS:
            with contextlib.suppress(ValueError):  # (not a number: kept as written)
                value = f"{float(value):g}"
            out[_RECIPE_FLAGS[flag]] = value
    return out


def recipe(
    env_id: str,
    episodes: int,
    expert_fraction: float,
    seed: int,
    command: str | None = None,
    *,
    env_kwargs: Mapping[str, Any] | None = None,
    agent: str | None = None,
    noise: float = 0.0,
    expert_noise: float = 0.0,
    expert_random: float = 0.0,
) -> dict[str, object]:
    """What a dataset records about how it was made (``fix`` regenerates missing data
    from it); ``command`` is the ``robustcheck collect`` line, when there was one.

    Example:
        >>> recipe("FetchPush-v4", 100, 0.1, 0)["policy"]
        'mixed0.1'
    """
    if agent is not None:
        policy = f"agent{noise:g}"
    else:
        policy = "random" if expert_fraction == 0 else f"mixed{expert_fraction:g}"
    explore = {"expert_noise": expert_noise, "expert_random": expert_random}
    explore = {k: v for k, v in explore.items() if v}  # recorded only when used
    policy += "".join(f"-{k.split('_')[1][0]}{v:g}" for k, v in explore.items())
    out: dict[str, object] = {
        "env_id": env_id,
        "episodes": episodes,
        "expert_fraction": expert_fraction,
        "seed": seed,
        "policy": policy,
    }
    out |= explore
    if env_kwargs:
        out["env_kwargs"] = dict(env_kwargs)
    if agent is not None:
        out |= {"agent": agent, "noise": noise}
    return out | ({"command": command} if command is not None else {})
