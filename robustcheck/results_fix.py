"""The results page's Table 3 by defence: what each defence's ``robustcheck fix`` did to
every plain agent clear of the do-nothing floor, under one requirement (issue 18).

The fixes are ``agents/make_defended_sareg.sh``'s: every attack of the paper at ε = 0.1 on
the state (``worst(eps=0.1)``) must keep the return at 0.7 × the plain agent's clean
return on seeds 0–4, the clean return within 5 %, epochs chosen on held-out seeds. Each
writes its outcome (``robustcheck fix --json``) to ``results/fix18-<env>-<algo>-<defence>.json``;
this module only reads those files.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

COLUMNS = ("scaa", "sareg", "auto")
"""The table's defence columns, in order (``auto``: the attack-matched choice)."""
PATTERN = "fix18-*.json"


def read_fixes(results_dir: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """``{(agent, defence column): outcome}`` of the fix outcomes in ``results_dir``; the
    column is the file name's last part (what ``--defense`` was given)."""
    fixes = {}
    for path in sorted(results_dir.glob(PATTERN)):
        doc = json.loads(path.read_text())
        if not {"agent", "status", "before", "after"} <= doc.keys():
            continue  # not one fix's outcome
        fixes[(str(doc["agent"]), path.stem.rsplit("-", 1)[1])] = doc
    return fixes


def eligible(scans: dict[str, dict], floors: dict[str, float], min_margin: float) -> list[str]:
    """Plain agents (no defence, not an extra trained seed) whose clean return is at least
    twice their task's do-nothing floor and ``min_margin`` above it."""
    out = []
    for name, doc in sorted(scans.items()):
        if "+" in name:
            continue
        clean, floor = doc["clean"]["mean"], floors.get(doc["env_id"], 0.0)
        if clean >= 2 * floor and clean - floor >= min_margin:
            out.append(name)
    return out


def _worst(checks: list[dict[str, Any]]) -> float:
    return min(float(c["mean"]) for c in checks[1:])  # [0] is the clean check


def cell(doc: dict[str, Any] | None) -> str:
    """One fix in a few words: its verdict, the best attack's return before → after, and
    the clean return's change. For ``auto``: the defence it chose."""
    if doc is None:
        return "not run"
    before, after = doc["before"], doc["after"]
    chosen = f" ({doc['defense']})" if doc.get("defense_reason") else ""
    verdict = "**fixed**" if doc["status"] == "fixed" else str(doc["status"])
    if not after:  # already robust: nothing was fine-tuned
        return f"{verdict}: {_worst(before):.2f}"
    clean_b, clean_a = before[0]["mean"], after[0]["mean"]
    return (
        f"{verdict}{chosen}: {_worst(before):.2f} → {_worst(after):.2f}; "
        f"clean {clean_b:.2f} → {clean_a:.2f} ({(clean_a - clean_b) / clean_b:+.1%})"
    )


def defence_table(
    scans: dict[str, dict], floors: dict[str, float], results_dir: Path, min_margin: float
) -> list[str]:
    """Markdown lines: one row per :func:`eligible` agent (and any other agent a fix was
    run on), one column per defence of :data:`COLUMNS`."""
    fixes = read_fixes(results_dir)
    names = sorted(set(eligible(scans, floors, min_margin)) | {a for a, _ in fixes})
    thresholds = {a: d["before"][1]["min_return"] for (a, _), d in fixes.items()}
    done = [d for d in fixes.values() if d["status"] == "fixed"]
    out = [
        "Requirement of every fix: each attack of the paper at ε = 0.1 on the state "
        "(`worst(eps=0.1)`: Uniform, SA-FGSM/PGD, SCR-FGSM/PGD with every negative tuple) "
        "keeps the return at ≥ 0.7 × the plain agent's clean return on seeds 0–4 × 10 "
        "episodes, the clean return within 5 %; epochs chosen on held-out seeds 100–104 "
        "(`agents/make_defended_sareg.sh`, outcomes in `results/fix18-*.json`). Each cell: "
        "verdict, the best attack's return plain → defended, the clean return; `auto` names "
        "the defence it chose. Agents: every plain agent with a clean return ≥ 2 × its "
        "task's do-nothing floor.",
        "",
        f"Run: {len(fixes)} fixes, {len(done)} fixed.",
        "",
        "| agent (threshold) | " + " | ".join(COLUMNS) + " |",
        "|---" * (len(COLUMNS) + 1) + "|",
    ]
    for name in names:
        thr = f" ({thresholds[name]:.2f})" if name in thresholds else ""
        row = [cell(fixes.get((name, c))) for c in COLUMNS]
        out.append(f"| {name}{thr} | " + " | ".join(row) + " |")
    return out
