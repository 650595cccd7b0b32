"""The evaluations a fix runs: the clean check and one per requirement."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from robustcheck.agent import Agent, InputStats, LoadedAgent
from robustcheck.attacks import Attack
from robustcheck.envs import EnvLike
from robustcheck.evaluation import Result, evaluate
from robustcheck.fix.outcome import Check
from robustcheck.fix.requirements import Requirement


class Evaluator:
    """Clean + requirement evaluations of an agent on ``env_id``."""

    def __init__(
        self,
        env_id: EnvLike,
        reqs: Sequence[Requirement],
        workers: int | None,
        device: str,
        stats: InputStats | None = None,
    ):
        self.env_id, self.reqs, self.workers, self.device = env_id, list(reqs), workers, device
        self.stats = stats
        """For an agent without a normaliser: the ``norm``-space statistics of every
        evaluation (the parent's), so before, each epoch and after share one threat model."""
        self.clean_protocol = max((r.protocol for r in reqs), key=lambda p: len(p[0]) * p[1])
        """The largest protocol among the requirements': the clean check's."""

    def _eval(
        self,
        agent: Agent | LoadedAgent,
        attack: Attack | None,
        seeds: Sequence[int],
        episodes: int,
    ) -> Result:
        return evaluate(
            agent,
            self.env_id,
            attack,
            episodes=episodes,
            seeds=list(seeds),
            workers=self.workers,
            device=self.device,
            stats=self.stats,
        )

    def on_seeds(self, seeds: Sequence[int], scale: float = 1.0) -> Evaluator:
        """The same evaluations on other seeds (``self`` when ``seeds`` is empty and
        ``scale`` is 1), each threshold times ``scale`` (see :func:`threshold_scale`)."""
        if not seeds and scale == 1.0:
            return self
        reqs = [
            replace(
                r, seeds=tuple(int(s) for s in seeds) or r.seeds, min_return=r.min_return * scale
            )
            for r in self.reqs
        ]
        return type(self)(self.env_id, reqs, self.workers, self.device, self.stats)

    def clean(self, agent: Agent | LoadedAgent) -> Check:
        """The clean evaluation, on the largest protocol among the requirements'."""
        seeds, episodes = self.clean_protocol
        res = self._eval(agent, None, seeds, episodes)
        return Check("none", None, res.mean, res.std, res.success_rate)

    def checks(self, agent: Agent | LoadedAgent) -> list[Check]:
        """The clean check, then one per requirement."""
        out = [self.clean(agent)]
        for r in self.reqs:
            res = self._eval(agent, r.attack, r.seeds, r.episodes)
            out.append(Check(str(r.attack), r.min_return, res.mean, res.std, res.success_rate))
        return out


SCALE_RANGE = (0.5, 2.0)
"""The largest correction :func:`threshold_scale` makes (beyond it the two seed sets are
too unlike for a ratio of clean returns to say how the attacked returns compare)."""


def threshold_scale(clean_here: float, clean_there: float) -> float:
    """How a threshold on one set of evaluation seeds translates to another: the input
    agent's clean return there over its clean return here, when both are positive and
    away from 0 (else 1), clipped to :data:`SCALE_RANGE`. Seed sets differ in difficulty:
    FetchReach GCSL returns 22.69 on seeds 100-104 and 20.64 on 0-4, so a fix choosing
    epochs on 100-104 against the 0-4 threshold stopped at an epoch that failed on 0-4.

    Example:
        >>> round(threshold_scale(20.64, 22.69), 3)
        1.099
        >>> threshold_scale(0.3, 1.2), threshold_scale(20.0, 80.0)
        (1.0, 2.0)
    """
    if clean_here < 1.0 or clean_there < 1.0:
        return 1.0
    low, high = SCALE_RANGE
    return min(max(clean_there / clean_here, low), high)
