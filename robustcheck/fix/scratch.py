"""An agent's recorded training recipe with some flags replaced: how a defence is trained
from scratch (the paper trains its defended agents so) when fine-tuning cannot fix the
agent, and how the zoo scripts train other seeds of a recipe."""

from __future__ import annotations

import shlex
from collections.abc import Sequence

_PREFIX = ("robustcheck", "train")
_RUN_ONLY = ("--overwrite", "--resume")
"""Flags that change how a run goes, not what it makes (older records had them)."""
_OWN_OUTPUTS = ("--plot",)
"""Flags naming a file the recorded run wrote beside its checkpoint: a new run must not
overwrite it, so they are dropped with their value."""


def recorded_train(command: str | None, overrides: Sequence[str] = ()) -> list[str] | None:
    """The arguments after ``robustcheck train`` of a recorded train ``command`` (an
    agent's ``meta["command"]``, a manifest entry's ``train_command``), each ``--flag
    value`` pair of ``overrides`` replacing the recorded value, or added; ``None`` when
    ``command`` is no ``robustcheck train`` line (a fix, an imported agent, an agent of
    ``robustcheck reproduce``). ``--resume``/``--overwrite`` and ``--plot`` are dropped.

    Example:
        >>> recorded_train("robustcheck train --env FetchReach-v4 --algo gofar --seed 0 "
        ...                "--out a.safetensors --overwrite", ["--algo", "gofar+sareg",
        ...                "--out", "b.safetensors"])
        ['--env', 'FetchReach-v4', '--algo', 'gofar+sareg', '--seed', '0', '--out', 'b.safetensors']
    """
    try:
        words = shlex.split(command or "")
    except ValueError:  # (not a command line robustcheck wrote: unbalanced quotes)
        return None
    if tuple(words[:2]) != _PREFIX:
        return None
    kept: list[str] = []
    for w in words[2:]:
        if kept and kept[-1] in _OWN_OUTPUTS:
            kept.pop()  # the flag and its value
        elif w not in _RUN_ONLY and not w.startswith(tuple(f + "=" for f in _OWN_OUTPUTS)):
            kept.append(w)
    words = kept
    if len(overrides) % 2:
        raise ValueError(f"overrides are --flag value pairs: {list(overrides)}")
    for flag, value in zip(overrides[::2], overrides[1::2], strict=True):
        if flag in words:
            words[words.index(flag) + 1] = value
        else:
            words += [flag, value]
    return words


def from_scratch_command(
    command: str | None, algo: str, out: str, dataset: str | None = None
) -> str | None:
    """The ``robustcheck train`` command that trains ``algo`` (a defended algorithm) from
    scratch with the recipe of the recorded train ``command``, writing ``out`` (on
    ``dataset`` when given: the data the fix found, where the recorded path may be
    relative to another directory or gone); ``None`` without a recorded train command.
    The defence gets ``train``'s own settings (SAReg: ε = 0.1 on the state, κ = 3; SCAA:
    its default attack), not the fix's threat balls, κ or training attacks, which
    ``train`` has no options for."""
    overrides = ["--algo", algo, "--out", out, *(["--dataset", dataset] if dataset else [])]
    words = recorded_train(command, overrides)
    return None if words is None else shlex.join([*_PREFIX, *words])
