"""Robustness radius: the smallest ε at which the agent falls below a threshold."""

import robustcheck as rc


def test_scr_radius_of_fetch_reach_ddpg():
    r = rc.robustness_radius(
        "FetchReach-v4/ddpg",
        "FetchReach-v4",
        "scr-pgd",
        min_return=25,
        neg="s-g",
        episodes=5,
        tol=0.01,
    )
    print(r)  # e.g. "scr-pgd radius 0.0625 (holds at 0.0547, breaks at 0.0625; min_return 25)"
    assert r.status == "found" and 0.03 < r.eps < 0.15


def test_uniform_noise_has_no_radius_below_0_3():
    r = rc.robustness_radius(
        "FetchReach-v4/ddpg", "FetchReach-v4", "uniform", min_return=25, hi=0.3, episodes=5
    )
    assert r.status == "above_range"
