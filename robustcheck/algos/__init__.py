"""Offline GCRL algorithms sharing one training loop (:mod:`robustcheck.algos.common`).

Names: ``ddpg``, ``gcsl``, ``gofar``; each with SimSR on the encoder (``ddpg-simsr``, …);
defended: ``<base>+scaa`` (SCR adversarial augmentation, the paper's Alg. 1) and
``<base>-simsr+sar`` (SimSR with the sensitivity-aware regulariser, Def. 5).
"""

from __future__ import annotations

from typing import Any

from robustcheck.errors import UsageError

BASE_ALGOS = ("ddpg", "gcsl", "gofar")
ALGOS = (*BASE_ALGOS, *(f"{a}-simsr" for a in BASE_ALGOS))
DEFENDED = (*(f"{a}+scaa" for a in BASE_ALGOS), *(f"{a}-simsr+sar" for a in BASE_ALGOS))


def get_algorithm(name: str, simsr_weight: float = 1.0) -> Any:
    """The algorithm factory ``(agent, cfg) -> Algorithm`` for ``name``."""
    from robustcheck.algos.ddpg import DDPG
    from robustcheck.algos.gcsl import GCSL
    from robustcheck.algos.gofar import GoFAR
    from robustcheck.algos.simsr import with_simsr
    from robustcheck.defenses.sar import with_sar
    from robustcheck.defenses.scaa import with_scaa

    base = {"ddpg": DDPG, "gcsl": GCSL, "gofar": GoFAR}
    if name not in ALGOS + DEFENDED:
        raise UsageError(f"unknown algorithm {name!r}: choose one of {', '.join(ALGOS + DEFENDED)}")
    if name.endswith("+scaa"):
        return with_scaa(base[name.removesuffix("+scaa")])
    if name.endswith("-simsr+sar"):
        return with_sar(base[name.removesuffix("-simsr+sar")], weight=simsr_weight)
    if name.endswith("-simsr"):
        return with_simsr(base[name.removesuffix("-simsr")], simsr_weight)
    return base[name]
