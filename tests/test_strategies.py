"""Hypothesis strategies over attacks: valid, round-tripping specs; shrinking toward the
mildest kind and the smallest ε (also on the real FetchReach env with the zoo agent)."""

from __future__ import annotations

import functools
import json
import math
import os
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, find, given, settings
from hypothesis import strategies as st

import robustcheck as rc
from robustcheck.attacks import SCRPGD, Attack, Uniform, parse
from robustcheck.errors import UsageError
from robustcheck.strategies import KIND_ORDER, attacks, eps_values, load_profile

ENV = "FetchReach-v4"
# find() settings for pure (env-free) searches: deterministic, no example database.
FIND = settings(max_examples=500, deadline=None, database=None, derandomize=True)


def on_grid(x: float, lo: float, step: float) -> bool:
    k = round((x - lo) / step)
    return math.isclose(x, lo + k * step, abs_tol=1e-9)


# -- drawn objects ------------------------------------------------------------------------
@settings(max_examples=200, deadline=None, database=None)
@given(attacks())
def test_drawn_attacks_are_valid_and_their_specs_round_trip(a):
    assert isinstance(a, Attack)
    assert a.kind in KIND_ORDER
    assert a.target in ("state", "goal", "both")
    assert 0.0 <= a.eps <= 0.3 and on_grid(a.eps, 0.0, 0.005)
    assert a.space == "norm" and "space=" not in str(a)
    assert ("neg=" in str(a)) == a.kind.startswith("scr-")
    assert parse(str(a)) == a
    assert str(parse(str(a))) == str(a)


@settings(max_examples=100, deadline=None, database=None)
@given(
    attacks(
        kinds=("sa-pgd", "scr-fgsm"),
        targets="goal",
        negatives=("-g",),
        eps=(0.02, 0.2),
        space="raw",
        step=0.03,
    )
)
def test_restricted_strategies_draw_only_what_was_asked(a):
    assert a.kind in ("sa-pgd", "scr-fgsm")
    assert a.target == "goal" and a.space == "raw"
    assert getattr(a, "neg", "s-g") == "s-g"  # the alias -g is normalised
    assert 0.02 <= a.eps <= 0.2 and on_grid(a.eps, 0.02, 0.03)
    assert parse(str(a)) == a


def is_drawn(a: Attack, kind: str, target: str | None = None, neg: str | None = None) -> bool:
    return a.kind == kind and target in (None, a.target) and neg in (None, getattr(a, "neg", None))


@pytest.mark.parametrize("kind", KIND_ORDER)
def test_every_kind_target_and_negative_can_be_drawn(kind):
    for target in ("state", "goal", "both"):
        a = find(attacks(), functools.partial(is_drawn, kind=kind, target=target), settings=FIND)
        assert (a.kind, a.target, a.eps) == (kind, target, 0.0)
    if kind.startswith("scr-"):
        for neg in ("-s+g", "s-g", "-s-g"):
            a = find(attacks(), functools.partial(is_drawn, kind=kind, neg=neg), settings=FIND)
            assert str(a) == f"{kind}(eps=0, target=state, neg={neg})"


# -- shrink order -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("lo", "step", "want"),
    [(0.0, 0.005, 0.1), (0.0, 0.01, 0.1), (0.0, 0.03, 0.12), (0.02, 0.03, 0.11)],
)
def test_find_shrinks_to_the_smallest_grid_eps_mildest_kind_and_state(lo, step, want):
    a = find(attacks(eps=(lo, 0.3), step=step), lambda a: a.eps >= 0.1, settings=FIND)
    assert a.eps == want  # exactly the smallest grid value ≥ 0.1
    assert type(a) is Uniform and a.kind == "uniform"
    assert a.target == "state"
    assert str(a) == f"uniform(eps={want:g}, target=state)"


def test_kind_order_is_mild_to_strong_whatever_the_order_given():
    a = find(attacks(kinds=("scr-pgd", "sa-pgd", "uniform")), lambda a: True, settings=FIND)
    assert str(a) == "uniform(eps=0, target=state)"
    a = find(
        attacks(negatives=("-s-g", "s-g", "-s+g")),
        lambda a: a.kind.startswith("scr-") and a.eps >= 0.05,
        settings=FIND,
    )
    assert str(a) == "scr-fgsm(eps=0.05, target=state, neg=-s+g)"
    a = find(
        attacks(targets=("both", "goal", "state")), lambda a: a.target != "state", settings=FIND
    )
    assert a.target == "goal" and a.kind == "uniform" and a.eps == 0.0


def test_a_milder_kind_is_preferred_over_a_smaller_eps():
    def breaks(a: Attack) -> bool:
        return (a.kind == "uniform" and a.eps >= 0.2) or (a.kind == "scr-pgd" and a.eps >= 0.05)

    a = find(attacks(step=0.01), breaks, settings=FIND)
    assert str(a) == "uniform(eps=0.2, target=state)"


def test_eps_values_lie_on_the_grid_and_shrink_to_the_smallest_passing_value():
    assert find(eps_values(0.0, 0.3, 0.01), lambda e: e > 0.123, settings=FIND) == 0.13
    assert find(eps_values(0.05, 0.3, 0.05), lambda e: True, settings=FIND) == 0.05
    assert find(eps_values(0.1, 0.1, 0.01), lambda e: True, settings=FIND) == 0.1
    assert find(eps_values(0.0, 0.3, 0.01), lambda e: e >= 0.29, settings=FIND) == 0.29

    @settings(max_examples=100, deadline=None, database=None)
    @given(eps_values(0.0, 0.3, 0.01))
    def check(e):
        assert 0.0 <= e <= 0.3 and on_grid(e, 0.0, 0.01)
        assert float(f"{e:g}") == e  # prints exactly as a spec string does

    check()


