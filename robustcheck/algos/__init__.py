"""Offline GCRL algorithms sharing one training loop (:mod:`robustcheck.algos.common`).

Names: ``ddpg``, ``gcsl``, ``gofar``, and each with SimSR on the encoder:
``ddpg-simsr``, ``gcsl-simsr``, ``gofar-simsr``.
"""

from __future__ import annotations

from typing import Any

from robustcheck.errors import UsageError

BASE_ALGOS = ("ddpg", "gcsl", "gofar")
ALGOS = (*BASE_ALGOS, *(f"{a}-simsr" for a in BASE_ALGOS))


def get_algorithm(name: str, simsr_weight: float = 1.0) -> Any:
    """The algorithm factory ``(agent, cfg) -> Algorithm`` for ``name``."""
    from robustcheck.algos.ddpg import DDPG
    from robustcheck.algos.gcsl import GCSL
    from robustcheck.algos.gofar import GoFAR
    from robustcheck.algos.simsr import with_simsr

    base = {"ddpg": DDPG, "gcsl": GCSL, "gofar": GoFAR}
    if name not in ALGOS:
        raise UsageError(f"unknown algorithm {name!r}: choose one of {', '.join(ALGOS)}")
    if name.endswith("-simsr"):
        return with_simsr(base[name.removesuffix("-simsr")], simsr_weight)
    return base[name]
