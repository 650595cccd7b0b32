"""Where a fix works and what it writes: the work directory ``<out>.fixing/`` (its
checkpoint, resume state, log and ``plan.json``), the best attempt's path, and the checks
that refuse to overwrite the input or other work."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from robustcheck.agent import GCAgent
from robustcheck.checkpoint import (
    atomic_write_bytes,
    load_tensors,
    load_trainer_tensors,
    save_agent,
)
from robustcheck.errors import CheckpointError, UsageError
from robustcheck.fix.config import FixConfig
from robustcheck.fix.outcome import FROM_SCRATCH, Check
from robustcheck.fix.requirements import Requirement
from robustcheck.mlp import MLPAgent
from robustcheck.paths import check_writable

WORK_CHECKPOINT = "agent.safetensors"
"""The fine-tuning's checkpoint inside the work directory."""
SCRATCH_CHECKPOINT = "scratch.safetensors"
"""The checkpoint of the training from scratch (``--from-scratch``) inside it."""


def work_dir(out: Path) -> Path:
    """Where an unfinished fix keeps its state (removed when the fix finishes)."""
    return out.with_name(out.name + ".fixing")


def best_attempt_path(out: Path) -> Path:
    """Where a fix that ran out of budget saves its best attempt (never at ``out``)."""
    return out.with_name(out.stem + ".best-attempt" + out.suffix)


