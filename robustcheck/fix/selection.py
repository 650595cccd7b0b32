"""How a fix ranks epochs and decides it is done: margins over the thresholds in return
units (:func:`slack`), clean return first (:func:`score`)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from robustcheck.algos.rows import EpochRow
from robustcheck.fix.outcome import Check
from robustcheck.fix.requirements import Requirement

CLEAN_FIRST = -1e6
"""Offset that ranks every epoch below the clean floor under every epoch above it."""


def row_of(checks: Sequence[Check]) -> EpochRow:
    """Checks (clean first, then one per requirement) as a log row's evaluations."""
    return EpochRow(
        -1,
        eval_return=checks[0].mean,
        eval_success=checks[0].success,
        req_returns=[c.mean for c in checks[1:]],
    )


def _clean(row: EpochRow) -> float:
    if row.eval_return is None:
        raise ValueError(f"epoch {row.epoch} has no clean evaluation to rank it by")
    return row.eval_return


def slack(row: EpochRow, reqs: Sequence[Requirement], clean_floor: float) -> float:
    """The smallest margin of a log row over the thresholds (clean floor included);
    ``≥ 0`` means fixed. Margins are in return units."""
    margins = [_clean(row) - clean_floor]
    margins += [ret - r.min_return for ret, r in zip(row.req_returns, reqs, strict=True)]
    return min(margins)


def margin(checks: Sequence[Check], clean_floor: float | None) -> float:
    """The smallest margin of checks (clean first, then one per requirement) over their
    thresholds, the clean floor included when there is one: :func:`slack` of an outcome's
    checks, ``≥ 0`` passes.

    Example:
        >>> checks = [Check("none", None, 27.0, 0, 1), Check("sa-pgd", 20.0, 21.5, 0, 1)]
        >>> margin(checks, None), margin(checks, 28.0)
        (1.5, -1.0)
    """
    floor = -math.inf if clean_floor is None else clean_floor
    rest = [c.mean - c.min_return for c in checks[1:] if c.min_return is not None]
    return min([checks[0].mean - floor, *rest])


def holds_with_margin(
    row: EpochRow, reqs: Sequence[Requirement], clean_floor: float, margin: float
) -> bool:
    """Whether every requirement of a log row holds with the fractional ``margin`` over its
    threshold (``return ≥ (1 + margin) × threshold``; a negative threshold needs
    ``margin × |threshold|`` above it, a threshold of 0 no margin) and the clean return
    keeps its floor: when a fix
    may stop before its budget.

    Example:
        >>> reqs = [Requirement("sa-pgd(eps=0.1)", 20.0)]
        >>> row = EpochRow(0, eval_return=29.0, req_returns=[20.5])
        >>> holds_with_margin(row, reqs, 28.0, 0.0), holds_with_margin(row, reqs, 28.0, 0.05)
        (True, False)
    """
    if _clean(row) < clean_floor:
        return False
    return all(
        ret >= r.min_return + margin * abs(r.min_return)
        for ret, r in zip(row.req_returns, reqs, strict=True)
    )


def score(row: EpochRow, reqs: Sequence[Requirement], clean_floor: float) -> float:
    """How an epoch ranks: epochs that keep the clean return above ``clean_floor`` first,
    by their :func:`slack`; the others after all of them, by how far the clean return
    fell. A hardened agent that gave up its clean return for a better margin under attack
    (a maximin of the two would allow it) is not one to keep."""
    clean_margin = _clean(row) - clean_floor
    return slack(row, reqs, clean_floor) if clean_margin >= 0 else CLEAN_FIRST + clean_margin


def improved(
    before: Sequence[Check],
    after: Sequence[Check],
    reqs: Sequence[Requirement],
    clean_floor: float,
) -> bool:
    """Whether ``after`` ranks above ``before`` by :func:`score`."""
    return score(row_of(after), reqs, clean_floor) > score(row_of(before), reqs, clean_floor)


def why_not_improved(
    before: Sequence[Check],
    after: Sequence[Check],
    reqs: Sequence[Requirement],
    clean_floor: float,
) -> str:
    """Why ``after`` does not rank above ``before`` (see :func:`improved`), in one clause:
    a table where most attacks rose can still be worse, when the clean return fell.

    Example:
        >>> reqs = [Requirement("scr-pgd(eps=0.1)", 9.9)]
        >>> spec = str(reqs[0].attack)
        >>> before = [Check("none", None, 11.65, 0, 1), Check(spec, 9.9, 5.4, 0, 0)]
        >>> after = [Check("none", None, 10.03, 0, 1), Check(spec, 9.9, 6.6, 0, 0)]
        >>> why_not_improved(before, after, reqs, clean_floor=11.07)
        'its clean return 10.03 fell below the floor 11.07'
    """
    clean = after[0].mean
    if clean < clean_floor:
        return f"its clean return {clean:.2f} fell below the floor {clean_floor:.2f}"
    was, now = (slack(row_of(c), reqs, clean_floor) for c in (before, after))
    return f"its smallest margin over the thresholds, {now:.2f}, is not above the input's {was:.2f}"
