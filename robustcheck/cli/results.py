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
    """Scan every agent (cached by sha256) and write the page."""
    from robustcheck.results import write_results
    from robustcheck.scan import check_one_pass

    check_output(args.out, "--out")
    check_one_pass(args.one_pass, args.ray)
    path = write_results(
        zoo_of(args),
        Path(args.out) if args.out else None,
        refresh=args.refresh,
        on_agent=lambda n: ctx.console.print(f"scan {n}"),
        ray_address=args.ray,
        one_pass=args.one_pass,
    )
    ctx.console.print(f"wrote {path}")
    return 0
