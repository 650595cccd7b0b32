"""The five attacks: threat model, maths, direction, spec strings."""

from __future__ import annotations

import math

import pytest
import torch

from robustcheck.attacks import (
    KINDS,
    NEGATIVES,
    SAFGSM,
    SAPGD,
    SCRFGSM,
    SCRPGD,
    Uniform,
    WorstOf,
    parse,
)
from robustcheck.errors import UsageError

OBS = 10
SINGLE = [
    Uniform,
    SAFGSM,
    SAPGD,
    *[lambda neg=n, **kw: SCRFGSM(neg=neg, **kw) for n in NEGATIVES],
    *[lambda neg=n, **kw: SCRPGD(neg=neg, **kw) for n in NEGATIVES],
]


@pytest.mark.parametrize("make", SINGLE)
@pytest.mark.parametrize("target", ["state", "goal", "both"])
@pytest.mark.parametrize("space", ["norm", "raw"])
def test_attack_stays_in_its_ball_and_on_its_target(make, target, space, reach_agent, reach_batch):
    s, g = reach_batch
    atk = make(eps=0.1, target=target, space=space, eps_goal=0.05 if target == "both" else None)
    noise = torch.rand(len(s), 13) * 2 - 1
    sa, ga = atk.perturb(reach_agent, s, g, noise)
    s_std, g_std = reach_agent.s_norm.std, reach_agent.g_norm.std
    s_scale = s_std if space == "norm" else torch.ones_like(s_std)
    g_scale = g_std if space == "norm" else torch.ones_like(g_std)
    eps_g = 0.05 if target == "both" else 0.1
    tol = 1e-5
    ds, dg = (sa - s).abs(), (ga - g).abs()
    if target in ("state", "both"):
        assert (ds <= 0.1 * s_scale + tol).all()
        assert ds.max() > 0  # it did move
    else:
        assert torch.equal(sa, s)
    if target in ("goal", "both"):
        assert (dg <= eps_g * g_scale + tol).all()
        assert dg.max() > 0
    else:
        assert torch.equal(ga, g)


@pytest.mark.parametrize("spec", ["scr-pgd(eps=0, target=both, eps_goal=0.1)",
                                  "sa-pgd(eps=0, target=both, eps_goal=0.1)"])  # fmt: skip
def test_a_goal_ball_alone_is_attacked_not_stepped_by_zero(spec, reach_agent, reach_batch):
    """ε = 0 with a goal radius: the state stays, the goal moves inside its own ball (its
    step from ε_goal; an ε-derived step of 0 left the "attacked" return the clean one)."""
    s, g = reach_batch
    sa, ga = parse(spec).perturb(reach_agent, s, g)
    dg = (ga - g).abs()
    assert torch.equal(sa, s)
    assert dg.max() > 0 and (dg <= 0.1 * reach_agent.g_norm.std + 1e-5).all()


def _scr_loss(atk, agent, s, g, sa, ga):
    return atk.loss(agent, s, g, sa, ga).mean().item()


@pytest.mark.parametrize("neg", NEGATIVES)
def test_pgd_reaches_lower_scr_loss_than_fgsm(neg, reach_agent, reach_batch):
    s, g = reach_batch
    fgsm, pgd = SCRFGSM(eps=0.1, neg=neg), SCRPGD(eps=0.1, neg=neg)
    lf = _scr_loss(fgsm, reach_agent, s, g, *fgsm.perturb(reach_agent, s, g))
    lp = _scr_loss(pgd, reach_agent, s, g, *pgd.perturb(reach_agent, s, g))
    clean = _scr_loss(pgd, reach_agent, s, g, s, g)
    assert lp < lf < clean


def test_pgd_lowers_sa_loss_more_than_fgsm(reach_agent, reach_batch):
    s, g = reach_batch
    fgsm, pgd = SAFGSM(eps=0.1), SAPGD(eps=0.1)
    q = reach_agent.q
    clean = q(s, g, reach_agent.act(s, g)).mean().item()
    qf = q(s, g, reach_agent.act(*fgsm.perturb(reach_agent, s, g))).mean().item()
    qp = q(s, g, reach_agent.act(*pgd.perturb(reach_agent, s, g))).mean().item()
    assert qp < clean and qf < clean  # the SA attack lowers Q
    assert qp <= qf


def test_scr_loss_falls_over_pgd_iterations(reach_agent, reach_batch):
    s, g = reach_batch
    losses = [
        _scr_loss(
            SCRPGD(eps=0.1, neg="-s-g"),
            reach_agent,
            s,
            g,
            *SCRPGD(eps=0.1, neg="-s-g", steps=k, step=0.01).perturb(reach_agent, s, g),
        )
        for k in (1, 3, 6, 10)
    ]
    assert losses == sorted(losses, reverse=True) and losses[-1] < losses[0]


