"""A known failing agent, recorded as xfail with the reason — it shows in the report."""

import pytest


@pytest.mark.xfail(
    reason="FetchReach DDPG is not robust to SCR-PGD at ε = 0.2 (return ≈ 2); "
    "harden it with `robustcheck fix` (SCAA)",
    strict=True,
)
def test_ddpg_survives_strong_scr(robustness):
    robustness.assert_robust(
        "FetchReach-v4/ddpg",
        "FetchReach-v4",
        "scr-pgd(eps=0.2, target=state, neg=-s-g)",
        min_return=20,
    )
