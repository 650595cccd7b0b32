"""Robustness assertions whose failure message is a small table a reviewer can act on:
returns under attack (:func:`assert_robust`, :func:`assert_more_robust`) and certified
bounds on the action change (:func:`assert_certified`)."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

from robustcheck.api import AgentRef, resolve_agent
from robustcheck.envs import kwargs_text
from robustcheck.errors import UsageError
from robustcheck.result import MAX_RETURN, Result
from robustcheck.scan import Certification, certify, check_statistic
from robustcheck.zoo import Zoo


class RobustnessError(AssertionError):
    """An agent's return under attack fell below its threshold."""

    def __init__(self, message: str, result: Result, min_return: float | None):
        super().__init__(message)
        self.result, self.min_return = result, min_return


def check_threshold(min_return: float, max_return: float = MAX_RETURN, horizon: int = 50) -> float:
    """A valid ``min_return``: a number in ``[0, max_return]`` (else :class:`UsageError`);
    ``max_return`` is the env's (:attr:`Result.max_return`, default the 50 Fetch steps')."""
    # a number, not a string: "25" from a config file would read as 25 only by luck
    if isinstance(min_return, bool) or not isinstance(min_return, numbers.Real):
        raise UsageError(f"min_return must be a number, got {min_return!r}")
    value = float(min_return)
    if math.isnan(value) or value < 0:
        raise UsageError(f"min_return must be ≥ 0, got {min_return}")
    if value > max_return:
        raise UsageError(
            f"min_return={value:g} can never be met: the largest attainable discounted return "
            f"on this env ({horizon} steps, γ=0.98) is {max_return:.1f}"
        )
    return value


def _unperturbed(result: Result) -> bool:
    """Whether the result's attack perturbed nothing (the clean run, or ε = 0 on every
    input it targets)."""
    from robustcheck.attacks import parse

    try:
        attack = parse(result.ensemble or result.attack)
    except UsageError:  # (a result built by hand with a free-form label)
        return False
    goal = attack.eps if attack.eps_goal is None else attack.eps_goal
    return attack.eps == 0 and (attack.target == "state" or goal == 0)


def _env_text(result: Result) -> str:
    """The env as it was made: its id, the kwargs beyond the registered ones, the horizon
    and the attainable return (a threshold reads against it)."""
    made = " ".join(filter(None, [result.env_id, kwargs_text(result.env_kwargs)]))
    return f"{made}  ({result.horizon} steps, max return {result.max_return:.2f})"


def format_table(
    result: Result, min_return: float | None = None, clean: Result | None = None
) -> str:
    """The failure table: agent, env, attack, per-seed returns, mean ± std, CI, threshold."""
    lo, hi = result.ci()
    rows = [
        (
            "agent",
            f"{result.agent}"
            + (f"  (sha256 {result.agent_sha256[:12]})" if result.agent_sha256 else ""),
        ),
        ("env", _env_text(result)),
        ("attack", f"{result.attack}  [{threat_model(result)}]"),
        ("seeds × episodes", f"{result.seeds} × {result.episodes}"),
        ("per-seed returns", ", ".join(f"{m:.2f}" for m in result.per_seed_mean)),
        ("return", f"{result.mean:.2f} ± {result.std:.2f}  (95% CI {lo:.2f}–{hi:.2f})"),
        ("success rate", f"{result.success_rate:.2f}"),
    ]
    if min_return is not None:
        rows.append(("threshold", f"min_return = {min_return:g}"))
    if clean is not None:
        rows.append(("clean return", f"{clean.mean:.2f} ± {clean.std:.2f}"))
    if result.critic:
        rows.append(("critic", result.critic))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}} │ {v}" for k, v in rows)


def clean_note(clean: Result | None, min_return: float | None) -> str | None:
    """What to say when the agent misses the threshold without attack too: then no
    defence is the fix (an untrained agent, or an SB3 zip tested without the VecNormalize
    statistics it was trained behind)."""
    if clean is None or min_return is None or clean.mean >= min_return:
        return None
    return (
        f"the clean return {clean.mean:.2f} misses it too: the agent fails without attack "
        "(train it further; an SB3 agent trained behind VecNormalize needs its statistics, "
        "vecnormalize=)"
    )


