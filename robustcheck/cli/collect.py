"""``robustcheck collect``: an offline dataset (Minari format) of random, noisy-agent and
(Fetch) expert episodes on any goal env."""

from __future__ import annotations

import argparse
import json
from typing import Any

from robustcheck.cli.common import (
    Context,
    add_env_options,
    add_expert_exploration,
    env_task,
    zoo_of,
)
from robustcheck.errors import UsageError
from robustcheck.options import option
from robustcheck.paths import check_writable

HELP = "collect an offline dataset (Minari format)"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    co = sub.add_parser("collect", help=HELP, description=HELP)
    add_env_options(co, required=True, help="goal env id, e.g. FetchPush-v4 or PointMaze_UMaze-v3")
    co.add_argument("--episodes", type=int, default=2000, help="episodes (default %(default)s)")
    co.add_argument(
        "--expert-fraction",
        type=float,
        default=0.0,
        help="share of scripted-expert episodes, the rest by --policy (default %(default)s; "
        "the paper: 0.1 for the object tasks; the experts are the Fetch tasks' only)",
    )
    add_expert_exploration(co)
    co.add_argument(
        "--policy",
        choices=("random", "agent"),
        default="random",
        help="the non-expert episodes: a uniform random policy over the action box, or "
        "--agent with Gaussian --noise on its actions (default %(default)s)",
    )
    co.add_argument(
        "--agent", default=None, help="(--policy agent) zoo name or checkpoint acting in --env"
    )
    co.add_argument(
        "--noise",
        type=float,
        default=0.0,
        help="(--policy agent) std of the Gaussian noise added to its actions (default 0)",
    )
    co.add_argument("--seed", type=int, default=0, help="collection seed (default %(default)s)")
    co.add_argument("--workers", type=int, default=0, help=option("workers").help)
    co.add_argument("--zoo", default="", help=option("zoo").help)
    co.add_argument("--out", required=True, help="dataset directory to create")
    co.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    return co


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Collect and save the dataset with its recipe (the command that made it)."""
    from robustcheck.data.collect import collect, expert_episodes, recipe
    from robustcheck.data.dataset import save_dataset

    env = env_task(args.env, args.env_kwargs)
    if args.policy == "agent" and not args.agent:
        raise UsageError("--policy agent needs --agent NAME_OR_CHECKPOINT (the acting agent)")
    if args.agent and args.policy != "agent":
        raise UsageError("--agent is the acting agent of --policy agent: add --policy agent")
    if args.noise and args.policy != "agent":
        raise UsageError("--noise is added to an agent's actions: add --policy agent --agent NAME")
    out = check_writable(args.out, "--out", directory=True)
    if out.exists() and not args.overwrite:
        raise UsageError(f"{out} already exists: choose another --out or pass --overwrite")
    agent = None
    if args.agent:
        from robustcheck.api import resolve_agent

        agent = resolve_agent(args.agent, zoo_of(args), args.env)
        kwargs = agent.env_kwargs_on(args.env, args.env_kwargs)
        if kwargs and args.env_kwargs is None:  # the env the acting agent was trained on
            args.env_kwargs = kwargs
            env = env_task(args.env, kwargs)
            ctx.console.print(f"env kwargs from {agent.name}: {json.dumps(kwargs)}")
    with ctx.progress() as bar:
        task = bar.add_task(f"collect {args.env}", total=args.episodes, info="")
        eps = collect(
            env,
            args.episodes,
            expert_fraction=args.expert_fraction,
            seed=args.seed,
            workers=args.workers or None,
            progress=lambda k: bar.advance(task, k),
            policy=agent,
            noise=args.noise,
            expert_noise=args.expert_noise,
            expert_random=args.expert_random,
        )
    how = recipe(
        args.env,
        args.episodes,
        args.expert_fraction,
        args.seed,
        ctx.command,
        env_kwargs=args.env_kwargs,
        agent=args.agent,
        noise=args.noise,
        expert_noise=args.expert_noise,
        expert_random=args.expert_random,
    )
    save_dataset(out, eps, env, recipe=how, overwrite=args.overwrite)
    succ = float(eps.final_success.mean())
    steps = eps.steps
    length = (
        f"{eps.horizon} steps"
        if int(steps.min()) == eps.horizon
        else f"{int(steps.min())}–{int(steps.max())} steps (mean {float(steps.mean()):.1f})"
    )
    n_expert = expert_episodes(args.expert_fraction, args.episodes)
    made_by = f"{n_expert} by the scripted expert, the rest " if n_expert else ""
    by = f"{args.agent}'s" if args.agent else "a uniform random policy's"
    ctx.console.print(
        f"wrote {out}: {args.episodes} episodes ({made_by}{by}) × {length}, final success of "
        f"the data {succ:.3f}"
    )
    return 0