# -- argument validation ------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(kinds=("fgsm",)), "unknown attack kind 'fgsm'"),
        (dict(kinds=("none",)), "unknown attack kind"),
        (dict(kinds=()), "at least one"),
        (dict(targets=("obs",)), "unknown target 'obs'"),
        (dict(negatives=("s+g",)), "unknown negative 's\\+g'"),
        (dict(space="pixels"), "unknown space"),
        (dict(eps=(0.3, 0.1)), "min must be ≤ max"),
        (dict(eps=(-0.1, 0.2)), "≥ 0"),
        (dict(eps=(0.0, float("nan"))), "finite"),
        (dict(eps=(0.0, float("inf"))), "finite"),
        (dict(eps=(0.0, 0.1, 0.2)), "min, max"),
        (dict(eps=("a", 0.2)), "must be a number"),
        (dict(step=0.0), "step must be > 0"),
        (dict(step=-0.01), "step must be > 0"),
    ],
)
def test_bad_arguments_raise_a_usage_error_at_once(kwargs, match):
    with pytest.raises(UsageError, match=match):
        attacks(**kwargs)


def test_eps_values_validates_its_range():
    with pytest.raises(UsageError, match="min must be ≤ max"):
        eps_values(0.2, 0.1)
    with pytest.raises(UsageError, match="≥ 0"):
        eps_values(-0.01, 0.1)
    with pytest.raises(UsageError, match="step"):
        eps_values(0.0, 0.1, 0.0)


# -- settings profiles --------------------------------------------------------------------
def test_profiles_are_registered_for_slow_rl_properties():
    prof = settings.get_profile("robustcheck")
    fast = settings.get_profile("robustcheck-fast")
    for p in (prof, fast):
        assert p.deadline is None and p.print_blob
        assert HealthCheck.too_slow in p.suppress_health_check
        assert HealthCheck.function_scoped_fixture in p.suppress_health_check
        assert p.derandomize == bool(os.environ.get("CI"))
    assert prof.max_examples == 12
    assert 1 <= fast.max_examples < prof.max_examples
    with pytest.raises(UsageError, match="robustcheck-fast"):
        load_profile("nope")


_PROBE = """
import functools
import json
from hypothesis import settings
before = settings().max_examples
import robustcheck.strategies as s
after_import = settings().max_examples
p = s.load_profile()
out = dict(before=before, after_import=after_import, loaded=settings().max_examples,
           returned=p.max_examples, derandomize=settings().derandomize,
           fast=s.load_profile("robustcheck-fast").max_examples, now=settings().max_examples)
print(json.dumps(out))
"""


@pytest.mark.parametrize("ci", [None, "1"])
def test_import_registers_without_loading_and_load_profile_loads(ci):
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci:
        env["CI"] = ci
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["after_import"] == got["before"] == 100  # hypothesis' default stays active
    assert got["loaded"] == got["returned"] == 12
    assert got["derandomize"] is bool(ci)
    assert got["fast"] == got["now"] < 12


def test_lazy_module_attribute():
    assert rc.strategies.attacks is attacks


# -- real env, zoo agent ------------------------------------------------------------------
@pytest.fixture(scope="module")
def zoo_agent():
    return rc.load_agent("FetchReach-v4/ddpg")


@pytest.mark.slow
def test_shrinking_on_the_real_env_finds_the_minimal_breaking_eps(zoo_agent):
    """SCR-PGD <s,−g> on the state: the minimal ε with mean return < 20 (2 episodes).

    Measured on this agent: ε = 0.05 → 28.4, 0.07 → 21.1, 0.08 → 14.4, 0.1 → 3.0, so the
    shrunk example is scr-pgd(eps=0.08, target=state, neg=s-g).
    """
    seen: dict[str, float] = {}

    def mean(a: Attack) -> float:
        spec = str(a)
        if spec not in seen:
            seen[spec] = rc.evaluate(zoo_agent, ENV, a, episodes=2, seeds=[0]).mean
        return seen[spec]

    strategy = attacks(
        kinds=("scr-pgd",), targets=("state",), negatives=("s-g",), eps=(0.0, 0.3), step=0.01
    )
    found = find(
        strategy,
        lambda a: mean(a) < 20,
        settings=settings(max_examples=20, deadline=None, database=None, derandomize=True),
    )
    assert isinstance(found, SCRPGD)
    assert (found.kind, found.target, found.neg) == ("scr-pgd", "state", "s-g")
    assert 0.05 <= found.eps <= 0.15 and on_grid(found.eps, 0.0, 0.01)
    assert seen[str(found)] < 20
    # Minimal: one grid step milder holds.
    below = SCRPGD(eps=round(found.eps - 0.01, 2), target="state", neg="s-g")
    assert mean(below) >= 20
    assert all(s.startswith("scr-pgd(") for s in seen)  # uniform never tried
    assert len(seen) <= 40


@settings(settings.get_profile("robustcheck-fast"), database=None)
@given(a=attacks(kinds=("uniform",), targets=("state",), eps=(0.0, 0.1), step=0.01))
def test_uniform_noise_up_to_eps_0_1_is_harmless_on_the_real_env(zoo_agent, a):
    assert rc.evaluate(zoo_agent, ENV, a, episodes=2, seeds=[0]).mean >= 25


def test_strategies_compose_with_other_strategies():
    pairs = st.tuples(attacks(kinds="uniform", eps=0.1), st.integers(0, 3))
    a, n = find(pairs, lambda p: p[1] >= 2, settings=FIND)
    assert str(a) == "uniform(eps=0.1, target=state)" and n == 2
