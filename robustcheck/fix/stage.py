"""One stage of a fix: the defence trained through the shared training loop with the
fix's callbacks (fine-tuning, or from scratch), its kept epoch re-verified
(:func:`train_stage`), its training settings (:func:`fine_tuning_config`) and what the
written agent records (:func:`hardened_critic`, :func:`hardened_meta`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from robustcheck.agent import GCAgent, LoadedAgent
from robustcheck.algos.callbacks import EpochHook
from robustcheck.algos.checkpointer import Checkpointer
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.rows import EpochRow
from robustcheck.algos.training import WarmStart, train
from robustcheck.checkpoint import load_tensors
from robustcheck.data.dataset import Transitions
from robustcheck.envs import EnvLike
from robustcheck.fix.callbacks import fix_callbacks, rank
from robustcheck.fix.config import FixConfig
from robustcheck.fix.defense import Defense
from robustcheck.fix.evaluator import Evaluator
from robustcheck.fix.outcome import FINE_TUNING, Check, FixOutcome, StageSummary


@dataclass
class Stage:
    """One way a fix trained a hardened agent, re-verified."""

    name: str
    """:data:`~robustcheck.fix.outcome.FINE_TUNING` or
    :data:`~robustcheck.fix.outcome.FROM_SCRATCH`."""
    defense: Defense
    """What it trained: the defence, its algorithm (``defense.spec``), balls and ramp."""
    cfg: TrainConfig
    checkpoint: str
    """Its checkpoint's file name in the work directory."""
    agent: GCAgent
    log: list[EpochRow]
    selected: int
    """Index into ``log`` of the kept epoch."""
    after: list[Check]
    """The requirements' own evaluations of the kept epoch."""
    fixed: bool
    critic: str | None
    """What its critic is (what its SA checks ran through; the written checkpoint's)."""

    def summary(self) -> StageSummary:
        """What the outcome reports of it."""
        return StageSummary(
            self.name, self.defense.spec.name, len(self.log), self.selected,
            "fixed" if self.fixed else "not fixed", self.after, self.log,
        )  # fmt: skip


def train_stage(
    kind: str,
    defense: Defense,
    tcfg: TrainConfig,
    checkpoint: str,
    *,
    name: str,
    data: Transitions,
    env: EnvLike,
    evaluator: Evaluator,
    selector: Evaluator,
    select_floor: float,
    clean_floor: float,
    stop_margin: float,
    work: Path,
    resume: bool,
    provenance: Callable[[Defense], dict[str, Any]],
    device: str,
    on_epoch: EpochHook | None,
    say: Callable[[str], None],
    refit: int,
    warm_start: WarmStart | None = None,
    normalizer: GCAgent | None = None,
    critic_note: str | None = None,
) -> Stage:
    """Train ``defense.spec`` with the fix's callbacks (selection on ``selector``), its
    checkpoint ``work/checkpoint`` (resumed when it has a state), then re-verify the kept
    epoch with the requirements' own evaluations, which name its critic ``critic_note``
    (default: the one its checkpoint records, a training's own)."""
    callbacks = fix_callbacks(
        selector,
        select_floor,
        name=f"{name} (fixing)",
        refit_critic_updates=refit,
        eval_critic_updates=tcfg.eval_critic_updates,
        on_epoch=on_epoch,
        stop_margin=stop_margin,
        # (a fine-tuning's config has none; a recipe's early stopping is the recipe's)
        patience=tcfg.patience,
        min_epochs=tcfg.min_epochs,
        first_fit_updates=tcfg.eval_critic_updates,
    )
    path = work / checkpoint
    spec = defense.spec
    trained = train(
        spec,
        data,
        env,
        tcfg,
        callbacks=callbacks,
        # killed in the first epoch: no state yet, and a fresh start is the same run
        checkpoint=Checkpointer(path, meta=provenance(defense), resume=resume and has_state(path)),
        warm_start=warm_start,
        normalizer=normalizer,
        device=device,  # the training runs where the evaluations do
    )
    what = "fine-tuned agent" if kind == FINE_TUNING else "agent trained from scratch"
    say(f"re-verifying the {what} with the requirements' evaluations")
    # (the critic its SA checks ran through, as the written checkpoint will name it)
    note = critic_note if critic_note is not None else load_tensors(path)[1].get("critic")
    meta = {"name": f"{name} (hardened)", **({"critic": note} if note else {})}
    after = evaluator.checks(LoadedAgent(trained.agent, meta))
    log = trained.log
    # the epoch the callbacks kept: ranked as they ranked it (the selection's own,
    # possibly calibrated, thresholds), so the reported epoch is the one written
    selected = max(range(len(log)), key=lambda i: rank(log[i], selector.reqs, select_floor))
    fixed = all(c.passed for c in after) and after[0].mean >= clean_floor
    return Stage(kind, defense, tcfg, checkpoint, trained.agent, log, selected, after, fixed, note)


