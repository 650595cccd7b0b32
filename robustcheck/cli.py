"""``robustcheck`` command line: scan | collect | train | fix | zoo | results | reproduce.

User mistakes print one line naming the problem and the fix and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from robustcheck.errors import UsageError
from robustcheck.options import EVAL_OPTIONS, THREADS, option

# Flags that change how a run starts, not what it makes: a resumed run equals an
# uninterrupted one (tested), so the recorded recipe is the from-scratch command.
_NOT_RECIPE = ("--resume", "--overwrite")


def _command_line(argv: Sequence[str]) -> str:
    """The command that makes this output from scratch, as written into its metadata."""
    return "robustcheck " + " ".join(shlex.quote(a) for a in argv if a not in _NOT_RECIPE)


def _set_threads(n: int) -> None:
    """``--threads``: torch's intra-op threads (0 leaves torch's default)."""
    if n < 0:
        raise UsageError(f"--threads must be ≥ 0, got {n}")
    if n:
        import torch

        torch.set_num_threads(n)


def _console() -> Any:
    from rich.console import Console

    return Console(stderr=True)


def _progress() -> Any:
    """A rich progress bar on a terminal; plain timestamped lines in a log file (a bar
    redrawn into a file shows nothing until it ends, and background jobs log to files)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = _console()
    if not console.is_terminal:
        return LogProgress(console)
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[info]}"),
        console=console,
        transient=False,
    )


class LogProgress:
    """The part of rich's ``Progress`` API robustcheck uses, as one line per step of at
    least ``every`` seconds (and at the end)."""

    def __init__(self, console: Any, every: float = 30.0):
        import time

        self.console, self.every, self.clock = console, every, time.monotonic
        self.tasks: dict[int, dict[str, Any]] = {}

    def __enter__(self) -> LogProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        for task_id, t in self.tasks.items():
            if t["printed"] != t["completed"]:
                self._line(task_id)

    def add_task(self, description: str, total: float | None = None, **fields: Any) -> int:
        task_id = len(self.tasks)
        now = self.clock()
        self.tasks[task_id] = {
            "description": description,
            "total": total,
            "completed": 0,
            "fields": fields,
            "start": now,
            "last": now,
            "printed": None,
        }
        return task_id

    def advance(self, task_id: int, advance: float = 1) -> None:
        self.update(task_id, completed=self.tasks[task_id]["completed"] + advance)

    def update(self, task_id: int, completed: float | None = None, **fields: Any) -> None:
        t = self.tasks[task_id]
        if completed is not None:
            t["completed"] = completed
        t["fields"].update(fields)
        done = t["total"] is not None and t["completed"] >= t["total"]
        if done or self.clock() - t["last"] >= self.every:
            self._line(task_id)

    def _line(self, task_id: int) -> None:
        t = self.tasks[task_id]
        t["last"], t["printed"] = self.clock(), t["completed"]
        elapsed = int(t["last"] - t["start"])
        total = f"/{t['total']:g}" if t["total"] is not None else ""
        info = t["fields"].get("info", "")
        self.console.print(
            f"{t['description']}: {t['completed']:g}{total} "
            f"[{elapsed // 60}:{elapsed % 60:02d}] {info}".rstrip(),
            highlight=False,
            soft_wrap=True,
        )


