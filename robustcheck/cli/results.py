"""``robustcheck results``: scan the whole zoo and write its RESULTS.md."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from robustcheck.cli.common import (
    Context,
    add_one_pass_option,
    add_ray_option,
    check_output,
    zoo_of,
)

HELP = "scan the whole zoo and write agents/RESULTS.md"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    rs = sub.add_parser("results", help=HELP, description=HELP)
    rs.add_argument("--out", default=None, help="page to write (default: the zoo's RESULTS.md)")
    rs.add_argument("--refresh", action="store_true", help="re-scan even if cached")
    add_ray_option(rs, "run the scans")
    add_one_pass_option(rs)
    rs.add_argument("--zoo", default="", help="zoo directory (default: the search path's first)")
    return rs


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Scan every agent not cached (by sha256), with a bar over them, and write the page."""
    from robustcheck.results import to_scan, write_results
    from robustcheck.scan import check_one_pass
    from robustcheck.zoo import read_manifest

    check_output(args.out, "--out")
    check_one_pass(args.one_pass, args.ray)
    zoo = zoo_of(args)
    manifest = read_manifest(zoo.root)
    todo = to_scan(zoo, args.refresh)
    ctx.console.print(
        f"{len(manifest)} agents: {len(manifest) - len(todo)} scans cached, {len(todo)} to run"
    )
    with ctx.progress() as bar:
        task = bar.add_task("results", total=len(todo), info="")
        started: list[str] = []

        def on_agent(name: str) -> None:  # called as each agent's scan starts
            bar.update(task, completed=len(started), info=f"scan {name}")
            started.append(name)

        path = write_results(
            zoo,
            Path(args.out) if args.out else None,
            refresh=args.refresh,
            on_agent=on_agent if args.ray is None else lambda n: ctx.console.print(f"scan {n}"),
            ray_address=args.ray,
            one_pass=args.one_pass,
        )
        if todo:
            bar.update(task, completed=len(todo), info="scanned")
    ctx.console.print(f"wrote {path}")
    return 0
