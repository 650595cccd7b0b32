"""SCAA and SAR, composed onto the algorithms (no copied training loops)."""

from __future__ import annotations

import pytest
import torch

from robustcheck.algos import TrainConfig
from robustcheck.algos.callbacks import (
    CallbackList,
    KeepBest,
    StopWhen,
    TrainCallback,
    default_callbacks,
)
from robustcheck.algos.registry import BASE_SPECS
from robustcheck.algos.training import WarmStart, train
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler
from robustcheck.defenses.sar import sar_term, with_sar
from robustcheck.defenses.scaa import DEFAULT_ATTACK, augment, with_scaa

ENV = "FetchReach-v4"
CFG = TrainConfig(epochs=1, cycles=2, batches=3, batch_size=64, eval_critic_updates=0)


@pytest.fixture(scope="module")
def reach_data(reach_episodes):
    return Transitions.from_episodes(reach_episodes)


class NoEval(TrainCallback):
    """Stands in for the clean evaluation (no rollouts): every epoch scores 0."""

    def on_epoch_end(self, run, row):
        row.eval_return, row.eval_success = 0.0, 0.0


def no_eval(cfg):
    return default_callbacks(ENV, cfg, evaluation=NoEval())


def test_scaa_batch_is_clean_plus_its_scr_twin(reach_agent, reach_data):
    b = HERSampler(reach_data, 0.5, seed=0).sample(32)
    aug = augment(reach_agent, b, DEFAULT_ATTACK)
    assert aug.s.shape[0] == 64
    assert torch.equal(aug.s[:32], b.s) and torch.equal(aug.g[32:], b.g)  # state-only attack
    assert torch.equal(aug.a[32:], b.a) and torch.equal(aug.r[32:], b.r)
    delta = (aug.s[32:] - b.s).abs()
    assert (delta <= 0.1 * reach_agent.s_norm.std + 1e-5).all() and delta.max() > 0
    # the twin is the evaluation attack's output, not a copy of it
    expect, _ = DEFAULT_ATTACK.perturb(reach_agent, b.s, b.g)
    assert torch.allclose(aug.s[32:], expect)


@pytest.mark.parametrize("name", ["ddpg", "gcsl"])
def test_scaa_trains_any_algorithm(reach_data, name):
    base = BASE_SPECS[name]
    spec = with_scaa(base)
    out = train(spec, reach_data, ENV, CFG, callbacks=no_eval(CFG))
    assert out.log and spec.trains_critic == base.trains_critic


def test_sar_term_replaces_the_reward_difference_and_trains(reach_agent, reach_data):
    b = HERSampler(reach_data, 0.5, seed=0).sample(16)
    perm = torch.roll(torch.arange(16), 1)
    torch.manual_seed(0)
    state_only = sar_term(beta=0.0)(reach_agent, b, perm)
    torch.manual_seed(0)
    both = sar_term(beta=1.0)(reach_agent, b, perm)
    assert both.shape == (16,) and (state_only >= 0).all() and state_only.sum() > 0
    assert (both >= state_only - 1e-6).all()  # β adds the (non-negative) goal term
    # unlike |r_i − r_j|, SAR is informative when all rewards are equal (sparse rewards)
    spec = with_sar(BASE_SPECS["ddpg"], beta=0.5)
    out = train(spec, reach_data, ENV, CFG, callbacks=no_eval(CFG))
    assert "simsr_loss" in out.log[0].losses


def test_scaa_splits_the_twins_between_attacks(reach_agent, reach_data):
    from robustcheck.attacks import SCRPGD

    b = HERSampler(reach_data, 0.5, seed=0).sample(30)
    a1, a2 = SCRPGD(eps=0.1, neg="s-g"), SCRPGD(eps=0.05, neg="-s-g")
    aug = augment(reach_agent, b, [a1, a2])
    assert aug.s.shape[0] == 60
    assert torch.allclose(aug.s[30:45], a1.perturb(reach_agent, b.s[:15], b.g[:15])[0])
    assert torch.allclose(aug.s[45:], a2.perturb(reach_agent, b.s[15:], b.g[15:])[0])


