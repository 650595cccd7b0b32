"""Batched attacked evaluation: determinism, independence of grouping, agreement with a
plain sequential loop (one stock env, batch-1 torch calls: how paper repos evaluate)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import robustcheck as rc
from robustcheck import seeding
from robustcheck.attacks import parse
from robustcheck.envs import EPISODE_STEPS, import_gym
from robustcheck.errors import UsageError
from robustcheck.evaluation import MAX_RETURN

ATTACKS = [
    "none",
    "uniform(eps=0.1, target=both)",
    "sa-pgd(eps=0.1, target=state)",
    "scr-pgd(eps=0.1, target=state, neg=-s-g, random_start=true)",
]


@pytest.fixture(scope="module")
def zoo_agent():
    return rc.load_agent("FetchReach-v4/ddpg")


def sequential_reference(agent, env_id, attack, seeds, episodes):
    """The naive loop: one stock gymnasium env (all wrappers), one episode at a time."""
    attack = parse(attack)
    env = import_gym().make(env_id)
    out_returns, out_dist = [], []
    for seed in seeds:
        for ep_seed in seeding.episode_seeds(seed, episodes):
            noise = seeding.uniform_table(np.array([ep_seed]), seeding.NOISE, (EPISODE_STEPS, 13))[
                0
            ]
            obs, _ = env.reset(seed=int(ep_seed))
            ret = 0.0
            for t in range(EPISODE_STEPS):
                s = torch.as_tensor(obs["observation"], dtype=torch.float32)[None]
                g = torch.as_tensor(obs["desired_goal"], dtype=torch.float32)[None]
                sa, ga = attack.perturb(agent, s, g, torch.from_numpy(noise[t])[None])
                with torch.no_grad():
                    a = agent.act(sa, ga)[0].numpy()
                obs, reward, *_ = env.step(a)
                ret += 0.98**t * (float(reward) + 1.0)
            out_returns.append(ret)
            out_dist.append(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
    return np.array(out_returns), np.array(out_dist)


@pytest.mark.slow
@pytest.mark.parametrize("attack", ATTACKS)
def test_batched_evaluation_matches_a_sequential_reference_loop(zoo_agent, attack):
    r = rc.evaluate(zoo_agent, "FetchReach-v4", attack, episodes=4, seeds=[0, 1])
    ref_ret, ref_dist = sequential_reference(zoo_agent.agent, "FetchReach-v4", attack, [0, 1], 4)
    np.testing.assert_allclose(r.returns.reshape(-1), ref_ret, atol=1e-6)
    np.testing.assert_allclose(r.final_distance.reshape(-1), ref_dist, atol=1e-4)


def test_evaluation_is_deterministic_and_independent_of_grouping(zoo_agent):
    atk = "scr-pgd(eps=0.1, target=state, neg=-s-g)"
    a = rc.evaluate(zoo_agent, "FetchReach-v4", atk, episodes=5, seeds=[0, 1])
    b = rc.evaluate(zoo_agent, "FetchReach-v4", atk, episodes=5, seeds=[0, 1])
    c = rc.evaluate(zoo_agent, "FetchReach-v4", atk, episodes=5, seeds=[0, 1], wave=3, workers=1)
    assert np.array_equal(a.returns, b.returns)
    assert np.array_equal(a.final_distance, b.final_distance)
    assert np.array_equal(a.returns, c.returns)
    np.testing.assert_allclose(a.final_distance, c.final_distance, atol=1e-6)


def test_result_statistics(zoo_agent):
    r = rc.evaluate(zoo_agent, "FetchReach-v4", None, episodes=5, seeds=[0, 1, 2])
    assert r.returns.shape == (3, 5)
    assert np.allclose(r.per_seed_mean, r.returns.mean(1))
    assert r.std == pytest.approx(r.per_seed_mean.std())
    lo, hi = r.ci()
    assert lo <= r.mean <= hi
    assert 0 <= r.mean <= MAX_RETURN
    d = r.to_dict()
    assert d["returns"] == r.returns.tolist() and d["attack"] == "none"
    assert "return" in str(r)


def test_worst_of_picks_the_lowest_member(zoo_agent):
    r = rc.evaluate(zoo_agent, "FetchReach-v4", "worst(eps=0.1)", episodes=2)
    assert len(r.members) == 9
    assert r.mean == min(m.mean for m in r.members)
    assert r.ensemble == "worst(eps=0.1, target=state)"
    # its line says it is an ensemble, which member won, and how many ran
    assert f"under worst(eps=0.1, target=state) (worst of 9 attacks: {r.attack}): " in str(r)


def test_a_failure_with_no_perturbation_says_the_agent_fails_without_attack(zoo_agent):
    """What hypothesis shrinks to when the agent misses the threshold clean: ε = 0."""
    for attack, says in (("uniform(eps=0)", True), ("none", True), ("uniform(eps=0.2)", False)):
        r = rc.evaluate(zoo_agent, "FetchReach-v4", attack, episodes=1)
        with pytest.raises(AssertionError) as e:
            rc.assert_robust(r, min_return=31.5)
        assert ("the agent fails this without attack" in str(e.value)) is says, attack


def test_dimension_mismatch_is_a_usage_error(zoo_agent):
    with pytest.raises(UsageError, match="does not fit FetchPush-v4"):
        rc.evaluate(zoo_agent, "FetchPush-v4", None, episodes=1)


def test_bad_evaluation_arguments(zoo_agent):
    with pytest.raises(UsageError, match="unknown env id"):
        rc.evaluate(zoo_agent, "FetchReach-v9", None)
    with pytest.raises(UsageError, match="episodes"):
        rc.evaluate(zoo_agent, "FetchReach-v4", None, episodes=0)
    with pytest.raises(UsageError, match="≥ 0"):
        rc.evaluate(zoo_agent, "FetchReach-v4", "uniform(eps=-1)")


def test_sa_attack_on_agent_without_critic_is_refused(reach_batch):
    from robustcheck.agent import GCAgent

    with pytest.raises(UsageError, match="critic"):
        rc.evaluate(
            GCAgent(10, 3, 4, critic=False), "FetchReach-v4", "sa-fgsm(eps=0.1)", episodes=1
        )


def test_sa_through_another_agents_critic_is_that_critics_attack_on_this_policy(zoo_agent):
    """A transfer attack: the agent's own critic passed as "another's" is the plain SA
    evaluation to the bit; a different critic moves the result and is named in it."""
    from robustcheck.agent import GCAgent

    spec, kw = "sa-pgd(eps=0.1)", dict(episodes=3, seeds=[0])
    own = rc.evaluate(zoo_agent, "FetchReach-v4", spec, **kw)
    same = rc.evaluate(rc.with_critic(zoo_agent, zoo_agent), "FetchReach-v4", spec, **kw)
    np.testing.assert_array_equal(same.returns, own.returns)
    assert same.critic == f"critic of {zoo_agent.name} ({zoo_agent.critic}), transferred"
    torch.manual_seed(0)
    other = rc.LoadedAgent(GCAgent(10, 3, 4), {"name": "random critic"})
    moved = rc.evaluate(rc.with_critic(zoo_agent, other), "FetchReach-v4", spec, **kw)
    assert moved.critic == "critic of random critic, transferred"
    assert not np.array_equal(moved.returns, own.returns)  # (the attack's target moved)
    clean = rc.evaluate(rc.with_critic(zoo_agent, other), "FetchReach-v4", None, **kw)
    base = rc.evaluate(zoo_agent, "FetchReach-v4", None, **kw)
    np.testing.assert_array_equal(clean.returns, base.returns)  # the policy is its own
    # an agent without a critic is SA-attacked through one; and refused a critic-less one
    gcsl = rc.LoadedAgent(GCAgent(10, 3, 4, critic=False), {"name": "no critic"})
    assert rc.with_critic(gcsl, zoo_agent).agent.q is zoo_agent.agent.q
    with pytest.raises(UsageError, match="no critic has no critic to attack"):
        rc.with_critic(zoo_agent, gcsl)
    with pytest.raises(UsageError, match=r"sizes \(10, 3, 4\).*\(25, 3, 4\)"):
        rc.with_critic(GCAgent(25, 3, 4), zoo_agent)


def test_rc_evaluate_stays_the_function_after_the_module_is_imported():
    import robustcheck.evaluation  # noqa: F401

    assert callable(rc.evaluate) and rc.evaluate.__name__ == "evaluate"


def test_assertion_helpers(zoo_agent):
    from robustcheck.assertions import RobustnessError

    clean = rc.evaluate(zoo_agent, "FetchReach-v4", None, episodes=2)
    broken = rc.evaluate(zoo_agent, "FetchReach-v4", "scr-pgd(eps=0.3, neg=s-g)", episodes=2)
    assert rc.assert_robust(clean, min_return=25, min_success=0.9) is clean
    with pytest.raises(RobustnessError, match="success rate"):
        rc.assert_robust(broken, min_return=0, min_success=0.5)
    with pytest.raises(UsageError, match=r"min_success is a fraction in \[0, 1\] \(e.g. 0.9\)"):
        rc.assert_robust(broken, min_success=90)
    # a threshold the clean run misses too: no defence is the fix, and the message says so
    with pytest.raises(RobustnessError, match=r"the clean return .* misses it too"):
        rc.assert_robust(broken, min_return=31, clean=clean)
    with pytest.raises(RobustnessError, match="dropped"):
        rc.assert_robust(broken, min_return=0, clean=clean, max_drop=0.5)
    with pytest.raises(RobustnessError, match="dropped"):  # a requirement on its own
        rc.assert_robust(broken, clean=clean, max_drop=0.5)
    assert rc.assert_robust(clean, clean=clean, max_drop=0.0) is clean
    with pytest.raises(UsageError, match="give a requirement"):
        rc.assert_robust(clean)
    with pytest.raises(RobustnessError, match="not the more robust"):
        rc.assert_more_robust(broken, broken, clean_a=clean, clean_b=clean)
    # like with like only: one attack, clean results of the same agents and episodes
    with pytest.raises(UsageError, match="evaluate both with one attack"):
        rc.assert_more_robust(broken, clean, clean_a=clean, clean_b=clean)
    with pytest.raises(UsageError, match="is an attacked one"):
        rc.assert_more_robust(broken, broken, clean_a=broken, clean_b=clean)
    other_seed = rc.evaluate(zoo_agent, "FetchReach-v4", None, episodes=2, seeds=[3])
    with pytest.raises(UsageError, match="different episodes"):
        rc.assert_more_robust(broken, broken, clean_a=other_seed, clean_b=clean)
    with pytest.raises(UsageError, match="can never be met"):
        rc.assert_robust(clean, min_return=32)


def test_do_nothing_floor_is_a_frozen_agent_on_the_same_episodes():
    from robustcheck.agent import GCAgent
    from robustcheck.evaluation import do_nothing_return

    agent = GCAgent(25, 3, 4)
    last = [m for m in agent.actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    frozen = rc.evaluate(agent, "FetchPush-v4", None, episodes=4, seeds=[3, 4])
    assert do_nothing_return("FetchPush-v4", episodes=4, seeds=[3, 4]) == frozen.mean


def _bare_agent():
    """A torch actor with no normaliser of its own (as a user's agent often is)."""
    torch.manual_seed(0)
    net = torch.nn.Sequential(
        torch.nn.Linear(13, 32), torch.nn.ReLU(), torch.nn.Linear(32, 4), torch.nn.Tanh()
    )
    return rc.agents.from_torch(net, obs_dim=10, goal_dim=3)


def test_an_agent_without_a_normaliser_gets_rollout_statistics_never_raw():
    from robustcheck.agent import InputStats
    from robustcheck.evaluation import rollout_stats, with_input_stats

    agent = _bare_agent()
    assert InputStats.own(agent) is None  # zeros and ones: no statistics of its own
    r = rc.evaluate(agent, "FetchReach-v4", "uniform(eps=0.1)", episodes=2)
    assert r.space == "norm" and r.stats_source.startswith("clean rollouts of the agent")
    stats = rollout_stats(agent, "FetchReach-v4")
    assert stats.source == r.stats_source
    assert torch.equal(stats.s_std, rollout_stats(agent, "FetchReach-v4").s_std)  # seeded
    assert bool((stats.s_std >= 0.01).all()) and not bool((stats.s_std == 1).all())
    # the ball is ε × those stds, not ε in raw units
    wrapped = with_input_stats(agent, "FetchReach-v4").agent
    radius = parse("uniform(eps=0.1, target=state)").radius(wrapped)
    assert torch.allclose(radius[:10], 0.1 * stats.s_std)
    raw = rc.evaluate(agent, "FetchReach-v4", "uniform(eps=0.1, space=raw)", episodes=2)
    assert raw.stats_source is None and raw.space == "raw"
    clean = rc.evaluate(agent, "FetchReach-v4", None, episodes=2)
    assert clean.stats_source is None


def test_given_statistics_are_used_and_named(zoo_agent):
    from robustcheck.agent import InputStats

    agent = _bare_agent()
    s_mean, s_std, g_mean, g_std = zoo_agent.agent.input_stats()
    stats = InputStats(s_mean, s_std, g_mean, g_std, "the zoo agent's normaliser")
    r = rc.evaluate(agent, "FetchReach-v4", "uniform(eps=0.1)", episodes=2, stats=stats)
    assert r.stats_source == "the zoo agent's normaliser"
    own = rc.evaluate(zoo_agent, "FetchReach-v4", "uniform(eps=0.1)", episodes=2)
    assert own.stats_source == "own normaliser"
    with pytest.raises(UsageError, match="normalises its input itself"):
        rc.evaluate(zoo_agent, "FetchReach-v4", "uniform(eps=0.1)", episodes=1, stats=stats)


def test_comparing_agents_under_different_threat_models_is_refused(zoo_agent):
    agent = _bare_agent()
    kw = dict(episodes=2)
    a = rc.evaluate(zoo_agent, "FetchReach-v4", "uniform(eps=0.05)", **kw)
    b = rc.evaluate(agent, "FetchReach-v4", "uniform(eps=0.05)", **kw)
    clean_a = rc.evaluate(zoo_agent, "FetchReach-v4", None, **kw)
    clean_b = rc.evaluate(agent, "FetchReach-v4", None, **kw)
    with pytest.raises(UsageError, match="different threat models"):
        rc.assert_more_robust(a, b, clean_a=clean_a, clean_b=clean_b)
    raw = rc.evaluate(zoo_agent, "FetchReach-v4", "uniform(eps=0.05, space=raw)", **kw)
    with pytest.raises(UsageError, match="different threat models"):
        rc.assert_more_robust(a, raw, clean_a=clean_a, clean_b=clean_a)


@pytest.mark.slow  # (two full scans: 1.5 min)
def test_a_scan_in_one_pass_equals_each_attack_evaluated_on_its_own():
    """evaluate_many steps every attack's episodes together but calls each attack on its
    own rows: each result is bit-identical to its own evaluate() (SA through the critic,
    SCR, uniform noise, clean; two ε; two seeds), and so is a one-pass scan's table."""
    import robustcheck as rc
    from robustcheck.evaluation import evaluate_many
    from robustcheck.scan import scan

    agent = rc.load_agent("FetchReach-v4/ddpg")
    kw = dict(episodes=3, seeds=[0, 4])
    clean, table = scan(agent, "FetchReach-v4", [0.1, 0.3], one_pass=True, **kw)
    alone = rc.evaluate(agent, "FetchReach-v4", None, **kw)
    assert np.array_equal(clean.returns, alone.returns)
    for eps, row in table.items():
        for label, r in row:
            own = rc.evaluate(agent, "FetchReach-v4", r.attack, **kw)
            assert np.array_equal(r.returns, own.returns), (eps, label)
            assert np.array_equal(r.final_distance, own.final_distance), (eps, label)
            assert (r.stats_source, r.critic, r.agent) == (own.stats_source, own.critic, own.agent)
    assert len({r.mean for row in table.values() for _, r in row}) > 3  # attacks differ
    # attacks too large for one wave, and worst(...), are evaluated one by one: same numbers
    many = evaluate_many(agent, "FetchReach-v4", ["worst(eps=0.1)", None], wave=4, **kw)
    worst = rc.evaluate(agent, "FetchReach-v4", "worst(eps=0.1)", **kw)
    assert many[0].members and np.array_equal(many[0].returns, worst.returns)
    assert np.array_equal(many[1].returns, alone.returns)
    with pytest.raises(UsageError, match="choose --one-pass or --ray"):
        scan(agent, "FetchReach-v4", [0.1], one_pass=True, ray="", **kw)


def test_one_pass_measures_the_statistics_of_an_agent_without_a_normaliser_once(monkeypatch):
    """An actor without its own normaliser: norm-space ε needs statistics of its clean
    rollouts; one pass measures them once for all its attacks, and every result names
    the same source as its own evaluate()."""
    from torch import nn

    import robustcheck.evaluation as ev
    from robustcheck import agents, reference

    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(13, 16), nn.ReLU(), nn.Linear(16, 4), nn.Tanh())
    actor = agents.from_torch(net, obs_dim=10, goal_dim=3)
    calls = []
    real = reference.rollout_stats
    monkeypatch.setattr(
        reference, "rollout_stats", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    specs = ["uniform(eps=0.1)", "scr-fgsm(eps=0.1)", "scr-pgd(eps=0.1)"]
    many = ev.evaluate_many(actor, "FetchReach-v4", specs, episodes=2)
    assert len(calls) == 1
    for spec, r in zip(specs, many, strict=True):
        own = ev.evaluate(actor, "FetchReach-v4", spec, episodes=2)
        assert np.array_equal(r.returns, own.returns) and r.stats_source == own.stats_source


@pytest.mark.parametrize(
    "kw, fragment",
    [(dict(seeds=[0, 0]), "twice"), (dict(seeds=[0.5]), "whole numbers"),
     (dict(seeds=[-1]), "whole numbers"), (dict(seeds=[]), "at least one"),
     (dict(seeds="5-1"), "empty"), (dict(seeds=None), "sequence of seeds"),
     (dict(episodes=2.5), "whole number"), (dict(episodes="2"), "whole number"),
     (dict(episodes=True), "whole number"), (dict(episodes=0), "≥ 1"),
     (dict(workers="two"), "workers"), (dict(workers=1.5), "workers"),
     (dict(stats=5), "stats must be InputStats"), (dict(progress=5), "progress must be")],
)  # fmt: skip
def test_the_librarys_seeds_and_episodes_are_checked_as_the_cli_checks_them(kw, fragment):
    """A seed named twice would count its episodes twice; 0.5 would run seed 0."""
    with pytest.raises(UsageError, match=fragment):
        rc.evaluate("FetchReach-v4/ddpg", "FetchReach-v4", **{"episodes": 1, **kw})


def test_the_library_takes_the_command_lines_seed_text_and_one_seed():
    from robustcheck.options import check_seeds

    assert check_seeds("0-2") == [0, 1, 2] and check_seeds(3) == [3]
    assert check_seeds(np.arange(2)) == [0, 1]  # (numpy ints are seeds too)
    r = rc.evaluate("FetchReach-v4/ddpg", "FetchReach-v4", episodes=1, seeds="0-1")
    assert r.returns.shape == (2, 1)


def test_library_arguments_that_are_not_what_they_should_be_are_one_clear_error(tmp_path):
    """Not an AttributeError or TypeError from deep inside: a UsageError naming the fix."""
    r = rc.evaluate("FetchReach-v4/ddpg", "FetchReach-v4", episodes=1)
    with pytest.raises(UsageError, match="result must be a Result"):
        rc.assert_robust(5, min_return=1)  # type: ignore[arg-type]
    with pytest.raises(UsageError, match="clean must be a Result"):
        rc.assert_robust(r, max_drop=0.1, clean=29.0)  # type: ignore[arg-type]
    with pytest.raises(UsageError, match="clean_b must be a Result"):
        rc.assert_more_robust(r, r, clean_a=r, clean_b=None)  # type: ignore[arg-type]
    for kw, fragment in [(dict(min_return=-3), "≥ 0"), (dict(min_return=5, seeds=[0.7]), "0.7"),
                         (dict(min_return=5, episodes="10"), "episodes")]:  # fmt: skip
        with pytest.raises(UsageError, match=fragment):
            rc.Requirement("scr-pgd(eps=0.1)", **kw)
    assert rc.Requirement("scr-pgd(eps=0.1)", 5, seeds="0-2").seeds == (0, 1, 2)
    path = rc.load_agent("FetchReach-v4/ddpg").meta["path"]
    with pytest.raises(UsageError, match="an agent of FetchReach-v4, not FetchPush-v4"):
        rc.agents.load(path, env_id="FetchPush-v4")
    assert rc.agents.load(path, env_id="FetchReach-v4").env_id == "FetchReach-v4"
    # with_critic takes names, as evaluate does
    assert rc.with_critic("FetchReach-v4/gcsl", "FetchReach-v4/ddpg").agent.q is not None
