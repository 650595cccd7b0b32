"""Watching evaluations as they finish: how the pytest plugin reports every evaluation a
test runs, including those made through ``rc.evaluate``, ``rc.robustness_radius`` or a
hypothesis search rather than its ``robustness`` fixture.

This module imports nothing: the plugin subscribes without loading torch.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

_OBSERVERS: list[Callable[[Any], None]] = []


@contextmanager
def observe(callback: Callable[[Any], None]) -> Iterator[None]:
    """Call ``callback(result)`` with every :class:`~robustcheck.evaluation.Result` that a
    top-level :func:`~robustcheck.evaluation.evaluate` call returns inside the block."""
    _OBSERVERS.append(callback)
    try:
        yield
    finally:
        _OBSERVERS.remove(callback)


def notify(result: Any) -> None:
    """Tell every observer about a finished evaluation."""
    for callback in list(_OBSERVERS):
        callback(result)
