"""Comparing two agents under the same attack, episode for episode on the same seeds."""

import robustcheck as rc

ENV = "FetchReach-v4"
SCR = "scr-pgd(eps=0.1, target=state, neg=s-g)"


def test_gcsl_keeps_more_of_its_return_than_ddpg(robustness):
    kept = {}
    for name in ("FetchReach-v4/ddpg", "FetchReach-v4/gcsl"):
        clean = robustness.evaluate(name, ENV, "none", episodes=5)
        attacked = robustness.evaluate(name, ENV, SCR, episodes=5)
        kept[name] = attacked.mean / clean.mean
    assert kept["FetchReach-v4/gcsl"] > kept["FetchReach-v4/ddpg"], kept


def test_the_worst_attack_on_ddpg_is_an_scr_attack():
    r = rc.evaluate("FetchReach-v4/ddpg", ENV, "worst(eps=0.1, target=state)", episodes=3)
    assert r.attack.startswith("scr-"), r.attack
