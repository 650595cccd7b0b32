"""pytest ``--robustcheck-report`` files, read back: which evaluations failed, per agent.

The report is plain JSON written by the plugin (``{"version": 1, "evaluations": [...]}``);
it is parsed as JSON only, never unpickled. ``robustcheck fix --from-report`` uses this.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from robustcheck.errors import UsageError
from robustcheck.fix import Requirement
from robustcheck.zoo import Zoo

Report = str | Path | dict[str, Any]
"""A report file, or its document as :func:`load_report` read it (read once, used twice)."""


def read_report(report: Report, include_xfail: bool = False) -> list[dict[str, Any]]:
    """The failing evaluations of a ``--robustcheck-report`` JSON file (plain JSON; never
    unpickled), validated. Failures inside xfail tests are known and left out unless
    ``include_xfail``."""
    doc = report if isinstance(report, dict) else load_report(report)
    return [
        rec
        for rec in doc["evaluations"]
        if rec.get("kind") != "certified"  # a bound on the action change, not a return
        and rec["passed"] is False
        and (include_xfail or not rec.get("expected_failure"))
    ]


def unfixable_failures(report: Report, include_xfail: bool = False) -> list[str]:
    """One line per failed test of the report that has no failing return or success
    requirement for the fixer: a test that failed before (or without) an evaluation
    (a bad agent name, env id or spec; an error in the test; a module that does not
    import), or on a certified bound. The report's ``failed_tests`` name them; reports
    written before it held them give only the certified ones."""
    doc = report if isinstance(report, dict) else load_report(report)
    fixable = {r["test"] for r in read_report(doc, include_xfail) if "test" in r}
    lines = []
    for rec in doc["evaluations"]:
        certified = rec.get("kind") == "certified" and rec["passed"] is False
        if certified and rec.get("test") and (include_xfail or not rec.get("expected_failure")):
            lines.append(f"{rec['test']}: a certified bound (the fixer hardens returns)")
            fixable.add(rec["test"])
    for failed in doc.get("failed_tests") or []:
        if isinstance(failed, dict) and failed.get("test") and failed["test"] not in fixable:
            lines.append(f"{failed['test']}: {failed.get('why', 'failed')}")
    return lines


def load_report(path: str | Path) -> dict[str, Any]:
    """A report's document, validated (plain JSON; never unpickled)."""
    p = Path(path)
    if not p.exists():
        raise UsageError(f"--from-report {p} does not exist: run pytest --robustcheck-report {p}")
    try:
        doc = json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UsageError(f"{p} is not a robustcheck report (invalid JSON: {e})") from None
    if (
        not isinstance(doc, dict)
        or doc.get("version") != 1
        or not isinstance(doc.get("evaluations"), list)
    ):
        raise UsageError(
            f"{p} is not a robustcheck report (expected {{'version': 1, 'evaluations': [...]}}"
            ", written by pytest --robustcheck-report)"
        )
    need = ("agent", "env_id", "attack", "seeds", "episodes", "min_return", "passed")
    for i, rec in enumerate(doc["evaluations"]):
        if not isinstance(rec, dict) or any(k not in rec for k in need):
            raise UsageError(f"{p}: evaluation #{i} lacks one of {', '.join(need)}")
    return doc


@dataclass(frozen=True)
class FailureGroup:
    """One agent's failing requirements in a report, and how to load it."""

    agent: str
    """The agent's name in the report."""
    env_id: str
    """The env its tests ran on."""
    ref: str
    """What loads it: its recorded file when that still exists, else its name."""
    reqs: list[Requirement]
    """Its failing requirements (duplicates merged)."""
    problem: str | None = None
    """Why it cannot be fixed from this report (its file changed since), if so."""
    env_kwargs: dict[str, Any] | None = None
    """The make kwargs its tests ran the env with (``None``: the registered ones, or a
    report written before they were recorded)."""
    gone: str | None = None
    """The file the report recorded for it when that no longer exists (the name is tried
    instead: a zoo name still loads on another machine)."""
    vecnormalize: str | None = None
    """The VecNormalize file its SB3 zip was tested with (``None``: none)."""
    skipped: tuple[str, ...] = ()
    """Its tests whose failing requirement is a success rate alone (``min_success``): the
    fixer hardens the return thresholds, and says it leaves these."""