def has_state(checkpoint: Path) -> bool:
    return checkpoint.with_name(checkpoint.name + ".state").exists()


def fine_tuning_config(cfg: FixConfig, defense: Defense, refresh_q: bool) -> TrainConfig:
    """The training settings of the fine-tuning (recorded in the hardened agent); with
    ``cfg.patience``, never stopped before SAReg's ε ramp ends."""
    ramp_end = defense.sareg.ramp[1] if defense.sareg is not None else 0.0
    return TrainConfig(
        epochs=cfg.budget,
        patience=cfg.patience,
        min_epochs=math.ceil(ramp_end * cfg.budget) if cfg.patience else 0,
        cycles=cfg.cycles,
        batches=cfg.batches,
        batch_size=cfg.batch_size,
        seed=cfg.seed,
        lr_actor=cfg.lr,
        lr_critic=cfg.lr,
        eval_critic_updates=cfg.critic_updates if refresh_q else 0,
        extra={**defense.simsr_extra, "fix": defense.name},
    )


def hardened_critic(meta: Mapping[str, Any], refreshed: bool, cfg: FixConfig) -> str | None:
    """What the hardened agent's critic is, for reports naming the critic an SA attack used."""
    if not meta.get("critic"):
        return None
    if refreshed and cfg.critic_updates == 0:  # (asked for: then it is the input's, as it was)
        return f"{meta['critic']}; not refitted to the hardened policy (--critic-updates 0)"
    if refreshed:
        return (
            f"{meta['critic']}; refitted to the hardened policy ({cfg.critic_updates} TD updates)"
        )
    return str(meta["critic"]) + " (fine-tuned with the agent)"


def hardened_meta(
    provenance: dict[str, Any],
    outcome: FixOutcome,
    kept: Stage,
    env_id: str,
    kwargs: Mapping[str, Any],
) -> dict[str, Any]:
    """The written agent's metadata: its provenance, what it is and how it trained, and
    what the outcome reports, so a resume that only finishes reports it too."""
    return {
        **provenance,
        "env_id": env_id,
        **({"env_kwargs": dict(kwargs)} if kwargs else {}),
        "algo": kept.defense.spec.name,
        "train": asdict(kept.cfg),
        "critic": kept.critic,
        "epochs_done": len(kept.log),
        "selected_epoch": kept.selected,
        "fix": {
            **provenance["fix"],
            "status": outcome.status,
            "before": [asdict(c) for c in outcome.before],
            "after": [asdict(c) for c in kept.after],
            "epochs": len(kept.log),
            "selected_epoch": kept.selected,
            "from_scratch": outcome.from_scratch,
            "clean_floor": outcome.clean_floor,
            "max_return": outcome.max_return,
            "select_thresholds": outcome.select_thresholds,
            "fine_tuning_data": outcome.fine_tuning_data,
            "stage": kept.name,
            "stages": [x.to_dict() for x in outcome.stages],
        },
    }
