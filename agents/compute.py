"""The zoo's training compute, from the logs beside its checkpoints (issue 20: "the total
compute in FINDINGS.md").

Each ``<checkpoint>.log.csv`` holds one row per epoch with ``train_s``, the wall time of
that epoch's minibatch updates on the machine that ran it (the 2-core dev VM for every
agent here). Not in it: the per-epoch clean evaluations, the evaluation critic's TD fit
(GCSL, GoFAR), the fixes' per-epoch attack evaluations and dataset collection, so the
totals are a lower bound on the wall time. A fix's log holds its fine-tuning epochs only
(the plain agent's training is counted with the plain agent).

    python agents/compute.py            # a table by task and kind, and the total
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

ROOT = Path(__file__).parent


def kind(name: str) -> str:
    """``plain``, ``simsr``, ``defended`` or ``trained seed`` from a zoo name."""
    algo = name.split("/", 1)[1]
    if "+" in algo:
        return "defended"
    if "-seed" in algo:
        return "trained seed"
    return "simsr" if algo.endswith("-simsr") else "plain"


def log_hours(checkpoint: Path) -> tuple[int, float] | None:
    """``(epochs, hours of updates)`` from a checkpoint's log, or ``None`` without one."""
    log = checkpoint.with_name(checkpoint.name + ".log.csv")
    if not log.exists():
        return None
    with log.open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("train_s")]
    return len(rows), sum(float(r["train_s"]) for r in rows) / 3600


def main() -> None:
    entries = json.loads((ROOT / "manifest.json").read_text())["agents"]
    table: dict[tuple[str, str], list[float]] = {}
    missing = []
    for name, entry in sorted(entries.items()):
        got = log_hours(ROOT / entry["file"])
        if got is None:
            missing.append(name)
            continue
        cell = table.setdefault((entry["env_id"], kind(name)), [0, 0, 0.0])
        cell[0] += 1
        cell[1] += got[0]
        cell[2] += got[1]
    print("| task | kind | agents | epochs | hours of updates |")
    print("|---|---|---|---|---|")
    for (env_id, k), (n, epochs, hours) in sorted(table.items()):
        print(f"| {env_id} | {k} | {n:.0f} | {epochs:.0f} | {hours:.2f} |")
    total = sum(c[2] for c in table.values())
    n_agents = sum(c[0] for c in table.values())
    print(f"\ntotal: {total:.1f} h of updates over {n_agents:.0f} agents")
    if missing:
        print(f"no log (not counted): {', '.join(missing)}")


if __name__ == "__main__":
    main()
