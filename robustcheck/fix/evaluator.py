"""The evaluations a fix runs: the clean check and one per requirement."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from robustcheck.agent import Agent, InputStats, LoadedAgent, with_critic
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
        input_critic: LoadedAgent | None = None,
    ):
        self.env_id, self.reqs, self.workers, self.device = env_id, list(reqs), workers, device
        self.stats = stats
        """For an agent without a normaliser: the ``norm``-space statistics of every
        evaluation (the parent's), so before, each epoch and after share one threat model."""
        self.input_critic = input_critic
        """A frozen copy of the agent before the fix: the critic of the requirements
        ``via_input_critic``."""
        if input_critic is None and any(r.via_input_critic for r in reqs):
            raise ValueError("requirements via the input's critic need input_critic")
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

    def on_seeds(
        self, seeds: Sequence[int], thresholds: Sequence[float] | None = None
    ) -> Evaluator:
        """The same evaluations on other seeds (empty: the same seeds), with other
        thresholds when given (one per requirement; see :func:`selection_thresholds`)."""
        given = list(thresholds) if thresholds is not None else [r.min_return for r in self.reqs]
        if len(given) != len(self.reqs):
            raise ValueError(f"{len(given)} thresholds for {len(self.reqs)} requirements")
        reqs = [
            replace(r, seeds=tuple(int(s) for s in seeds) or r.seeds, min_return=thr)
            for r, thr in zip(self.reqs, given, strict=True)
        ]
        return type(self)(
            self.env_id, reqs, self.workers, self.device, self.stats, self.input_critic
        )

    def clean(self, agent: Agent | LoadedAgent) -> Check:
        """The clean evaluation, on the largest protocol among the requirements'."""
        seeds, episodes = self.clean_protocol
        res = self._eval(agent, None, seeds, episodes)
        return Check("none", None, res.mean, res.std, res.success_rate, list(seeds), episodes)

    def checks(self, agent: Agent | LoadedAgent) -> list[Check]:
        """The clean check, then one per requirement."""
        out = [self.clean(agent)]
        for r in self.reqs:
            who = (
                with_critic(agent, self.input_critic)
                if self.input_critic and r.via_input_critic
                else agent
            )
            res = self._eval(who, r.attack, r.seeds, r.episodes)
            row = (res.mean, res.std, res.success_rate, list(r.seeds), r.episodes)
            threat = (res.space, res.stats_source, res.critic)  # (what the tables say ran)
            out.append(Check(str(r.attack), r.min_return, *row, *threat))
        return out


def selection_thresholds(
    reqs: Sequence[Requirement], here: Sequence[Check], there: Sequence[Check]
) -> list[float]:
    """Each requirement's threshold moved to another set of evaluation seeds by the input
    agent's own difference between them under that attack: ``threshold + (return there −
    return here)``, from the input's checks on both sets (clean first, then one per
    requirement, as :meth:`Evaluator.checks` gives them).

    Seed sets differ in difficulty, and differently under each attack: FetchReach GCSL
    returns 20.64 clean and 10.85 under SA-PGD on seeds 0-4, 22.69 and 16.21 on seeds
    100-104. A fix choosing epochs on 100-104 against the 0-4 threshold (14.45) stopped
    after two epochs (held-out SA-PGD 17.25) that left 13.44 on 0-4; scaling the
    threshold by the clean returns' ratio (×1.10, 15.89) did not stop that. Moved by the
    input's own SA-PGD difference it is 19.81 there.

    Example:
        >>> from robustcheck.fix.outcome import Check
        >>> req = Requirement("sa-pgd(eps=0.1)", 14.45)
        >>> here = [Check("none", None, 20.64, 0, 1), Check("sa-pgd", 14.45, 10.85, 0, 0)]
        >>> there = [Check("none", None, 22.69, 0, 1), Check("sa-pgd", 14.45, 16.21, 0, 0)]
        >>> round(selection_thresholds([req], here, there)[0], 2)
        19.81
    """
    if len(here) != len(reqs) + 1 or len(there) != len(reqs) + 1:
        raise ValueError("checks must be the clean one, then one per requirement")
    return [r.min_return + (t.mean - h.mean) for r, h, t in zip(reqs, here[1:], there[1:])]
