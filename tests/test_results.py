"""The results page's claim checks (on synthetic scan summaries)."""

from __future__ import annotations

from robustcheck.results import claims


def doc(clean, **cols):
    return {
        "clean": {"mean": clean},
        "columns": {k.replace("_", " "): {"mean": v} for k, v in cols.items()},
    }


def test_claims_are_checked_against_our_numbers():
    scans = {
        "FetchReach-v4/ddpg": doc(30, Uniform=29, SCR_PGD=2),
        "FetchReach-v4/gcsl": doc(20, Uniform=19, SCR_PGD=18),
        "FetchReach-v4/ddpg-simsr": doc(30, Uniform=29, SCR_PGD=25),
    }
    text = "\n".join(claims(scans))
    assert "in 1 of 1 task(s)" in text
    assert "most robust: gcsl" in text
    assert "FetchReach-v4/ddpg-simsr: keeps 83% vs 7% (yes)" in text


def test_claims_with_too_few_agents():
    assert claims({}) == ["(not enough agents yet)"]