# -- collect ----------------------------------------------------------------------------------
def cmd_collect(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from robustcheck.data.collect import collect
    from robustcheck.data.dataset import save_dataset
    from robustcheck.envs import check_env_id

    check_env_id(args.env)
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise UsageError(f"{out} already exists: choose another --out or pass --overwrite")
    with _progress() as bar:
        task = bar.add_task(f"collect {args.env}", total=args.episodes, info="")
        eps = collect(
            args.env,
            args.episodes,
            expert_fraction=args.expert_fraction,
            seed=args.seed,
            workers=args.workers or None,
            progress=lambda k: bar.advance(task, k),
        )
    recipe = {
        "env_id": args.env,
        "episodes": args.episodes,
        "expert_fraction": args.expert_fraction,
        "seed": args.seed,
        "policy": "random" if args.expert_fraction == 0 else f"mixed{args.expert_fraction:g}",
        "command": _command_line(argv),
    }
    save_dataset(out, eps, args.env, recipe=recipe, overwrite=args.overwrite)
    succ = float(eps.final_success.mean())
    _console().print(
        f"wrote {out}: {args.episodes} episodes × 50 steps, final success of the data {succ:.3f}"
    )
    return 0


# -- train ------------------------------------------------------------------------------------
def cmd_train(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from robustcheck.algos import get_algorithm
    from robustcheck.algos.common import TrainConfig, train
    from robustcheck.data.dataset import dataset_info, load_dataset
    from robustcheck.envs import check_env_id

    check_env_id(args.env)
    simsr = {"simsr_weight": args.simsr_weight, "simsr_scale": args.simsr_scale}
    for key, value in simsr.items():
        flag = "--" + key.replace("_", "-")
        if value != 1.0 and "simsr" not in args.algo:
            raise UsageError(
                f"{flag} applies to SimSR algorithms, not {args.algo}: use {args.algo}-simsr"
            )
        if not value > 0:
            raise UsageError(f"{flag} must be > 0, got {value}")
    if args.simsr_joint and "simsr" not in args.algo:
        raise UsageError(
            f"--simsr-joint applies to SimSR algorithms, not {args.algo}: use {args.algo}-simsr"
        )
    algo = get_algorithm(args.algo, simsr_weight=args.simsr_weight)
    _set_threads(args.threads)
    out = Path(args.out)
    if args.plot_path and not Path(args.plot_path).parent.exists():
        raise UsageError(f"cannot write {args.plot_path}: its directory does not exist")
    if out.exists() and not (args.resume or args.overwrite):
        raise UsageError(f"{out} already exists: choose another --out, --resume or --overwrite")
    data = load_dataset(args.dataset, args.env)
    cfg = TrainConfig(
        epochs=args.epochs,
        cycles=args.cycles,
        batches=args.batches,
        batch_size=args.batch_size,
        seed=args.seed,
        relabel=args.relabel,
        lr_actor=args.lr_actor,
        lr_critic=args.lr_critic,
        eval_episodes=args.eval_episodes,
        patience=args.patience,
        min_epochs=args.min_epochs,
        # recorded only when set, so the runs before these options existed still resume
        extra={k: v for k, v in simsr.items() if v != 1.0}
        | ({"simsr_joint": True} if args.simsr_joint else {}),
    )
    meta = {
        "dataset": {
            "path": str(args.dataset),
            "recipe": dataset_info(args.dataset)["robustcheck_recipe"],
        },
        "command": _command_line(argv),
    }
    with _progress() as bar:
        task = bar.add_task(f"train {args.algo} on {args.env}", total=cfg.epochs, info="")

        def tick(done: int, total: int, row: dict[str, float]) -> None:
            info = f"return {row['eval_return']:.2f}  success {row['eval_success']:.2f}"
            bar.update(task, completed=done, info=info)

        outcome = train(
            algo, data, args.env, cfg, out=out, meta=meta, resume=args.resume, progress=tick
        )
    from robustcheck.checkpoint import load_tensors

    saved = load_tensors(out)[1]
    last = saved.get("final", outcome.log[-1])
    kept = kept_epoch_note(saved, len(outcome.log))
    _console().print(
        f"wrote {out}{kept}: clean return {last['eval_return']:.2f}, success "
        f"{last['eval_success']:.2f} ({cfg.eval_episodes} episodes); log in {out.name}.log.csv"
    )
    if args.plot_path:
        plot_training(args.plot_path, outcome.log, saved.get("selected_epoch"), args.algo, args.env)
        _console().print(f"wrote {args.plot_path}")
    return 0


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


def plot_training(
    path: str, log: list[dict[str, float]], selected: int | None, algo: str, env_id: str
) -> None:
    """PNG: the clean evaluation return after each epoch, the kept epoch marked (epochs
    counted from 1, as the progress bar and :func:`kept_epoch_note` count them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robustcheck.scan import _save_png

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot([r["epoch"] + 1 for r in log], [r["eval_return"] for r in log], marker=".")
    if selected is not None:
        ax.axvline(selected + 1, color="0.5", ls=":", label=f"kept epoch {selected + 1}")
        ax.legend(fontsize=8)
    ax.set_xlabel("epoch")
    ax.set_ylabel("clean evaluation return (max 31.8)")
    ax.set_ylim(0, 33)
    ax.set_title(f"robustcheck train {algo} on {env_id}", fontsize=10)
    fig.tight_layout()
    _save_png(fig, path)


# -- scan -------------------------------------------------------------------------------------
def cmd_scan(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from robustcheck.scan import run_scan

    return run_scan(args, _console(), _progress)


# -- fix ------------------------------------------------------------------------------------
def cmd_fix(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from robustcheck.cli_fix import run_fix

    _set_threads(args.threads)
    return run_fix(args, _console(), _progress, _command_line(argv))


# -- results --------------------------------------------------------------------------------
def cmd_results(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from robustcheck.results import write_results

    out = Path(args.out) if args.out else None
    path = write_results(
        out, refresh=args.refresh, on_agent=lambda n: _console().print(f"scan {n}")
    )
    _console().print(f"wrote {path}")
    return 0


# -- reproduce ------------------------------------------------------------------------------
def cmd_reproduce(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from robustcheck.reproduce import reproduce

    return reproduce(args, _console(), _progress)


# -- zoo --------------------------------------------------------------------------------------
def cmd_zoo(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from rich.console import Console
    from rich.table import Table

    from robustcheck.zoo import add_to_zoo, manifest, planned, remove_from_zoo

    if args.action == "remove":
        if not args.name:
            raise UsageError("usage: robustcheck zoo remove NAME")
        removed = remove_from_zoo(args.name)
        _console().print(
            f"removed {args.name} from the manifest and deleted "
            + (", ".join(str(p) for p in removed) or "no files")
        )
        return 0
    if args.action == "add":
        if not args.name or not args.checkpoint:
            raise UsageError("usage: robustcheck zoo add NAME CHECKPOINT")
        entry = add_to_zoo(args.name, args.checkpoint, seeds=args.seeds, episodes=args.episodes)
        c = entry["clean"]
        _console().print(
            f"added {args.name}: clean return {c['mean']:.2f} ± {c['std']:.2f}, "
            f"success {c['success_rate']:.2f} ({len(args.seeds)} seeds × {args.episodes} episodes)"
        )
        return 0
    entries = manifest()
    if args.action == "show":
        if not args.name:
            raise UsageError("usage: robustcheck zoo show NAME")
        if args.name not in entries:
            raise UsageError(f"{args.name!r} is not in the zoo: `robustcheck zoo list` names them")
        print(json.dumps({"name": args.name, **entries[args.name]}, indent=2))
        return 0
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(entries, indent=2))
    paper = _paper_nature()
    table = Table(title="robustcheck agent zoo")
    for col in ("name", "algo", "clean return", "paper", "success", "trained on"):
        table.add_column(col)
    for name, e in entries.items():
        clean = e.get("clean", {})
        table.add_row(
            name,
            e.get("algo", ""),
            f"{clean.get('mean', float('nan')):.2f} ± {clean.get('std', float('nan')):.2f}",
            f"{paper[name]:.2f}" if name in paper else "—",
            f"{clean.get('success_rate', float('nan')):.2f}",
            _dataset_of(e),
        )
    # wide enough that names are never cut, whatever the terminal (or pipe) reports
    console = Console(width=max(140, Console().width))
    console.print(table)
    for kind, names in planned().items():
        missing: dict[str, list[str]] = {}
        for n in names:
            if n not in entries:
                env, algo = n.split("/")
                missing.setdefault(env, []).append(algo)
        line = f"{kind}: {len(names) - sum(map(len, missing.values()))} of {len(names)}"
        if missing:
            line += " · missing " + "; ".join(f"{e}: {', '.join(a)}" for e, a in missing.items())
        console.print(line, highlight=False)
    return 0


def _paper_nature() -> dict[str, float]:
    """The paper's clean return (its Nature column) per zoo name, where it has one."""
    from robustcheck.results import paper_numbers

    doc = paper_numbers()
    return {n: v[0] for t in ("table1", "table2") for n, v in doc.get(t, {}).items()}


def _dataset_of(entry: dict[str, Any]) -> str:
    """The --dataset of an entry's train command (its parent's, for a hardened agent)."""
    words = shlex.split(entry.get("train_command") or "")
    return Path(words[words.index("--dataset") + 1]).name if "--dataset" in words else "?"


def _schedule_options(p: argparse.ArgumentParser, t: Any, epochs: bool = True) -> None:
    """``[--epochs] --cycles --batches --batch-size``, defaulting to ``t`` (a TrainConfig
    or a FixConfig, whose budget replaces the epochs)."""
    if epochs:
        p.add_argument("--epochs", type=int, default=t.epochs, help="epochs (default %(default)s)")
    for flag, default, what in (
        ("--cycles", t.cycles, "cycles per epoch"),
        ("--batches", t.batches, "updates per cycle"),
        ("--batch-size", t.batch_size, "minibatch"),
    ):
        p.add_argument(flag, type=int, default=default, help=f"{what} (default %(default)s)")


def _protocol_seeds(p: argparse.ArgumentParser, what: str) -> None:
    """``--seeds``, defaulting to the paper's protocol (seeds 0-4)."""
    p.add_argument(
        "--seeds", type=option("seeds").type, default=[0, 1, 2, 3, 4], help=f"{what} (default 0-4)"
    )


def _early_stopping_options(
    p: argparse.ArgumentParser, t: Any, what: str = "early stopping"
) -> None:
    """``--eval-episodes/--patience/--min-epochs``, defaulting to the TrainConfig ``t``."""
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=t.eval_episodes,
        help="clean evaluation episodes after each epoch (default %(default)s)",
    )
    p.add_argument(
        "--patience",
        type=int,
        default=t.patience,
        help=f"{what}: epochs without a better eval return (0: off)",
    )
    p.add_argument(
        "--min-epochs",
        type=int,
        default=t.min_epochs,
        help="early stopping never stops before this epoch",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``robustcheck`` command."""
    from robustcheck.attacks.base import DEFAULT_SPACE, SPACES, TARGETS
    from robustcheck.zoo import DEFAULT_AGENT

    p = argparse.ArgumentParser(
        prog="robustcheck",
        description="Adversarial robustness tests for goal-conditioned RL agents (Fetch tasks).",
    )
    sub = p.add_subparsers(dest="command")

    def add_eval_options(sp: argparse.ArgumentParser) -> None:
        for opt in EVAL_OPTIONS:
            sp.add_argument(f"--{opt.name}", type=opt.type, default=opt.default, help=opt.help)

    sc = sub.add_parser(
        "scan", help="attack an agent with every attack and print the paper's table"
    )
    sc.add_argument(
        "agent",
        nargs="?",
        default=DEFAULT_AGENT,
        help=f"zoo name or checkpoint (default {DEFAULT_AGENT})",
    )
    sc.add_argument("--env", default=None, help="env id (default: the agent's)")
    sc.add_argument("--eps", default="0.1", help="ε values, comma-separated (default 0.1)")
    sc.add_argument(
        "--space", choices=SPACES, default=DEFAULT_SPACE, help="ε space (default %(default)s)"
    )
    sc.add_argument(
        "--target", choices=TARGETS, default="state", help="perturbed input (default state)"
    )
    sc.add_argument(
        "--attack",
        action="append",
        default=None,
        help="attack spec(s) instead of the paper's set (repeatable)",
    )
    sc.add_argument(
        "--json", dest="json_path", default=None, help="write every number to this JSON file"
    )
    sc.add_argument(
        "--plot", dest="plot_path", default=None, help="PNG of return against ε per attack"
    )
    add_eval_options(sc)

    co = sub.add_parser("collect", help="collect an offline dataset (Minari format)")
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

    # Defaults come from TrainConfig: one definition shared by the CLI and the library.
    from robustcheck.algos import ALGOS
    from robustcheck.algos.common import TrainConfig

    t = TrainConfig()
    tr = sub.add_parser("train", help="train an agent offline on a dataset")
    tr.add_argument("--env", required=True, help="Fetch env id, e.g. FetchPush-v4")
    tr.add_argument(
        "--algo",
        default="ddpg",
        help=f"algorithm (default %(default)s): {', '.join(ALGOS)}, or any of them "
        "with +scaa / -simsr+sar",
    )
    tr.add_argument("--dataset", required=True, help="a Minari dataset directory")
    tr.add_argument("--out", required=True, help="checkpoint to write (.safetensors)")
    _schedule_options(tr, t)
    tr.add_argument(
        "--relabel",
        type=float,
        default=t.relabel,
        help="HER relabelling probability (default: the algorithm's)",
    )
    tr.add_argument(
        "--lr-actor", type=float, default=t.lr_actor, help="default: the algorithm's (GoFAR's code)"
    )
    tr.add_argument("--lr-critic", type=float, default=t.lr_critic, help="default: the algorithm's")
    tr.add_argument("--seed", type=int, default=t.seed, help="training seed (default %(default)s)")
    tr.add_argument(
        "--simsr-weight",
        type=float,
        default=1.0,
        help="weight of the SimSR loss on the encoder (-simsr algorithms; default %(default)s)",
    )
    tr.add_argument(
        "--simsr-scale",
        type=float,
        default=1.0,
        help="scale c of SimSR's immediate term, M ← c·|r_i − r_j| + γ·M' (default 1, the "
        "paper's Thm. 1; 1 − γ keeps the fixed point within the cosine distance's range)",
    )
    tr.add_argument(
        "--simsr-joint",
        action="store_true",
        help="add the SimSR loss to the actor's loss (one optimiser; --simsr-weight then "
        "trades them off) instead of a separate Adam step on the encoder",
    )
    _early_stopping_options(tr, t)
    tr.add_argument("--threads", type=THREADS.type, default=THREADS.default, help=THREADS.help)
    tr.add_argument("--resume", action="store_true", help="continue an interrupted run")
    tr.add_argument("--plot", dest="plot_path", default=None, help="PNG of the return per epoch")
    tr.add_argument("--overwrite", action="store_true", help="replace an existing --out")

    from robustcheck.cli_fix import add_fix_parser

    add_fix_parser(sub, add_eval_options)

    rs = sub.add_parser("results", help="scan the whole zoo and write agents/RESULTS.md")
    rs.add_argument("--out", default=None, help="page to write (default agents/RESULTS.md)")
    rs.add_argument("--refresh", action="store_true", help="re-scan even if cached")

    rp = sub.add_parser("reproduce", help="train and scan several seeds (the paper's protocol)")
    rp.add_argument("--env", required=True, help="Fetch env id, e.g. FetchReach-v4")
    rp.add_argument("--algo", default="ddpg", help="algorithm (default %(default)s)")
    _protocol_seeds(rp, "training seeds, one agent each")
    rp.add_argument("--out-dir", required=True, help="datasets, checkpoints and reproduce.json")
    rp.add_argument("--eps", type=float, default=0.1, help="attack ε (default %(default)s)")
    rp.add_argument("--episodes", type=int, default=10, help="test episodes per trained seed")
    rp.add_argument(
        "--data-episodes", type=int, default=2000, help="episodes per dataset (default %(default)s)"
    )
    rp.add_argument(
        "--data-seed", type=int, default=0, help="seed of the shared dataset (default %(default)s)"
    )
    _schedule_options(rp, t)
    rp.add_argument(
        "--eval-critic-updates",
        type=int,
        default=t.eval_critic_updates,
        help="TD updates of the evaluation critic for GCSL/GoFAR (default %(default)s)",
    )
    _early_stopping_options(rp, t, "early stopping per seed, as the zoo")

    z = sub.add_parser(
        "zoo",
        help="list the agent zoo, show one entry (its commands), add a trained agent or remove one",
    )
    z.add_argument(
        "action",
        nargs="?",
        default="list",
        choices=["list", "show", "add", "remove"],
        help="default list",
    )
    z.add_argument("name", nargs="?", help="(show, add, remove) zoo name, e.g. FetchReach-v4/ddpg")
    z.add_argument("checkpoint", nargs="?", help="(add) checkpoint inside the zoo directory")
    _protocol_seeds(z, "(add) seeds of the clean evaluation")
    z.add_argument(
        "--episodes", type=int, default=10, help="(add) episodes per seed (default %(default)s)"
    )
    z.add_argument("--json", dest="json_path", default=None, help="(list) write the manifest")
    return p


COMMANDS = {
    "scan": cmd_scan,
    "collect": cmd_collect,
    "train": cmd_train,
    "fix": cmd_fix,
    "zoo": cmd_zoo,
    "results": cmd_results,
    "reproduce": cmd_reproduce,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``robustcheck`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv:
        argv = ["scan"]
    args = parser.parse_args(argv)
    if args.command is None:
        args = parser.parse_args(["scan", *argv])
    try:
        return COMMANDS[args.command](args, argv)
    except UsageError as e:
        print(f"robustcheck: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = (
            " (continue with the same command and --resume)"
            if args.command
            in (
                "train",
                "fix",
            )
            else ""
        )
        print(f"robustcheck: interrupted{hint}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `robustcheck zoo show NAME | head`: the reader left, not an error
        # Python would complain again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell tool killed by the pipe reports


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
