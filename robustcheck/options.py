"""Evaluation options shared by the CLI and the pytest plugin: one definition per option.

This module imports nothing heavy; the pytest plugin reads it at collection time.
"""

from __future__ import annotations

import argparse
import json
import numbers
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from robustcheck.errors import UsageError

TARGETS = ("state", "goal", "both")
"""What an attack perturbs: the state, the goal, or both."""
SPACES = ("norm", "raw")
"""Where ε is measured: the agent's normalised input, or raw observation units."""
UPDATES = ("sign", "grad")
"""A gradient attack's step: ℓ∞ sign steps, or the plain gradient step of the paper's Def. 4."""
COLUMN_SETS = ("stated", "traced")
"""What the paper's SCR columns perturb in a scan: ``stated``, what its text says (every
column on the scan's target); ``traced``, where its Table 1 numbers trace to in its
appendix table (:data:`robustcheck.attacks.kinds.TRACED`)."""
DEFAULT_SPACE = "norm"
"""The paper's ``o0`` space, chosen by measurement against its Table 1 (docs/model.md)."""


MAX_SEEDS = 10_000
"""The most seeds one option may name: a typo like ``0-100000000`` is refused, not run."""


class OptionError(ValueError, argparse.ArgumentTypeError):
    """A bad option value; argparse prints its message, the plugin turns it into a usage
    error."""


def int_list(text: str) -> list[int]:
    """``"0,1,2"`` or ``"0-4"`` → a list of distinct ints ≥ 0 (seeds), or an
    :class:`OptionError` naming what is wrong.

    Example:
        >>> int_list("0-2,5")
        [0, 1, 2, 5]
        >>> int_list("5-1")
        Traceback (most recent call last):
        ...
        robustcheck.options.OptionError: the range 5-1 is empty: write LO-HI with LO ≤ HI
    """
    out: list[int] = []
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) > 1 and not all(parts):  # ("0,,1" or "0,": a slip, not seeds 0 and 1)
        raise OptionError(f"{text!r} has an empty item: write seeds as 0,1,2 or 0-4")
    for part in parts:
        if not part:
            continue
        lo_text, dash, hi_text = part.partition("-")
        try:
            lo, hi = int(lo_text), int(hi_text) if dash else int(lo_text)
        except ValueError:
            raise OptionError(
                f"{part!r} is not a seed or a range: write seeds ≥ 0 as 0,1,2 or 0-4"
            ) from None
        if hi < lo:
            raise OptionError(f"the range {part} is empty: write LO-HI with LO ≤ HI")
        if len(out) + hi - lo + 1 > MAX_SEEDS:
            raise OptionError(f"{text!r} names more than {MAX_SEEDS} seeds: name fewer")
        out.extend(range(lo, hi + 1))
    if not out:
        raise OptionError(f"no seeds in {text!r}: write seeds ≥ 0 as 0,1,2 or 0-4")
    if len(set(out)) != len(out):
        raise OptionError(f"{text!r} names a seed twice: name each seed once")
    return out


def check_seeds(seeds: object, what: str = "seeds") -> list[int]:
    """The library's ``seeds=`` argument as a list of distinct ints ≥ 0, else a
    :class:`~robustcheck.errors.UsageError` naming the fix: a sequence of whole numbers,
    one seed (``3``), or the command line's text (``"0-4"``), as the pytest marker takes.

    Example:
        >>> check_seeds((0, 1)), check_seeds("0-2"), check_seeds(3)
        ([0, 1], [0, 1, 2], [3])
    """
    if isinstance(seeds, str):
        try:
            return int_list(seeds)
        except OptionError as e:
            raise UsageError(f"{what}: {e}") from None
    if isinstance(seeds, numbers.Integral) and not isinstance(seeds, bool):
        seeds = [seeds]
    if not isinstance(seeds, Iterable):
        raise UsageError(f"{what} must be a sequence of seeds ≥ 0 (e.g. [0, 1] or '0-4'), "
                         f"got {seeds!r}")  # fmt: skip
    out = []
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, numbers.Integral) or int(s) < 0:
            raise UsageError(f"{what} are whole numbers ≥ 0: {s!r} is not one")
        out.append(int(s))
    if not out:
        raise UsageError(f"give at least one of the {what}")
    if len(set(out)) != len(out):
        raise UsageError(f"{what} {out} name a seed twice: name each seed once")
    return out


