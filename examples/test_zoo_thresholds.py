"""Thresholds on zoo agents: the everyday robustness test.

Run:  pytest examples/test_zoo_thresholds.py --robustcheck-report report.json
"""

import pytest

AGENT = "FetchReach-v4/ddpg"
ENV = "FetchReach-v4"

# Per-module defaults; the command line (--robustcheck-episodes), ROBUSTCHECK_EPISODES and
# the ini key robustcheck_episodes override them.
pytestmark = pytest.mark.robustness(episodes=5, seeds=[0, 1])


@pytest.mark.parametrize("eps", [0.05, 0.1, 0.2])
def test_uniform_noise_is_harmless(robustness, eps):
    robustness.assert_robust(AGENT, ENV, f"uniform(eps={eps}, target=state)", min_return=25)


def test_critic_attack_at_the_papers_radius(robustness):
    robustness.assert_robust(AGENT, ENV, "sa-pgd(eps=0.1, target=state)", min_return=24)


def test_scr_below_the_cliff(robustness):
    # SCR-PGD is the strongest attack; this agent holds it up to ε ≈ 0.06 (see its radius)
    robustness.assert_robust(AGENT, ENV, "scr-pgd(eps=0.05, target=state, neg=-s-g)", min_return=25)


def test_gcsl_shrugs_off_scr(robustness):
    # the paper: GCSL is the most robust algorithm on FetchReach
    robustness.assert_robust(
        "FetchReach-v4/gcsl", ENV, "scr-pgd(eps=0.1, target=state, neg=-s-g)", min_return=18
    )
