"""Offline GCRL algorithms sharing one training loop (:mod:`robustcheck.algos.common`).

Names: ``ddpg``, ``gcsl``, ``gofar``; each with SimSR on the encoder (``ddpg-simsr``, …);
defended: ``<base>+scaa`` (SCR adversarial augmentation, the paper's Alg. 1),
``<base>-simsr+sar`` (SimSR with the sensitivity-aware regulariser, Def. 5) and
``<base>-simsr+sar+scaa`` (both: the paper's ARTs).
"""

from __future__ import annotations

from typing import Any

from robustcheck.errors import UsageError

BASE_ALGOS = ("ddpg", "gcsl", "gofar")
ALGOS = (*BASE_ALGOS, *(f"{a}-simsr" for a in BASE_ALGOS))
DEFENDED = (
    *(f"{a}+scaa" for a in BASE_ALGOS),
    *(f"{a}-simsr+sar" for a in BASE_ALGOS),
    *(f"{a}-simsr+scaa" for a in BASE_ALGOS),
    *(f"{a}-simsr+sar+scaa" for a in BASE_ALGOS),
)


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
        return with_scaa(get_algorithm(name.removesuffix("+scaa"), simsr_weight))
    if name.endswith("-simsr+sar"):
        return with_sar(base[name.removesuffix("-simsr+sar")], weight=simsr_weight)
    if name.endswith("-simsr"):
        return with_simsr(base[name.removesuffix("-simsr")], simsr_weight)
    return base[name]


DEFENSES = ("scaa", "sar", "scaa+sar")
"""What ``robustcheck fix`` can compose onto an agent's algorithm: SCAA (Alg. 1), SAR on
the SimSR loss (Def. 5), or both (the paper's ARTs on a SimSR agent)."""


def base_of(algo: str) -> tuple[str, bool]:
    """``"gofar-simsr+sar"`` → ``("gofar", True)``: the base algorithm and whether the
    agent was trained with a SimSR loss (defence suffixes dropped)."""
    name = algo.split("+", 1)[0]
    simsr = name.endswith("-simsr")
    base = name.removesuffix("-simsr")
    if base not in BASE_ALGOS:
        raise UsageError(
            f"cannot fine-tune an agent trained by {algo!r}: robustcheck trains "
            f"{', '.join(BASE_ALGOS)} (with -simsr); retrain it with `robustcheck train`"
        )
    return base, simsr


def defended_algorithm(
    algo: str,
    defense: str,
    attacks: Any = None,
    *,
    twins: str = "same",
    beta: float = 1.0,
    simsr_weight: float = 1.0,
) -> tuple[Any, str]:
    """The factory fine-tuning an agent trained by ``algo`` with ``defense``, and its name.

    SCAA wraps the agent's own algorithm (a SimSR agent keeps its SimSR loss); SAR makes it
    ``<base>-simsr+sar`` (the reward-difference term replaced by SAR).
    """
    from robustcheck.defenses.scaa import DEFAULT_ATTACK, with_scaa

    if defense not in DEFENSES:
        raise UsageError(f"unknown defence {defense!r}: choose auto, {', '.join(DEFENSES)}")
    base, simsr = base_of(algo)
    if "sar" in defense.split("+"):
        from robustcheck.defenses.sar import with_sar

        factory = with_sar(get_algorithm(base), beta=beta, weight=simsr_weight)
        name = f"{base}-simsr+sar"
    else:
        factory = get_algorithm(f"{base}-simsr" if simsr else base, simsr_weight)
        name = f"{base}-simsr" if simsr else base
    if "scaa" in defense.split("+"):
        factory = with_scaa(factory, attacks or DEFAULT_ATTACK, twins)
        name += "+scaa"
    return factory, name
