"""The one exception type for mistakes a user can fix.

Every check on user input (env ids, attack specs, checkpoints, thresholds, datasets)
raises :class:`UsageError` with a message that names the problem and the fix. The CLI
prints that message alone and exits with code 2; library callers get an ordinary
``ValueError`` subclass.
"""

from __future__ import annotations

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
