import pytest


@pytest.mark.robustness(episodes=10, seeds=[0, 1, 2, 3, 4])
def test_my_agent_resists_scr(robustness):
    robustness.assert_robust(
        "model.zip", "FetchReach-v4", "scr-pgd(eps=0.3, neg=-s+g)", min_return=25.26
    )
