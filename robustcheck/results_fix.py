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
import re
import statistics
from pathlib import Path
from typing import Any

from robustcheck.agent import is_transferred
from robustcheck.fix.outcome import FROM_SCRATCH

COLUMNS = ("scaa", "sareg", "auto", "scratch")
"""The table's defence columns, in order (``auto``: the attack-matched choice;
``scratch``: auto's defence trained from scratch with the agent's recorded recipe,
``fix --defense auto --from-scratch-only``, where auto's fine-tuning did not fix the agent)."""
PATTERN = "fix18-*.json"
TRANSFER = "transfer-sa.json"
"""``agents/transfer_sa.py``'s measurements: each fixed agent's SA attacks through its
input's critic, for the outcomes of fixes that checked its own critic only."""
SEED_NAME = re.compile(r"^(?P<base>.+)-seed(?P<seed>\d+)$")
"""A zoo name of an extra trained seed: ``<base>-seed<k>`` (``robustcheck reproduce``'s)."""
RECIPE_SUFFIX = re.compile(r"-e[0-9.]+(-n[0-9.]+)?(-r[0-9.]+)?$")
"""The data-recipe suffix of a seed group's name (``-e0.3``: 30 % expert data;
``-e0.3-n0.2-r0.3``: that expert exploring, ``collect --expert-noise/--expert-random``;
:func:`robustcheck.reproduce.recipe_suffix`)."""


def recipe_tag(entry: dict[str, Any]) -> str:
    """The suffix the seed groups of a manifest entry's data recipe are named with
    (:func:`~robustcheck.reproduce.recipe_suffix` of its collect command's share and
    exploration; see :data:`RECIPE_SUFFIX`).

    Example:
        >>> recipe_tag({"env_id": "FetchPush-v4", "collect_command": "robustcheck collect "
        ...             "--env FetchPush-v4 --expert-fraction 0.3 --expert-noise 0.2 "
        ...             "--expert-random 0.3 --seed 0"})
        '-e0.3-n0.2-r0.3'
    """
    from robustcheck.data.collect import command_recipe
    from robustcheck.reproduce import recipe_suffix

    r = command_recipe(entry.get("collect_command"))
    share, noise, rand = (
        float(r.get(k, 0)) for k in ("expert_fraction", "expert_noise", "expert_random")
    )
    return recipe_suffix(entry["env_id"], share, noise, rand)


def seed_zero(base: str, manifest: dict[str, dict[str, Any]]) -> str | None:
    """The zoo agent that stands for the seed group ``base`` (``FetchPush-v4/gofar-e0.3``:
    the names ``<base>-seed<k>``): the plain agent of the name without the recipe suffix,
    when the group is named for that agent's own data recipe (:func:`recipe_tag`); else
    ``None``, so a group of another recipe tried beside it is not joined to it.

    Example:
        >>> reach = {"FetchReach-v4/ddpg": {"env_id": "FetchReach-v4"}}
        >>> seed_zero("FetchReach-v4/ddpg", reach), seed_zero("FetchReach-v4/ddpg-e0.3", reach)
        ('FetchReach-v4/ddpg', None)
    """
    plain = RECIPE_SUFFIX.sub("", base)
    entry = manifest.get(plain)
    return plain if entry is not None and plain + recipe_tag(entry) == base else None


def checked_transfer(doc: dict[str, Any]) -> bool:
    """Whether a fix outcome checked its SA attacks through the input's critic too (the
    fixer does since ``with_transfer``; earlier outcomes checked the agent's own only)."""
    return any(is_transferred(c.get("critic")) for c in doc["before"] + doc["after"])


def lowest_sa(row: dict[str, Any], critic: str = "input") -> float:
    """The lowest SA return of a :data:`TRANSFER` row through ``critic`` (``"own"``: the
    hardened agent's; ``"input"``: the agent it was hardened from)."""
    return min(v["mean"] for k, v in row.items() if k.startswith(f"{critic} "))


def read_transfer(results_dir: Path) -> dict[str, dict[str, Any]]:
    """``{outcome file name: row}`` of :data:`TRANSFER` (empty when it is not there)."""
    path = results_dir / TRANSFER
    if not path.is_file():
        return {}
    return {r["outcome"]: r for r in json.loads(path.read_text())["rows"]}