def _same_file(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and a.samefile(b)
    except OSError:
        return False


def check_paths(src: Path | None, out: Path, resume: bool, overwrite: bool) -> Path:
    """Refuse outputs that would overwrite the input (at ``src``, when it is a file) or
    other work; returns the work dir."""
    if src is not None and _same_file(src, out):
        raise UsageError(
            f"--out {out} is the input agent: the fixer never overwrites its input; "
            "choose another --out"
        )
    if out.suffix != ".safetensors":
        raise UsageError(f"--out {out} must end in .safetensors")
    check_writable(out, "--out")
    work = work_dir(out)
    for path in (out, best_attempt_path(out)):
        if path.exists() and finished_fix(work, path):
            if resume:
                continue  # this fix wrote it and was stopped while tidying up: --resume ends it
            raise UsageError(
                f"{path} was written by the fix in {work}, stopped before it finished: pass "
                "--resume to finish it"
            )
        if path.exists() and not overwrite:
            what = "" if path == out else f" (the best attempt of an earlier fix to --out {out})"
            raise UsageError(
                f"{path} already exists{what}: choose another --out or pass --overwrite"
            )
    if work.exists() and not (work / "plan.json").exists():
        shutil.rmtree(work)  # an older robustcheck's plan, killed before it was written
    if resume and not (work / "plan.json").exists():
        raise UsageError(
            f"nothing to resume: {work} holds no unfinished fix (run without --resume)"
        )
    if not resume and work.exists():
        raise UsageError(
            f"{work} holds an unfinished fix of {out}: pass --resume to continue it, or "
            "delete that directory to start over"
        )
    return work


def fix_plan(
    reqs: Sequence[Requirement],
    cfg: FixConfig,
    env: Mapping[str, Any] | None = None,
    data: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """What a resumed fix must match: the requirements, the settings, the env (id and make
    kwargs: its before-checks were measured there) and what names the fine-tuning data."""
    plan = {"requirements": [r.to_dict() for r in reqs], "config": cfg.to_dict()}
    for key, value in (("env", env), ("data", data)):
        if value is not None:
            plan[key] = json.loads(json.dumps(dict(value)))  # (as plan.json reads back)
    return plan


def write_plan(
    work: Path,
    parent: Path | None,
    parent_sha256: str | None,
    plan: dict[str, Any],
    before: Sequence[Check],
    command: str | None,
) -> None:
    """Create ``work`` with its ``plan.json``: the parent, the plan and the before-checks.
    Built beside it and renamed into place, so a kill leaves either no work directory or
    one a ``--resume`` continues."""
    tmp = work.with_name(work.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    saved = {
        "parent": None if parent is None else str(parent),
        "parent_sha256": parent_sha256,
        **plan,
        "before": [asdict(c) for c in before],
        "command": command,
    }
    atomic_write_bytes(tmp / "plan.json", json.dumps(saved, indent=1).encode())
    os.replace(tmp, work)


_PLAN_PARTS = {
    "requirements": "set of requirements (--attack, --min-return, seeds, episodes)",
    "config": "fix setting (the options of `robustcheck fix`)",
    "env": "env (--env, --env-kwargs)",
    "data": "fine-tuning data (--dataset, --rollouts)",
}
"""What each part of a plan is, as a refused resume names it."""


def resumed_before(work: Path, parent_sha256: str | None, plan: dict[str, Any]) -> list[Check]:
    """The before-checks of the unfinished fix in ``work``, if it is this same fix."""
    saved = json.loads((work / "plan.json").read_text())
    if saved["parent_sha256"] != parent_sha256:
        raise UsageError(
            f"{work} is a fix of another agent (sha256 {str(saved['parent_sha256'])[:12]}): "
            "delete it to start over"
        )
    # (a plan from before env and data were recorded: those are not compared)
    other = [_PLAN_PARTS[k] for k, v in plan.items() if k in saved and saved[k] != v]
    if other and (plan["config"].get("transfer_check") and "transfer_check" not in
                  saved.get("config", {})):  # fmt: skip
        raise UsageError(
            f"{work} was started before fixes checked SA attacks through the input's critic "
            "too: resume it as it was with --no-transfer-check, or delete it to start over"
        )
    if other:
        raise UsageError(
            f"{work} was started with another {' and another '.join(other)}: rerun its "
            f"command ({saved.get('command')}) with --resume, or delete it to start over"
        )
    return [Check(**c) for c in saved["before"]]


def finished_fix(work: Path, target: Path, where: Mapping[str, Any] | None = None) -> bool:
    """Whether ``target`` is the result of the unfinished fix in ``work`` (same parent,
    requirements and settings, and, where its plan records them, the same ``where``: env
    and data, as :func:`fix_plan` takes them): the fix was stopped after writing it, before
    removing ``work``."""
    try:
        saved = json.loads((work / "plan.json").read_text())
        meta = load_tensors(target)[1]
    except (OSError, ValueError, CheckpointError):
        return False
    fix = meta.get("fix") or {}
    parent = meta.get("parent") or {}
    same_place = all(
        saved[k] == json.loads(json.dumps(dict(v))) for k, v in (where or {}).items() if k in saved
    )
    return (
        parent.get("sha256") == saved.get("parent_sha256")
        and fix.get("requirements") == saved.get("requirements")
        and fix.get("config") == saved.get("config")
        and same_place
    )


def finish_work(target: Path, work: Path, checkpoint: str | None = None) -> None:
    """The steps after the result is written: the training log of its ``checkpoint``
    in ``work`` beside it (default: the one ``target`` records), ``work`` removed (also
    what a ``--resume`` of a fix stopped here does)."""
    if checkpoint is None:
        checkpoint = _written_from(target)
    for suffix in (".log.csv", ".log.json"):
        log = work / f"{checkpoint}{suffix}"
        if log.exists():
            shutil.copyfile(log, target.with_name(target.name + suffix))
    shutil.rmtree(work, ignore_errors=True)


def write_hardened(
    target: Path,
    agent: GCAgent | MLPAgent,
    work: Path,
    meta: dict[str, Any],
    checkpoint: str = WORK_CHECKPOINT,
) -> None:
    """The result at ``target``, atomically (then :func:`finish_work`), trained in
    ``work/checkpoint``. The trainer's own networks travel along, so the result can be
    fixed again."""
    trainer = load_trainer_tensors(work / checkpoint)
    save_agent(target, agent, meta, trainer=trainer)


def _written_from(target: Path) -> str:
    """The work checkpoint a fix's result came from: the from-scratch one when the result
    says so, else the fine-tuning's."""
    try:
        stage = (load_tensors(target)[1].get("fix") or {}).get("stage")
    except (OSError, ValueError, CheckpointError):
        stage = None
    return SCRATCH_CHECKPOINT if stage == FROM_SCRATCH else WORK_CHECKPOINT
