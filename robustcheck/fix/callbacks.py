"""A fix's training callbacks: evaluate every epoch on the selection seeds
(:class:`FixEvaluation`), keep the best-scoring epoch, stop once every requirement holds
with a margin (:func:`fix_callbacks`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch

from robustcheck.agent import Critic, GCAgent, LoadedAgent
from robustcheck.algos.base import device_of
from robustcheck.algos.callbacks import (
    CallbackList,
    CallbackState,
    EpochHook,
    FitEvalCritic,
    KeepBest,
    Progress,
    StopWhen,
    TrainCallback,
)
from robustcheck.algos.eval_critic import fit_eval_critic
from robustcheck.algos.rows import EpochRow
from robustcheck.algos.run import TrainRun
from robustcheck.fix.evaluator import Evaluator
from robustcheck.fix.requirements import Requirement
from robustcheck.fix.selection import holds_with_margin, score, slack

SELECTION_CRITIC = "selection_critic."
"""Prefix of the from-scratch selection critic's tensors in the resume state."""


class FixEvaluation(TrainCallback):
    """After each epoch: the clean check and every requirement (on the selection seeds),
    recorded into the row as ``eval_return``, ``eval_success`` and ``req_returns``; none
    before :meth:`KeepBest.first_eligible <robustcheck.algos.callbacks.KeepBest.first_eligible>`
    (a from-scratch run whose schedule has not settled: no epoch there may be kept).

    With ``refit_critic_updates``, the evaluation critic is refitted to the policy first:
    SA attacks need Q of the policy being trained. A fine-tuned agent's own critic is
    refitted warm. An agent trained from scratch without a Q critic (GCSL, GoFAR) borrows
    a selection critic, fitted fresh with ``first_fit_updates`` at the first evaluated
    epoch and warm after it, kept here (and in the resume state) rather than in the agent,
    so the kept weights carry none and the agent gets its own at the end
    (:class:`~robustcheck.algos.callbacks.FitEvalCritic`), as ``robustcheck train`` gives it.
    """

    def __init__(
        self,
        evaluator: Evaluator,
        name: str,
        refit_critic_updates: int = 0,
        first_fit_updates: int = 0,
        clean_floor: float = -math.inf,
    ):
        self.evaluator, self.name, self.refit = evaluator, name, refit_critic_updates
        self.clean_floor = clean_floor
        self.first_fit = first_fit_updates or refit_critic_updates
        self.critic: Critic | None = None
        self._saved: dict[str, torch.Tensor] = {}

    def on_epoch_end(self, run: TrainRun, row: EpochRow) -> None:
        if row.epoch < KeepBest.first_eligible(run):
            return
        agent = run.agent
        borrowed = bool(self.refit) and agent.critic is None and isinstance(agent, GCAgent)
        if borrowed:
            agent.critic = self.critic or self._restored(agent)
        if self.refit:
            warm = agent.critic is not None
            updates = self.refit if warm else self.first_fit
            fit_eval_critic(agent, run.data, run.cfg, updates, warm=warm)
        checks = self.evaluator.checks(LoadedAgent(agent, {"name": self.name}))
        row.eval_return, row.eval_success = checks[0].mean, checks[0].success
        row.req_returns = [c.mean for c in checks[1:]]
        row.margin = slack(row, self.evaluator.reqs, self.clean_floor)
        if borrowed:
            self.critic, agent.critic = agent.critic, None

    def _restored(self, agent: GCAgent) -> Critic | None:
        """The selection critic of a resumed run (``None`` before its first evaluation)."""
        if not self._saved:
            return None
        with torch.random.fork_rng(devices=[]):  # its initial weights are overwritten: the
            # training's random stream must not move, so a resumed run stays the same run
            critic = Critic(agent.obs_dim + agent.goal_dim, agent.action_dim, agent.normalize)
        critic.load_state_dict(self._saved)
        return critic.to(device_of(agent))

    def state(self) -> CallbackState:
        # (restored but not yet used again: the restored tensors, so a save keeps them)
        sd = self.critic.state_dict() if self.critic is not None else self._saved
        return {SELECTION_CRITIC + k: v.detach().cpu() for k, v in sd.items()}, {}

    def restore(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        n = len(SELECTION_CRITIC)
        self._saved = {k[n:]: v for k, v in tensors.items() if k.startswith(SELECTION_CRITIC)}


def fix_callbacks(
    evaluator: Evaluator,
    clean_floor: float,
    *,
    name: str,
    refit_critic_updates: int,
    eval_critic_updates: int,
    on_epoch: EpochHook | None,
    stop_margin: float = 0.0,
    patience: int = 0,
    min_epochs: int = 0,
    first_fit_updates: int = 0,
) -> CallbackList:
    """A fix's callbacks: evaluate each epoch (:class:`FixEvaluation`), keep the epoch of
    the best :func:`~robustcheck.fix.selection.score` (with ``patience``: stop after that
    many epochs without a better one, never before ``min_epochs``: a training from
    scratch), stop once every requirement holds with ``stop_margin``
    (:func:`~robustcheck.fix.selection.holds_with_margin`), report progress, fit the
    evaluation critic at the end (``eval_critic_updates``)."""
    reqs = evaluator.reqs

    def fix_score(row: EpochRow) -> float:
        return rank(row, reqs, clean_floor)

    def done(row: EpochRow) -> bool:
        return row.eval_return is not None and holds_with_margin(
            row, reqs, clean_floor, stop_margin
        )

    callbacks: list[TrainCallback] = [
        FixEvaluation(evaluator, name, refit_critic_updates, first_fit_updates, clean_floor),
        KeepBest(fix_score, patience=patience, min_epochs=min_epochs, label="selection score"),
        StopWhen(done),
    ]
    if on_epoch is not None:
        callbacks.append(Progress(on_epoch))
    callbacks.append(FitEvalCritic(eval_critic_updates))
    return CallbackList(callbacks)


def rank(row: EpochRow, reqs: Sequence[Requirement], clean_floor: float) -> float:
    """:func:`~robustcheck.fix.selection.score`, ``-inf`` for an epoch not evaluated
    (before a from-scratch schedule settles)."""
    return -math.inf if row.eval_return is None else score(row, reqs, clean_floor)