def check_fraction(value: float | None, name: str) -> float | None:
    """``value`` checked: a fraction in [0, 1] (or ``None``); ``name`` says which
    (``max_drop``, ``min_success``: 0.9, not 90)."""
    if value is not None and not (
        isinstance(value, (int, float)) and not isinstance(value, bool) and 0 <= value <= 1
    ):
        raise UsageError(f"{name} is a fraction in [0, 1] (e.g. 0.9), got {value!r}")
    return value


def check_max_drop(max_drop: float | None) -> float | None:
    """``max_drop`` checked: a fraction in [0, 1] (or ``None``)."""
    return check_fraction(max_drop, "max_drop")


def return_threshold(
    min_return: float | None, max_drop: float | None, clean: Result | None
) -> float | None:
    """The return threshold the requirements mean: ``min_return``, or ``(1 − max_drop) ×
    clean`` where that is stricter (what a report records and the fixer hardens for).

    Example:
        >>> import numpy as np
        >>> clean = Result("E", "none", "a", [0], 1, np.full((1, 1), 30.0), np.ones((1, 1)),
        ...                np.zeros((1, 1)), 0.0)
        >>> return_threshold(25, 0.1, clean), return_threshold(None, 0.2, clean)
        (27.0, 24.0)
    """
    if max_drop is None or clean is None or clean.mean <= 0:
        return min_return
    by_drop = (1.0 - max_drop) * clean.mean
    return by_drop if min_return is None else max(min_return, by_drop)


def check_results(**given: object) -> None:
    """Refuse an argument that should be a :class:`Result` (``rc.evaluate``'s) and is not
    (a number, ``None``): one line naming it, not an ``AttributeError`` inside."""
    for name, value in given.items():
        if not isinstance(value, Result):
            raise UsageError(
                f"{name} must be a Result (what rc.evaluate returns), got {type(value).__name__}"
                f" {value!r:.40}"
            )


def assert_robust(
    result: Result,
    min_return: float | None = None,
    *,
    clean: Result | None = None,
    max_drop: float | None = None,
    min_success: float | None = None,
) -> Result:
    """Fail unless ``result``'s mean discounted return is at least ``min_return``.

    ``max_drop`` (with ``clean``) also bounds the fractional drop from the clean return;
    ``min_success`` the final-step success rate. Any of the three alone is a requirement;
    none is a :class:`UsageError`.
    Returns the result, so assertions chain. A threshold above the attainable maximum
    (≈ 31.8) is a :class:`UsageError`, not a failure.

    Example:
        >>> import robustcheck as rc
        >>> r = rc.evaluate("FetchReach-v4/ddpg", "FetchReach-v4", "uniform")  # doctest: +SKIP
        >>> rc.assert_robust(r, min_return=25)  # doctest: +SKIP
    """
    __tracebackhide__ = True
    check_results(result=result, **({} if clean is None else {"clean": clean}))
    if min_return is None and max_drop is None and min_success is None:
        raise UsageError("give a requirement: min_return=, max_drop= (with clean=) or min_success=")
    if min_return is not None:
        min_return = check_threshold(min_return, result.max_return, result.horizon)
    check_max_drop(max_drop)
    check_fraction(min_success, "min_success")
    problems = []
    if min_return is not None and result.mean < min_return:
        problems.append(f"mean return {result.mean:.2f} < min_return {min_return:g}")
    if max_drop is not None:
        if clean is None:
            raise UsageError("max_drop needs the clean result: pass clean=...")
        if clean.mean > 0 and (clean.mean - result.mean) / clean.mean > max_drop:
            drop = (clean.mean - result.mean) / clean.mean
            problems.append(
                f"return dropped {drop:.0%} from clean, more than max_drop {max_drop:.0%}"
            )
    if min_success is not None and result.success_rate < min_success:
        problems.append(f"success rate {result.success_rate:.2f} < min_success {min_success:g}")
    if problems:
        if _unperturbed(result):  # (hypothesis shrinks to ε = 0 when the agent fails clean)
            problems.append("with no perturbation (ε = 0): the agent fails this without attack")
        elif note := clean_note(clean, min_return):
            problems.append(note)
        message = (
            "not robust: " + "; ".join(problems) + "\n" + format_table(result, min_return, clean)
        )
        raise RobustnessError(message, result, min_return)
    return result


