"""What a fix reports: one :class:`Check` per evaluation and the :class:`FixOutcome`."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from robustcheck.algos.rows import EpochRow
from robustcheck.checkpoint import load_tensors
from robustcheck.options import seeds_text
from robustcheck.result import MAX_RETURN

FIXED, NOT_FIXED = 0, 1
"""The CLI's exit codes: fixed (or nothing to fix), not fixed within the budget."""
FINE_TUNING, FROM_SCRATCH = "fine-tuning", "from scratch"
"""The two ways a fix trains a hardened agent (:attr:`FixOutcome.stage`)."""
CANNOT_FIX = "cannot fix"
"""The status of an agent a ``--from-report`` run could not fix at all (``error`` says why)."""


@dataclass
class Check:
    """One evaluation of the agent before or after the fix."""

    attack: str
    """The attack's canonical spec, as reports print it (``none``: the clean check)."""
    min_return: float | None
    """The requirement's threshold (``None`` for the clean check)."""
    mean: float
    """Mean discounted return."""
    std: float
    """Its ± (``Result.std``: over the seeds' means with several seeds, else over the
    episodes)."""
    success: float
    """Success rate at the final step."""
    seeds: list[int] = field(default_factory=list)
    """The evaluation seeds it ran on (empty in outcomes written before checks kept them)."""
    episodes: int = 0
    """Episodes per seed (0: not recorded)."""
    space: str | None = None
    """ε's space (``norm``, ``raw``; ``None``: the clean check, or not recorded)."""
    stats_source: str | None = None
    """Where the statistics behind ``norm``-space ε came from (the agent's normaliser, or
    the parent's, pinned for an agent without one)."""
    critic: str | None = None
    """The critic an SA attack ran through (``None``: no critic used)."""

    @property
    def passed(self) -> bool:
        """Whether the mean return meets the threshold (always, for the clean check)."""
        return self.min_return is None or self.mean >= self.min_return


