"""Evaluation options shared by the CLI and the pytest plugin: one definition per option.

This module imports nothing heavy; the pytest plugin reads it at collection time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

TARGETS = ("state", "goal", "both")
"""What an attack perturbs: the state, the goal, or both."""
SPACES = ("norm", "raw")
"""Where ε is measured: the agent's normalised input, or raw observation units."""
DEFAULT_SPACE = "norm"
"""The paper's ``o0`` space, chosen by measurement against its Table 1 (docs/model.md)."""


def int_list(text: str) -> list[int]:
    """``"0,1,2"`` or ``"0-4"`` → a list of ints."""
    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part[1:]:
            lo, hi = part.split("-", 1) if not part.startswith("-") else (part, part)
            out.extend(range(int(lo), int(hi) + 1))
        else:
            out.append(int(part))
    return out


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


EVAL_OPTIONS: tuple[Option, ...] = (
    Option("episodes", int, 10, "test episodes per evaluation seed (the paper: 10)"),
    Option("seeds", int_list, [0], "evaluation seeds, e.g. 0,1,2 or 0-4 (each gives its episodes)"),
    Option("workers", int, 0, "threads stepping the envs (0: one per core)"),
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
    int,
    0,
    "torch threads for training (0: torch's default); the same count gives the same weights",
)
"""``train`` and ``fix``: plain updates run 1.3-1.8x faster on 2 threads than on 1, SCAA and
SAR updates (small attack ops) not at all (``benchmarks/bench_train.py``)."""


def option(name: str) -> Option:
    """The shared option called ``name``."""
    return next(o for o in EVAL_OPTIONS if o.name == name)
