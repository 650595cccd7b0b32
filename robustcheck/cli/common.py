"""What every command shares: the console, progress, option groups, output checks.

Nothing heavy is imported here: building the parser (``robustcheck --help``) stays fast.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from robustcheck.errors import UsageError
from robustcheck.options import ENV_KWARGS_HELP, EVAL_OPTIONS, THREADS, env_kwargs, option
from robustcheck.paths import check_writable

# Flags that change how a run starts, not what it makes: a resumed run equals an
# uninterrupted one (tested), so the recorded recipe is the from-scratch command.
_NOT_RECIPE = ("--resume", "--overwrite")


def command_line(argv: Sequence[str]) -> str:
    """The command that makes this output from scratch, as written into its metadata.

    Example:
        >>> command_line(["train", "--env", "FetchPush-v4", "--resume", "--out", "a b"])
        "robustcheck train --env FetchPush-v4 --out 'a b'"
    """
    return "robustcheck " + " ".join(shlex.quote(a) for a in argv if a not in _NOT_RECIPE)


@dataclass
class Context:
    """What a command's ``run`` gets besides its arguments."""

    argv: list[str]
    """The command line as given (after ``robustcheck``)."""

    @property
    def command(self) -> str:
        """The from-scratch recipe of this run (:func:`command_line`)."""
        return command_line(self.argv)

    @property
    def console(self) -> Any:
        """A rich console on stderr (stdout stays for machine-readable output)."""
        return console()

    def progress(self) -> Any:
        """A progress bar (see :func:`progress`)."""
        return progress()


def console() -> Any:
    """A rich console on stderr."""
    from rich.console import Console

    return Console(stderr=True)


def plain(text: str) -> str:
    """Docstring text for the terminal: ``code`` marks dropped (``x`` → x).

    Example:
        >>> plain("``eps_goal`` sets ``x + U(−ε, ε)``")
        'eps_goal sets x + U(−ε, ε)'
    """
    return text.replace("``", "")


def print_wide(table: Any, width: int = 120, stderr: bool = True) -> None:
    """Print a rich table without wrapping its cells (attack specs, agent names), whatever
    width a pipe reports; on stderr, or stdout for a command's main output."""
    from rich.console import Console

    Console(stderr=stderr, width=max(width, Console(stderr=stderr).width)).print(table)


def progress() -> Any:
    """A rich progress bar on a terminal; plain timestamped lines in a log file (a bar
    redrawn into a file shows nothing until it ends, and background jobs log to files)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    out = console()
    if not out.is_terminal:
        return LogProgress(out)
    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[info]}"),
        console=out,
        transient=False,
    )
    return LazyProgress(bar)


class LazyProgress:
    """A rich progress bar that appears with the first step of work: a command that
    stops on bad input before any work (the library validates first) shows no bar."""

    def __init__(self, bar: Any):
        self.bar, self.started = bar, False

    def __enter__(self) -> LazyProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.started:
            self.bar.stop()

    def add_task(self, description: str, total: float | None = None, **fields: Any) -> int:
        return int(self.bar.add_task(description, total=total, **fields))

    def _start(self) -> None:
        if not self.started:
            self.bar.start()
            self.started = True

    def advance(self, task_id: int, advance: float = 1) -> None:
        self._start()
        self.bar.advance(task_id, advance)

    def update(self, task_id: int, completed: float | None = None, **fields: Any) -> None:
        self._start()
        self.bar.update(task_id, completed=completed, **fields)


class LogProgress:
    """The part of rich's ``Progress`` API robustcheck uses, as one line per step of at
    least ``every`` seconds (and at the end)."""

    def __init__(self, console: Any, every: float = 30.0):
        self.console, self.every, self.clock = console, every, time.monotonic
        self.tasks: dict[int, dict[str, Any]] = {}

    def __enter__(self) -> LogProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        for task_id, t in self.tasks.items():
            # a task that never moved (bad input, stopped before any work) prints nothing
            if t["printed"] != t["completed"] and t["completed"]:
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

    def update(
        self,
        task_id: int,
        completed: float | None = None,
        total: float | None = None,
        **fields: Any,
    ) -> None:
        t = self.tasks[task_id]
        if completed is not None:
            t["completed"] = completed
        if total is not None:  # (a fix's training from scratch runs longer than its budget)
            t["total"] = total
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


# -- option groups ------------------------------------------------------------------------------
def add_eval_options(p: argparse.ArgumentParser) -> None:
    """``--episodes --seeds --workers --device --zoo``: shared with the pytest plugin."""
    for opt in EVAL_OPTIONS:
        shown = f" (default {opt.shown_default})" if opt.shown_default else ""
        p.add_argument(f"--{opt.name}", type=opt.type, default=opt.default, help=opt.help + shown)


def add_env_options(
    p: argparse.ArgumentParser, *, required: bool = False, help: str | None = None
) -> None:
    """``--env ID --env-kwargs JSON``: any Gymnasium goal env and its make kwargs."""
    p.add_argument(
        "--env",
        required=required,
        default=None,
        help=help or "goal env id, e.g. FetchPush-v4 or PointMaze_UMaze-v3",
    )
    p.add_argument(
        "--env-kwargs", dest="env_kwargs", type=env_kwargs, default=None, help=ENV_KWARGS_HELP
    )


def env_task(env_id: str, kwargs: Mapping[str, Any] | None) -> Any:
    """``--env``/``--env-kwargs`` checked (one clear error before any work): the env id
    when there are no kwargs (what the commands have always passed down), else its
    :class:`~robustcheck.envs.GoalTask`."""
    from robustcheck.envs import check_env_id, goal_task

    if not kwargs:
        return check_env_id(env_id)
    return goal_task(env_id, kwargs)


def add_threads(p: argparse.ArgumentParser) -> None:
    """``--threads``: torch's intra-op threads for training."""
    p.add_argument("--threads", type=THREADS.type, default=THREADS.default, help=THREADS.help)