def group_failures(records: list[dict[str, Any]], zoo: Zoo | None = None) -> list[FailureGroup]:
    """Failing records, grouped per (agent, env, env kwargs), in report order. An agent that
    cannot be fixed from the report (its recorded file changed since, or is gone and the
    name is no agent of ``zoo``, or the tests ran an object with no file) is kept with a
    ``problem``, not raised, so a mixed report still fixes the others."""
    from robustcheck.checkpoint import file_sha256

    groups: dict[tuple[str, str, str, str | None], FailureGroup] = {}
    success_only: dict[tuple[str, str, str, str | None], list[str]] = {}
    success_agent: dict[tuple[str, str, str, str | None], str] = {}
    for rec in records:
        ref, problem = rec["agent"], None
        path = rec.get("agent_path")
        gone = path if path and not Path(path).exists() else None
        if path and Path(path).exists():
            ref = path
            sha = rec.get("agent_sha256")
            if sha and file_sha256(path) != sha:
                problem = (
                    f"{path} has changed since the report was written (sha256 differs): "
                    "re-run the tests to get a fresh report"
                )
        vn = rec.get("vecnormalize") or {}
        kwargs = rec.get("env_kwargs") or None
        key = (ref, rec["env_id"], json.dumps(kwargs, sort_keys=True), vn.get("path"))
        if rec["min_return"] is None:  # a success-rate requirement alone (min_success): the
            # fixer hardens for returns (the agent's return failures, if any), and says so
            test = rec.get("test", rec["agent"])
            if test not in success_only.setdefault(key, []):
                success_only[key].append(test)
            success_agent.setdefault(key, rec["agent"])
            continue
        req = Requirement(
            rec["attack"], float(rec["min_return"]), tuple(rec["seeds"]), int(rec["episodes"])
        )
        if vn and not problem:  # part of the agent: the zip alone is another agent
            problem = _vecnormalize_problem(vn)
        group = groups.setdefault(
            key,
            FailureGroup(
                rec["agent"], rec["env_id"], ref, [], problem, kwargs, gone, vn.get("path")
            ),
        )
        if req not in group.reqs:
            group.reqs.append(req)
    for key, tests in success_only.items():
        why = (
            f"{', '.join(tests)} require(s) a success rate only (min_success): the fixer "
            "hardens for a return threshold; add min_return= or max_drop= to it"
        )
        if key in groups:  # hardened for its return thresholds; these are said, not dropped
            groups[key] = replace(groups[key], skipped=tuple(tests))
        else:
            groups[key] = FailureGroup(success_agent[key], key[1], key[0], [], why)
    return [_unloadable(g, zoo or Zoo.discover()) for g in groups.values()]


def _unloadable(g: FailureGroup, zoo: Zoo) -> FailureGroup:
    """The group, with its problem said when its agent cannot be loaded: the recorded file
    is gone and the name is no zoo agent, or the tests ran an object with no file."""
    if g.problem or g.ref in zoo or Path(g.ref).exists():
        return g
    if g.gone:
        why = (f"{g.gone}, the file the report recorded for {g.agent}, no longer exists, and "
               "that name is no zoo agent: re-run the tests for a fresh report")  # fmt: skip
    else:
        why = (f"{g.agent} was an agent object in memory (the report records no file): save "
               "it with rc.agents.save and test the checkpoint")  # fmt: skip
    return replace(g, problem=why)


def _vecnormalize_problem(vn: dict[str, Any]) -> str | None:
    """Why the VecNormalize file a record names cannot be used (gone, or changed)."""
    from robustcheck.checkpoint import file_sha256

    path = str(vn.get("path"))
    if not Path(path).is_file():
        return (
            f"{path}, the VecNormalize file the agent was tested with, no longer exists: "
            "re-run the tests for a fresh report"
        )
    if vn.get("sha256") and file_sha256(path) != vn["sha256"]:
        return (
            f"{path} (VecNormalize) has changed since the report was written (sha256 "
            "differs): re-run the tests to get a fresh report"
        )
    return None


def fixed_name(agent_ref: str) -> str:
    """File name of a hardened agent: ``FetchReach-v4/ddpg`` →
    ``FetchReach-v4__ddpg.hardened.safetensors``, ``models/sac.zip`` →
    ``sac.hardened.safetensors``."""
    is_file = agent_ref.endswith((".safetensors", ".zip"))
    stem = Path(agent_ref).stem if is_file else agent_ref
    return stem.replace("/", "__").replace("\\", "__") + ".hardened.safetensors"
