"""``robustcheck zoo``: list the agent zoo, show one entry, add a trained agent, remove one."""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path
from typing import Any

from robustcheck.cli.common import Context, add_protocol_seeds, check_output, print_wide, zoo_of
from robustcheck.errors import UsageError
from robustcheck.options import positive_int

HELP = "list the agent zoo, show one entry (its commands), add a trained agent or remove one"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    z = sub.add_parser("zoo", help=HELP, description=HELP)
    z.add_argument(
        "action",
        nargs="?",
        default="list",
        choices=["list", "show", "add", "remove"],
        help="default list",
    )
    z.add_argument("name", nargs="?", help="(show, add, remove) zoo name, e.g. FetchReach-v4/ddpg")
    z.add_argument(
        "checkpoint",
        nargs="?",
        help="(add) checkpoint inside the zoo directory, or an SB3 .zip there (with --env: "
        "converted to a checkpoint beside it); a relative path not found here is read "
        "from the zoo directory, as the manifest's commands write it",
    )
    z.add_argument("--env", default=None, help="(add) env id of an SB3 zip")
    z.add_argument(
        "--vecnormalize", default=None, metavar="PKL", help="(add) an SB3 zip's VecNormalize file"
    )
    add_protocol_seeds(z, "(add) seeds of the clean evaluation")
    z.add_argument(
        "--episodes",
        type=positive_int,
        default=10,
        help="(add) episodes per seed (default %(default)s)",
    )
    z.add_argument("--json", dest="json_path", default=None, help="(list) write the manifest")
    z.add_argument(
        "--zoo", default="", help="zoo directory searched first (and written by add, remove)"
    )
    return z


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Run one zoo action."""
    zoo = zoo_of(args, create=args.action == "add")  # (add makes a new --zoo directory)
    console = ctx.console
    if (args.action or "list") == "list" and args.name:  # (`zoo list extra`, `zoo NAME`)
        raise UsageError(
            f"zoo list takes no NAME ({args.name!r}): robustcheck zoo show NAME shows one entry"
        )
    for flag, (action, given) in {
        "--json": ("list", args.json_path),
        "--env": ("add", args.env),
        "--vecnormalize": ("add", args.vecnormalize),
    }.items():
        if given and (args.action or "list") != action:  # (not silently ignored)
            raise UsageError(f"{flag} applies to zoo {action}, not zoo {args.action}: drop it")
    if args.action in ("show", "remove") and args.checkpoint:
        raise UsageError(f"zoo {args.action} takes one NAME: drop {args.checkpoint!r}")
    if args.action == "remove":
        if not args.name:
            raise UsageError("usage: robustcheck zoo remove NAME")
        removed = zoo.remove(args.name)
        console.print(
            f"removed {args.name} from the manifest and deleted "
            + (", ".join(str(p) for p in removed) or "no files")
        )
        return 0
    if args.action == "add":
        if not args.name or not args.checkpoint:
            raise UsageError("usage: robustcheck zoo add NAME CHECKPOINT")
        entry = zoo.add(
            args.name,
            args.checkpoint,
            seeds=args.seeds,
            episodes=args.episodes,
            env_id=args.env,
            vecnormalize=args.vecnormalize,
        )
        c = entry["clean"]
        if "converted_from" in entry:
            console.print(f"converted {entry['converted_from']['file']} to {entry['file']}")
        console.print(
            f"added {args.name}: clean return {c['mean']:.2f} ± {c['std']:.2f}, "
            f"success {c['success_rate']:.2f} ({len(args.seeds)} seed(s) × {args.episodes} "
            "episodes)"
        )
        return 0
    entries = zoo.entries()
    if args.action == "show":
        if not args.name:
            raise UsageError("usage: robustcheck zoo show NAME")
        if args.name not in entries:
            raise UsageError(f"{args.name!r} is not in the zoo: `robustcheck zoo list` names them")
        where = zoo.source_of(args.name)
        doc = {"name": args.name, **entries[args.name], "zoo": str(where.path)}
        print(json.dumps(doc | {"found_in": where.source}, indent=2))
        return 0
    return _list(zoo, entries, args)


def _max_return(entry: dict[str, Any]) -> str:
    """The attainable return of the entry's env (its kwargs): what its clean return is of,
    since a zoo may mix envs (31.8 on Fetch, 49.9 on PointMaze, 1 on a maze that ends)."""
    from robustcheck.envs import goal_task
    from robustcheck.errors import UsageError

    try:
        return f"{goal_task(str(entry.get('env_id')), entry.get('env_kwargs')).max_return:.1f}"
    except UsageError:  # (an env this machine cannot make)
        return "?"


def _list(zoo: Any, entries: dict[str, dict[str, Any]], args: argparse.Namespace) -> int:
    from rich.table import Table

    from robustcheck.results import paper_nature, planned
    from robustcheck.zoo import FULL_ZOO_HINT

    check_output(args.json_path, "--json")
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(entries, indent=2))
    paper = paper_nature(zoo)
    table = Table(title="robustcheck agent zoo")
    cols = ("name", "algo", "clean return", "of max", "paper", "success", "trained on", "from")
    for col in cols:
        table.add_column(col)
    for name, e in entries.items():
        clean = e.get("clean", {})
        table.add_row(
            name,
            e.get("algo", ""),
            f"{clean.get('mean', float('nan')):.2f} ± {clean.get('std', float('nan')):.2f}",
            _max_return(e),
            f"{paper[name]:.2f}" if name in paper else "—",
            f"{clean.get('success_rate', float('nan')):.2f}",
            _dataset_of(e),
            zoo.source_of(name).source,
        )
    # wide enough that names are never cut, whatever the terminal (or pipe) reports
    print_wide(table, width=170, stderr=False)
    lines = []
    for kind, names in planned(zoo).items():
        missing: dict[str, list[str]] = {}
        for n in names:
            if n not in entries:
                env, algo = n.split("/")
                missing.setdefault(env, []).append(algo)
        line = f"{kind}: {len(names) - sum(map(len, missing.values()))} of {len(names)}"
        if missing:
            line += " · missing " + "; ".join(f"{e}: {', '.join(a)}" for e, a in missing.items())
        lines.append(line)
    lines.append("search path: " + "; ".join(f"{d.path} [{d.source}]" for d in zoo.dirs))
    if zoo.packaged_only:
        lines.append(f"only the packaged default agents: {FULL_ZOO_HINT}")
    for line in lines:
        print(line)
    return 0


def _dataset_of(entry: dict[str, Any]) -> str:
    """The --dataset of an entry's train command (its parent's, for a hardened agent); for
    one trained inside ``reproduce`` (no such flag), its collect command's recipe."""
    from robustcheck.data.collect import command_recipe

    words = shlex.split(entry.get("train_command") or "")
    if "--dataset" in words:
        return Path(words[words.index("--dataset") + 1]).name
    recipe = command_recipe(entry.get("collect_command"))
    recipe.pop("env_id", None)
    return ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in recipe.items()) or "?"
