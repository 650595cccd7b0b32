"""Property-based search over attacks: hypothesis shrinks a failure to the mildest attack
at the smallest ε that still breaks the agent.

The first property holds (uniform noise never breaks the agent up to ε = 0.3). The second
fails on purpose: hypothesis reports the minimal breaking SCR attack, e.g.
``scr-pgd(eps=0.08, target=state, neg=s-g)`` — that line is what you read in CI.
"""

import pytest
from hypothesis import given

import robustcheck as rc
from robustcheck.strategies import attacks

AGENT = "FetchReach-v4/ddpg"
ENV = "FetchReach-v4"


@given(attack=attacks(kinds=("uniform",), eps=(0.0, 0.3), step=0.05))
def test_uniform_noise_never_breaks_the_agent(attack):
    assert rc.evaluate(AGENT, ENV, attack, episodes=2).mean >= 25, str(attack)


@pytest.mark.xfail(
    reason="SCR-PGD breaks FetchReach DDPG near ε = 0.08 (the shrunk example)",
    raises=AssertionError,
    strict=True,
)
@given(
    attack=attacks(
        kinds=("scr-pgd",), targets=("state",), negatives=("s-g",), eps=(0.0, 0.3), step=0.01
    )
)
def test_scr_never_breaks_the_agent(attack):
    assert rc.evaluate(AGENT, ENV, attack, episodes=2).mean >= 20, str(attack)
