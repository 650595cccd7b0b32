"""An agent's recorded training recipe: its settings, which ``fix --from-scratch`` trains
the defence with (the paper trains its defended agents so) when fine-tuning cannot fix
the agent, and its command line with some flags replaced, which a fix that ends not fixed
prints and the zoo scripts train other seeds of a recipe with."""

from __future__ import annotations

import shlex
from collections.abc import Mapping, Sequence
from dataclasses import fields
from typing import Any

from robustcheck.algos.config import TrainConfig
from robustcheck.errors import UsageError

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


SCRATCH_MODES = ("never", "fallback", "only")
"""``FixConfig.from_scratch``: never train the defence from scratch; train it when
fine-tuning ends not fixed; train it instead of fine-tuning."""


def scratch_recipe(meta: Mapping[str, Any], name: str) -> TrainConfig:
    """The training settings an agent robustcheck trained records (``meta["train"]``),
    over the length its run had (``epochs_done``: early stopping ended FetchReach GoFAR
    at epoch 23 of 100): what ``fix --from-scratch`` trains the defended algorithm with,
    so it trains as long as the agent it replaces did, SAReg's ε schedule scaled to that.
    (Over the full 100, Reach GoFAR + SAReg was judged only from epoch 76, long after the
    plain run had stopped, and lost its clean return at κ = 3 and at κ = 0.3 alike.)
    Raises :class:`UsageError` naming why there is none: an agent a fix made (its
    settings are a fine-tuning's), an imported one, or one from before the record.

    Example:
        >>> scratch_recipe({"train": {"epochs": 50, "patience": 10}}, "a").patience
        10
        >>> scratch_recipe({"train": {"epochs": 100}, "epochs_done": 23}, "a").epochs
        23
        >>> scratch_recipe({"source": {"kind": "stable-baselines3"}}, "m.zip")
        Traceback (most recent call last):
        ...
        robustcheck.errors.UsageError: m.zip records no training recipe (...): ...
    """
    if meta.get("fix"):
        parent = (meta.get("parent") or {}).get("name") or "the agent it came from"
        raise UsageError(
            f"{name} was made by a fix, whose training is a fine-tuning, not a recipe: "
            f"fix {parent} with --from-scratch instead"
        )
    recorded = meta.get("train")
    if meta.get("source") or not isinstance(recorded, Mapping):
        raise UsageError(
            f"{name} records no training recipe (robustcheck did not train it): "
            "--from-scratch retrains an agent robustcheck trained; drop it"
        )
    known = {f.name for f in fields(TrainConfig)}
    settings = {k: v for k, v in recorded.items() if k in known}
    ran = meta.get("epochs_done")
    if isinstance(ran, int) and 0 < ran < int(settings.get("epochs", ran + 1)):
        settings["epochs"] = ran
    try:
        return TrainConfig(**settings)
    except (TypeError, ValueError, UsageError) as e:
        raise UsageError(f"{name}'s recorded training settings are unreadable ({e})") from None
