"""Robustness radius by bisection on ε, on the real FetchReach env with the zoo agent."""

from __future__ import annotations

import json
import math
import re

import pytest

import robustcheck as rc
from robustcheck.attacks import SCRPGD, parse
from robustcheck.errors import UsageError
from robustcheck.evaluation import MAX_RETURN
from robustcheck.radius import Radius, robustness_radius

ENV = "FetchReach-v4"


@pytest.fixture(scope="module")
def zoo_agent():
    return rc.load_agent("FetchReach-v4/ddpg")


@pytest.fixture(scope="module")
def scr_radius(zoo_agent) -> Radius:
    """SCR-PGD <s,−g> on the state, 3 episodes, tol 0.02 (measured: 0.0625)."""
    return robustness_radius(
        zoo_agent, ENV, "scr-pgd", 25.0, neg="s-g", target="state", episodes=3, tol=0.02
    )


def check_bracket(r: Radius, tol: float) -> None:
    holds, breaks = r.bracket
    assert r.status == "found"
    assert r.eps == r.breaks_at == breaks
    assert holds < breaks and breaks - holds <= tol
    assert r.mean_at(breaks) < r.min_return <= r.mean_at(holds)
    # Every evaluation is consistent with the bracket: ε ≤ holds_at held or was above
    # the bracket; ε ≥ breaks_at broke or was below it (bisection keeps the invariant).
    assert [e for e, m in r.evaluations if holds < e < breaks] == []
    parsed = parse(r.attack)
    assert parsed.eps == breaks and parsed.kind == r.kind


def test_scr_pgd_radius_on_the_zoo_agent(scr_radius):
    r = scr_radius
    assert 0.05 < r.eps <= 0.12
    check_bracket(r, 0.02)
    assert r.min_return == 25.0
    # hi first, then clean, then bisection midpoints.
    assert [e for e, _ in r.evaluations[:2]] == [0.5, 0.0]
    assert r.evaluations[0][1] < 25 <= r.evaluations[1][1]
    assert r.attack == f"scr-pgd(eps={r.eps:g}, target=state, neg=s-g)"
    assert isinstance(parse(r.attack), SCRPGD)
    assert len(r.evaluations) == len({e for e, _ in r.evaluations})  # no ε evaluated twice


def test_radius_reads_well(scr_radius):
    text = str(scr_radius)
    assert re.fullmatch(
        r"scr-pgd radius 0\.\d+ \(holds at 0\.\d{4}, breaks at 0\.\d{4}; min_return 25\)", text
    ), text
    assert f"breaks at {scr_radius.breaks_at:.4f}" in text


def test_the_attack_at_the_radius_really_breaks_the_agent(zoo_agent, scr_radius):
    """Re-evaluating the reported spec string reproduces the recorded mean exactly."""
    r = rc.evaluate(zoo_agent, ENV, scr_radius.attack, episodes=3, seeds=[0])
    assert r.mean == scr_radius.mean_at(scr_radius.eps) < 25


def test_uniform_noise_has_no_radius_within_0_3(zoo_agent):
    r = robustness_radius(zoo_agent, ENV, "uniform", 25.0, hi=0.3, episodes=3, tol=0.02)
    assert r.status == "above_range"
    assert r.eps == math.inf and r.bracket == (0.3, math.inf)
    assert len(r.evaluations) == 1 and r.evaluations[0][0] == 0.3
    assert r.evaluations[0][1] >= 25
    assert r.attack == "uniform(eps=0.3, target=state)"
    assert str(r).startswith("uniform radius > 0.3 (holds at 0.3000")


def test_an_agent_below_min_return_when_clean_has_radius_zero(zoo_agent):
    # Clean ≈ 29.5 on 2 episodes: a threshold of 31.5 (attainable: ≤ 31.8) is never met.
    r = robustness_radius(zoo_agent, ENV, "scr-pgd", 31.5, episodes=2, tol=0.05)
    assert r.status == "broken_clean" and r.eps == 0.0
    assert r.breaks_at == 0.0 and math.isnan(r.holds_at)
    assert [e for e, _ in r.evaluations] == [0.5, 0.0]
    assert r.mean_at(0.0) < 31.5
    assert str(r).startswith("scr-pgd radius 0 (clean return ")
    assert "below min_return 31.5" in str(r)


def test_a_lo_that_already_breaks_falls_back_to_zero(zoo_agent):
    r = robustness_radius(
        zoo_agent, ENV, "scr-pgd", 25.0, lo=0.1, hi=0.3, neg="s-g", episodes=2, tol=0.02
    )
    assert [e for e, _ in r.evaluations[:3]] == [0.3, 0.1, 0.0]
    assert 0.0 < r.eps <= 0.1
    check_bracket(r, 0.02)


def test_a_zoo_name_and_extra_attack_parameters_are_accepted():
    r = rc.robustness_radius(
        "FetchReach-v4/ddpg", ENV, "scr-fgsm", 25.0, hi=0.3, neg="s-g", episodes=2, tol=0.04
    )
    assert r.status == "found" and r.kind == "scr-fgsm"
    check_bracket(r, 0.04)
    r2 = robustness_radius(
        "FetchReach-v4/ddpg",
        ENV,
        "scr-pgd",
        25.0,
        hi=0.3,
        neg="s-g",
        episodes=2,
        tol=0.1,
        steps=3,
        random_start=True,
    )
    assert "steps=3" in r2.attack and "random_start=true" in r2.attack
    assert parse(r2.attack) == SCRPGD(eps=r2.eps, neg="s-g", steps=3, random_start=True)