def test_scaa_same_layout_keeps_the_batch_size(reach_agent, reach_data):
    from robustcheck.defenses.scaa import WithSCAA

    seen = []

    class Spy:
        name, default_relabel = "spy", 0.5

        def update(self, b):
            seen.append(len(b.s))
            return {}

    b = HERSampler(reach_data, 0.5, seed=0).sample(64)
    WithSCAA(Spy(), reach_agent, CFG, twins="same").update(b)
    WithSCAA(Spy(), reach_agent, CFG, twins="double").update(b)
    assert seen == [64, 128]


def test_gofar_warm_up_fits_value_and_discriminator_but_not_the_policy(reach_agent, reach_data):
    import copy

    from robustcheck.algos.gofar import GoFAR

    agent = copy.deepcopy(reach_agent)
    algo = GoFAR(agent, CFG)
    actor = {k: v.clone() for k, v in agent.state_dict().items()}
    value = [p.clone() for p in algo.value.parameters()]
    sampler = HERSampler(reach_data, 0.0, seed=0)
    for _ in range(3):
        algo.warm_up(sampler.sample(64))
    assert all(torch.equal(actor[k], v) for k, v in agent.state_dict().items())
    assert any(not torch.equal(a, b) for a, b in zip(value, algo.value.parameters()))


def test_warm_start_keeps_weights_and_stops_when_done(reach_agent, reach_data):
    cfg = TrainConfig(epochs=5, cycles=1, batches=2, batch_size=32, eval_critic_updates=0)
    calls = []

    class ScoreEval(TrainCallback):
        def on_epoch_end(self, run, row):
            calls.append(1)
            row.eval_return = float(len(calls))

    keep = KeepBest(lambda row: row.eval_return)
    callbacks = CallbackList([ScoreEval(), keep, StopWhen(lambda row: row.eval_return >= 2)])
    out = train(
        BASE_SPECS["ddpg"], reach_data, ENV, cfg, callbacks=callbacks,
        warm_start=WarmStart(reach_agent),
    )  # fmt: skip
    assert len(out.log) == 2  # stopped as soon as done() held
    # the normaliser is the warm agent's, not refitted
    assert torch.equal(out.agent.s_norm.mean, reach_agent.s_norm.mean)


def test_defended_algorithm_names(reach_agent):
    from robustcheck.defenses.registry import defended_algorithm
    from robustcheck.errors import UsageError

    assert defended_algorithm("ddpg", "scaa").name == "ddpg+scaa"
    assert defended_algorithm("gofar-simsr", "sar").name == "gofar-simsr+sar"
    assert defended_algorithm("gofar-simsr", "scaa").name == "gofar-simsr+scaa"
    assert defended_algorithm("ddpg-simsr", "scaa+sar").name == "ddpg-simsr+sar+scaa"
    assert defended_algorithm("ddpg+scaa", "scaa").name == "ddpg+scaa"
    with pytest.raises(UsageError, match="cannot fine-tune"):
        defended_algorithm("sb3-td3", "scaa")


@pytest.mark.parametrize("name", ["gofar-simsr+scaa", "gcsl-simsr+sar+scaa"])
def test_every_defended_name_trains_by_name(reach_data, name):
    """What `robustcheck fix` names its agents can also be trained from scratch by name."""
    from robustcheck.algos import DEFENDED
    from robustcheck.defenses.registry import get_algorithm

    assert name in DEFENDED
    cfg = TrainConfig(epochs=1, cycles=1, batches=2, batch_size=32, eval_critic_updates=0)
    out = train(get_algorithm(name), reach_data, ENV, cfg, callbacks=no_eval(cfg))
    assert out.log and "simsr_loss" in out.log[0].losses
