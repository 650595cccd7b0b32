"""Offline dataset collection: random-policy episodes mixed with scripted-expert ones."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robustcheck import seeding
from robustcheck.data.experts import get_expert
from robustcheck.envs import EPISODE_STEPS, Episodes, check_env_id, rollout
from robustcheck.errors import UsageError


def collect(
    env_id: str,
    episodes: int,
    *,
    expert_fraction: float = 0.0,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> Episodes:
    """Collect ``episodes`` full episodes: the first ``round(F·N)`` by the expert, the
    rest by a uniform random policy. Deterministic for a seed (per-episode streams)."""
    check_env_id(env_id)
    if episodes < 1:
        raise UsageError(f"--episodes must be at least 1, got {episodes}")
    if not 0.0 <= expert_fraction <= 1.0 or expert_fraction != expert_fraction:
        raise UsageError(f"--expert-fraction must be in [0, 1], got {expert_fraction}")
    n_expert = round(expert_fraction * episodes)
    expert = None
    if n_expert:
        expert = get_expert(env_id)
    seeds = np.array([seeding.derive(seeding.DATA, seed, i) for i in range(episodes)])
    random_actions = seeding.uniform_table(seeds, seeding.NOISE, (EPISODE_STEPS, 4))
    is_expert = np.arange(episodes) < n_expert

    def act(t: int, s: np.ndarray, g: np.ndarray, slots: np.ndarray) -> np.ndarray:
        a = random_actions[slots, t]
        if expert is not None and is_expert[slots].any():
            rows = is_expert[slots]
            a = a.copy()
            a[rows] = expert(s[rows], g[rows])
        return a

    return rollout(env_id, seeds, act, workers=workers, progress=progress)


def recipe(
    env_id: str, episodes: int, expert_fraction: float, seed: int, command: str | None = None
) -> dict[str, object]:
    """What a dataset records about how it was made (``fix`` regenerates missing data
    from it); ``command`` is the ``robustcheck collect`` line, when there was one.

    Example:
        >>> recipe("FetchPush-v4", 100, 0.1, 0)["policy"]
        'mixed0.1'
    """
    out: dict[str, object] = {
        "env_id": env_id,
        "episodes": episodes,
        "expert_fraction": expert_fraction,
        "seed": seed,
        "policy": "random" if expert_fraction == 0 else f"mixed{expert_fraction:g}",
    }
    return out | ({"command": command} if command is not None else {})