def test_lazy_attribute():
    assert rc.robustness_radius is robustness_radius


class _NeverEvaluated:
    """Validation must happen before any episode runs: evaluating this agent would fail."""


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(min_return=40.0), r"maximum attainable return 31\.8"),
        (dict(min_return=MAX_RETURN + 0.01), r"31\.8"),
        (dict(min_return=-1.0), "between 0 and"),
        (dict(min_return=float("nan")), "min_return must be a finite number"),
        (dict(min_return="high"), "min_return must be a number"),
        (dict(lo=0.3, hi=0.3), "lo must be < hi"),
        (dict(lo=0.4, hi=0.2), "lo must be < hi"),
        (dict(lo=-0.1), "lo must be ≥ 0"),
        (dict(hi=float("inf")), "hi must be a finite number"),
        (dict(tol=0.0), "tol must be > 0"),
        (dict(tol=-0.01), "tol must be > 0"),
        (dict(attack_kind="fgsm"), "unknown attack kind 'fgsm'"),
        (dict(attack_kind="none"), "unknown attack kind"),
        (dict(target="obs"), "target must be one of"),
        (dict(neg="+s+g"), "neg must be one of"),
        (dict(space="pixels"), "space must be one of"),
        (dict(stepz=3), "no parameter 'stepz'"),
        (dict(eps=0.1), "give lo and hi"),
        (dict(steps=0), "steps must be an integer ≥ 1"),
    ],
)
def test_bad_arguments_raise_a_usage_error_before_any_evaluation(kwargs, match, monkeypatch):
    import robustcheck.radius

    def never(*a, **k):
        raise AssertionError("evaluated before the arguments were checked")

    monkeypatch.setattr(robustcheck.radius, "evaluate", never)
    kwargs = {"attack_kind": "scr-pgd", **kwargs}
    with pytest.raises(UsageError, match=match):
        robustness_radius("FetchReach-v4/ddpg", ENV, **kwargs)


def test_the_min_return_message_names_the_maximum_and_the_maximum_itself_is_allowed():
    with pytest.raises(UsageError) as info:
        robustness_radius("FetchReach-v4/ddpg", ENV, min_return=40)
    msg = str(info.value)
    assert "40" in msg and f"{MAX_RETURN:.1f}" in msg and "maximum" in msg
    for ok in (0.0, MAX_RETURN):  # valid: the threshold passes, the object is then refused
        with pytest.raises(UsageError, match="_NeverEvaluated is not an agent"):
            robustness_radius(_NeverEvaluated(), ENV, min_return=ok)  # type: ignore[arg-type]


def test_radius_strings_for_each_status():
    found = Radius(
        eps=0.0625,
        bracket=(0.05, 0.0625),
        evaluations=[(0.5, 1.0), (0.0, 29.8), (0.05, 29.0), (0.0625, 20.0)],
        attack="scr-pgd(eps=0.0625, target=state, neg=-s-g)",
        min_return=25.0,
        status="found",
        kind="scr-pgd",
    )
    assert str(found) == "scr-pgd radius 0.0625 (holds at 0.0500, breaks at 0.0625; min_return 25)"
    above = Radius(
        math.inf,
        (0.3, math.inf),
        [(0.3, 28.0)],
        "uniform(eps=0.3, target=state)",
        25.0,
        "above_range",
    )
    want = "uniform radius > 0.3 (holds at 0.3000, the top of the range; min_return 25)"
    assert str(above) == want  # kind read off the spec when not given
    broken = Radius(
        0.0,
        (math.nan, 0.0),
        [(0.5, 0.0), (0.0, 12.3)],
        "scr-pgd(eps=0, target=state, neg=-s-g)",
        25.0,
        "broken_clean",
        "scr-pgd",
    )
    want = "scr-pgd radius 0 (clean return 12.30 is already below min_return 25)"
    assert str(broken) == want
    # strict JSON for each status: a non-finite ε is null, the status says why
    docs = [json.loads(json.dumps(r.to_dict(), allow_nan=False)) for r in (found, above, broken)]
    assert [(d["status"], d["eps"], d["holds_at"], d["breaks_at"]) for d in docs] == [
        ("found", 0.0625, 0.05, 0.0625), ("above_range", None, 0.3, None),
        ("broken_clean", 0.0, None, 0.0)]  # fmt: skip
    assert hash(found) == hash(found)  # frozen and hashable despite the evaluations list
    with pytest.raises(AttributeError):
        found.eps = 0.1  # type: ignore[misc]


def test_the_radius_is_measured_on_the_env_the_agent_was_trained_on():
    """An agent recording its env's make kwargs (a 10-step FetchReach, say) is measured on
    that env, as rc.evaluate and scan measure it; env_kwargs= overrides."""
    from robustcheck.agent import LoadedAgent

    a = rc.load_agent("FetchReach-v4/ddpg")
    short = LoadedAgent(a.agent, {**a.meta, "env_kwargs": {"max_episode_steps": 10}})
    kw = dict(min_return=1, hi=0.001, episodes=1)
    r = rc.robustness_radius(short, "FetchReach-v4", "uniform", **kw)
    expected = rc.evaluate(short, "FetchReach-v4", "uniform(eps=0.001)", episodes=1).mean
    assert r.evaluations == [(0.001, expected)] and expected < 10  # (10 steps: < 10)
    full = rc.robustness_radius(short, "FetchReach-v4", "uniform", env_kwargs={}, **kw)
    assert full.evaluations[0][1] > 20  # (the registered 50 steps)
