"""Offline GCRL algorithms sharing one training loop (:mod:`robustcheck.algos.common`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from robustcheck.errors import UsageError


def get_algorithm(name: str) -> Callable[..., Any]:
    """The algorithm class for ``name`` (``ddpg``, ``gcsl``, ``gofar``)."""
    from robustcheck.algos.ddpg import DDPG
    from robustcheck.algos.gcsl import GCSL
    from robustcheck.algos.gofar import GoFAR

    algos: dict[str, Callable[..., Any]] = {"ddpg": DDPG, "gcsl": GCSL, "gofar": GoFAR}
    if name not in algos:
        raise UsageError(f"unknown algorithm {name!r}: choose one of {', '.join(algos)}")
    return algos[name]
