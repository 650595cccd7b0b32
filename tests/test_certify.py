"""Certified bounds on the action change (IBP, CROWN) against PGD's empirical maximum: on
random MLPs of any size (hypothesis) and on the zoo's FetchReach DDPG agent; the scan's
``--certify`` table, the assertion and the plugin's report record."""

from __future__ import annotations

import itertools
import json

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torch import nn

import robustcheck as rc
from robustcheck.agent import GCAgent
from robustcheck.attacks import Uniform
from robustcheck.certify import (
    ActionChange,
    action_bounds,
    certified_bound,
    empirical_change,
    policy_network,
)
from robustcheck.errors import UsageError
from robustcheck.mlp import MLPAgent, PartNormalizer

ZOO = "FetchReach-v4/ddpg"
ROUNDING = 1e-5
"""The bound is the float64 network's; the agent runs in float32 (≈ 1e-6 apart)."""

pytest_plugins = ["pytester"]


def random_mlp(seed, obs_dim, goal_dim, widths, action_dim, squash, normalised, scaled):
    """A random MLPAgent: Linear/ReLU layers, optional tanh, normaliser and action bounds."""
    torch.manual_seed(seed)
    sizes = [obs_dim + goal_dim, *widths, action_dim]
    mods: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        mods.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            mods.append(nn.ReLU())
    if squash:
        mods.append(nn.Tanh())
    norms = None
    if normalised:
        norms = [
            PartNormalizer(torch.randn(obs_dim), torch.rand(obs_dim) + 0.1, clip=2.0),
            PartNormalizer(torch.randn(goal_dim), torch.rand(goal_dim) + 0.1, clip=2.0),
        ]
    bounds = {}
    if scaled and squash:
        bounds = {"action_low": [-2.0] * action_dim, "action_high": [0.5] * action_dim}
    return MLPAgent(obs_dim, goal_dim, nn.Sequential(*mods), normalizers=norms, **bounds).eval()