def transfer_by_agent(results_dir: Path, manifest: dict[str, dict[str, Any]]) -> dict[str, float]:
    """``{zoo name: the lower SA return through its input's critic}`` of the defended zoo
    agents :data:`TRANSFER` measured as the zoo holds them now (their sha256; for its
    ``zoo`` rows, the input's too), for the defended table's column."""
    path = results_dir / TRANSFER
    if not path.is_file():
        return {}
    doc = json.loads(path.read_text())
    by_file = {e["file"]: n for n, e in manifest.items()}

    def current(name: str | None, row: dict[str, Any]) -> bool:  # (the agent measured)
        return name in manifest and manifest[name].get("sha256") == row.get("agent_sha256")

    out = {}
    for r in doc.get("zoo", []):
        entry = manifest.get(r["input"]) or {}
        if current(r["agent"], r) and entry.get("sha256") == r.get("input_sha256"):
            out[r["agent"]] = lowest_sa(r)
    for r in doc.get("rows", []):
        name = by_file.get(str(r["agent"]).removeprefix("agents/"))
        if name is not None and current(name, r):
            out[name] = lowest_sa(r)
    return out


def transfer_cell(doc: dict[str, Any], row: dict[str, Any] | None) -> str:
    """What a fixed outcome that checked its own critic only did through its input's
    (``row``: its :data:`TRANSFER` measurement); ``""`` for the others."""
    if doc["status"] != "fixed" or checked_transfer(doc) or row is None:
        return ""
    worst = lowest_sa(row)
    held = "holds" if row["holds_input"] else "**fails**"
    return f"; SA through its input's critic {worst:.2f}: {held}"


def read_fixes(
    results_dir: Path, scans: dict[str, dict] | None = None
) -> dict[tuple[str, str], dict[str, Any]]:
    """``{(agent, defence column): outcome}`` of the fix outcomes in ``results_dir``; the
    column is the file name's last part (what ``--defense`` was given). With ``scans``
    (the zoo's scan documents by name), only the outcomes :func:`measured_on` the agent
    the zoo now holds under that name (:func:`stale_fixes` lists the others)."""
    fixes = {}
    for path in sorted(results_dir.glob(PATTERN)):
        doc = json.loads(path.read_text())
        if not {"agent", "status", "before", "after"} <= doc.keys():
            continue  # not one fix's outcome
        agent = str(doc["agent"])
        if scans is not None and agent in scans and not measured_on(doc, scans[agent]):
            continue
        fixes[(agent, path.stem.rsplit("-", 1)[1])] = {**doc, "file": path.name}
    return fixes


def measured_on(outcome: dict[str, Any], scan: dict[str, Any]) -> bool:
    """Whether a fix outcome measured the agent a scan document is of: the input's sha256
    the outcome records against the scan's; for outcomes written before fixes recorded it,
    their clean check against the scan's clean return on the same seeds and episodes
    (seeded evaluation: equal to the last bit for the same agent, tested)."""
    sha = outcome.get("agent_sha256")
    if sha is not None:
        return bool(sha == scan.get("agent_sha256"))
    before = outcome.get("before") or []
    return bool(before) and before[0]["mean"] == scan["clean"]["mean"]


def stale_fixes(results_dir: Path, scans: dict[str, dict]) -> list[str]:
    """``agent (defence)`` of each outcome measured on an earlier agent of its name."""
    current = read_fixes(results_dir, scans)
    return [f"{a} ({c})" for (a, c) in read_fixes(results_dir) if (a, c) not in current]


def eligible(scans: dict[str, dict], floors: dict[str, float], min_margin: float) -> list[str]:
    """Plain agents (no defence, not an extra trained seed) whose clean return is at least
    twice their task's do-nothing floor and ``min_margin`` above it."""
    out = []
    for name, doc in sorted(scans.items()):
        if "+" in name or SEED_NAME.match(name):
            continue
        clean, floor = doc["clean"]["mean"], floors.get(doc["env_id"], 0.0)
        if clean >= 2 * floor and clean - floor >= min_margin:
            out.append(name)
    return out