def test_pgd_descends_l_sim_so_similarity_rises(reach_agent, reach_batch):
    """Direction pin: V ← V − α·sign(∇L_sim) raises ψ(V)·ψ(neg); the reverse sign lowers it."""
    s, g = reach_batch
    atk = SCRPGD(eps=0.1, neg="-s+g")
    z_neg = reach_agent.encode(*atk.negative(reach_agent, s, g)).detach()

    def sim(s_):
        return (reach_agent.encode(s_, g) * z_neg).sum(-1).mean().item()

    assert sim(atk.perturb(reach_agent, s, g)[0]) > sim(s)
    # the reverse attack: one ascent step on L_sim of the same size
    x = s.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(atk.loss(reach_agent, s, g, x, g).sum(), x)
    reverse = s + 0.01 * reach_agent.s_norm.std * grad.sign()
    assert sim(reverse) < sim(s)
    with pytest.raises(UsageError):
        SCRPGD(eps=0.1, step=-0.01)  # negative step sizes are refused


def test_negation_is_taken_in_eps_space(reach_agent, reach_batch):
    s, g = reach_batch
    ns, _ = SCRPGD(neg="-s-g", space="norm").negative(reach_agent, s, g)
    # in the normalised space: norm(neg) = −norm(x) (before clipping)
    z = (s - reach_agent.s_norm.mean) / reach_agent.s_norm.std
    zn = (ns - reach_agent.s_norm.mean) / reach_agent.s_norm.std
    assert torch.allclose(zn, -z, atol=1e-4)
    ns_raw, ng_raw = SCRPGD(neg="s-g", space="raw").negative(reach_agent, s, g)
    assert torch.equal(ns_raw, s) and torch.equal(ng_raw, -g)


def test_gradients_flow_through_the_normaliser(reach_agent, reach_batch):
    s, g = reach_batch
    s = s.clone().requires_grad_(True)
    g = g.clone().requires_grad_(True)
    reach_agent.act(s, g).sum().backward()
    assert s.grad is not None and s.grad.abs().sum() > 0 and g.grad.abs().sum() > 0


def test_attacks_are_batched_per_sample(reach_agent, reach_batch):
    """One batched call equals per-sample calls (no cross-talk between samples)."""
    s, g = reach_batch
    atk = SCRPGD(eps=0.1, neg="-s-g")
    sa, _ = atk.perturb(reach_agent, s[:8], g[:8])
    one = torch.cat([atk.perturb(reach_agent, s[i : i + 1], g[i : i + 1])[0] for i in range(8)])
    assert torch.allclose(sa, one, atol=1e-6)


def test_uniform_uses_the_given_noise(reach_agent, reach_batch):
    s, g = reach_batch
    u = torch.ones(len(s), 13)
    sa, ga = Uniform(eps=0.1, space="raw").perturb(reach_agent, s, g, u)
    assert torch.allclose(sa - s, torch.full_like(s, 0.1)) and torch.equal(ga, g)


SPECS = [
    "none",
    "uniform(eps=0.1, target=state)",
    "sa-fgsm(eps=0.05, target=goal)",
    "sa-pgd(eps=0.1, target=both, eps_goal=0.02, steps=20)",
    "scr-fgsm(eps=0.1, target=state, neg=-s+g)",
    "scr-pgd(eps=0.1, target=state, neg=-s-g)",
    "scr-pgd(eps=0.03, target=goal, neg=s-g, space=raw, step=0.005, random_start=true)",
    "worst(eps=0.1, target=state)",
]


@pytest.mark.parametrize("spec", SPECS)
def test_spec_strings_round_trip(spec):
    atk = parse(spec)
    assert str(atk) == spec
    assert parse(str(atk)) == atk


def test_a_mistyped_attack_kind_gets_the_closest_one():
    with pytest.raises(UsageError, match=r"unknown attack 'scr-pdg': .* Did you mean 'scr-pgd'\?"):
        parse("scr-pdg(eps=0.1)")


def test_spec_aliases_and_defaults():
    assert str(parse("scr-pgd")) == "scr-pgd(eps=0.1, target=state, neg=-s-g)"
    assert parse("scr-pgd(neg=state)").neg == "-s+g"
    assert parse("SCR-PGD(eps=0.1)") == SCRPGD(eps=0.1)
    assert parse("clean") == parse("none")
    assert set(KINDS) == {"none", "uniform", "sa-fgsm", "sa-pgd", "scr-fgsm", "scr-pgd", "worst"}


@pytest.mark.parametrize(
    "spec, msg",
    [
        ("fgsm(eps=0.1)", "unknown attack"),
        ("scr-pgd(eps=-0.1)", "≥ 0"),
        ("scr-pgd(eps=nan)", "finite"),
        ("scr-pgd(eps=inf)", "finite"),
        ("scr-pgd(eps=abc)", "number"),
        ("scr-pgd(target=arm)", "target"),
        ("scr-pgd(neg=s+g)", "neg"),
        ("scr-pgd(steps=0)", "steps"),
        ("uniform(neg=-s-g)", "no parameter"),
        ("scr-pgd(eps=0.1", "cannot parse"),
        ("scr-pgd(space=pixels)", "space"),
    ],
)
def test_bad_specs_get_clear_errors(spec, msg):
    with pytest.raises(UsageError, match=msg):
        parse(spec)


