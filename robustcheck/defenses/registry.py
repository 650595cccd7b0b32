"""Every algorithm name, defended or not, built into an
:class:`~robustcheck.algos.spec.AlgorithmSpec`.

It lives here, above :mod:`robustcheck.algos`, because defences wrap algorithms: the
imports run one way (``defenses`` → ``algos``), never back.
"""

from __future__ import annotations

from collections.abc import Sequence

from robustcheck.algos.names import BASE_ALGOS, AlgoName
from robustcheck.algos.registry import BASE_SPECS, undefended_spec
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.attacks import Attack
from robustcheck.defenses.sar import with_sar
from robustcheck.defenses.sareg import SAReg
from robustcheck.defenses.scaa import DEFAULT_ATTACK, with_scaa
from robustcheck.errors import UsageError


def get_algorithm(
    name: str | AlgoName,
    simsr_weight: float = 1.0,
    *,
    attacks: Sequence[Attack] = (),
    twins: str = "same",
    beta: float = 1.0,
    sareg: SAReg | None = None,
) -> AlgorithmSpec:
    """The spec of algorithm ``name`` (any of :data:`~robustcheck.algos.names.ALGOS` and
    :data:`~robustcheck.algos.names.DEFENDED`; a :class:`UsageError` for anything else).

    ``simsr_weight`` weighs the SimSR loss; SCAA augments with ``attacks`` (default: the
    paper's SCR-PGD ``<−s, g>``) in the ``twins`` layout; ``beta`` is SAR's trade-off;
    ``sareg`` holds the smoothness regulariser's settings (default
    :class:`~robustcheck.defenses.sareg.SAReg`: ε = 0.1 on the state, κ = 3, SA-DDPG's
    ε schedule).

    Example:
        >>> get_algorithm("gofar-simsr+sar+scaa").name
        'gofar-simsr+sar+scaa'
        >>> get_algorithm("gcsl+sareg+scaa").name
        'gcsl+sareg+scaa'
    """
    parsed = AlgoName.parse(name)
    if "sar" in parsed.defenses:
        spec = with_sar(BASE_SPECS[parsed.base], beta=beta, weight=simsr_weight)
    else:
        spec = undefended_spec(parsed, simsr_weight)
    if "sareg" in parsed.defenses:
        # inside SCAA: the regulariser is a term of the actor loss on whatever batch the
        # base updates on (with SCAA: the clean rows lead the augmented batch)
        spec = spec.wrapped(f"{spec.name}+sareg", sareg or SAReg())
    if "scaa" in parsed.defenses:
        spec = with_scaa(spec, tuple(attacks) or DEFAULT_ATTACK, twins)
    assert spec.name == str(parsed), (spec.name, str(parsed))
    return spec


def fine_tunable(algo: str) -> AlgoName:
    """The parsed name of an agent's algorithm, or a :class:`UsageError` saying that
    robustcheck cannot fine-tune an agent some other tool trained."""
    try:
        return AlgoName.parse(algo)
    except UsageError:
        raise UsageError(
            f"cannot fine-tune an agent trained by {algo!r}: robustcheck trains "
            f"{', '.join(BASE_ALGOS)} (with -simsr); retrain it with `robustcheck train`"
        ) from None


def defended_algorithm(
    algo: str | AlgoName,
    defense: str,
    attacks: Sequence[Attack] = (),
    *,
    twins: str = "same",
    beta: float = 1.0,
    simsr_weight: float = 1.0,
    sareg: SAReg | None = None,
) -> AlgorithmSpec:
    """The spec fine-tuning an agent trained by ``algo`` with ``defense``
    (:meth:`AlgoName.defended <robustcheck.algos.names.AlgoName.defended>`: SCAA keeps a
    SimSR agent's SimSR loss; SAR makes it ``<base>-simsr+sar``; ``sareg``: the smoothness
    regulariser's settings when ``defense`` has it).

    Example:
        >>> defended_algorithm("ddpg-simsr", "scaa+sar").name
        'ddpg-simsr+sar+scaa'
        >>> defended_algorithm("gofar", "sareg").name
        'gofar+sareg'
    """
    parent = algo if isinstance(algo, AlgoName) else fine_tunable(algo)
    name = parent.defended(defense)
    return get_algorithm(name, simsr_weight, attacks=attacks, twins=twins, beta=beta, sareg=sareg)
