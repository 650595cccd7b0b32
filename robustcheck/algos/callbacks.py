"""Callbacks of the training loop, in the spirit of stable-baselines3's: after each epoch
they record evaluations into its :class:`~robustcheck.algos.rows.EpochRow`, keep the
best weights and decide when to stop.

:func:`default_callbacks` is what ``robustcheck train`` runs: a clean evaluation after
every epoch, early stopping that keeps the best epoch (``patience``/``min_epochs``) and,
for algorithms without a Q critic (GCSL, GoFAR), an evaluation critic fitted at the end.
``robustcheck fix`` composes its own list from the same pieces.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import torch

from robustcheck.algos.config import TrainConfig
from robustcheck.algos.eval_critic import fit_eval_critic
from robustcheck.algos.rows import EpochRow
from robustcheck.algos.run import TrainRun
from robustcheck.evaluation import evaluate

CallbackState = tuple[dict[str, torch.Tensor], dict[str, Any]]
"""What a callback adds to the resume state: tensors and JSON-ready metadata."""

EpochHook = Callable[[int, int, EpochRow], None]
"""``(epochs done, total epochs, row)``: a progress report after each epoch."""


class TrainCallback:
    """Hooks of :func:`~robustcheck.algos.training.train`; each one a no-op here.

    After every epoch the loop calls :meth:`on_epoch_end` of each callback in order (the
    agent in eval mode), writes the checkpoint, then stops if any callback's
    :meth:`should_stop` says so. Callbacks with state that a resumed run needs return it
    from :meth:`state`; the checkpointer stores it and hands it back to :meth:`restore`.
    """

    def on_train_start(self, run: TrainRun) -> None:
        """Before the first epoch (after a resume's state is restored)."""

    def on_epoch_end(self, run: TrainRun, row: EpochRow) -> None:
        """After an epoch's updates: evaluate, record into ``row``, score."""

    def should_stop(self, run: TrainRun) -> bool:
        """Whether training ends after the epochs in ``run.log``; asked after each epoch
        and before the first one of a resumed run (a run that had stopped stays stopped).
        Decide from state :meth:`restore` brings back, not from what happened in-process."""
        return False

    def on_train_end(self, run: TrainRun) -> None:
        """After the last epoch: change the final agent (call ``run.save()`` after)."""

    def state(self) -> CallbackState:
        """Tensors and metadata a resumed run needs."""
        return {}, {}

    def restore(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        """Take back what :meth:`state` saved (``meta`` may lack it: an older state)."""


class CallbackList(TrainCallback):
    """Several callbacks called in order (:meth:`should_stop`: any of them)."""

    def __init__(self, callbacks: Iterable[TrainCallback]):
        self.callbacks = list(callbacks)

    def on_train_start(self, run: TrainRun) -> None:
        for cb in self.callbacks:
            cb.on_train_start(run)

    def on_epoch_end(self, run: TrainRun, row: EpochRow) -> None:
        for cb in self.callbacks:
            cb.on_epoch_end(run, row)

    def should_stop(self, run: TrainRun) -> bool:
        return any(cb.should_stop(run) for cb in self.callbacks)

    def on_train_end(self, run: TrainRun) -> None:
        for cb in self.callbacks:
            cb.on_train_end(run)

    def state(self) -> CallbackState:
        tensors: dict[str, torch.Tensor] = {}
        meta: dict[str, Any] = {}
        for cb in self.callbacks:
            t, m = cb.state()
            tensors.update(t)
            meta.update(m)
        return tensors, meta

    def restore(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        for cb in self.callbacks:
            cb.restore(tensors, meta)


class CleanEvaluation(TrainCallback):
    """The clean evaluation after each epoch: ``eval_return``, ``eval_success`` and
    ``eval_distance`` over ``episodes`` episodes of evaluation seed ``10000 + seed``
    (disjoint from the test seeds)."""

    def __init__(self, env_id: str, episodes: int, seed: int):
        self.env_id, self.episodes, self.seed = env_id, episodes, seed

    def on_epoch_end(self, run: TrainRun, row: EpochRow) -> None:
        r = evaluate(
            run.agent,
            self.env_id,
            None,
            episodes=self.episodes,
            seeds=[10_000 + self.seed],
            device=str(run.device),  # where the agent is trained
        )
        row.eval_return = r.mean
        row.eval_success = r.success_rate
        row.eval_distance = float(r.final_distance.mean())


def clean_return(row: EpochRow) -> float:
    """The default score of an epoch: its clean evaluation return (``-inf`` without one)."""
    return -float("inf") if row.eval_return is None else row.eval_return


class KeepBest(TrainCallback):
    """Keep the weights of the best-scoring epoch and end with them; with ``patience``,
    stop after that many epochs without a better score (never before ``min_epochs``).

    The kept epoch's index goes into the checkpoint's metadata as ``selected_epoch`` (and
    a one-line ``early_stopping`` note); its row becomes the checkpoint's ``final``.
    """

    def __init__(
        self,
        score: Callable[[EpochRow], float] = clean_return,
        *,
        patience: int = 0,
        min_epochs: int = 0,
        label: str = "clean eval return",
    ):
        self.score, self.patience, self.min_epochs, self.label = score, patience, min_epochs, label
        self.best_epoch, self.best_score = -1, -float("inf")
        self.weights: dict[str, torch.Tensor] | None = None

    @classmethod
    def early_stopping(cls, cfg: TrainConfig) -> KeepBest:
        """Early stopping on the clean return with ``cfg``'s patience and minimum."""
        return cls(patience=cfg.patience, min_epochs=cfg.min_epochs)

    @staticmethod
    def first_eligible(run: TrainRun) -> int:
        """The first epoch that may be kept: a from-scratch training's
        :meth:`~robustcheck.algos.spec.AlgorithmSpec.settled_epoch` (before it, e.g., the
        smoothness regulariser's ε is still off or ramping: keeping such an epoch would
        name an undefended agent defended); 0 when fine-tuning, whose kept epoch its own
        score judges."""
        return 0 if run.warm_started else run.spec.settled_epoch(run.cfg)

    def on_epoch_end(self, run: TrainRun, row: EpochRow) -> None:
        first = self.first_eligible(run)
        if 0 <= self.best_epoch < first:  # restored from a state that predates the rule,
            # or a resume with more --epochs moved the schedule: not this algorithm's epoch
            self.weights, self.best_epoch, self.best_score = None, -1, -float("inf")
        score = self.score(row)
        if row.epoch >= first and score > self.best_score:
            self.weights = {k: v.detach().clone() for k, v in run.agent.state_dict().items()}
            self.best_epoch, self.best_score = row.epoch, score

    def should_stop(self, run: TrainRun) -> bool:
        epoch = run.log[-1].epoch
        return (
            bool(self.patience)
            and self.best_epoch >= 0  # (none eligible yet: the schedule is still running)
            and epoch + 1 >= self.min_epochs
            and epoch - self.best_epoch >= self.patience
        )

    def on_train_end(self, run: TrainRun) -> None:
        if self.weights is None:
            return
        run.agent.load_state_dict(self.weights)
        run.meta["selected_epoch"] = self.best_epoch
        first = self.first_eligible(run)
        run.meta["early_stopping"] = (
            f"best {self.label} {self.best_score:.2f} at epoch {self.best_epoch + 1} "
            f"(counted from 1); stopped after {len(run.log)} epochs"
            + (f" (patience {self.patience})" if self.patience else "")
            + (f"; epochs before {first + 1} not eligible ({run.spec.name}'s schedule)"
               if first else "")
        )  # fmt: skip
        run.final = run.log[self.best_epoch]
        run.save()

    def state(self) -> CallbackState:
        if self.weights is None:
            return {}, {}
        tensors = {f"best.{k}": v for k, v in self.weights.items()}
        return tensors, {"best_epoch": self.best_epoch, "best_return": self.best_score}

    def restore(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        if "best_epoch" in meta:
            self.weights = {k[5:]: v for k, v in tensors.items() if k.startswith("best.")}
            self.best_epoch, self.best_score = meta["best_epoch"], meta["best_return"]


class StopWhen(TrainCallback):
    """Stop once ``done(last row)`` holds (``robustcheck fix``: every requirement met)."""

    def __init__(self, done: Callable[[EpochRow], bool]):
        self.done = done

    def should_stop(self, run: TrainRun) -> bool:
        return self.done(run.log[-1])


class Progress(TrainCallback):
    """Report ``(epochs done, total, row)`` after each epoch (a progress bar's tick)."""

    def __init__(self, report: EpochHook):
        self.report = report

    def on_epoch_end(self, run: TrainRun, row: EpochRow) -> None:
        self.report(row.epoch + 1, run.cfg.epochs, row)


class FitEvalCritic(TrainCallback):
    """After training an algorithm without a Q critic (GCSL, GoFAR): fit the evaluation
    critic ``Q^π`` with ``updates`` TD updates (:mod:`robustcheck.algos.eval_critic`), so
    SA attacks can be run on the agent; a fine-tuned agent's critic is refitted warm."""

    def __init__(self, updates: int):
        self.updates = updates

    def on_train_end(self, run: TrainRun) -> None:
        if run.spec.trains_critic or self.updates <= 0:
            return
        run.meta["critic"] = fit_eval_critic(
            run.agent, run.data, run.cfg, self.updates, warm=run.warm_started
        )
        run.save()


def default_callbacks(
    env_id: str, cfg: TrainConfig, *extra: TrainCallback, evaluation: TrainCallback | None = None
) -> CallbackList:
    """What ``robustcheck train`` runs: ``evaluation`` (default :class:`CleanEvaluation`
    of ``cfg.eval_episodes`` episodes), early stopping when ``cfg.patience`` is set,
    ``extra`` (e.g. :class:`Progress`), and the evaluation critic
    (``cfg.eval_critic_updates``)."""
    callbacks: list[TrainCallback] = [
        evaluation or CleanEvaluation(env_id, cfg.eval_episodes, cfg.seed)
    ]
    if cfg.patience:
        callbacks.append(KeepBest.early_stopping(cfg))
    callbacks += [*extra, FitEvalCritic(cfg.eval_critic_updates)]
    return CallbackList(callbacks)