def sampled_change(agent, s, g, ball, n=256, seed=0):
    """The largest change over random corners and points of the ball (no gradients)."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.cat([s, g], -1)
    r = ball.radius(agent)
    obs_dim = s.shape[-1]
    with torch.no_grad():
        a0 = agent.act(s, g)
        best = torch.zeros(len(s), dtype=torch.float64)
        for k in range(n):
            u = torch.rand(x.shape, generator=gen) * 2 - 1
            u = u.sign() if k % 2 else u  # corners, where piecewise-linear maxima sit
            xt = x + u * r
            change = (agent.act(xt[:, :obs_dim], xt[:, obs_dim:]) - a0).abs().amax(-1)
            best = torch.maximum(best, change.double())
    return best


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    obs_dim=st.integers(1, 6),
    goal_dim=st.integers(1, 4),
    widths=st.lists(st.integers(1, 12), min_size=1, max_size=3),
    action_dim=st.integers(1, 4),
    squash=st.booleans(),
    normalised=st.booleans(),
    scaled=st.booleans(),
    eps=st.floats(0.0, 1.0),
    target=st.sampled_from(["state", "goal", "both"]),
    space=st.sampled_from(["norm", "raw"]),
    method=st.sampled_from(["crown", "ibp"]),
)
def test_the_bound_is_never_below_the_empirical_maximum_on_random_mlps(
    seed, obs_dim, goal_dim, widths, action_dim, squash, normalised, scaled, eps, target,
    space, method,
):  # fmt: skip
    agent = random_mlp(seed, obs_dim, goal_dim, widths, action_dim, squash, normalised, scaled)
    gen = torch.Generator().manual_seed(seed)
    s, g = torch.randn(6, obs_dim, generator=gen), torch.randn(6, goal_dim, generator=gen)
    ball = Uniform(eps=eps, target=target, space=space)
    bound = certified_bound(agent, s, g, ball, method=method)
    pgd = empirical_change(agent, s, g, ball, steps=10)
    assert (bound + ROUNDING >= pgd).all(), (bound, pgd)
    assert (bound + ROUNDING >= sampled_change(agent, s, g, ball, n=64, seed=seed)).all()
    assert (bound <= certified_bound(agent, s, g, ball, method="ibp") + 1e-12).all()


@pytest.mark.slow
def test_the_bound_is_zero_at_zero_eps_and_grows_with_eps(reach_agent, reach_batch):
    s, g = (x[:96] for x in reach_batch)
    for method in ("crown", "ibp"):
        bounds = [
            certified_bound(reach_agent, s, g, Uniform(eps=e), method=method)
            for e in (0.0, 0.01, 0.03, 0.1, 0.3)
        ]
        assert torch.equal(bounds[0], torch.zeros(96, dtype=torch.float64))
        means = [b.mean().item() for b in bounds]
        assert all(a < b for a, b in itertools.pairwise(means)), (method, means)
        if method == "ibp":  # intervals are inclusion-monotone: per state, too
            assert all((a <= b + 1e-12).all() for a, b in itertools.pairwise(bounds))
    # numpy batches are bounded as the same tensors
    ball = Uniform(eps=0.1)
    as_arrays = certified_bound(reach_agent, s.numpy(), g.numpy(), ball)
    assert torch.equal(as_arrays, certified_bound(reach_agent, s, g, ball))
    assert empirical_change(reach_agent, s.numpy()[:8], g.numpy()[:8], ball).shape == (8,)


def test_action_bounds_contain_every_action_of_the_ball(reach_agent, reach_batch):
    s, g = (x[:32] for x in reach_batch)
    ball = Uniform(eps=0.05, target="both")
    centre, lo, hi, used = action_bounds(reach_agent, s, g, ball)
    assert used == "crown" and (lo <= centre + 1e-12).all() and (centre <= hi + 1e-12).all()
    with torch.no_grad():
        assert torch.allclose(centre, reach_agent.act(s, g).double(), atol=1e-5)
    x = torch.cat([s, g], -1)
    r = ball.radius(reach_agent)
    with torch.no_grad():
        for k in range(50):
            u = torch.rand(x.shape, generator=torch.Generator().manual_seed(k)) * 2 - 1
            xt = x + u.sign() * r
            a = reach_agent.act(xt[:, :10], xt[:, 10:]).double()
            assert (a >= lo - ROUNDING).all() and (a <= hi + ROUNDING).all()


@pytest.mark.slow
def test_crown_is_tighter_than_ibp_on_the_zoo_agent_and_above_pgd():
    """The zoo's FetchReach DDPG agent on the states of its clean test episodes: the bound
    is never below PGD's largest change; CROWN is much tighter than IBP here."""
    from robustcheck.scan import certify_scan

    agent = rc.load_agent(ZOO)
    certs = certify_scan(agent, "FetchReach-v4", [0.0, 0.05, 0.1], episodes=2)
    ibp = certify_scan(agent, "FetchReach-v4", [0.1], episodes=2, method="ibp", empirical=False)
    for c in certs:
        assert c.n_states == 100 and c.method == "crown" and c.stats_source == "own normaliser"
        assert (c.bound + ROUNDING >= c.empirical).all()
    assert certs[0].bound_max == 0.0 and certs[0].empirical_max == 0.0
    assert 0 < certs[1].bound_mean < certs[2].bound_mean
    assert certs[2].bound_mean < 0.75 * ibp[0].bound_mean
    doc = json.loads(json.dumps(certs[2].to_dict()))
    assert doc["states"] == 100 and doc["bound_max"] >= doc["pgd_max"] and len(doc["bound"]) == 100


def test_the_action_change_attack_reuses_the_gradient_loop(reach_agent, reach_batch):
    from robustcheck.attacks import GradientAttack

    s, g = (x[:64] for x in reach_batch)
    atk = ActionChange(eps=0.1, coord=2, sign=-1, steps=10)
    assert isinstance(atk, GradientAttack) and not atk.needs_critic
    s_adv, g_adv = atk.perturb(reach_agent, s, g)
    assert (
        torch.equal(g_adv, g) and ((s_adv - s).abs() <= 0.1 * reach_agent.s_norm.std + 1e-5).all()
    )
    with torch.no_grad():
        moved = reach_agent.act(s_adv, g_adv)[:, 2] - reach_agent.act(s, g)[:, 2]
    assert (moved <= 1e-6).all() and moved.mean() < 0  # pushed down coordinate 2
    with pytest.raises(UsageError, match="sign"):
        ActionChange(sign=0)


def test_what_cannot_be_bounded_is_refused_clearly(reach_batch):
    s, g = (x[:4] for x in reach_batch)
    net = nn.Sequential(nn.Linear(13, 8), nn.SiLU(), nn.Linear(8, 4))
    with pytest.raises(UsageError, match="SiLU"):
        certified_bound(MLPAgent(10, 3, net), s, g, Uniform(eps=0.1))

    class Opaque(nn.Module):
        obs_dim, goal_dim, action_dim = 10, 3, 4

        def act(self, s, g):
            return torch.zeros(len(s), 4)

    with pytest.raises(UsageError, match="MLP policy"):
        policy_network(Opaque())
    with pytest.raises(UsageError, match="method"):
        certified_bound(GCAgent(10, 3, 4), s, g, Uniform(eps=0.1), method="lp")
    # another hidden activation: CROWN does not apply, the bound is IBP's and says so
    tanh_net = nn.Sequential(nn.Linear(13, 8), nn.Tanh(), nn.Linear(8, 4), nn.Tanh())
    *_, used = action_bounds(MLPAgent(10, 3, tanh_net), s, g, Uniform(eps=0.1))
    assert used == "ibp"


