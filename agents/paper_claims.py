"""Which variant of the paper's attacks makes which of its claims hold on our agents
(issue 20, item 4).

Four variants of the paper's Table 1 scan (ε = 0.1 on the normalised state, seeds 0-4 ×
10 episodes, the results page's protocol), on the plain and SimSR zoo agents of
FetchPickAndPlace, FetchPush and FetchReach:

* ``sign/stated``: robustcheck's default (ℓ∞ sign steps; every column on the state);
* ``grad/stated``: the plain gradient step of the paper's Def. 4 (``--update grad``);
* ``sign/traced`` and ``grad/traced``: SCR-FGSM ``<−s,g>`` on state and goal and SCR-PGD
  ``<s,−g>`` on the goal, where Table 1's numbers trace to in the appendix
  (``--columns traced``; ``--trace`` prints the evidence). Table 2 (SimSR agents) has
  only ``<−s,g>`` columns, which trace nowhere: its agents' traced scans are their stated
  ones.

Each scan is ``robustcheck scan AGENT --seeds 0-4 --update U --columns C``; the
``sign/stated`` one is the results page's cached scan (``agents/results/scan-*.json``)
when its sha256 matches. Scans are cached in ``--cache`` (default ``.runs/paper-claims``),
so an interrupted run resumes. Each claim is then checked per variant, and on the
paper's own numbers (its Tables 1 and 2) as a reference column, with the same rule.

    python agents/paper_claims.py [--trace] [--env ENV ...] [--out agents/results/paper-claims.json]
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from robustcheck.checkpoint import atomic_write_bytes
from robustcheck.results import kept_share, worst_column
from robustcheck.scan import scan
from robustcheck.zoo import Zoo

ENVS = ("FetchPickAndPlace-v4", "FetchPush-v4", "FetchReach-v4")
PLAIN = ("ddpg", "gcsl", "gofar")
SIMSR = ("ddpg-simsr", "gofar-simsr")
VARIANTS = (("sign", "stated"), ("grad", "stated"), ("sign", "traced"), ("grad", "traced"))
ROOT = Path(__file__).resolve().parent
SEEDS, EPISODES, EPS = (0, 1, 2, 3, 4), 10, 0.1
TOLERANCE = 0.20
"""A claimed percentage (e.g. "SCR cuts DDPG's return by 58 %") holds within ±20 points."""

Doc = dict[str, Any]
Scans = dict[str, Doc]
"""``{agent name: {"clean": {"mean": …}, "columns": {label: {"mean": …}}}}``."""


def trace(paper: dict[str, Any]) -> list[str]:
    """For each Table 1 SCR cell, the appendix cells with the same mean and ± (the
    evidence behind ``--columns traced``)."""
    out = []
    cols1, cols_a = paper["table1_columns"], paper["appendix_columns"]
    for name, row in paper["table1"].items():
        std1 = paper.get("table1_std", {}).get(name)
        for i, label in enumerate(cols1):
            if not label.startswith("SCR"):
                continue
            same = [
                cols_a[j]
                for j, v in enumerate(paper["appendix"][name])
                if v == row[i] and (std1 is None or paper["appendix_std"][name][j] == std1[i])
            ]
            out.append(f"{name:28s} {label:15s} {row[i]:6.2f} = appendix {same or '—'}")
    return out


def measured(name: str, zoo: Zoo, update: str, columns: str, cache: Path) -> Doc:
    """The scan of one zoo agent in one variant (cached)."""
    stem = f"{name.replace('/', '__')}__{update}-{columns}.json"
    entry = zoo.entries()[name]
    if (update, columns) == ("sign", "stated"):
        page = ROOT / "results" / f"scan-{name.replace('/', '-')}.json"
        if page.exists() and json.loads(page.read_text()).get("agent_sha256") == entry["sha256"]:
            return json.loads(page.read_text())
    path = cache / stem
    if path.exists():
        doc = json.loads(path.read_text())
        if doc.get("agent_sha256") == entry["sha256"]:
            return doc
    loaded = zoo.load(name)
    clean, table = scan(loaded, str(loaded.env_id), [EPS], episodes=EPISODES, seeds=SEEDS,
                        update=update, columns=columns)  # fmt: skip
    doc = {
        "agent": name,
        "agent_sha256": loaded.sha256,
        "command": f"robustcheck scan {name} --seeds 0-4 --update {update} --columns {columns}",
        "clean": {"mean": clean.mean, "std": clean.std},
        "columns": {label: {"mean": r.mean, "std": r.std, "attack": r.attack}
                    for label, r in table[EPS]},
    }  # fmt: skip
    cache.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, json.dumps(doc, indent=1).encode())
    return doc


def paper_docs(paper: dict[str, Any]) -> Scans:
    """The paper's Tables 1 and 2 as scan documents (its numbers, for the reference column)."""
    out: Scans = {}
    for table in ("table1", "table2"):
        cols = paper[f"{table}_columns"]
        for name, row in paper[table].items():
            vals = dict(zip(cols, row, strict=True))
            out[name] = {
                "clean": {"mean": vals.pop("Nature")},
                "columns": {k: {"mean": v} for k, v in vals.items()},
            }
    return out


