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

    def on_seeds(self, seeds: Sequence[int]) -> Evaluator:
        """The same evaluations on other seeds (``self`` when ``seeds`` is empty)."""
        if not seeds:
            return self
        reqs = [replace(r, seeds=tuple(int(s) for s in seeds)) for r in self.reqs]
        return Evaluator(self.env_id, reqs, self.workers, self.device, self.stats)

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