@dataclass
class StageSummary:
    """One way the fix trained a hardened agent (fine-tuning, or from scratch), re-verified."""

    stage: str
    """``fine-tuning`` or ``from scratch``."""
    algo: str
    """The algorithm it trained."""
    epochs: int
    """Epochs run."""
    selected_epoch: int
    """The kept epoch (0: its first)."""
    status: str
    """``fixed`` or ``not fixed``."""
    after: list[Check]
    """The requirements' evaluations of its kept epoch (clean first)."""
    log: list[EpochRow] = field(default_factory=list)
    """Its per-epoch evaluations (the kept stage's are also :attr:`FixOutcome.log`), so
    the stage that was not kept still shows how it went."""

    def to_dict(self) -> dict[str, Any]:
        """As JSON-ready values (log rows in the training log's columns)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["after"] = [asdict(c) for c in self.after]
        d["log"] = [row.to_dict() for row in self.log]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StageSummary:
        """:meth:`to_dict`'s inverse (a checkpoint's or a JSON's; one written before
        stages kept their logs has none)."""
        return cls(
            **{
                **d,
                "after": [Check(**c) for c in d["after"]],
                "log": [EpochRow.from_dict(r) for r in d.get("log", [])],
            }
        )


@dataclass
class FixOutcome:
    """What :func:`~robustcheck.fix.fix_agent` did: before/after checks, the defence,
    where the agent went."""

    agent: str
    """The input agent's name."""
    env_id: str
    """Its env."""
    status: str
    """``already robust``, ``fixed``, ``not fixed`` or ``cannot fix`` (:data:`CANNOT_FIX`)."""
    before: list[Check]
    """The clean check, then one per requirement, of the input agent."""
    after: list[Check] = field(default_factory=list)
    """The same checks of the kept agent (empty when nothing was fine-tuned)."""
    defense: str | None = None
    """The defence applied (one of :data:`~robustcheck.algos.names.DEFENSES`: ``scaa``,
    ``sar``, ``sareg``, ``sareg+scaa``, …)."""
    defense_reason: str | None = None
    """Why ``--defense auto`` chose it (the failing attacks it is matched to); ``None``
    when ``--defense`` named it."""
    algo: str | None = None
    """The algorithm the kept stage trained (the hardened agent's ``algo``)."""
    out: str | None = None
    """Where the hardened agent (or the best attempt) was written."""
    exported: str | None = None
    """Where ``export="sb3"`` wrote it as a stable-baselines3 zip."""
    fine_tuning_data: str | None = None
    """What the agent was fine-tuned on (one line: a dataset, or its own rollouts)."""
    epochs: int = 0
    """Epochs the kept stage ran (fine-tuning, or training from scratch)."""
    selected_epoch: int | None = None
    """Index into ``log`` of the epoch chosen (0: the stage's first epoch)."""
    wall_s: float = 0.0
    """Seconds the whole fix took."""
    clean_floor: float | None = None
    """The clean return the kept agent must keep."""
    select_seeds: list[int] = field(default_factory=list)
    """Seeds the epoch was chosen on (empty: the requirements' own)."""
    select_thresholds: list[float] = field(default_factory=list)
    """The thresholds epochs were chosen against on :attr:`select_seeds`, one per
    requirement (:func:`~robustcheck.fix.evaluator.selection_thresholds`; the given ones
    when not calibrated)."""
    log: list[EpochRow] = field(default_factory=list)
    """Per-epoch evaluations of the kept stage (``eval_return``, ``req_returns``; none
    before a from-scratch schedule settles)."""
    why_nothing_written: str | None = None
    """Set when the fix kept no agent: why its best epoch was not better than the input."""
    error: str | None = None
    """Set (status ``cannot fix``) when the agent could not be fixed at all, e.g. one agent
    of a ``--from-report`` run: the one-line reason; nothing was written for it."""
    agent_sha256: str | None = None
    """The input agent's sha256 (its checkpoint's tensors; ``None`` for an object without
    one): which agent ``before`` measured, so a table of outcomes can tell when the agent
    of that name has changed since."""
    from_scratch: str | None = None
    """When not fixed and no training from scratch ran (``FixConfig.from_scratch`` is
    ``never``): the ``robustcheck train`` command that trains the defended
    algorithm from scratch with the input's recorded recipe, writing ``out``, on the
    recorded dataset by its absolute path here (a shell line: ``robustcheck collect …
    && robustcheck train …`` when that dataset is on no path here and its recipe is known)
    (:func:`~robustcheck.fix.scratch.from_scratch_command`, with ``train``'s settings of
    the defence; ``None`` when the input records no train command: an imported agent, an
    agent of ``robustcheck reproduce``)."""

    stage: str | None = None
    """Which stage :attr:`after` measured, and made the agent written to :attr:`out`
    when one was: :data:`FINE_TUNING` or :data:`FROM_SCRATCH` (``FixConfig.from_scratch``;
    the first that fixed the agent, else the better); ``None`` when none ran."""
    stages: list[StageSummary] = field(default_factory=list)
    """Every stage run, in order (fine-tuning, then from scratch when it did not fix)."""
    max_return: float = MAX_RETURN
    """The env's largest attainable discounted return (the scale of every return here;
    :func:`~robustcheck.envs.attainable_return`)."""

    @property
    def protocol(self) -> str:
        """The seeds × episodes its checks ran on (``"seeds 0-4 × 10 episodes"``; each
        check's own, joined by "; " where they differ; ``""`` when none recorded them)."""
        runs = {(tuple(c.seeds), c.episodes) for c in self.before + self.after if c.episodes}
        return "; ".join(
            f"seeds {seeds_text(list(seeds))} × {n} episodes" for seeds, n in sorted(runs)
        )

    @classmethod
    def from_checkpoint(cls, path: str | Path, wall_s: float = 0.0) -> FixOutcome:
        """The outcome a hardened checkpoint records, with the epoch log beside it (what
        ``--resume`` of a fix stopped after its final write reports: what the
        uninterrupted fix reported, for checkpoints written since they record it all)."""
        meta = load_tensors(path)[1]
        fix = meta["fix"]
        log_path = Path(path).with_name(Path(path).name + ".log.json")  # (finish_work's copy)
        log = json.loads(log_path.read_text()) if log_path.exists() else []
        return cls(
            agent=str((meta.get("parent") or {}).get("name")),
            env_id=str(meta["env_id"]),
            status=str(fix["status"]),
            before=[Check(**c) for c in fix["before"]],
            agent_sha256=(meta.get("parent") or {}).get("sha256"),
            after=[Check(**c) for c in fix["after"]],
            defense=fix.get("defense"),
            defense_reason=fix.get("defense_reason"),
            algo=meta.get("algo"),
            out=str(path),
            exported=str(Path(path).with_suffix(".zip"))
            if Path(path).with_suffix(".zip").exists()
            else None,
            epochs=int(fix.get("epochs", 0)),
            selected_epoch=fix.get("selected_epoch"),
            from_scratch=fix.get("from_scratch"),
            stage=fix.get("stage", FINE_TUNING),
            log=[EpochRow.from_dict(r) for r in log],
            clean_floor=fix.get("clean_floor"),
            select_seeds=list((fix.get("config") or {}).get("select_seeds") or []),
            select_thresholds=list(fix.get("select_thresholds") or []),
            fine_tuning_data=fix.get("fine_tuning_data"),
            stages=[StageSummary.from_dict(x) for x in fix.get("stages") or []],
            max_return=float(fix.get("max_return", MAX_RETURN)),
            wall_s=wall_s,
        )

    @property
    def selected_epoch_number(self) -> int | None:
        """The chosen epoch counted from 1, as the progress bar and the plot count them."""
        return None if self.selected_epoch is None else self.selected_epoch + 1

    @property
    def exit_code(self) -> int:
        """The CLI's exit code: 0 fixed or nothing to fix, 1 not fixed or cannot fix."""
        return NOT_FIXED if self.status in ("not fixed", CANNOT_FIX) else FIXED

    def to_dict(self) -> dict[str, Any]:
        """Everything, as JSON-ready values (what ``--json`` writes; log rows in the
        training log's columns)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["before"] = [asdict(c) for c in self.before]
        d["after"] = [asdict(c) for c in self.after]
        d["select_seeds"] = list(self.select_seeds)
        d["log"] = [row.to_dict() for row in self.log]
        d["stages"] = [x.to_dict() for x in self.stages]
        return {**d, "exit_code": self.exit_code}