def check_count(value: object, what: str, low: int = 1) -> int:
    """A whole-number argument ≥ ``low`` (``episodes=``), else a
    :class:`~robustcheck.errors.UsageError` (``2.5``, ``"2"`` and ``True`` are not counts)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise UsageError(f"{what} must be a whole number ≥ {low}, got {value!r}")
    return int(value)


def int_at_least(low: int) -> Callable[[str], int]:
    """A parser of integers ≥ ``low`` that raises an :class:`OptionError` naming the bound.

    Example:
        >>> int_at_least(1)("3")
        3
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise OptionError(f"{text!r} is not an integer") from None
        if value < low:
            raise OptionError(f"{value} must be ≥ {low}")
        return value

    return parse


positive_int = int_at_least(1)
"""Episodes, sizes: an integer ≥ 1."""
count = int_at_least(0)
"""Workers, threads (``0``: the default): an integer ≥ 0."""


def env_kwargs(text: str) -> dict[str, Any]:
    """``--env-kwargs``: a JSON object of ``gym.make`` keyword arguments, or an
    :class:`OptionError` naming what is wrong.

    Example:
        >>> env_kwargs('{"continuing_task": false}')
        {'continuing_task': False}
        >>> env_kwargs("continuing_task=false")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        robustcheck.options.OptionError: --env-kwargs takes a JSON object ... (not JSON)
    """
    try:
        value = json.loads(text)
    except (TypeError, ValueError):
        value = None
        why = "not JSON"
    else:
        why = f"a JSON {type(value).__name__}, not an object"
    if not isinstance(value, dict):
        raise OptionError(
            "--env-kwargs takes a JSON object of make() keyword arguments, e.g. "
            f"'{{\"continuing_task\": false}}'; got {text!r} ({why})"
        )
    return value


ENV_KWARGS_HELP = (
    "JSON object of gym.make keyword arguments for --env, e.g. "
    "'{\"continuing_task\": false}' (default: those the agent or the dataset records, "
    "else the registered ones)"
)
"""Help text of ``--env-kwargs`` (every command that makes an env)."""


def seeds_text(seeds: Sequence[int]) -> str:
    """The inverse of :func:`int_list` for printing: ``[0, 1, 2]`` → ``"0-2"``.

    Example:
        >>> seeds_text([100, 101, 102]), seeds_text([0, 2])
        ('100-102', '0,2')
    """
    seeds = list(seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


@dataclass(frozen=True)
class Option:
    """One evaluation option: ``--<name>`` on the CLI, ``--robustcheck-<name>`` in pytest."""

    name: str
    """Option name (kebab-case)."""
    type: Callable[[str], Any]
    """Parser from the command-line string."""
    default: Any
    """Value when nothing sets it."""
    help: str
    """One-line help text."""

    @property
    def dest(self) -> str:
        return self.name.replace("-", "_")

    @property
    def shown_default(self) -> str:
        """The default as a user writes it (``[0, 1]`` → ``0,1``; ``""`` for none)."""
        d = self.default
        return ",".join(map(str, d)) if isinstance(d, list) else str(d)


EVAL_OPTIONS: tuple[Option, ...] = (
    Option("episodes", positive_int, 10, "test episodes per evaluation seed (the paper: 10)"),
    Option("seeds", int_list, [0], "evaluation seeds, e.g. 0,1,2 or 0-4 (each gives its episodes)"),
    Option("workers", count, 0, "threads stepping the envs (0: one per core)"),
    Option("device", str, "cpu", "torch device for the agent and the attacks (cpu, cuda, cuda:N)"),
    Option(
        "zoo",
        str,
        "",
        "zoo directory searched first (then $ROBUSTCHECK_ZOO, a checkout's agents/, the "
        "packaged agents)",
    ),
)


THREADS = Option(
    "threads",
    count,
    0,
    "torch threads for training (0: torch's default); the same count gives the same weights",
)
"""``train`` and ``fix``: plain updates run 1.3-1.8x faster on 2 threads than on 1, SCAA and
SAR updates (small attack ops) not at all (``benchmarks/bench_train.py``)."""


def option(name: str) -> Option:
    """The shared option called ``name``."""
    return next(o for o in EVAL_OPTIONS if o.name == name)