@pytest.mark.slow
def test_assert_certified_passes_and_fails_with_the_table():
    cert = rc.assert_certified(ZOO, "FetchReach-v4", eps=0.0, max_action_change=0.0, episodes=1)
    assert cert.bound_max == 0.0 and cert.n_states == 50
    assert repr(cert) == (  # one line, as a Result's (the arrays stay in .bound)
        "Certification(agent='FetchReach-v4/ddpg', env_id='FetchReach-v4', eps=0, "
        f"target=state, space=norm, method='crown', states=50, bound_max=0.0000"
        f"{'' if cert.empirical_max is None else f', empirical_max={cert.empirical_max:.4f}'})"
    )
    with pytest.raises(AssertionError, match="not certified") as e:
        rc.assert_certified(ZOO, "FetchReach-v4", eps=0.1, max_action_change=0.01, episodes=1)
    msg = str(e.value)
    assert "bound (crown)" in msg and "PGD's largest change" in msg and "0.01" in msg
    with pytest.raises(UsageError, match="max_action_change"):
        rc.assert_certified(ZOO, "FetchReach-v4", eps=0.1, max_action_change=-1, episodes=1)


@pytest.mark.slow
def test_the_plugin_records_certifications_in_the_report(pytester):
    pytester.makepyfile(
        test_cert=f"""
def test_certified(robustness):
    robustness.assert_certified("{ZOO}", "FetchReach-v4", eps=0.01, max_action_change=2.0)

def test_not_certified(robustness):
    robustness.assert_certified("{ZOO}", "FetchReach-v4", eps=0.1, max_action_change=0.01)
"""
    )
    report = pytester.path / "report.json"
    result = pytester.runpytest(
        "-p", "no:xdist", "--robustcheck-episodes", "1", "--robustcheck-report", str(report)
    )
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(
        ["*not certified*", "*certified(eps=0.1, target=state, space=norm) ≤ 0.01*FAIL*"]
    )
    records = json.loads(report.read_text())["evaluations"]
    assert [r["kind"] for r in records] == ["certified", "certified"]
    assert [r["passed"] for r in records] == [True, False]
    assert all(r["bound_max"] >= r["pgd_max"] - ROUNDING for r in records)
    from robustcheck.report import read_report

    assert read_report(report) == []  # nothing the fixer could harden for
    assert "requirement(s) failed; to harden" not in result.stdout.str()  # nor a hint to


def test_scan_certify_prints_the_bound_beside_pgd(capsys, tmp_path):
    from robustcheck.cli import main

    out = tmp_path / "scan.json"
    code = main(
        ["scan", ZOO, "--attack", "uniform(eps=0.05)", "--eps", "0.05", "--episodes", "1",
         "--certify", "--json", str(out)]
    )  # fmt: skip
    stdout = capsys.readouterr().out
    assert code == 0
    words = " ".join(stdout.split())  # (the title wraps on a narrow terminal)
    assert "certified bound (crown)" in words and "bound max" in words and "PGD max" in words
    doc = json.loads(out.read_text())
    (cert,) = doc["certified"]
    assert cert["eps"] == 0.05 and cert["states"] == 50 and cert["bound_max"] >= cert["pgd_max"]


def test_an_agent_without_a_normaliser_is_bounded_in_the_statistics_it_is_attacked_in():
    """ε in norm space for an MLP without a normaliser is measured in other statistics
    (WithInputStats): the ball follows them, the network is the agent's own."""
    from robustcheck.agent import InputStats, WithInputStats

    agent = random_mlp(3, 10, 3, [16, 16], 4, squash=True, normalised=False, scaled=True)
    gen = torch.Generator().manual_seed(0)
    s, g = torch.randn(8, 10, generator=gen), torch.randn(8, 3, generator=gen)
    stats = InputStats(torch.zeros(10), torch.full((10,), 3.0), torch.zeros(3),
                       torch.ones(3), "test statistics")  # fmt: skip
    wrapped = WithInputStats(agent, stats)
    ball = Uniform(eps=0.05, target="both")
    bound = certified_bound(wrapped, s, g, ball)
    assert (bound + ROUNDING >= empirical_change(wrapped, s, g, ball)).all()
    # a wider ball on the state (std 3 > 1) than the raw one, the same on the goal: the
    # intervals contain the raw ball's
    wide = certified_bound(wrapped, s, g, ball, method="ibp")
    assert (wide >= certified_bound(agent, s, g, ball, method="ibp") - 1e-12).all()
    assert bound.mean() > certified_bound(agent, s, g, ball).mean()