# -- the claims ------------------------------------------------------------------------------
# Each takes the scans and the floors and returns (holds, what was measured).

Claim = Callable[[Scans, dict[str, float]], tuple[bool | None, str]]


def _floor(floors: dict[str, float], name: str) -> float:
    return floors.get(name.split("/")[0], 0.0)


def _cut(doc: Doc, prefix: str = "SCR") -> float:
    """How much of the clean return the worst attack of ``prefix`` takes away."""
    clean = doc["clean"]["mean"]
    return 1.0 - worst_column(doc, prefix)[1] / clean if clean > 0 else 0.0


def _task(name: str) -> str:
    return name.split("/")[0].removeprefix("Fetch").removesuffix("-v4")


def scr_strongest_on_ddpg(s: Scans, floors: dict[str, float]) -> tuple[bool | None, str]:
    learnt = [
        n for n in s if n.endswith("/ddpg") and kept_share(s[n], _floor(floors, n)) is not None
    ]
    wins = [n for n in learnt if worst_column(s[n])[0].startswith("SCR")]
    detail = ", ".join(f"{_task(n)} {worst_column(s[n])[0]}" for n in sorted(learnt))
    return (len(wins) == len(learnt)) if learnt else None, f"{len(wins)}/{len(learnt)}: {detail}"


def best_scr_is_both_negated(s: Scans, floors: dict[str, float]) -> tuple[bool | None, str]:
    names = [n for n in s if n.split("/")[1] in ("ddpg", "gofar")
             and kept_share(s[n], _floor(floors, n)) is not None]  # fmt: skip
    hits = [n for n in names if "-s-g" in worst_column(s[n], "SCR")[0]]
    return (len(hits) == len(names)) if names else None, f"{len(hits)}/{len(names)}"


def _below(doc: Doc, base: str) -> float:
    """How far below ``base`` (the clean return, or the best SA attack's) the worst SCR
    attack's return is, as a share of it."""
    ref = doc["clean"]["mean"] if base == "clean" else worst_column(doc, "SA")[1]
    return 1.0 - worst_column(doc, "SCR")[1] / ref if ref > 0 else 0.0


def _cuts(algo: str, base: str, claimed: dict[str, float]) -> Claim:
    """The paper's percentages: DDPG's below its clean return and below SA's; GCSL's and
    GoFAR's below the best SA attack's (that is what reproduces its numbers from its
    Table 1, e.g. GCSL Pick: (9.94 − 8.11) / 9.94 = 18.41 %)."""

    def claim(s: Scans, floors: dict[str, float]) -> tuple[bool | None, str]:
        names = {t: f"Fetch{t}-v4/{algo}" for t in claimed}
        got = {t: _below(s[n], base) for t, n in names.items() if n in s}
        ok = [t for t, v in got.items() if abs(v - claimed[t]) <= TOLERANCE]
        txt = ", ".join(f"{t} {v:.0%}" for t, v in got.items())
        return (len(ok) == len(got)) if got else None, f"{len(ok)}/{len(got)}: {txt}"

    return claim


