"""Robustness radius: the smallest ε at which an attack breaks an agent, by bisection.

"Breaks" means the mean discounted return (:func:`robustcheck.evaluate`) falls below
``min_return``. The search evaluates the top of the range first, then the clean agent,
then bisects on ε until the bracket ``(holds_at, breaks_at]`` is at most ``tol`` wide.

Bisection assumes the return falls with ε; where it does not (noise, a few episodes), the
result is still a genuine crossing: the agent held at ``holds_at`` and broke at
``breaks_at``, both measured and listed in :attr:`Radius.evaluations`.

Example:
    >>> import robustcheck as rc
    >>> r = rc.robustness_radius("FetchReach-v4/ddpg", "FetchReach-v4", "scr-pgd",
    ...                          min_return=25, neg="s-g", episodes=3, tol=0.02)
    ...  # doctest: +SKIP
    >>> print(r)  # doctest: +SKIP
    scr-pgd radius 0.0625 (holds at 0.0469, breaks at 0.0625; min_return 25)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Literal

from robustcheck.api import AgentRef, resolve_agent
from robustcheck.attacks import KINDS, Attack, NoAttack
from robustcheck.envs import goal_task
from robustcheck.errors import UsageError
from robustcheck.evaluation import evaluate
from robustcheck.zoo import Zoo

__all__ = ["STATUSES", "Radius", "robustness_radius"]

Status = Literal["found", "above_range", "broken_clean"]
STATUSES: tuple[str, ...] = ("found", "above_range", "broken_clean")
"""``found``: a bracket narrower than ``tol``; ``above_range``: the agent holds at ``hi``;
``broken_clean``: the clean agent is already below ``min_return`` (radius 0)."""


@dataclass(frozen=True)
class Radius:
    """The result of :func:`robustness_radius`.

    Example:
        >>> r = Radius(eps=0.0625, bracket=(0.05, 0.0625), evaluations=[(0.5, 1.2)],
        ...            attack="scr-pgd(eps=0.0625, target=state, neg=-s-g)",
        ...            min_return=25.0, status="found", kind="scr-pgd")
        >>> print(r)
        scr-pgd radius 0.0625 (holds at 0.0500, breaks at 0.0625; min_return 25)
    """

    eps: float
    """The smallest breaking ε found (``breaks_at``); 0 if ``broken_clean``, ``inf`` if
    ``above_range`` (the radius is then only known to exceed ``hi``)."""
    bracket: tuple[float, float]
    """``(holds_at, breaks_at)``: the largest ε seen to hold and the smallest seen to break
    (``(hi, inf)`` for ``above_range``, ``(nan, 0)`` for ``broken_clean``)."""
    evaluations: list[tuple[float, float]] = field(hash=False)
    """``(eps, mean_return)`` in the order evaluated."""
    attack: str
    """Spec string of the attack at ``breaks_at`` (at ``hi`` for ``above_range``)."""
    min_return: float
    """The threshold: the agent holds while its mean return is ≥ this."""
    status: Status
    """One of :data:`STATUSES`."""
    kind: str = ""
    """The attack kind (``scr-pgd``, …)."""

    @property
    def holds_at(self) -> float:
        """The largest ε at which the agent was measured to hold."""
        return self.bracket[0]

    @property
    def breaks_at(self) -> float:
        """The smallest ε at which the agent was measured to break."""
        return self.bracket[1]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready values, as :meth:`Result.to_dict <robustcheck.result.Result.to_dict>`
        gives (a non-finite ε, as ``above_range`` and ``broken_clean`` have, is ``None``:
        the status says which).

        Example:
            >>> Radius(0.0625, (0.05, 0.0625), [(0.5, 1.2)], "scr-pgd(eps=0.0625)", 25.0,
            ...        "found", "scr-pgd").to_dict()["breaks_at"]
            0.0625
        """

        def finite(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "kind": self.kind, "status": self.status, "eps": finite(self.eps),
            "holds_at": finite(self.holds_at), "breaks_at": finite(self.breaks_at),
            "attack": self.attack, "min_return": self.min_return,
            "evaluations": [[e, m] for e, m in self.evaluations],
        }  # fmt: skip

    def mean_at(self, eps: float) -> float:
        """The mean return measured at ``eps`` (KeyError if it was not evaluated)."""
        for e, m in self.evaluations:
            if e == eps:
                return m
        raise KeyError(eps)

    def __str__(self) -> str:
        kind = self.kind or self.attack.split("(", 1)[0]
        thr = f"min_return {self.min_return:g}"
        if self.status == "above_range":
            return (
                f"{kind} radius > {self.holds_at:g} (holds at {self.holds_at:.4f}, the top of "
                f"the range; {thr})"
            )
        if self.status == "broken_clean":
            clean = self.mean_at(self.breaks_at)
            return f"{kind} radius 0 (clean return {clean:.2f} is already below {thr})"
        return (
            f"{kind} radius {self.eps:.4g} (holds at {self.holds_at:.4f}, breaks at "
            f"{self.breaks_at:.4f}; {thr})"
        )


