"""Comparing two agents under the same attack, episode for episode on the same seeds."""

import robustcheck as rc

ENV = "FetchReach-v4"
SCR = "scr-pgd(eps=0.1, target=state, neg=s-g)"


def test_gcsl_keeps_more_of_its_return_than_ddpg(robustness):
    runs = {}
    for name in ("FetchReach-v4/gcsl", "FetchReach-v4/ddpg"):
        clean = robustness.evaluate(name, ENV, "none", episodes=5)
        runs[name] = (robustness.evaluate(name, ENV, SCR, episodes=5), clean)
    (gcsl, gcsl_clean), (ddpg, ddpg_clean) = runs.values()
    rc.assert_more_robust(gcsl, ddpg, clean_a=gcsl_clean, clean_b=ddpg_clean)


def test_the_worst_attack_on_ddpg_is_an_scr_attack():
    r = rc.evaluate("FetchReach-v4/ddpg", ENV, "worst(eps=0.1, target=state)", episodes=3)
    assert r.attack.startswith("scr-"), r.attack
