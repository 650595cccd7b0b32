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
from robustcheck.data.her import HERSampler
from robustcheck.defenses.sar import sar_term, with_sar
from robustcheck.defenses.scaa import DEFAULT_ATTACK, augment, with_scaa

ENV = "FetchReach-v4"
CFG = TrainConfig(epochs=1, cycles=2, batches=3, batch_size=64, eval_critic_updates=0)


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


def test_early_stopping_keeps_no_epoch_before_a_from_scratch_schedule_settles(reach_data):
    """Trained from scratch, ``+sareg`` has its ε off for the first half of the updates:
    an early-stopping run whose clean return peaks there must neither keep nor stop on
    those epochs (it would write a plain agent named defended)."""
    from robustcheck.defenses.sareg import with_sareg

    cfg = TrainConfig(epochs=8, cycles=1, batches=2, batch_size=32, eval_critic_updates=0,
                      patience=1)  # fmt: skip
    spec = with_sareg(BASE_SPECS["ddpg"])
    assert spec.settled_epoch(cfg) == 6  # the ramp (0.5, 0.75) of 8 epochs
    scores = iter([9.0, 1, 1, 1, 1, 1, 2.0, 3.0])  # the best clean return is epoch 0's

    class ScoreEval(TrainCallback):
        def on_epoch_end(self, run, row):
            row.eval_return = next(scores)

    class Meta(TrainCallback):
        def on_train_end(self, run):
            self.meta = dict(run.meta)

    keep, meta = KeepBest(lambda row: row.eval_return, patience=1), Meta()
    out = train(spec, reach_data, ENV, cfg, callbacks=CallbackList([ScoreEval(), keep, meta]))
    assert len(out.log) == 8 and meta.meta["selected_epoch"] == 7
    assert "epochs before 7 not eligible (ddpg+sareg's schedule)" in meta.meta["early_stopping"]
    assert out.log[-1].to_dict()["sareg_eps"] > 0  # the kept epoch ran the regulariser
    # the plain algorithm, same scores: epoch 0 kept, stopped after patience 1
    scores = iter([9.0, 1, 1, 1, 1, 1, 2.0, 3.0])
    keep = KeepBest(lambda row: row.eval_return, patience=1)
    plain = train(BASE_SPECS["ddpg"], reach_data, ENV, cfg,
                  callbacks=CallbackList([ScoreEval(), keep, meta]))  # fmt: skip
    assert len(plain.log) == 2 and meta.meta["selected_epoch"] == 0


def test_a_restored_best_epoch_before_the_schedule_settles_is_dropped(reach_agent):
    """A resumed run whose saved best predates the rule (or whose --epochs grew, moving
    the schedule) must not keep that epoch: it is dropped at the next epoch's end."""
    from types import SimpleNamespace

    from robustcheck.algos.rows import EpochRow
    from robustcheck.defenses.sareg import with_sareg

    cfg = TrainConfig(epochs=8, patience=1)
    run = SimpleNamespace(spec=with_sareg(BASE_SPECS["ddpg"]), cfg=cfg, warm_started=False,
                          agent=reach_agent, log=[])  # fmt: skip
    keep = KeepBest(lambda row: row.eval_return, patience=1)
    keep.restore({}, {"best_epoch": 2, "best_return": 9.0})  # a state saved at epoch 3
    keep.on_epoch_end(run, EpochRow(5, {}, eval_return=1.0))  # still ramping: none kept
    run.log = [EpochRow(5, {})]
    assert keep.best_epoch == -1 and not keep.should_stop(run)
    keep.on_epoch_end(run, EpochRow(6, {}, eval_return=1.0))
    assert keep.best_epoch == 6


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


# -- the state-adversarial smoothness regulariser (SAReg, SA-DDPG's) ------------------------


@pytest.mark.parametrize(
    "threat",
    ["uniform(eps=0.1, target=state)", "uniform(eps=0.05, target=both, eps_goal=0.2)",
     "sa-pgd(eps=0.1, target=goal, space=raw)"],
)  # fmt: skip
def test_sareg_inner_max_stays_in_the_ball_and_beats_a_random_point(
    reach_agent, reach_batch, threat
):
    from robustcheck.attacks import parse
    from robustcheck.defenses.sareg import threat_ball

    atk = parse(threat)
    ball = threat_ball(atk)
    assert (ball.eps, ball.target, ball.space, ball.eps_goal) == (
        atk.eps, atk.target, atk.space, atk.eps_goal
    ) and ball.random_start and ball.steps == 5  # fmt: skip
    s, g = reach_batch
    x = torch.cat([s, g], -1)
    r = ball.radius(reach_agent)
    noise = torch.rand(x.shape, generator=torch.Generator().manual_seed(1)) * 2 - 1
    s_adv, g_adv = ball.perturb(reach_agent, s, g, noise)
    delta = (torch.cat([s_adv, g_adv], -1) - x).abs()
    assert (delta <= r + 1e-5).all()  # in the ball, on the target dims only
    assert ((r == 0) <= (delta == 0)).all()
    with torch.no_grad():
        a0 = reach_agent.act(s, g)
        start = x + noise * r  # where the maximisation starts: a random point of the ball
        gap_start = (reach_agent.act(start[:, :10], start[:, 10:]) - a0).pow(2).sum(-1)
        gap_adv = (reach_agent.act(s_adv, g_adv) - a0).pow(2).sum(-1)
    assert gap_adv.mean() > 1.5 * gap_start.mean()
    assert (gap_adv >= gap_start).float().mean() > 0.9


