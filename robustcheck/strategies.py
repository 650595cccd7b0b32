"""Hypothesis strategies over attack configurations, ordered for shrinking.

Hypothesis shrinks integers toward 0 and ``sampled_from`` toward its first element. The
strategies here lean on that so a failing robustness property shrinks to the *mildest*
attack at the *smallest* ε that still breaks the agent:

* ε is drawn as an integer index on a fixed grid ``lo, lo + step, …, hi``, so it shrinks
  toward ``lo`` and the reported ε is a round grid value (``0.08``, not ``0.0791…``);
* kinds are drawn mildest first (``uniform`` → ``sa-fgsm`` → ``sa-pgd`` → ``scr-fgsm`` →
  ``scr-pgd``), targets ``state`` → ``goal`` → ``both``, negatives in
  :data:`robustcheck.attacks.NEGATIVES` order (``-s+g`` → ``s-g`` → ``-s-g``), whatever
  order they are passed in;
* the kind is drawn before ε, so a milder kind is preferred over a smaller ε.

Importing this module registers two settings profiles for slow RL properties (each
example runs real MuJoCo episodes): ``robustcheck`` and ``robustcheck-fast``. It does not
load either: call :func:`load_profile` (e.g. in a ``conftest.py``), or pass a profile to
``@settings(settings.get_profile("robustcheck"))`` on one test.

Example:
    >>> from hypothesis import find
    >>> from robustcheck.strategies import attacks
    >>> a = find(attacks(), lambda a: a.eps >= 0.1)
    >>> str(a)
    'uniform(eps=0.1, target=state)'
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from hypothesis import settings
from hypothesis import strategies as st

from robustcheck.attacks import (
    NEGATIVES,
    SAFGSM,
    SAPGD,
    SCRFGSM,
    SCRPGD,
    SPACES,
    TARGETS,
    Attack,
    Uniform,
)
from robustcheck.attacks.kinds import NEG_ALIASES
from robustcheck.errors import UsageError
from robustcheck.profiles import PROFILES, register_profiles

__all__ = [
    "DEFAULT_STEP",
    "KIND_ORDER",
    "PROFILES",
    "attacks",
    "eps_values",
    "load_profile",
]

KIND_ORDER: tuple[str, ...] = ("uniform", "sa-fgsm", "sa-pgd", "scr-fgsm", "scr-pgd")
"""The kinds :func:`attacks` draws, mildest first (the order shrinking moves toward)."""

_CLASSES: dict[str, type[Attack]] = {
    "uniform": Uniform,
    "sa-fgsm": SAFGSM,
    "sa-pgd": SAPGD,
    "scr-fgsm": SCRFGSM,
    "scr-pgd": SCRPGD,
}
_SCR_KINDS = ("scr-fgsm", "scr-pgd")

DEFAULT_STEP = 0.005
"""Default ε grid step of :func:`attacks` and :func:`eps_values`."""

register_profiles()  # PROFILES: robustcheck (12 examples) and robustcheck-fast (4)


def load_profile(name: str = "robustcheck") -> settings:
    """Make one of this module's settings profiles the active hypothesis profile.

    ``robustcheck``: 12 examples, no deadline, derandomised when ``$CI`` is set, the
    ``too_slow`` and ``function_scoped_fixture`` health checks off, reproduction blobs
    printed. ``robustcheck-fast``: the same with 4 examples. Returns the profile.

    Example:
        >>> from robustcheck.strategies import load_profile
        >>> load_profile("robustcheck-fast").max_examples  # doctest: +SKIP
        4
    """
    if name not in PROFILES:
        raise UsageError(
            f"unknown robustcheck profile {name!r}: choose one of {', '.join(PROFILES)}"
        )
    settings.load_profile(name)
    return settings.get_profile(name)


def _number(name: str, value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(out) or math.isinf(out):
        raise UsageError(f"{name} must be a finite number, got {value!r}")
    return out


def _grid(lo: float, hi: float, step: float) -> list[float]:
    """ε grid values ``lo + i·step ≤ hi``, each rounded to what a spec string prints."""
    lo, hi, step = _number("eps min", lo), _number("eps max", hi), _number("eps step", step)
    if lo < 0 or hi < 0:
        raise UsageError(f"eps range must be ≥ 0, got ({lo:g}, {hi:g})")
    if lo > hi:
        raise UsageError(f"eps range min must be ≤ max, got min {lo:g} > max {hi:g}")
    if step <= 0:
        raise UsageError(f"eps step must be > 0, got {step:g}")
    n = math.floor((hi - lo) / step + 1e-9)
    # 6 significant digits: exactly what ``str(attack)`` prints, so specs round-trip.
    values = [float(f"{lo + i * step:g}") for i in range(n + 1)]
    return [v for v in values if v <= hi] or [lo]


def eps_values(
    lo: float = 0.0, hi: float = 0.3, step: float = DEFAULT_STEP
) -> st.SearchStrategy[float]:
    """ε on the grid ``lo, lo + step, …`` (up to ``hi``), shrinking toward ``lo``.

    Drawn as an integer index, so shrinking moves down the grid one value at a time and
    never lands between grid points. Values are rounded to 6 significant digits, as
    spec strings print them.

    Example:
        >>> from hypothesis import find
        >>> from robustcheck.strategies import eps_values
        >>> find(eps_values(0.0, 0.3, 0.01), lambda e: e > 0.123)
        0.13
    """
    values = _grid(lo, hi, step)
    return st.integers(0, len(values) - 1).map(values.__getitem__)


def _choices(name: str, given: str | Sequence[str], allowed: Sequence[str]) -> list[str]:
    """Validate names, drop duplicates, and order them as in ``allowed`` (mildest first)."""
    items = [given] if isinstance(given, str) else list(given)
    if not items:
        raise UsageError(f"{name} must name at least one of {', '.join(allowed)}")
    bad = [x for x in items if x not in allowed]
    if bad:
        raise UsageError(f"unknown {name} {bad[0]!r}: choose from {', '.join(allowed)}")
    return [x for x in allowed if x in items]


def attacks(
    kinds: str | Sequence[str] = KIND_ORDER,
    targets: str | Sequence[str] = TARGETS,
    negatives: str | Sequence[str] = NEGATIVES,
    eps: float | tuple[float, float] = (0.0, 0.3),
    space: str | Sequence[str] | None = None,
    step: float = DEFAULT_STEP,
) -> st.SearchStrategy[Attack]:
    """Attacks drawn so that shrinking ends at the mildest kind, ``state``, smallest ε.

    Args:
        kinds: attack kinds from :data:`KIND_ORDER`; drawn mildest first whatever the
            order given. SA kinds need an agent with a critic.
        targets: from ``state``, ``goal``, ``both`` (drawn in that order).
        negatives: SCR negative tuples from ``-s+g``, ``s-g``, ``-s-g`` (aliases such as
            ``-g`` accepted); used by ``scr-*`` kinds only.
        eps: ``(min, max)`` ε range, or one ε.
        space: ``None`` for the default ε space (left out of the spec), or ``norm`` /
            ``raw``, or a sequence of them (drawn ``norm`` first).
        step: ε grid step.

    Raises:
        UsageError: an unknown kind, target, negative or space, an empty list, or an ε
            range that is negative, not finite, or has min > max; a step ≤ 0.

    Example:
        >>> from hypothesis import find
        >>> from robustcheck.strategies import attacks
        >>> a = find(attacks(kinds=("scr-pgd",), eps=(0.0, 0.3), step=0.01),
        ...          lambda a: a.eps >= 0.05 and a.target != "state")
        >>> str(a)
        'scr-pgd(eps=0.05, target=goal, neg=-s+g)'
    """
    kind_list = _choices("attack kind", kinds, KIND_ORDER)
    target_list = _choices("target", targets, TARGETS)
    neg_given = [negatives] if isinstance(negatives, str) else list(negatives)
    bad_neg = [n for n in neg_given if n not in NEG_ALIASES]
    if bad_neg:
        raise UsageError(
            f"unknown negative {bad_neg[0]!r}: choose from {', '.join(NEGATIVES)} "
            "(<−s,g>, <s,−g>, <−s,−g>)"
        )
    neg_list = _choices("negative", [NEG_ALIASES[n] for n in neg_given], NEGATIVES)
    space_list = None if space is None else _choices("space", space, SPACES)
    if isinstance(eps, (tuple, list)):
        if len(eps) != 2:
            raise UsageError(f"eps must be (min, max) or one number, got {eps!r}")
        lo, hi = eps
    else:
        lo = hi = eps
    eps_strategy = eps_values(lo, hi, step)

    @st.composite
    def draw_attack(draw: st.DrawFn) -> Attack:
        # Draw order = shrink priority: kind, target, negative, space, then ε.
        kind = draw(st.sampled_from(kind_list))
        target = draw(st.sampled_from(target_list))
        extra: dict[str, Any] = {}
        if kind in _SCR_KINDS:
            extra["neg"] = draw(st.sampled_from(neg_list))
        if space_list is not None:
            extra["space"] = draw(st.sampled_from(space_list))
        value = draw(eps_strategy)
        return _CLASSES[kind](eps=value, target=target, **extra)

    return draw_attack()