def _check_float(name: str, value: object) -> float:
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(out) or math.isinf(out):
        raise UsageError(f"{name} must be a finite number, got {value!r}")
    return out


def _round(eps: float) -> float:
    """ε at 6 significant digits: what spec strings print, so ``parse(attack).eps == eps``."""
    return float(f"{eps:g}")


def robustness_radius(
    agent: AgentRef,
    env_id: str,
    attack_kind: str = "scr-pgd",
    min_return: float = 25.0,
    *,
    lo: float = 0.0,
    hi: float = 0.5,
    tol: float = 0.01,
    target: str = "state",
    neg: str = "-s-g",
    space: str = "norm",
    episodes: int = 10,
    seeds: Sequence[int] = (0,),
    zoo: Zoo | None = None,
    env_kwargs: dict[str, Any] | None = None,
    **attack_kwargs: Any,
) -> Radius:
    """The smallest ε at which ``attack_kind`` drives the mean return below ``min_return``.

    Evaluates at ``hi`` first: if the agent holds there the radius is reported as
    ``> hi`` (status ``above_range``). Then at ``lo`` (clean when ``lo`` is 0): if the
    clean agent is below ``min_return``, the radius is 0 (``broken_clean``). If the agent
    already breaks at a ``lo`` > 0 the search falls back to the range ``[0, lo]``.
    Otherwise it bisects until ``breaks_at − holds_at ≤ tol`` (``found``). Each ε costs
    one :func:`robustcheck.evaluate` call of ``episodes`` × ``len(seeds)`` episodes.
    ε values are kept at 6 significant digits (as spec strings print them, so
    ``parse(r.attack).eps == r.eps``); a ``tol`` finer than that stops at the finest bracket.

    Args:
        agent: an agent, a zoo name, a checkpoint path or an SB3 zip (converted for
            ``env_id``), loaded once (:func:`robustcheck.api.resolve_agent`).
        env_id: the goal env (a registered id, a :class:`~robustcheck.envs.GoalTask`).
        attack_kind: ``uniform``, ``sa-fgsm``, ``sa-pgd``, ``scr-fgsm``, ``scr-pgd`` or
            ``worst``.
        min_return: the agent holds while its mean discounted return is ≥ this; between
            0 and the env's largest attainable return (≈ 31.8 for Fetch's 50 steps).
        lo, hi: the ε range searched (``0 ≤ lo < hi``).
        tol: the width at which bisection stops (> 0).
        target, neg, space: the attack's target, SCR negative tuple (``scr-*`` only) and
            ε space.
        episodes, seeds: passed to :func:`robustcheck.evaluate`.
        zoo: where a zoo name is looked up (default :meth:`Zoo.discover`).
        env_kwargs: the env's make kwargs; default (its own env) the kwargs the agent was
            trained with, as :func:`robustcheck.evaluate` and ``scan`` make it.
        **attack_kwargs: other attack parameters (``steps``, ``random_start``, …).

    Raises:
        UsageError: ``min_return`` NaN, negative or above the maximum return; ``lo ≥ hi``,
            ``lo < 0`` or ``tol ≤ 0``; an unknown kind or attack parameter.

    Example:
        >>> import robustcheck as rc
        >>> r = rc.robustness_radius("FetchReach-v4/ddpg", "FetchReach-v4", "scr-pgd",
        ...                          min_return=25, neg="s-g", episodes=3, tol=0.02)
        ...  # doctest: +SKIP
        >>> r.status, r.bracket  # doctest: +SKIP
        ('found', (0.046875, 0.0625))
    """
    min_return = _check_float("min_return", min_return)
    if min_return < 0:
        raise UsageError(f"min_return must be between 0 and the maximum attainable return, "
                         f"got {min_return:g}")  # fmt: skip
    lo, hi, tol = _check_float("lo", lo), _check_float("hi", hi), _check_float("tol", tol)
    if lo < 0:
        raise UsageError(f"lo must be ≥ 0, got {lo:g}")
    if lo >= hi:
        raise UsageError(f"lo must be < hi, got lo {lo:g} ≥ hi {hi:g}")
    if tol <= 0:
        raise UsageError(f"tol must be > 0, got {tol:g}")
    kind = str(attack_kind).lower()
    cls = KINDS.get(kind)
    if cls is None or kind == "none":
        choices = ", ".join(k for k in KINDS if k != "none")
        raise UsageError(f"unknown attack kind {attack_kind!r}: choose one of {choices}")
    names = {f.name for f in fields(cls)}
    params: dict[str, Any] = {"target": target, "space": space, **attack_kwargs}
    if "neg" in names:
        params["neg"] = neg
    unknown = sorted(set(params) - names)
    if unknown:
        raise UsageError(
            f"attack {kind!r} has no parameter {unknown[0]!r}: it takes {', '.join(sorted(names))}"
        )
    if "eps" in attack_kwargs:
        raise UsageError("eps is what robustness_radius searches: give lo and hi instead")

    def build(eps: float) -> Attack:
        return cls(eps=eps, **params)

    build(hi)  # validate the attack parameters before any episode runs
    loaded = resolve_agent(agent, zoo, env_id)
    # the env every ε is measured on, made once: the agent's own kwargs on its own env;
    # its horizon bounds the threshold
    task = goal_task(env_id, loaded.env_kwargs_on(env_id, env_kwargs))
    if min_return > task.max_return:
        raise UsageError(
            f"min_return must be between 0 and the maximum attainable return "
            f"{task.max_return:.1f} ({task.horizon} steps, γ = 0.98), "
            f"got {min_return:g}"
        )

    evaluations: list[tuple[float, float]] = []

    def mean_at(eps: float) -> float:
        attack = NoAttack() if eps == 0 else build(eps)  # ε = 0 perturbs nothing
        mean = evaluate(loaded, task, attack, episodes=episodes, seeds=seeds).mean
        evaluations.append((eps, mean))
        return mean

    def result(eps: float, bracket: tuple[float, float], at: float, status: Status) -> Radius:
        return Radius(
            eps=eps,
            bracket=bracket,
            evaluations=evaluations,
            attack=str(build(at)),
            min_return=min_return,
            status=status,
            kind=kind,
        )

    hi, lo = _round(hi), _round(lo)
    if mean_at(hi) >= min_return:
        return result(math.inf, (hi, math.inf), hi, "above_range")
    if mean_at(lo) < min_return:
        if lo == 0 or mean_at(0.0) < min_return:
            return result(0.0, (math.nan, 0.0), 0.0, "broken_clean")
        hi, lo = lo, 0.0
    while hi - lo > tol:
        mid = _round((lo + hi) / 2)
        if mid in (lo, hi):  # no representable ε left between them
            break
        if mean_at(mid) < min_return:
            hi = mid
        else:
            lo = mid
    return result(hi, (lo, hi), hi, "found")
