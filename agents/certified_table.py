"""Certified bound vs PGD's largest action change, plain against hardened (issue 18).

For every defended zoo agent and the plain agent it was hardened from: the CROWN upper
bound on ‖π(x̃) − π(x)‖∞ over the ε-ball (state, normalised ε) of each state of the
clean test episodes (seed 0 × 10 episodes = 500 states), and the largest change a PGD
attack finds there, at ε = 0.05 and 0.1: what ``robustcheck scan AGENT --certify
--eps 0.05,0.1`` prints. The bound is never below PGD's change (tested); the gap is how
loose it is. Actions lie in [−1, 1], so a change of 2 is the whole range.

    python agents/certified_table.py [--out agents/results/certified.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from robustcheck.checkpoint import atomic_write_bytes
from robustcheck.scan import certify_scan
from robustcheck.zoo import Zoo

EPS = (0.05, 0.1)
ROOT = Path(__file__).resolve().parent


def pairs(zoo: Zoo) -> list[tuple[str, str]]:
    """``(plain, hardened)`` for every defended agent of the zoo (``<plain>+<defence>``)."""
    names = sorted(zoo.entries())
    return [(n.split("+")[0], n) for n in names if "+" in n and n.split("+")[0] in names]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "certified.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    zoo = Zoo.discover()
    rows, seen = [], {}
    for plain, hardened in pairs(zoo):
        for name in (plain, hardened):
            if name not in seen:
                certs = certify_scan(zoo.load(name), name.split("/")[0], EPS, episodes=10)
                seen[name] = {f"{c.eps:g}": {"bound_mean": c.bound_mean, "bound_max": c.bound_max,
                                             "pgd_mean": c.empirical_mean,
                                             "pgd_max": c.empirical_max, "method": c.method}
                              for c in certs}  # fmt: skip
                print(f"{name:40s} " + "  ".join(
                    f"ε {e}: bound {v['bound_mean']:.3f} / PGD {v['pgd_mean']:.3f}"
                    for e, v in seen[name].items()), flush=True)  # fmt: skip
        rows.append((plain, hardened))
    doc = {
        "command": "robustcheck scan AGENT --certify --eps 0.05,0.1 (seed 0 × 10 episodes)",
        "agents": seen,
        "pairs": rows,
    }
    atomic_write_bytes(args.out, json.dumps(doc, indent=1).encode())
    print("\n| plain → hardened | ε | bound mean | PGD mean | PGD max |\n|---|---|---|---|---|")
    for plain, hardened in rows:
        for e in (f"{x:g}" for x in EPS):
            p, h = seen[plain][e], seen[hardened][e]
            print(f"| {hardened} | {e} | {p['bound_mean']:.3f} → {h['bound_mean']:.3f} | "
                  f"{p['pgd_mean']:.3f} → {h['pgd_mean']:.3f} | "
                  f"{p['pgd_max']:.3f} → {h['pgd_max']:.3f} |")  # fmt: skip
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
