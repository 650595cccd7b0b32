"""The zoo's training compute, from the logs beside its checkpoints (issue 20: "the total
compute in FINDINGS.md").

Each ``<checkpoint>.log.csv`` holds one row per epoch with ``train_s``, the wall time of
that epoch's minibatch updates on the machine that ran it (the 2-core dev VM for every
agent here). Not in it: the per-epoch clean evaluations, the evaluation critic's TD fit
(GCSL, GoFAR), the fixes' per-epoch attack evaluations and dataset collection, so the
totals are a lower bound on the wall time. A fix's log holds its fine-tuning epochs only
(the plain agent's training is counted with the plain agent).

``train_s`` is wall time, so an epoch during which the job was paused (SIGSTOP by
``.runs/pausable.sh`` while another heavy job ran) logs the pause too. Every epoch of an
agent runs the same number of updates, so the last column counts an epoch slower than
``PAUSED`` × the agent's median epoch at that median: the updates' own time. (A
from-scratch ``+sareg`` run's epochs cost more once its ε is on, so the median is taken
separately over the epochs with and without the regulariser, ``sareg_eps > 0``.)

    python agents/compute.py            # a table by task and kind, and the total
"""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

ROOT = Path(__file__).parent
PAUSED = 1.5
"""An epoch this many times slower than its agent's median one was paused, not working."""


def kind(name: str) -> str:
    """``plain``, ``simsr``, ``defended`` or ``trained seed`` from a zoo name."""
    algo = name.split("/", 1)[1]
    if "+" in algo:
        return "defended"
    if "-seed" in algo:
        return "trained seed"
    return "simsr" if algo.endswith("-simsr") else "plain"


def log_hours(checkpoint: Path) -> tuple[int, float, float] | None:
    """``(epochs, hours as logged, hours with paused epochs at the median)`` from a
    checkpoint's log, or ``None`` without one."""
    log = checkpoint.with_name(checkpoint.name + ".log.csv")
    if not log.exists():
        return None
    with log.open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("train_s")]
    secs = [float(r["train_s"]) for r in rows]
    regime = [float(r.get("sareg_eps") or 0) > 0 for r in rows]  # the regulariser on
    med = {k: statistics.median([s for s, on in zip(secs, regime) if on == k])
           for k in set(regime)}  # fmt: skip
    working = [med[on] if s > PAUSED * med[on] else s for s, on in zip(secs, regime)]
    return len(secs), sum(secs) / 3600, sum(working) / 3600


def main() -> None:
    entries = json.loads((ROOT / "manifest.json").read_text())["agents"]
    table: dict[tuple[str, str], list[float]] = {}
    missing = []
    for name, entry in sorted(entries.items()):
        got = log_hours(ROOT / entry["file"])
        if got is None:
            missing.append(name)
            continue
        cell = table.setdefault((entry["env_id"], kind(name)), [0, 0, 0.0, 0.0])
        for i, v in enumerate((1, *got)):
            cell[i] += v
    print("| task | kind | agents | epochs | hours as logged | hours, paused epochs at median |")
    print("|---|---|---|---|---|---|")
    for (env_id, k), (n, epochs, hours, working) in sorted(table.items()):
        print(f"| {env_id} | {k} | {n:.0f} | {epochs:.0f} | {hours:.2f} | {working:.2f} |")
    logged, total = (sum(c[i] for c in table.values()) for i in (2, 3))
    n_agents = sum(c[0] for c in table.values())
    print(
        f"\ntotal: {total:.1f} h of updates over {n_agents:.0f} agents "
        f"({logged:.1f} h as logged, pauses included)"
    )
    if missing:
        print(f"no log (not counted): {', '.join(missing)}")


if __name__ == "__main__":
    main()
