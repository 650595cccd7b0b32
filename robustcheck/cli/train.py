"""``robustcheck train``: train an agent offline on a dataset."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

from robustcheck.cli.common import (
    Context,
    add_early_stopping_options,
    add_env_options,
    add_optimiser_options,
    add_schedule_options,
    add_threads,
    check_outputs,
    config_from_args,
    env_task,
    set_threads,
)
from robustcheck.errors import UsageError
from robustcheck.options import option
from robustcheck.paths import check_writable

HELP = "train an agent offline on a dataset"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    # Defaults come from TrainConfig: one definition shared by the CLI and the library.
    from robustcheck.algos import ALGOS, TrainConfig

    t = TrainConfig()
    tr = sub.add_parser("train", help=HELP, description=HELP)
    add_env_options(tr, required=True, help="goal env id, e.g. FetchPush-v4 or PointMaze_UMaze-v3")
    tr.add_argument(
        "--algo",
        default="ddpg",
        help=f"algorithm (default %(default)s): {', '.join(ALGOS)}, or any of them with "
        "defences composed on: +scaa, +sareg (the smoothness regulariser), -simsr+sar, e.g. "
        "ddpg+sareg+scaa",
    )
    tr.add_argument(
        "--dataset",
        required=True,
        help="a Minari dataset directory, or the id of a dataset in the local Minari store "
        "(e.g. pointmaze/umaze-v2; never downloaded)",
    )
    tr.add_argument("--out", required=True, help="checkpoint to write (.safetensors)")
    add_schedule_options(tr, t)
    add_optimiser_options(tr, t)
    tr.add_argument("--seed", type=int, default=t.seed, help="training seed (default %(default)s)")
    tr.add_argument(
        "--simsr-weight",
        type=float,
        default=None,
        help="weight of the SimSR loss on the encoder (-simsr algorithms; default 1)",
    )
    tr.add_argument(
        "--simsr-scale",
        type=float,
        default=None,
        help="scale c of SimSR's immediate term, M ← c·|r_i − r_j| + γ·M' (default 1 − γ, "
        "bounded: the fixed point stays in the cosine distance's range; 1: the paper's Thm. "
        "1 as written, what the zoo's SimSR agents were trained with)",
    )
    tr.add_argument(
        "--simsr-joint",
        action="store_true",
        help="add the SimSR loss to the actor's loss (one optimiser; --simsr-weight then "
        "trades them off) instead of a separate Adam step on the encoder",
    )
    add_early_stopping_options(tr, t)
    add_threads(tr)
    device = option("device")
    tr.add_argument(
        "--device",
        type=device.type,
        default=device.default,
        help="torch device for the training and its evaluations (cpu, cuda, cuda:N; default "
        "%(default)s, the tested path)",
    )
    tr.add_argument("--resume", action="store_true", help="continue an interrupted run")
    tr.add_argument("--plot", dest="plot_path", default=None, help="PNG of the return per epoch")
    tr.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    return tr


def kept_epoch_note(meta: dict[str, Any], epochs: int) -> str:
    """Which epoch early stopping kept, counted from 1 as the progress bar counts (the
    checkpoint's ``selected_epoch`` is the 0-based index into its log); ``""`` without
    early stopping.

    Example:
        >>> kept_epoch_note({"selected_epoch": 25}, 36)
        ' (kept epoch 26 of 36, early stopping)'
        >>> kept_epoch_note({}, 3)
        ''
    """
    if "selected_epoch" not in meta:
        return ""
    return f" (kept epoch {meta['selected_epoch'] + 1} of {epochs}, early stopping)"


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Train, checkpoint after every epoch, print the kept epoch's clean return."""
    from robustcheck.algos import AlgoName, TrainConfig
    from robustcheck.algos.callbacks import Progress, default_callbacks
    from robustcheck.algos.checkpointer import Checkpointer
    from robustcheck.algos.rows import EpochRow
    from robustcheck.algos.simsr import with_default_scale
    from robustcheck.algos.training import train
    from robustcheck.checkpoint import load_tensors
    from robustcheck.data.dataset import (
        dataset_env_kwargs,
        dataset_info,
        load_dataset,
        resolve_dataset,
    )
    from robustcheck.defenses.registry import get_algorithm
    from robustcheck.defenses.sareg import ramp_shortfall
    from robustcheck.evaluation import check_device

    check_device(args.device)  # before the dataset is read or anything written
    env = env_task(args.env, args.env_kwargs)
    name = AlgoName.parse(args.algo)
    with_simsr = AlgoName(name.base, True, name.defenses)
    if args.simsr_scale is not None and not name.simsr:
        raise UsageError(f"--simsr-scale applies to SimSR algorithms, not {name}: use {with_simsr}")
    simsr = with_default_scale(  # (γ is not an option)
        args.algo, {"simsr_weight": args.simsr_weight, "simsr_scale": args.simsr_scale},
        TrainConfig.gamma,
    )  # fmt: skip
    for key, value in simsr.items():
        if value is None:
            continue
        flag = "--" + key.replace("_", "-")
        if not name.simsr:  # (given at all: the default is None)
            raise UsageError(f"{flag} applies to SimSR algorithms, not {name}: use {with_simsr}")
        if not value > 0:
            raise UsageError(f"{flag} must be > 0, got {value}")
    if args.simsr_joint and not name.simsr:
        raise UsageError(f"--simsr-joint applies to SimSR algorithms, not {name}: use {with_simsr}")
    algo = get_algorithm(name, simsr_weight=1.0 if args.simsr_weight is None else args.simsr_weight)
    set_threads(args.threads)
    out = Path(args.out)
    if out.suffix != ".safetensors":
        raise UsageError(f"--out {out} must end in .safetensors (robustcheck's checkpoint format)")
    check_writable(out, "--out")
    check_outputs((args.plot_path, "--plot"), (out, "--out"))
    if out.exists() and not (args.resume or args.overwrite):
        raise UsageError(f"{out} already exists: choose another --out, --resume or --overwrite")
    # recorded only when not 1, so the runs before these options existed still resume
    extra = {k: v for k, v in simsr.items() if v is not None and v != 1.0}
    extra |= {"simsr_joint": True} if args.simsr_joint else {}
    cfg = replace(config_from_args(TrainConfig, args), extra=extra)  # validated before the data
    short = ramp_shortfall(algo, cfg)
    if short:
        ctx.console.print(f"[yellow]warning[/]: {short}")
    recorded = None if args.env_kwargs is not None else dataset_env_kwargs(args.dataset, args.env)
    if recorded:  # the env the data was collected on, not the registered one
        env = env_task(args.env, recorded)
        ctx.console.print(f"env kwargs from the dataset: {json.dumps(recorded)}")
    data = load_dataset(args.dataset, env)
    meta = {
        "dataset": {
            "path": str(resolve_dataset(args.dataset)),
            # (the path as given is relative to where train ran: a fix elsewhere finds it)
            "resolved": str(Path(resolve_dataset(args.dataset)).resolve()),
            "recipe": dataset_info(args.dataset)["robustcheck_recipe"],
        },
        "command": ctx.command,
    }
    with ctx.progress() as bar:
        task = bar.add_task(f"train {args.algo} on {args.env}", total=cfg.epochs, info="")

        def tick(done: int, total: int, row: EpochRow) -> None:
            info = f"return {row.eval_return:.2f}  success {row.eval_success:.2f}"
            bar.update(task, completed=done, info=info)

        outcome = train(
            algo,
            data,
            env,
            cfg,
            callbacks=default_callbacks(env, cfg, Progress(tick)),
            checkpoint=Checkpointer(out, meta=meta, resume=args.resume),
            device=args.device,
        )
    saved = load_tensors(out)[1]
    last = saved.get("final") or outcome.log[-1].to_dict()
    kept = kept_epoch_note(saved, len(outcome.log))
    ctx.console.print(
        f"wrote {out}{kept}: clean return {last['eval_return']:.2f}, success "
        f"{last['eval_success']:.2f} ({cfg.eval_episodes} episodes); log in {out.name}.log.csv"
    )
    if args.plot_path:
        from robustcheck.envs import goal_task
        from robustcheck.plots import plot_training

        task = goal_task(env)  # (env: the id, or the task made with its kwargs)
        selected = saved.get("selected_epoch")
        plot_training(args.plot_path, outcome.log, selected, args.algo, task.label, task.max_return)
        ctx.console.print(f"wrote {args.plot_path}")
    return 0