def add_schedule_options(p: argparse.ArgumentParser, defaults: Any, epochs: bool = True) -> None:
    """``[--epochs] --cycles --batches --batch-size``, defaulting to ``defaults`` (a
    TrainConfig or a FixConfig, whose budget replaces the epochs)."""
    if epochs:
        p.add_argument(
            "--epochs", type=int, default=defaults.epochs, help="epochs (default %(default)s)"
        )
    for flag, default, what in (
        ("--cycles", defaults.cycles, "cycles per epoch"),
        ("--batches", defaults.batches, "updates per cycle"),
        ("--batch-size", defaults.batch_size, "minibatch"),
    ):
        p.add_argument(flag, type=int, default=default, help=f"{what} (default %(default)s)")


def add_optimiser_options(p: argparse.ArgumentParser, defaults: Any) -> None:
    """``--relabel --lr-actor --lr-critic``, defaulting to the TrainConfig ``defaults``
    (``None``: the algorithm's own; ``train`` and ``reproduce``)."""
    for flag, default, what in (
        ("--relabel", defaults.relabel, "HER relabelling probability"),
        ("--lr-actor", defaults.lr_actor, "actor learning rate"),
        ("--lr-critic", defaults.lr_critic, "critic learning rate"),
    ):
        p.add_argument(flag, type=float, default=default, help=f"{what} (default: the algorithm's)")


def add_protocol_seeds(p: argparse.ArgumentParser, what: str) -> None:
    """``--seeds``, defaulting to the paper's protocol (seeds 0-4)."""
    p.add_argument(
        "--seeds", type=option("seeds").type, default=[0, 1, 2, 3, 4], help=f"{what} (default 0-4)"
    )


def add_ray_option(p: argparse.ArgumentParser, what: str, unit: str = "one per agent") -> None:
    """``--ray [ADDRESS]``: ``what`` as Ray tasks, ``unit`` (``None``: off; ``""``: a
    local Ray; else the cluster's address)."""
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help=f"{what} as Ray tasks, {unit}: on the cluster at ADDRESS (auto, "
        "ray://HEAD:10001), or a local Ray when none is given (the ray extra)",
    )


def add_one_pass_option(p: argparse.ArgumentParser) -> None:
    """``--one-pass``: each agent's whole table in one lockstep pass
    (:func:`~robustcheck.evaluation.evaluate_many`)."""
    p.add_argument(
        "--one-pass",
        action="store_true",
        help="step each agent's whole table in one lockstep pass (the same numbers; no "
        "faster on 2 cores, more envs per step for more cores)",
    )


