"""Whole-zoo ``robustcheck results`` wall time: each agent's attacks one after another
(the default) against each agent's whole table in one lockstep pass (``--one-pass``).

Each variant re-scans every agent (``--refresh``) in its own copy of the zoo directory,
so the zoo itself is not touched; the variants alternate ``--rounds`` times. Every
agent's cached scan JSON and the written page are then compared between the variants:
one pass must give the same numbers to the bit, or the benchmark says which differ.

Run:  python benchmarks/bench_results.py [--rounds 1] [--zoo agents]
Writes benchmarks/results/bench_results.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from robustcheck.results import write_results
from robustcheck.zoo import Zoo, read_manifest, scan_path

VARIANTS = {"per-attack": False, "one-pass": True}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--zoo", default=str(Path(__file__).parents[1] / "agents"))
    ap.add_argument("--out", default=str(Path(__file__).parent / "results/bench_results.json"))
    args = ap.parse_args()
    names = list(read_manifest(Path(args.zoo)))
    times: dict[str, list[float]] = {v: [] for v in VARIANTS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for variant, one_pass in VARIANTS.items():
                root = Path(tmp) / f"{variant}-{r}"
                shutil.copytree(args.zoo, root, ignore=shutil.ignore_patterns("*.fixing"))
                t0 = time.perf_counter()
                write_results(Zoo(root), refresh=True, one_pass=one_pass)
                times[variant].append(time.perf_counter() - t0)
                print(f"round {r} {variant:10s} {times[variant][-1]:7.1f} s", flush=True)
        base = {v: Path(tmp) / f"{v}-0" for v in VARIANTS}
        differ = [
            n for n in names
            if json.loads(scan_path(n, base["per-attack"]).read_text())
            != json.loads(scan_path(n, base["one-pass"]).read_text())
        ]  # fmt: skip
        page_equal = (base["per-attack"] / "RESULTS.md").read_text() == (
            base["one-pass"] / "RESULTS.md"
        ).read_text()
    med = {v: statistics.median(t) for v, t in times.items()}
    out = {
        "agents": len(names),
        "seconds": times,
        "median_s": med,
        "one_pass_over_per_attack": med["one-pass"] / med["per-attack"],
        "scans_that_differ": differ,
        "pages_equal": page_equal,
    }
    print(json.dumps(out, indent=1))
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