@pytest.mark.parametrize(
    "name", ["ddpg+sareg", "gcsl+sareg", "gofar+sareg", "ddpg-simsr+sar+sareg", "gcsl+sareg+scaa"]
)
def test_sareg_composes_onto_every_algorithm(reach_data, name):
    from robustcheck.algos import DEFENDED
    from robustcheck.defenses.registry import get_algorithm

    assert name in DEFENDED
    spec = get_algorithm(name)
    assert spec.name == name
    out = train(spec, reach_data, ENV, CFG, callbacks=no_eval(CFG))
    losses = out.log[0].losses
    # SA-DDPG's schedule: no regulariser for the first half, ε ramps up over the next
    # quarter, then holds; the epoch's mean ε is between 0 and the target
    assert losses["sareg_loss"] > 0 and 0 < losses["sareg_eps"] < 0.1


def test_sareg_schedule_resumes_where_it_stopped(tmp_path, reach_data):
    """The update count behind the ε ramp is saved with the resume state: a killed and
    resumed training equals an uninterrupted one."""
    from robustcheck.algos.checkpointer import Checkpointer
    from robustcheck.checkpoint import load_agent_file
    from robustcheck.defenses.registry import get_algorithm

    class Killed(Exception):
        pass

    class KillAfterFirstEpoch(TrainCallback):
        def should_stop(self, run):  # called once the epoch is saved
            raise Killed

    cfg = TrainConfig(epochs=2, cycles=1, batches=3, batch_size=32, eval_critic_updates=0)
    spec = get_algorithm("gcsl+sareg")
    whole, part = tmp_path / "whole.safetensors", tmp_path / "part.safetensors"
    full = train(spec, reach_data, ENV, cfg, callbacks=no_eval(cfg),
                 checkpoint=Checkpointer(whole))  # fmt: skip
    with pytest.raises(Killed):
        train(spec, reach_data, ENV, cfg, checkpoint=Checkpointer(part),
              callbacks=CallbackList([no_eval(cfg), KillAfterFirstEpoch()]))  # fmt: skip
    out = train(spec, reach_data, ENV, cfg, callbacks=no_eval(cfg),
                checkpoint=Checkpointer(part, resume=True))  # fmt: skip
    # 6 updates, ε off for the first half, then 2/3 and all of the target ε = 0.1
    expect = [0.0, 0.1 * (0 + 2 / 3 + 1) / 3]
    assert [r.losses["sareg_eps"] for r in full.log] == pytest.approx(expect)
    assert [r.losses["sareg_eps"] for r in out.log] == pytest.approx(expect)
    a, _ = load_agent_file(whole)
    b, _ = load_agent_file(part)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


@pytest.mark.slow
def test_sareg_makes_the_policy_smoother_than_the_plain_update(reach_agent, reach_data):
    """The same fine-tuning steps with and without the regulariser: with it, the action
    moves less under the worst perturbation PGD finds (the quantity it penalises)."""
    import copy

    from robustcheck.certify import empirical_change
    from robustcheck.defenses.sareg import SAReg

    cfg = TrainConfig(epochs=1, cycles=1, batches=100, batch_size=64, eval_critic_updates=0)
    b = HERSampler(reach_data, 1.0, seed=3).sample(128)
    ball = DEFAULT_ATTACK  # ε = 0.1 on the state, normalised space
    changes = {}
    for label, spec in (
        ("plain", BASE_SPECS["gcsl"]),
        ("sareg", BASE_SPECS["gcsl"].wrapped("gcsl+sareg", SAReg(kappa=30.0, ramp=(0.0, 0.0)))),
    ):
        torch.manual_seed(0)
        agent = copy.deepcopy(reach_agent)
        algo = spec.build(agent, cfg)
        sampler = HERSampler(reach_data, 1.0, seed=0)
        for _ in range(100):
            algo.update(sampler.sample(64))
        changes[label] = empirical_change(agent, b.s, b.g, ball, steps=10).mean().item()
    assert changes["sareg"] < 0.7 * changes["plain"], changes


def test_train_warns_when_the_budget_leaves_the_sareg_ramp_short(tmp_path, reach_episodes, capsys):
    """Two updates: the ε ramp (50 % → 75 % of the updates) never turns on, and the
    agent would carry the defended name without its defence; eight reach full ε."""
    from robustcheck.cli import main
    from robustcheck.data.dataset import save_dataset

    data = tmp_path / "d"
    save_dataset(data, reach_episodes, "FetchReach-v4", recipe={"env_id": "FetchReach-v4"})
    said = []
    for batches in ("2", "8"):
        code = main(["train", "--env", "FetchReach-v4", "--algo", "ddpg+sareg", "--dataset",
                     str(data), "--out", str(tmp_path / f"a{batches}.safetensors"), "--epochs",
                     "1", "--cycles", "1", "--batches", batches, "--batch-size", "32",
                     "--eval-episodes", "1"])  # fmt: skip
        assert code == 0
        said.append(" ".join(capsys.readouterr().err.split()))
    assert "with 2 updates its last one uses 0% of ε, so this agent is barely defended" in said[0]
    assert "barely defended" not in said[1]
