"""The one exception type for mistakes a user can fix.

Every check on user input (env ids, attack specs, checkpoints, thresholds, datasets)
raises :class:`UsageError` with a message that names the problem and the fix. The CLI
prints that message alone and exits with code 2; library callers get an ordinary
``ValueError`` subclass.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path


class UsageError(ValueError):
    """Bad input from the user: the message names the problem and how to fix it."""


class CheckpointError(UsageError):
    """A checkpoint file is missing, malformed, tampered with, or not a safetensors file."""


def missing_zoo(path: object, given: str) -> UsageError:
    """The error for a zoo directory a user named (``given``: ``--zoo``, ``$ROBUSTCHECK_ZOO``)
    that is not there: a misspelt zoo would fall through to another zoo's agent of the
    same name. (Here, import-light, so the pytest plugin refuses it at start too.)"""
    what = "is not a directory" if Path(str(path)).exists() else "does not exist"
    return UsageError(
        f"zoo directory {path} ({given}) {what}: give an existing zoo directory "
        "(robustcheck zoo add --zoo DIR makes one)"
    )


def not_a_file(path: str | Path, what: str, fix: str) -> str:
    """The message for an input file that is not there: ``"{what} is a directory: {fix}"``
    or ``"… does not exist: …"`` (a directory named where a file is wanted is not missing).
    """
    state = "is a directory" if Path(path).is_dir() else "does not exist"
    return f"{what} {state}: {fix}"


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """``" Did you mean 'x'?"`` for the closest of ``choices`` to a mistyped ``word``
    (case-insensitive), else ``""``: the end of an unknown-name error.

    Example:
        >>> did_you_mean("scr-pdg", ["scr-pgd", "sa-pgd", "uniform"])
        " Did you mean 'scr-pgd'?"
    """
    folded = {c.lower(): c for c in choices}
    close = difflib.get_close_matches(word.lower(), list(folded), n=1, cutoff=0.75)
    return f" Did you mean {folded[close[0]]!r}?" if close else ""
