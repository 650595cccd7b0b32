"""SCAA and SAR, composed onto the algorithms (no copied training loops)."""

from __future__ import annotations

import pytest
import torch

from robustcheck.algos.common import TrainConfig, train
from robustcheck.algos.ddpg import DDPG
from robustcheck.algos.gcsl import GCSL
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler
from robustcheck.defenses.sar import sar_term, with_sar
from robustcheck.defenses.scaa import DEFAULT_ATTACK, augment, with_scaa

CFG = TrainConfig(epochs=1, cycles=2, batches=3, batch_size=64, eval_critic_updates=0)


@pytest.fixture(scope="module")
def reach_data(reach_episodes):
    return Transitions.from_episodes(reach_episodes)


def no_eval(agent):
    return {"eval_return": 0.0, "eval_success": 0.0}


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


@pytest.mark.parametrize("base", [DDPG, GCSL])
def test_scaa_trains_any_algorithm(reach_data, base):
    factory = with_scaa(base)
    out = train(factory, reach_data, "FetchReach-v4", CFG, evaluate_fn=no_eval)
    assert out.log and factory.trains_critic == base.trains_critic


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
    out = train(with_sar(DDPG, beta=0.5), reach_data, "FetchReach-v4", CFG, evaluate_fn=no_eval)
    assert "simsr_loss" in out.log[0]