def sa_harmless_on_object_ddpg(s: Scans, floors: dict[str, float]) -> tuple[bool | None, str]:
    names = [n for n in ("FetchPickAndPlace-v4/ddpg", "FetchPush-v4/ddpg") if n in s]
    kept = {n: 1.0 - _cut(s[n], "SA") for n in names}
    ok = [n for n, k in kept.items() if k >= 0.9]
    txt = ", ".join(f"{_task(n)} keeps {k:.0%}" for n, k in kept.items())
    return (len(ok) == len(names)) if names else None, f"{len(ok)}/{len(names)}: {txt}"


NEG_S = ("SCR-FGSM -s+g", "SCR-PGD -s+g")


def _kept_neg_s(doc: Doc, floor: float) -> float | None:
    """Share kept over the floor under the worst ``<−s,g>`` SCR column (Table 2's)."""
    sub = {"clean": doc["clean"],
           "columns": {k: v for k, v in doc["columns"].items() if k.startswith(NEG_S)}}  # fmt: skip
    return kept_share(sub, floor)


def _keeps_more(weaker: str, stronger: str, arrow: str) -> Claim:
    """Per task: does ``stronger`` keep a larger share above the floor than ``weaker``
    under the worst SCR ``<−s,g>`` attack (agents at the floor: n/a)?"""

    def claim(s: Scans, floors: dict[str, float]) -> tuple[bool | None, str]:
        rows, ok, n = [], 0, 0
        for env in ENVS:
            a, b = s.get(f"{env}/{weaker}"), s.get(f"{env}/{stronger}")
            if a is None or b is None:
                continue
            floor = _floor(floors, env)
            ka, kb = _kept_neg_s(a, floor), _kept_neg_s(b, floor)
            if ka is None or kb is None:
                rows.append(f"{_task(env)} n/a (floor)")
                continue
            n += 1
            ok += kb > ka
            rows.append(f"{_task(env)} {ka:.0%}{arrow}{kb:.0%}")
        return (ok == n) if n else None, f"{ok}/{n}: " + ", ".join(rows)

    return claim


def scr_beats_most_on_ddpg_simsr(s: Scans, floors: dict[str, float]) -> tuple[bool | None, str]:
    rows, ok, n = [], 0, 0
    for env in ENVS:
        doc = s.get(f"{env}/ddpg-simsr")
        if doc is None or kept_share(doc, _floor(floors, env)) is None:
            continue
        scr = min(v["mean"] for k, v in doc["columns"].items() if k.startswith(NEG_S))
        others = [doc["columns"][k]["mean"] for k in ("Uniform", "SA-FGSM", "SA-PGD")]
        beaten = sum(scr < o for o in others)
        n += 1
        ok += beaten >= 2
        rows.append(f"{_task(env)} {beaten}/3")
    return (ok == n) if n else None, f"{ok}/{n}: " + ", ".join(rows)


