"""The ``robustcheck`` command: a thin face over the library, one module per command.

``robustcheck scan | attacks | collect | train | fix | zoo | results | reproduce |
import``. Each command module has ``HELP``, ``add_parser(subparsers)`` and ``run(args,
ctx) -> exit code``. Only the command being run has its parser built and its module imported, so
``robustcheck --help`` and ``--version`` import neither torch nor MuJoCo.

User mistakes print one line naming the problem and the fix and exit with code 2.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import os
import sys
from collections.abc import Iterable, Sequence
from types import ModuleType
from typing import NoReturn

from robustcheck import __version__
from robustcheck.cli.common import Context
from robustcheck.errors import UsageError

COMMANDS: dict[str, str] = {
    "scan": "attack an agent with every attack and print the paper's table",
    "attacks": "list every attack kind with its keys, defaults and meaning",
    "collect": "collect an offline dataset (Minari format)",
    "train": "train an agent offline on a dataset",
    "fix": "harden an agent that fails robustness requirements (SCAA, SAR, SAReg; re-verified)",
    "results": "scan the whole zoo and write agents/RESULTS.md",
    "reproduce": "train and scan several seeds (the paper's protocol)",
    "zoo": "list the agent zoo, show one entry (its commands), add a trained agent or remove one",
    "import": "convert a stable-baselines3 TD3/DDPG/SAC/TQC zip into a robustcheck checkpoint",
}
"""Every command and its one-line help (the module ``robustcheck.cli.<name>`` runs it)."""

MODULES = {"import": "import_agent"}
"""Commands whose module is not named after them (``import`` is a Python keyword)."""

DEFAULT_COMMAND = "scan"
"""What ``robustcheck`` runs with no command (the README's main job)."""

RESUMABLE = ("train", "fix")
"""Commands an interrupted run of which continues with ``--resume``."""


def command_module(name: str) -> ModuleType:
    """The module implementing command ``name``."""
    return importlib.import_module(f"robustcheck.cli.{MODULES.get(name, name)}")


class Parser(argparse.ArgumentParser):
    """argparse with robustcheck's error format: one line naming the problem, exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(full: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser of the ``robustcheck`` command: the commands in ``full``
    (default: all) with every option, the others as one-line entries of ``--help``."""
    wanted = set(COMMANDS if full is None else full)
    p = Parser(
        prog="robustcheck",
        description="Adversarial robustness tests for goal-conditioned RL agents on any "
        f"Gymnasium goal env (the Fetch tasks built in). Without a command: {DEFAULT_COMMAND}.",
    )
    p.add_argument("--version", action="version", version=f"robustcheck {__version__}")
    sub = p.add_subparsers(dest="command", metavar="{" + ",".join(COMMANDS) + "}")
    for name, help_text in COMMANDS.items():
        if name in wanted:
            command_module(name).add_parser(sub)
        else:
            sub.add_parser(name, help=help_text)
    return p


def _which(argv: list[str]) -> str | None:
    """The command an argument list runs (``None`` for ``--help``/``--version`` alone)."""
    if not argv:
        return DEFAULT_COMMAND
    if argv[0] in COMMANDS:
        return argv[0]
    if argv[0] in ("-h", "--help", "--version"):
        return None
    return DEFAULT_COMMAND  # `robustcheck --seeds 0-4`: options of the default command


def _mistyped_command(argv: list[str]) -> str | None:
    """Why a first word that is close to a command's name, and neither a zoo name (they
    have a ``/``) nor a file, is refused rather than scanned as an agent."""
    word = argv[0] if argv else ""
    if not word or word.startswith("-") or word in COMMANDS or "/" in word or "." in word:
        return None
    close = difflib.get_close_matches(word, COMMANDS, n=1, cutoff=0.7)
    if not close or os.path.exists(word):
        return None
    return f"unknown command {word!r} (did you mean {close[0]}?): see robustcheck --help"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``robustcheck`` console script."""
    try:
        return _main(argv)
    except KeyboardInterrupt:  # (during start-up: importing torch, building the parser)
        print("robustcheck: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = _which(argv)
    typo = _mistyped_command(argv)
    if typo:
        print(f"robustcheck: error: {typo}", file=sys.stderr)
        return 2
    if command is not None and (not argv or argv[0] not in COMMANDS):
        argv = [command, *argv]
    parser = build_parser(full=[command] if command else [])
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, or a bad argument (already printed)
        return int(e.code or 0)
    try:
        return int(command_module(args.command).run(args, Context(argv)))
    except UsageError as e:
        print(f"robustcheck: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = " (continue with the same command and --resume)" if command in RESUMABLE else ""
        print(f"robustcheck: interrupted{hint}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `robustcheck zoo show NAME | head`: the reader left, not an error
        # Python would complain again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell tool killed by the pipe reports
