"""``robustcheck attacks``: every attack kind, its keys, defaults and meaning."""

from __future__ import annotations

import argparse
import json
from typing import Any

from robustcheck.cli.common import Context, plain, print_wide

HELP = "list every attack kind with its keys, defaults and meaning"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "attacks",
        help=HELP,
        description=HELP + ". A spec is KIND(key=value, ...), e.g. scr-pgd(eps=0.1, neg=s-g).",
    )
    p.add_argument("--json", action="store_true", help="print the catalogue as JSON on stdout")
    return p


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Print the attack catalogue (a table, or JSON with ``--json``)."""
    from rich.table import Table

    from robustcheck.attacks.spec import catalogue

    kinds = catalogue()
    if args.json:
        doc = [
            {
                "kind": k.name,
                "doc": k.doc,
                "needs_critic": k.needs_critic,
                "aliases": list(k.aliases),
                "example": k.example,
                "keys": [
                    {"name": x.name, "default": x.default, "doc": x.doc, "aliases": list(x.aliases)}
                    for x in k.keys
                ],
            }
            for k in kinds
        ]
        print(json.dumps(doc, indent=1))
        return 0
    table = Table(title="robustcheck attacks: write a spec as KIND(key=value, ...)")
    for col in ("kind", "what it does", "keys (default): meaning"):
        table.add_column(col, overflow="fold")
    for k in kinds:
        keys = "\n".join(
            f"{x.name} ({_fmt(x.default)}"
            + (f"; also {', '.join(x.aliases)}" if x.aliases else "")
            + f"): {plain(x.doc)}"
            for x in k.keys
        )
        what = plain(k.doc) + ("\n(needs a critic Q(s, g, a))" if k.needs_critic else "")
        table.add_row(k.name, what, keys or "—")
    print_wide(table, width=140, stderr=False)
    aliases = "; ".join(f"{', '.join(k.aliases)} = {k.name}" for k in kinds if k.aliases)
    print(f"aliases: {aliases}. Example: {kinds[-2].example}")
    print(
        "key aliases (torchattacks, ART, CleverHans): alpha, eps_step, eps_iter = step (the "
        "step size, in ε's space); max_iter, nb_iter = steps"
    )
    return 0


def _fmt(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return "—" if value is None else f"{value:g}" if isinstance(value, float) else str(value)