def threat_model(result: Result) -> str:
    """How ε was measured: its space and, in ``norm`` space, the statistics' source.

    Example:
        >>> import numpy as np
        >>> r = Result("FetchReach-v4", "uniform(eps=0.1, target=state)", "a", [0], 1,
        ...            np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), 0.0,
        ...            stats_source="own normaliser")
        >>> threat_model(r)
        'ε space: norm, statistics: own normaliser'
    """
    if result.space == "norm" and result.stats_source:
        return f"ε space: norm, statistics: {result.stats_source}"
    return f"ε space: {result.space}"


def assert_more_robust(a: Result, b: Result, *, clean_a: Result, clean_b: Result) -> None:
    """Fail unless agent ``a`` keeps a larger share of its clean return than ``b`` under
    the same attack (compare agents whose clean returns differ).

    Both must have been attacked under one threat model: ε in the same space, measured
    with statistics of the same source (each agent's own normaliser, or the same
    ``stats=``); otherwise a :class:`UsageError` says what differs.
    """
    __tracebackhide__ = True
    check_results(a=a, b=b, clean_a=clean_a, clean_b=clean_b)
    attacked = "none" not in (a.attack, b.attack)
    if attacked and threat_model(a) != threat_model(b):
        raise UsageError(
            f"{a.agent} and {b.agent} were attacked under different threat models "
            f"({a.attack} [{threat_model(a)}] vs {b.attack} [{threat_model(b)}]): evaluate "
            "both with the same attack and, for agents without a normaliser, the same stats="
        )
    problem = _unlike(a, b, clean_a, clean_b)
    if problem:
        raise UsageError(f"assert_more_robust compares like with like: {problem}")
    kept_a = a.mean / max(clean_a.mean, 1e-9)
    kept_b = b.mean / max(clean_b.mean, 1e-9)
    if kept_a <= kept_b:
        raise RobustnessError(
            f"{a.agent} keeps {kept_a:.0%} of its clean return under {a.attack}, "
            f"{b.agent} keeps {kept_b:.0%}: {a.agent} is not the more robust\n"
            + format_table(a, None, clean_a)
            + "\n\n"
            + format_table(b, None, clean_b),
            a,
            0.0,
        )


def _unlike(a: Result, b: Result, clean_a: Result, clean_b: Result) -> str | None:
    """What makes the comparison meaningless (``None``: nothing): another attack, env or
    episodes, or a clean result that is not its agent's clean evaluation on them."""
    if a.attack != b.attack:
        return f"{a.agent} ran {a.attack}, {b.agent} {b.attack}: evaluate both with one attack"
    if a.env_id != b.env_id:
        return f"{a.agent} ran on {a.env_id}, {b.agent} on {b.env_id}"
    for r, clean in ((a, clean_a), (b, clean_b)):
        if clean.attack != "none":
            return f"clean result of {r.agent} is an attacked one ({clean.attack})"
        if clean.agent != r.agent:
            return f"the clean result given for {r.agent} is {clean.agent}'s"
    runs = [(r, list(r.seeds), r.episodes) for r in (a, b, clean_a, clean_b)]
    if len({str((s, e)) for _, s, e in runs}) > 1:
        shown = "; ".join(f"{r.agent} {r.attack}: seeds {s} × {e}" for r, s, e in runs)
        return f"the results ran on different episodes ({shown}): use the same seeds and episodes"
    return None