def add_early_stopping_options(
    p: argparse.ArgumentParser, defaults: Any, what: str = "early stopping"
) -> None:
    """``--eval-episodes/--patience/--min-epochs``, defaulting to the TrainConfig ``defaults``."""
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=defaults.eval_episodes,
        help="clean evaluation episodes after each epoch (default %(default)s)",
    )
    p.add_argument(
        "--patience",
        type=int,
        default=defaults.patience,
        help=f"{what}: epochs without a better eval return (0: off)",
    )
    p.add_argument(
        "--min-epochs",
        type=int,
        default=defaults.min_epochs,
        help="early stopping never stops before this epoch",
    )


def add_outputs(p: argparse.ArgumentParser, json_help: str, plot_help: str | None) -> None:
    """``--json PATH`` (and ``--plot PATH`` when ``plot_help``)."""
    p.add_argument("--json", dest="json_path", default=None, help=json_help)
    if plot_help:
        p.add_argument("--plot", dest="plot_path", default=None, help=plot_help)


_OUTPUT_KINDS = {"--json": "json", "--plot": "png"}


def check_output(path: str | Path | None, flag: str) -> None:
    """Refuse an output path that cannot be written, before any work
    (:func:`~robustcheck.paths.check_writable`), or an existing file that is not an
    earlier output of the same kind (a ``--json`` never replaces a checkpoint); a
    ``--plot`` without matplotlib."""
    if not path:
        return
    if flag == "--plot":  # (not after an hour of training)
        from robustcheck.plots import pyplot

        pyplot()
    target = check_writable(path, flag)
    kind = _OUTPUT_KINDS.get(flag)
    if target.exists() and kind is not None and not _is_kind(target, kind):
        raise UsageError(
            f"{flag} {path} exists and is not a {kind.upper()} file: robustcheck replaces only "
            "its own earlier outputs; choose another path"
        )


def check_outputs(*given: tuple[str | Path | None, str]) -> None:
    """:func:`check_output` of each ``(path, flag)``, and refuse two flags that name one
    file (the second write would replace the first: ``--json x --plot x``)."""
    seen: dict[Path, str] = {}
    for path, flag in given:
        if not path:
            continue
        key = Path(path).resolve()
        if key in seen:
            raise UsageError(f"{seen[key]} and {flag} both name {path}: give each its own file")
        seen[key] = flag
        check_output(path, flag)


def _is_kind(path: Path, kind: str) -> bool:
    head = path.open("rb").read(8)
    if kind == "png":
        return head == b"\x89PNG\r\n\x1a\n"
    try:
        json.loads(path.read_text())
    except (UnicodeDecodeError, ValueError):
        return False
    return True


def set_threads(n: int) -> None:
    """``--threads``: torch's intra-op threads (0 leaves torch's default)."""
    if n < 0:
        raise UsageError(f"--threads must be ≥ 0, got {n}")
    if n:
        import torch

        torch.set_num_threads(n)


def zoo_of(args: argparse.Namespace, create: bool = False) -> Any:
    """The :class:`~robustcheck.zoo.Zoo` a command searches: ``--zoo`` first, then the
    default search path (``create``: ``--zoo`` may be a directory not made yet)."""
    from robustcheck.zoo import Zoo

    return Zoo.discover(getattr(args, "zoo", None) or None, create=create)


C = TypeVar("C")


def config_from_args(cls: type[C], args: argparse.Namespace, **renamed: str) -> C:
    """Build the frozen config dataclass ``cls`` from parsed arguments: each field from the
    argument of the same name (``renamed`` maps a field to another argument's dest); fields
    the command line does not offer keep their defaults. One definition of the mapping
    for every command."""
    given = vars(args)
    kwargs = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        dest = renamed.get(f.name, f.name)
        if dest in given:
            value = given[dest]
            # argparse gives lists (or None for an unused repeatable flag); configs hold tuples
            kwargs[f.name] = tuple(value or ()) if isinstance(f.default, tuple) else value
    return cls(**kwargs)


def add_expert_exploration(p: argparse.ArgumentParser) -> None:
    """``--expert-noise --expert-random``: the scripted expert explores like a trained
    DDPG+HER agent collecting data (``collect`` and ``reproduce``)."""
    p.add_argument(
        "--expert-noise",
        type=float,
        default=0.0,
        metavar="SIGMA",
        help="std of Gaussian noise on the expert's actions, as a trained DDPG+HER agent "
        "explores (HER: 0.2; default 0: the noiseless script)",
    )
    p.add_argument(
        "--expert-random",
        type=float,
        default=0.0,
        metavar="P",
        help="per-step probability that an expert action is replaced by a uniform random "
        "one (HER: 0.3; default 0)",
    )
