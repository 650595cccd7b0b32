"""pytest ``--robustcheck-report`` files, read back: which evaluations failed, per agent.

The report is plain JSON written by the plugin (``{"version": 1, "evaluations": [...]}``);
it is parsed as JSON only, never unpickled. ``robustcheck fix --from-report`` uses this.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from robustcheck.attacks import NoAttack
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
    if p.is_dir():
        raise UsageError(f"--from-report {p} is a directory: give the report's JSON file")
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
        bad = _bad_field(rec)
        if bad:
            raise UsageError(
                f"{p}: evaluation #{i} has a bad {bad}: re-run the tests with "
                "--robustcheck-report for a fresh report"
            )
    return doc


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _bad_field(rec: dict[str, Any]) -> str | None:
    """The first field of a report record whose type is not the plugin's, if any (a hand-
    edited or foreign file would otherwise fail deep inside the fixer)."""
    number = (int, float)
    checks = {
        "agent": isinstance(rec["agent"], str),
        "env_id": isinstance(rec["env_id"], str),
        "attack": isinstance(rec["attack"], str),
        "seeds": isinstance(rec["seeds"], list)
        and bool(rec["seeds"])  # (none: nothing was evaluated)
        and all(_is_int(x) for x in rec["seeds"]),
        "episodes": _is_int(rec["episodes"]) and rec["episodes"] >= 1,
        "min_return": rec["min_return"] is None
        or (isinstance(rec["min_return"], number) and not isinstance(rec["min_return"], bool)),
        "passed": rec["passed"] is None or isinstance(rec["passed"], bool),
        "agent_path": _str_or_none(rec.get("agent_path")),
        "agent_sha256": _str_or_none(rec.get("agent_sha256")),
        "test": _str_or_none(rec.get("test")),
        "env_kwargs": rec.get("env_kwargs") is None or isinstance(rec["env_kwargs"], dict),
        "vecnormalize": rec.get("vecnormalize") is None
        or (
            isinstance(rec["vecnormalize"], dict)
            and isinstance(rec["vecnormalize"].get("path"), str)
        ),
    }
    return next((f"{k} ({rec.get(k)!r})" for k, ok in checks.items() if not ok), None)


def _str_or_none(x: object) -> bool:
    return x is None or isinstance(x, str)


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
    """Its failing tests the fixer does not harden for, each as ``"test: why"`` (a success
    rate alone, a clean-return threshold, an attack spec this process does not know): they
    are said, and keep the run from reading fixed, while its other requirements are fixed."""


def group_failures(records: list[dict[str, Any]], zoo: Zoo | None = None) -> list[FailureGroup]:
    """Failing records, grouped per (agent, env, env kwargs), in report order. An agent that
    cannot be fixed from the report (its recorded file changed since, or is gone and the
    name is no agent of ``zoo``, or the tests ran an object with no file) is kept with a
    ``problem``, not raised, so a mixed report still fixes the others; a record the fixer
    does not harden for (:func:`_set_aside`) is kept in its group's ``skipped``."""
    from robustcheck.checkpoint import file_sha256

    Key = tuple[str, str, str, str | None]
    groups: dict[Key, FailureGroup] = {}
    aside: dict[Key, tuple[str, list[str]]] = {}  # (agent name, "test: why" lines)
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
        req, why = _set_aside(rec)
        if req is None:
            lines = aside.setdefault(key, (rec["agent"], []))[1]
            if why not in lines:
                lines.append(why)
            continue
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
    for key, (agent, lines) in aside.items():
        if key in groups:  # hardened for its return thresholds; these are said, not dropped
            groups[key] = replace(groups[key], skipped=tuple(lines))
        else:
            groups[key] = FailureGroup(agent, key[1], key[0], [], "; ".join(lines))
    return [_unloadable(g, zoo or Zoo.discover()) for g in groups.values()]


def _set_aside(rec: dict[str, Any]) -> tuple[Requirement | None, str]:
    """A failing record's requirement, or ``None`` and why the fixer does not harden for
    it, as ``"test: why"``: a success rate alone (the fixer hardens return thresholds), a
    clean-return threshold (hardening against attacks cannot raise it), or an attack this
    process does not know (a custom kind registered in the tests' process only)."""
    test = rec.get("test", rec["agent"])
    if rec["min_return"] is None:
        return None, (
            f"{test}: requires a success rate alone (min_success), and the fixer hardens for "
            "a return threshold: add min_return= or max_drop= to it"
        )
    try:
        req = Requirement(
            rec["attack"], float(rec["min_return"]), tuple(rec["seeds"]), int(rec["episodes"])
        )
    except UsageError as e:
        return None, f"{test}: {e}"
    if isinstance(req.attack, NoAttack):
        return None, (
            f"{test}: the agent misses min_return {req.min_return:g} without any attack; "
            "hardening against attacks cannot raise its clean return: retrain it (or lower "
            "the threshold)"
        )
    return req, ""


def fixed_names(groups: list[FailureGroup]) -> list[str]:
    """The hardened agents' file names, one per group, all distinct: the report's agent
    name (``FetchReach-v4/ddpg`` → ``FetchReach-v4__ddpg.hardened.safetensors``), a file
    agent's stem (``models/sac.zip`` → ``sac.hardened.safetensors``); where two groups
    would share one (an agent tested on two envs or env kwargs, two files of one stem),
    each of them gets its env id and a digest of what tells it apart.

    Example:
        >>> a = FailureGroup("FetchReach-v4/ddpg", "FetchReach-v4", "agents/x/ddpg.safetensors", [])
        >>> fixed_names([a, replace(a, agent="FetchPush-v4/ddpg")])
        ['FetchReach-v4__ddpg.hardened.safetensors', 'FetchPush-v4__ddpg.hardened.safetensors']
    """

    def base(g: FailureGroup) -> str:
        name = Path(g.agent).stem if g.agent.endswith((".safetensors", ".zip")) else g.agent
        return re.sub(r"[^\w.+-]", "_", name.replace("/", "__").replace("\\", "__"))

    bases = [base(g) for g in groups]
    shared = Counter(bases)
    names = []
    for g, b in zip(groups, bases, strict=True):
        if shared[b] > 1:
            what = json.dumps([g.ref, g.env_id, g.env_kwargs, g.vecnormalize], sort_keys=True)
            env = re.sub(r"[^\w.+-]", "_", g.env_id)  # ("ns/Id-v0", "my_envs:Id-v0")
            b = f"{b}-{env}-{hashlib.sha256(what.encode()).hexdigest()[:8]}"
        names.append(f"{b}.hardened.safetensors")
    return names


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
