"""``robustcheck reproduce``: train and scan several seeds (the paper's protocol)."""

from __future__ import annotations

import argparse
from typing import Any

from robustcheck.cli import common
from robustcheck.cli.common import Context

HELP = "train and scan several seeds (the paper's protocol)"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    from robustcheck.algos import TrainConfig

    t = TrainConfig()
    rp = sub.add_parser("reproduce", help=HELP, description=HELP)
    common.add_env_options(rp, required=True, help="goal env id, e.g. FetchReach-v4")
    rp.add_argument("--algo", default="ddpg", help="algorithm (default %(default)s)")
    common.add_protocol_seeds(rp, "training seeds, one agent each")
    rp.add_argument("--out-dir", required=True, help="datasets, checkpoints and reproduce.json")
    rp.add_argument("--eps", type=float, default=0.1, help="attack ε (default %(default)s)")
    rp.add_argument("--episodes", type=int, default=10, help="test episodes per trained seed")
    rp.add_argument(
        "--data-episodes", type=int, default=2000, help="episodes per dataset (default %(default)s)"
    )
    rp.add_argument(
        "--data-seed", type=int, default=0, help="seed of the shared dataset (default %(default)s)"
    )
    rp.add_argument(
        "--expert-fraction",
        type=float,
        default=None,
        help="share of scripted-expert episodes in the data (default: the paper's, 0 on "
        "FetchReach and 0.1 on the other Fetch tasks; 0 on envs without a scripted expert)",
    )
    common.add_expert_exploration(rp)
    common.add_schedule_options(rp, t)
    common.add_optimiser_options(rp, t)
    common.add_threads(rp)
    rp.add_argument(
        "--eval-critic-updates",
        type=int,
        default=t.eval_critic_updates,
        help="TD updates of the evaluation critic for GCSL/GoFAR (default %(default)s)",
    )
    common.add_early_stopping_options(rp, t, "early stopping per seed, as the zoo")
    rp.add_argument("--zoo", default="", help="zoo directory with the paper's numbers")
    return rp


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Run the protocol; print the table; write ``<out-dir>/reproduce.json``."""
    from rich.table import Table

    from robustcheck.algos import TrainConfig
    from robustcheck.reproduce import Protocol, reproduce

    common.set_threads(args.threads)
    protocol = Protocol(
        env_id=args.env,
        algo=args.algo,
        seeds=tuple(args.seeds),
        eps=args.eps,
        episodes=args.episodes,
        data_episodes=args.data_episodes,
        data_seed=args.data_seed,
        train=common.config_from_args(TrainConfig, args),
        expert_share=args.expert_fraction,
        expert_noise=args.expert_noise,
        expert_random=args.expert_random,
        env_kwargs=args.env_kwargs,
    )
    console = ctx.console
    with ctx.progress() as bar:
        tasks: dict[int, Any] = {}

        def tick(seed: int, done: int, total: int, row: Any) -> None:
            if seed not in tasks:
                tasks[seed] = bar.add_task(f"train {args.algo} seed {seed}", total=total, info="")
            bar.update(tasks[seed], completed=done, info=f"return {row.eval_return:.2f}")

        result = reproduce(
            protocol,
            args.out_dir,
            zoo=common.zoo_of(args),
            on_epoch=tick,
            on_seed=lambda seed, clean: console.print(f"seed {seed}: clean {clean:.2f}"),
            command=ctx.command,
        )
    t = Table(
        title=f"{args.algo} on {args.env}: mean ± std over {len(result.per_seed)} trained seeds "
        f"(ε = {args.eps:g}, state, normalised; {args.episodes} test episodes per seed)"
    )
    for col in ("attack", "ours", "paper"):
        t.add_column(col, justify="left" if col == "attack" else "right")
    for c, s in result.summary.items():
        paper = result.paper.get(c)
        t.add_row(
            c, f"{s['mean']:.2f} ± {s['std']:.2f}", f"{paper:.2f}" if paper is not None else "—"
        )
    console.print(t)
    console.print(f"wrote {args.out_dir}/reproduce.json")
    return 0
