"""One row of a training log per epoch (:class:`EpochRow`) and its CSV/JSON form.

The serialised columns are ``epoch, <losses>, train_s, eval_return, eval_success,
eval_distance`` and, for ``robustcheck fix``, ``req0_return, req1_return, …``: the keys
every log and resume state written so far uses, so those stay readable and resumable.
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robustcheck.checkpoint import atomic_write_bytes

_REQ = re.compile(r"req(\d+)_return")
_EVALS = ("eval_return", "eval_success", "eval_distance", "margin")


@dataclass
class EpochRow:
    """What one epoch did: its mean losses, its wall time and the evaluations callbacks
    recorded into it after the epoch.

    Example:
        >>> row = EpochRow(0, {"actor_loss": 0.5}, train_s=1.0, eval_return=3.0)
        >>> row.to_dict()
        {'epoch': 0, 'actor_loss': 0.5, 'train_s': 1.0, 'eval_return': 3.0}
        >>> EpochRow.from_dict(row.to_dict()) == row
        True
    """

    epoch: int
    """0-based index of the epoch."""
    losses: dict[str, float] = field(default_factory=dict)
    """Mean of each loss the algorithm reported over the epoch's updates."""
    train_s: float | None = None
    """Seconds the epoch's updates took (evaluation not included)."""
    eval_return: float | None = None
    """Mean discounted return of the clean evaluation after the epoch."""
    eval_success: float | None = None
    """Success rate of that evaluation (final step)."""
    eval_distance: float | None = None
    """Mean final distance to the goal of that evaluation."""
    req_returns: list[float] = field(default_factory=list)
    """``robustcheck fix``: the mean return under each requirement's attack, in order."""
    margin: float | None = None
    """``robustcheck fix``: the epoch's smallest margin over the thresholds it is selected
    by (the clean floor included), in return units; ``≥ 0``: every requirement holds there."""

    def to_dict(self) -> dict[str, Any]:
        """The row as the CSV/JSON logs and checkpoint metadata hold it (unset fields
        left out)."""
        out: dict[str, Any] = {"epoch": self.epoch, **self.losses}
        if self.train_s is not None:
            out["train_s"] = self.train_s
        for key in _EVALS:
            value = getattr(self, key)
            if value is not None:
                out[key] = value
        out.update({f"req{i}_return": v for i, v in enumerate(self.req_returns)})
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> EpochRow:
        """A row read back from a log or a resume state (:meth:`to_dict`'s inverse)."""
        row = cls(int(d["epoch"]))
        reqs: dict[int, float] = {}
        for key, value in d.items():
            match = _REQ.fullmatch(key)
            if key == "epoch":
                pass
            elif match:
                reqs[int(match.group(1))] = value
            elif key == "train_s":
                row.train_s = value
            elif key in _EVALS:
                setattr(row, key, value)
            else:
                row.losses[key] = value
        row.req_returns = [reqs[i] for i in sorted(reqs)]
        return row


def write_log(out: Path, log: Sequence[EpochRow]) -> None:
    """``<out>.log.json`` and ``<out>.log.csv`` (atomically), one row per epoch."""
    rows = [row.to_dict() for row in log]
    atomic_write_bytes(out.with_name(out.name + ".log.json"), json.dumps(rows, indent=1).encode())
    keys = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic_write_bytes(out.with_name(out.name + ".log.csv"), buf.getvalue().encode())