# -- certified bounds ----------------------------------------------------------------------------


class CertificationError(AssertionError):
    """An agent's certified bound on the action change exceeds its threshold."""

    def __init__(self, message: str, certification: Certification, max_action_change: float):
        super().__init__(message)
        self.certification, self.max_action_change = certification, max_action_change


def check_action_change(value: float) -> float:
    """A valid ``max_action_change``: a finite number ≥ 0 (else :class:`UsageError`)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"max_action_change must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise UsageError(f"max_action_change must be a finite number ≥ 0, got {value}")
    return v


def format_certification(cert: Certification, max_action_change: float | None = None) -> str:
    """The failure table of a certified assertion: agent, env, ball, states, bound, PGD."""
    rows = [
        (
            "agent",
            cert.agent + (f"  (sha256 {cert.agent_sha256[:12]})" if cert.agent_sha256 else ""),
        ),
        ("env", cert.env_id),
        (
            "ε-ball",
            cert.ball + (f"  (statistics: {cert.stats_source})" if cert.space == "norm" else ""),
        ),
        ("states", f"{cert.n_states} ({cert.seeds} × {cert.episodes} clean episodes)"),
        (f"bound ({cert.method})", f"mean {cert.bound_mean:.4f}, max {cert.bound_max:.4f}"),
    ]
    if cert.empirical is not None:
        rows.append(
            (
                "PGD's largest change",
                f"mean {cert.empirical_mean:.4f}, max {cert.empirical_max:.4f}  "
                "(a lower bound of the true maximum)",
            )
        )
    if max_action_change is not None:
        rows.append(("threshold", f"max_action_change = {max_action_change:g}"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}} │ {v}" for k, v in rows)


def check_certified(
    cert: Certification, max_action_change: float, *, statistic: str = "max"
) -> Certification:
    """Fail unless ``cert``'s bound (its ``statistic``: the ``max`` over the states, every
    state certified; or the ``mean``) is at most ``max_action_change``."""
    __tracebackhide__ = True
    thr = check_action_change(max_action_change)
    value = cert.statistic(statistic)
    if value > thr:
        raise CertificationError(
            f"not certified: {statistic} bound on ‖π(x̃) − π(x)‖∞ {value:.4f} > "
            f"max_action_change {thr:g}\n" + format_certification(cert, thr),
            cert,
            thr,
        )
    return cert


def assert_certified(
    agent: AgentRef,
    env_id: str,
    *,
    eps: float,
    max_action_change: float,
    target: str = "state",
    space: str = "norm",
    eps_goal: float | None = None,
    statistic: str = "max",
    method: str = "crown",
    episodes: int = 10,
    seeds: Sequence[int] = (0,),
    zoo: Zoo | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> Certification:
    """Fail unless no observation in the ε-ball of any state of the agent's clean test
    episodes can move its action by more than ``max_action_change`` (ℓ∞, a certified
    bound: :mod:`robustcheck.certify`). ``statistic="mean"`` bounds the mean over the
    states instead. The ball is the attacks' (``target``, ε in ``space``). Returns the
    :class:`~robustcheck.scan.Certification` (with PGD's largest change beside the bound).
    The env is made with ``env_kwargs``, else (its own env) with the agent's recorded ones.

    Example:
        >>> import robustcheck as rc
        >>> rc.assert_certified("FetchReach-v4/ddpg", "FetchReach-v4", eps=0.01,
        ...                     max_action_change=2.0, episodes=1).bound_max <= 2.0
        True
    """
    __tracebackhide__ = True
    thr = check_action_change(max_action_change)
    check_statistic(statistic)
    loaded = resolve_agent(agent, zoo, env_id)
    cert = certify(
        loaded, env_id, eps, target=target, space=space, eps_goal=eps_goal,
        episodes=episodes, seeds=seeds, method=method, env_kwargs=env_kwargs,
    )  # fmt: skip
    return check_certified(cert, thr, statistic=statistic)