def _worst(checks: list[dict[str, Any]]) -> float:
    return min(float(c["mean"]) for c in checks[1:])  # [0] is the clean check


def cell(doc: dict[str, Any] | None) -> str:
    """One fix in a few words: its verdict, the best attack's return before → after, and
    the clean return's change. For ``auto``: the defence it chose; ``from scratch`` when
    the kept agent was trained from scratch (``fix --from-scratch``)."""
    if doc is None:
        return "not run"
    before, after = doc["before"], doc["after"]
    if len(before) < 2:  # nothing was measured (status "cannot fix": its error says why)
        return f"{doc['status']}: {doc.get('error') or 'no checks'}"
    chosen = f" ({doc['defense']})" if doc.get("defense_reason") else ""
    if doc.get("stage") == FROM_SCRATCH:  # fine-tuning did not fix it (--from-scratch)
        chosen += " from scratch"
    verdict = "**fixed**" if doc["status"] == "fixed" else str(doc["status"])
    if not after:  # already robust: nothing was fine-tuned
        return f"{verdict}: {_worst(before):.2f}"
    clean_b, clean_a = before[0]["mean"], after[0]["mean"]
    return (
        f"{verdict}{chosen}: {_worst(before):.2f} → {_worst(after):.2f}; "
        f"clean {clean_b:.2f} → {clean_a:.2f} ({clean_change(clean_b, clean_a)})"
    )


NEAR_ZERO = 1.0
"""A clean return below this (discounted) has no relative change worth printing."""


def clean_change(before: float, after: float) -> str:
    """The clean return's relative change, ``+0.2%``; ``plain ≈ 0`` where the plain
    agent's is under :data:`NEAR_ZERO` (a relative change of a return near 0 says nothing)."""
    return f"{(after - before) / before:+.1%}" if before >= NEAR_ZERO else "plain ≈ 0"


def defence_table(
    scans: dict[str, dict], floors: dict[str, float], results_dir: Path, min_margin: float
) -> list[str]:
    """Markdown lines: one row per :func:`eligible` agent (and any other agent a fix was
    run on), one column per defence of :data:`COLUMNS`. Outcomes measured on an earlier
    agent of a name are left out, and named."""
    # (the seeds' outcomes have their own table: neither rows nor counts here)
    fixes = {k: d for k, d in read_fixes(results_dir, scans).items() if not SEED_NAME.match(k[0])}
    stale = [s for s in stale_fixes(results_dir, scans) if not SEED_NAME.match(s.split(" ")[0])]
    names = sorted(set(eligible(scans, floors, min_margin)) | {a for a, _ in fixes})
    thresholds = {a: d["before"][1]["min_return"] for (a, _), d in fixes.items()
                  if len(d["before"]) > 1}  # fmt: skip
    done = [d for d in fixes.values() if d["status"] == "fixed"]
    transfer = read_transfer(results_dir)
    cells = {k: cell(d) + transfer_cell(d, transfer.get(d["file"])) for k, d in fixes.items()}
    masked = [k for k, c in cells.items() if c.endswith(": **fails**")]
    out = [
        "Requirement of every fix: each attack of the paper at ε = 0.1 on the state "
        "(`worst(eps=0.1)`: Uniform, SA-FGSM/PGD, SCR-FGSM/PGD with every negative tuple) "
        "keeps the return at ≥ 0.7 × the plain agent's clean return on seeds 0–4 × 10 "
        "episodes, the clean return within 5 %; epochs chosen on held-out seeds 100–104 "
        "(`agents/make_defended_sareg.sh`, outcomes in `results/fix18-*.json`). Each cell: "
        "verdict, the best attack's return plain → defended, the clean return; `auto` names "
        "the defence it chose; `scratch`: that defence trained from scratch with the agent's "
        "recorded recipe and judged the same way (the same command with `--defense auto "
        "--from-scratch-only`), run where the `auto` fine-tuning did not fix the agent "
        "(`make_defended_sareg.sh scratch`; on Reach GoFAR(SimSR) also where `sareg` did not). "
        "Agents: every "
        "plain agent with a clean return ≥ 2 × its task's do-nothing floor. The fixer checks "
        "every SA attack through the hardened agent's own critic and through its input's, "
        "frozen; fixes run before it did were re-measured through the input's critic "
        "(`python agents/transfer_sa.py`, `results/transfer-sa.json`) and say so in their "
        "cell.",
        "",
        f"Fixes run: {len(fixes)}; fixed: {len(done)}"
        + (
            f", of which {len(masked)} fail SA through their input's critic ("
            f"{', '.join(f'{a} {c}' for a, c in sorted(masked))})"
            if masked
            else ""
        )
        + ".",
        "",
        "| agent (threshold) | " + " | ".join(COLUMNS) + " |",
        "|---" * (len(COLUMNS) + 1) + "|",
    ]
    for name in names:
        thr = f" ({thresholds[name]:.2f})" if name in thresholds else ""
        row = [cells.get((name, c), "not run") for c in COLUMNS]
        out.append(f"| {name}{thr} | " + " | ".join(row) + " |")
    if stale:
        out += ["", "Not shown: outcomes measured on an earlier agent of the same name (the "
                f"zoo's has been retrained since; re-run them): {', '.join(stale)}."]  # fmt: skip
    return out


