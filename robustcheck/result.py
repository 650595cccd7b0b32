"""One evaluation's numbers: :class:`Result` keeps every episode's return, final
success and distance, and what ran (attack, ε space, the statistics behind "norm", the
critic)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from robustcheck.envs import EPISODE_STEPS, attainable_return, max_return

MAX_RETURN = max_return(EPISODE_STEPS)
"""The largest attainable discounted return of the 50-step Fetch tasks (reward 1 at every
step): ≈ 31.8. Other horizons: :func:`robustcheck.envs.max_return`, ``Result.max_return``."""


def spread_note(n_seeds: int) -> str:
    """What a result's ± is (:attr:`Result.std`), as tables say it: over the seeds' means
    with several seeds (the paper's), over the episodes with one."""
    return "± over the seeds' means" if n_seeds >= 2 else "± over the episodes"


def space_note(space: str | None, stats_source: str | None = None) -> str:
    """What ε's space is, as every table says it: ``"ε in the normalised input space
    (statistics: …)"`` or ``"ε in the raw observation space"``."""
    if space == "raw":
        return "ε in the raw observation space"
    of_stats = f" (statistics: {stats_source})" if stats_source else ""
    return f"ε in the normalised input space{of_stats}"


@dataclass
class Result:
    """One evaluation: an agent on an env under one attack, over seeds × episodes.

    ``returns``, ``final_success`` and ``final_distance`` are ``(n_seeds, episodes)``.
    """

    env_id: str
    attack: str
    agent: str
    seeds: list[int]
    episodes: int
    returns: np.ndarray
    final_success: np.ndarray
    final_distance: np.ndarray
    wall_s: float
    space: str = "norm"
    agent_sha256: str | None = None
    critic: str | None = None
    stats_source: str | None = None
    """Where the statistics behind ``norm``-space ε came from (``None``: clean or raw)."""
    agent_path: str | None = None
    """The file the agent was loaded from, if any (reports can repeat the run from it)."""
    vecnormalize: dict[str, str] | None = None
    """The VecNormalize file an SB3 zip was loaded with (``path``, ``sha256``): part of the
    agent, so a report re-loads the zip with it."""
    members: list[Result] = field(default_factory=list)
    ensemble: str | None = None
    horizon: int = EPISODE_STEPS
    """Steps per episode (the env spec's ``max_episode_steps``)."""
    env_kwargs: dict[str, Any] | None = None
    """The ``make`` kwargs the env was built with (``None``: the registered defaults)."""
    reward: str | None = None
    """Which reward the metric used (:attr:`robustcheck.envs.GoalTask.reward_note`)."""

    @property
    def max_return(self) -> float:
        """The largest attainable discounted return over :attr:`horizon` steps."""
        return attainable_return(self.horizon, self.env_kwargs)

    @property
    def per_seed_mean(self) -> np.ndarray:
        """Mean discounted return of each evaluation seed."""
        return self.returns.mean(axis=1)

    @property
    def mean(self) -> float:
        """Mean discounted return over all episodes."""
        return float(self.returns.mean())

    @property
    def std(self) -> float:
        """Std of the per-seed means (the paper's ±) with ≥ 2 seeds, else over episodes
        (:func:`spread_note` says which)."""
        if len(self.seeds) >= 2:
            return float(self.per_seed_mean.std())
        return float(self.returns.std())

    @property
    def success_rate(self) -> float:
        """Fraction of episodes whose goal is reached at the final step."""
        return float(self.final_success.mean())

    def ci(self, level: float = 0.95, resamples: int = 2000) -> tuple[float, float]:
        """Percentile bootstrap CI of the mean return (seeded: the same every time)."""
        flat = self.returns.reshape(-1)
        if flat.size < 2:
            return (float(flat.mean()), float(flat.mean()))
        rng = np.random.default_rng(0)
        means = flat[rng.integers(0, flat.size, (resamples, flat.size))].mean(1)
        lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
        return float(lo), float(hi)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with every per-episode number and the summary statistics."""
        d = asdict(self)
        d["members"] = [m.to_dict() for m in self.members]
        for k in ("returns", "final_success", "final_distance"):
            d[k] = np.asarray(d[k]).tolist()
        lo, hi = self.ci()
        d.update(
            mean=self.mean,
            std=self.std,
            ci95=[lo, hi],
            per_seed_mean=self.per_seed_mean.tolist(),
            success_rate=self.success_rate,
            final_distance_mean=float(self.final_distance.mean()),
            max_return=self.max_return,
        )
        return d

    def __repr__(self) -> str:
        return (
            f"Result(agent={self.agent!r}, env_id={self.env_id!r}, attack={self.attack!r}, "
            f"mean={self.mean:.2f}, std={self.std:.2f}, seeds={self.seeds}, "
            f"episodes={self.episodes})"
        )

    def __str__(self) -> str:
        lo, hi = self.ci()
        # an ensemble's numbers are its worst member's: say both, and how many ran
        under = (
            f"{self.ensemble} (worst of {len(self.members)} attacks: {self.attack})"
            if self.ensemble
            else self.attack
        )
        return (
            f"{self.agent} on {self.env_id} under {under}: return {self.mean:.2f} ± "
            f"{self.std:.2f} (95% CI {lo:.2f}–{hi:.2f}), success {self.success_rate:.2f}, "
            f"{len(self.seeds)} seed(s) × {self.episodes} episodes"
        )
