"""``robustcheck collect``: an offline dataset (Minari format) of random and expert episodes."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from robustcheck.cli.common import Context
from robustcheck.errors import UsageError
from robustcheck.options import option

HELP = "collect an offline dataset (Minari format)"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    co = sub.add_parser("collect", help=HELP, description=HELP)
    co.add_argument("--env", required=True, help="Fetch env id, e.g. FetchPush-v4")
    co.add_argument("--episodes", type=int, default=2000, help="episodes (default %(default)s)")
    co.add_argument(
        "--expert-fraction",
        type=float,
        default=0.0,
        help="share of scripted-expert episodes, the rest random (default %(default)s; "
        "the paper: 0.1 for the object tasks)",
    )
    co.add_argument("--seed", type=int, default=0, help="collection seed (default %(default)s)")
    co.add_argument("--workers", type=int, default=0, help=option("workers").help)
    co.add_argument("--out", required=True, help="dataset directory to create")
    co.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    return co


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Collect and save the dataset with its recipe (the command that made it)."""
    from robustcheck.data.collect import collect, recipe
    from robustcheck.data.dataset import save_dataset
    from robustcheck.envs import check_env_id

    check_env_id(args.env)
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise UsageError(f"{out} already exists: choose another --out or pass --overwrite")
    with ctx.progress() as bar:
        task = bar.add_task(f"collect {args.env}", total=args.episodes, info="")
        eps = collect(
            args.env,
            args.episodes,
            expert_fraction=args.expert_fraction,
            seed=args.seed,
            workers=args.workers or None,
            progress=lambda k: bar.advance(task, k),
        )
    how = recipe(args.env, args.episodes, args.expert_fraction, args.seed, ctx.command)
    save_dataset(out, eps, args.env, recipe=how, overwrite=args.overwrite)
    succ = float(eps.final_success.mean())
    ctx.console.print(
        f"wrote {out}: {args.episodes} episodes × 50 steps, final success of the data {succ:.3f}"
    )
    return 0