def _mean_std(values: list[float]) -> str:
    return f"{statistics.fmean(values):.2f} ± {statistics.pstdev(values):.2f}"


def seeds_cell(docs: list[dict[str, Any]]) -> str:
    """Several training seeds' fixes with one defence: how many it fixed (and how many
    were already robust, apart), the best attack's return before → after and the clean
    change, mean ± std over the seeds."""
    tuned = [d for d in docs if d["after"] and len(d["before"]) >= 2]
    fixed = sum(d["status"] == "fixed" for d in docs)
    robust = sum(d["status"] == "already robust" for d in docs)
    text = f"{fixed}/{len(docs)} fixed" + (f", {robust} already robust" if robust else "")
    if tuned:
        before = [_worst(d["before"]) for d in tuned]
        after = [_worst(d["after"]) for d in tuned]
        base = [(d["before"][0]["mean"], d["after"][0]["mean"]) for d in tuned]
        rel = [(a - b) / b for b, a in base if b >= NEAR_ZERO]  # (as clean_change)
        clean = f"{statistics.fmean(rel):+.1%}" if rel else "plain ≈ 0"
        text += f": {_mean_std(before)} → {_mean_std(after)}; clean {clean}"
    return text


def defence_seeds_table(
    results_dir: Path,
    scans: dict[str, dict] | None = None,
    manifest: dict[str, dict[str, Any]] | None = None,
) -> list[str]:
    """Markdown lines: the fixes of an agent's training seeds (``<agent>-seed<k>``)
    aggregated per defence, with the zoo agent of ``manifest`` standing for the group
    (:func:`seed_zero`) as its seed 0 unless the group has its own ``-seed0``; empty when
    none were run. With ``scans``, only outcomes measured on the agents the zoo holds now."""
    fixes = read_fixes(results_dir, scans)
    groups: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for (agent, column), doc in fixes.items():
        m = SEED_NAME.match(agent)
        if m:
            groups.setdefault(m["base"], {}).setdefault(column, []).append(doc)
    if not groups:
        return []
    for base, columns in groups.items():  # seed 0: the zoo's agent of that recipe
        plain = seed_zero(base, manifest or {})
        for column, docs in columns.items():
            own_seed0 = (f"{base}-seed0", column) in fixes
            if plain and (plain, column) in fixes and not own_seed0:
                docs.insert(0, fixes[(plain, column)])
    out = [
        "Over training seeds (issue 18, item 4; `agents/make_multiseed_fix.sh`): the same "
        "fix applied to the agent (seed 0) and to `<agent>-seed<k>`, each with the "
        "threshold 0.7 × its own clean return. Each cell: how many were fixed, then the best "
        "attack's return plain → defended and the clean change, mean ± std over the seeds.",
        "",
        "| agent (seeds) | " + " | ".join(COLUMNS) + " |",
        "|---" * (len(COLUMNS) + 1) + "|",
    ]
    for base, columns in sorted(groups.items()):
        n = max(len(d) for d in columns.values())
        row = [seeds_cell(columns[c]) if c in columns else "not run" for c in COLUMNS]
        out.append(f"| {base} ({n}) | " + " | ".join(row) + " |")
    return out
