"""The one exception type for mistakes a user can fix.

Every check on user input (env ids, attack specs, checkpoints, thresholds, datasets)
raises :class:`UsageError` with a message that names the problem and the fix. The CLI
prints that message alone and exits with code 2; library callers get an ordinary
``ValueError`` subclass.
"""

from __future__ import annotations


class UsageError(ValueError):
    """Bad input from the user: the message names the problem and how to fix it."""


class CheckpointError(UsageError):
    """A checkpoint file is missing, malformed, tampered with, or not a safetensors file."""