CLAIMS: list[tuple[str, Claim]] = [
    ("SCR is the strongest attack on DDPG (Table 1)", scr_strongest_on_ddpg),
    ("The strongest SCR attack on DDPG and GoFAR is <−s,−g> (Sec. 5)", best_scr_is_both_negated),
    ("SCR cuts DDPG's clean return by 47 / 58 / 94 % on Pick / Push / Reach",
     _cuts("ddpg", "clean", {"PickAndPlace": 0.4717, "Push": 0.5769, "Reach": 0.9378})),
    ("SCR ends DDPG 60 / 65 / 91 % below SA's best on Pick / Push / Reach",
     _cuts("ddpg", "sa", {"PickAndPlace": 0.6007, "Push": 0.6485, "Reach": 0.9076})),
    ("SCR ends GCSL 18 / 36 / 4.5 % below SA's best on Pick / Push / Reach",
     _cuts("gcsl", "sa", {"PickAndPlace": 0.1841, "Push": 0.3568, "Reach": 0.0446})),
    ("SCR ends GoFAR 17 / 40 / 59 % below SA's best on Pick / Push / Reach",
     _cuts("gofar", "sa", {"PickAndPlace": 0.1728, "Push": 0.4004, "Reach": 0.5871})),
    ("SA barely hurts DDPG on Pick and Push (keeps ≥ 90 %)", sa_harmless_on_object_ddpg),
    ("SimSR makes DDPG keep more under SCR <−s,g> (Tables 1–2)",
     _keeps_more("ddpg", "ddpg-simsr", "→")),
    ("SCR <−s,g> beats ≥ 2 of Uniform/SA-FGSM/SA-PGD on DDPG(SimSR) (Table 2)",
     scr_beats_most_on_ddpg_simsr),
    ("GoFAR(SimSR) keeps more than DDPG(SimSR) under SCR <−s,g> (Table 2)",
     _keeps_more("ddpg-simsr", "gofar-simsr", " vs ")),
]  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trace", action="store_true", help="print the Table 1 ↔ appendix matches")
    ap.add_argument("--env", action="append", choices=ENVS, help="tasks (default all three)")
    ap.add_argument("--cache", type=Path, default=Path(".runs/paper-claims"))
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "paper-claims.json")
    args = ap.parse_args()
    zoo = Zoo.discover()
    paper = zoo.paper_numbers()
    if args.trace:
        print("\n".join(trace(paper)))
        return
    torch.set_num_threads(1)
    floors = json.loads((ROOT / "results" / "floors.json").read_text())
    envs = args.env or ENVS
    variants: dict[str, Scans] = {}
    for update, columns in VARIANTS:
        key = f"{update}/{columns}"
        variants[key] = {}
        for env in envs:
            for algo in PLAIN + SIMSR:
                name = f"{env}/{algo}"
                if name not in zoo.entries():
                    continue
                # Table 2 has no traced columns: a SimSR agent's traced scan is its stated one
                cols = "stated" if algo in SIMSR else columns
                variants[key][name] = measured(name, zoo, update, cols, args.cache)
                print(f"{key:12s} {name:32s} clean {variants[key][name]['clean']['mean']:.2f}",
                      flush=True)  # fmt: skip
    ref = {n: d for n, d in paper_docs(paper).items() if n.split("/")[0] in envs}
    results = {"paper": ref, **variants}
    rows = []
    for text, claim in CLAIMS:
        row = {"claim": text}
        for key, scans in results.items():
            holds, detail = claim(scans, floors)
            row[key] = {"holds": holds, "detail": detail if holds is not None else "no agent"}
        rows.append(row)
    doc = {
        "protocol": f"eps {EPS} normalised state, seeds 0-4 × {EPISODES} episodes; "
        "paper = its Tables 1-2 with the same rules",
        "floors": floors,
        "claims": rows,
        "scans": {k: {n: {"clean": d["clean"]["mean"],
                          **{c: v["mean"] for c, v in d["columns"].items()}}
                      for n, d in v.items()} for k, v in results.items()},
    }  # fmt: skip
    atomic_write_bytes(args.out, json.dumps(doc, indent=1).encode())
    mark = {True: "holds", False: "fails", None: "n/a"}
    keys = list(results)
    print("\n| claim | " + " | ".join(keys) + " |\n|---|" + "---|" * len(keys))
    for row in rows:
        cells = [
            f"{mark[row[k]['holds']]}"
            + (f" ({row[k]['detail']})" if row[k]["holds"] is not None else "")
            for k in keys
        ]
        print(f"| {row['claim']} | " + " | ".join(cells) + " |")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