def test_worst_of_members():
    w = WorstOf(eps=0.1)
    assert len(w.members(True)) == 9 and len(w.members(False)) == 7
    assert all(m.eps == 0.1 for m in w.members())


def test_sa_attack_without_critic_is_refused(reach_batch):
    from robustcheck.agent import GCAgent

    agent = GCAgent(10, 3, 4, critic=False)
    with pytest.raises(UsageError, match="critic"):
        SAPGD().perturb(agent, *reach_batch)


def test_default_pgd_schedule_is_the_papers():
    atk = SCRPGD()
    assert atk.steps == 10 and math.isclose(atk.eps / atk.steps, 0.01)


def test_plain_gradient_steps_descend_stay_in_the_ball_and_round_trip(reach_agent, reach_batch):
    """update=grad: the paper's Def. 4 as written (V ← V − α·∇L), projected like PGD."""
    s, g = reach_batch
    atk = parse("scr-pgd(eps=0.1, neg=-s+g, update=grad)")
    assert str(atk) == "scr-pgd(eps=0.1, target=state, neg=-s+g, update=grad)"
    assert parse(str(atk)) == atk
    adv, _ = atk.perturb(reach_agent, s, g)
    r = atk.radius(reach_agent)[:10]
    assert bool(((adv - s).abs() <= r + 1e-6).all())
    ctx = atk.prepare(reach_agent, s, g)
    before = atk.loss(reach_agent, s, g, s, g, ctx).mean()
    after = atk.loss(reach_agent, s, g, adv, g, ctx).mean()
    assert after < before  # it descends L_sim, as the sign version does
    signed = parse("scr-pgd(eps=0.1, neg=-s+g)").perturb(reach_agent, s, g)[0]
    # plain steps of 0.01 × ∇ use less of the ball than sign steps of 0.01
    assert (adv - s).abs().mean() < (signed - s).abs().mean()
    with pytest.raises(UsageError, match="update"):
        parse("scr-pgd(update=adam)")


def test_paper_set_variants_change_only_what_they_name():
    """``update`` reaches every gradient attack; ``columns="traced"`` moves exactly the
    two traced SCR columns off the state, and labels say where they went."""
    from robustcheck.attacks.kinds import TRACED, paper_attack_set

    stated = paper_attack_set(0.1)
    traced = paper_attack_set(0.1, update="grad", columns="traced")
    assert len(stated) == len(traced) == 9
    for (l0, a0), (l1, a1) in zip(stated, traced, strict=True):
        moved = TRACED.get(tuple(l0.split(" ")[:2]))  # type: ignore[arg-type]
        assert l1 == (l0 if moved is None else f"{l0} ({moved})")
        assert a1.target == (moved or "state")
        assert getattr(a1, "update", "grad") == "grad" and getattr(a0, "update", "sign") == "sign"
        assert parse(str(a1)) == a1  # what ran is written in its spec
    assert [a.target for _, a in paper_attack_set(0.1, target="both")] == ["both"] * 9
    with pytest.raises(UsageError, match="traced"):
        paper_attack_set(0.1, target="goal", columns="traced")
    with pytest.raises(UsageError, match="columns"):
        paper_attack_set(0.1, columns="guessed")


def test_traced_columns_are_where_the_papers_numbers_are():
    """The evidence behind TRACED, re-read from the paper's numbers: each traced Table 1
    column equals (mean and ±) the appendix cell it is traced to in most agents, and no
    other SCR column of Table 1 matches an appendix twin more than once (all-zero cells,
    FetchSlide's, match anything and are not counted)."""
    from robustcheck.attacks.kinds import TRACED
    from robustcheck.zoo import Zoo

    paper = Zoo.discover().paper_numbers()
    c1, ca = paper["table1_columns"], paper["appendix_columns"]

    def matches(label: str, cell: str) -> int:
        i, j = c1.index(label), ca.index(cell)
        return sum(
            row[i] == paper["appendix"][name][j] != 0
            and paper["table1_std"][name][i] == paper["appendix_std"][name][j]
            for name, row in paper["table1"].items()
        )

    for (kind, neg), on in TRACED.items():
        assert matches(f"{kind} {neg}", f"{on} {kind} {neg}") >= 7
    for label in c1:
        if label.startswith("SCR") and tuple(label.split(" ")) not in TRACED:
            kind, neg = label.split(" ")
            assert max(matches(label, f"{on} {kind} {neg}") for on in ("both", "goal")) <= 1
