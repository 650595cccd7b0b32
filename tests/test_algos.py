"""The training loop, its callbacks and checkpointer, the algorithm names and registry,
DDPG/GCSL and the HER sampler."""

from __future__ import annotations

import contextlib
import itertools
import re

import numpy as np
import pytest
import torch

from robustcheck.algos import ALGOS, DEFENDED, AlgoName, TrainConfig
from robustcheck.algos.callbacks import TrainCallback, default_callbacks
from robustcheck.algos.checkpointer import Checkpointer
from robustcheck.algos.gcsl import GCSL
from robustcheck.algos.registry import BASE_SPECS
from robustcheck.algos.rows import EpochRow, write_log
from robustcheck.algos.training import train
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler
from robustcheck.errors import UsageError

ENV = "FetchReach-v4"
DDPG_SPEC, GCSL_SPEC, GOFAR_SPEC = (BASE_SPECS[n] for n in ("ddpg", "gcsl", "gofar"))
TINY = TrainConfig(
    epochs=2, cycles=2, batches=3, batch_size=64, eval_episodes=1, eval_critic_updates=12
)


class NoEval(TrainCallback):
    """Stands in for the clean evaluation (no rollouts): every epoch scores 0."""

    def on_epoch_end(self, run, row):
        row.eval_return, row.eval_success = 0.0, 0.0


def no_eval(cfg, *extra, evaluation=None):
    """The default callbacks (early stopping, evaluation critic) without rollouts."""
    return default_callbacks(ENV, cfg, *extra, evaluation=evaluation or NoEval())


def test_her_relabels_with_future_achieved_goals(reach_data):
    b = HERSampler(reach_data, relabel=0.5, seed=0).sample(4000)
    frac = b.relabelled.float().mean().item()
    assert 0.45 < frac < 0.55
    off = b.offset[b.relabelled]
    assert (off >= 1).all() and (b.offset[~b.relabelled] == 0).all()
    # reward is the sparse reward of the next achieved goal
    d = (b.ag2 - b.g).norm(dim=-1)
    assert torch.equal(b.r.squeeze(-1), -(d > 0.05).float())
    # a goal relabelled to the very next achieved goal is reached
    assert (b.r.squeeze(-1)[b.relabelled & (b.offset == 1)] == 0).all()


def test_her_samples_every_future_offset(reach_data):
    b = HERSampler(reach_data, relabel=1.0, seed=1).sample(20000)
    assert b.relabelled.all()
    assert b.offset.min() == 1 and b.offset.max() == 50


def test_target_networks_share_the_fitted_normaliser(reach_data):
    """Regression: targets were copied before the stats were fitted and saw raw inputs."""
    captured = {}

    class Capture(TrainCallback):
        def on_train_start(self, run):
            captured["algo"] = run.algo

    train(DDPG_SPEC, reach_data, ENV, TINY, callbacks=no_eval(TINY, Capture()))
    algo = captured["algo"]
    assert torch.equal(algo.target.s_norm.std, algo.agent.s_norm.std)
    assert not torch.equal(algo.agent.s_norm.std, torch.ones_like(algo.agent.s_norm.std))


@pytest.mark.parametrize("algo", ["ddpg", "gcsl"])
def test_resumed_training_equals_uninterrupted(tmp_path, reach_data, algo):
    spec = BASE_SPECS[algo]
    full = train(
        spec,
        reach_data,
        ENV,
        TINY,
        callbacks=no_eval(TINY),
        checkpoint=Checkpointer(tmp_path / "full.safetensors"),
    )
    half_cfg = TrainConfig(**{**TINY.__dict__, "epochs": 1})
    train(
        spec,
        reach_data,
        ENV,
        half_cfg,
        callbacks=no_eval(half_cfg),
        checkpoint=Checkpointer(tmp_path / "part.safetensors"),
    )
    resumed = train(
        spec,
        reach_data,
        ENV,
        TINY,
        callbacks=no_eval(TINY),
        checkpoint=Checkpointer(tmp_path / "part.safetensors", resume=True),
    )
    for (k, a), (_, b) in zip(full.agent.state_dict().items(), resumed.agent.state_dict().items()):
        assert torch.equal(a, b), k
    assert [r.epoch for r in resumed.log] == [0, 1]


def test_resume_refuses_another_dataset_algorithm_or_settings(tmp_path, reach_data):
    out = tmp_path / "a.safetensors"
    one = TrainConfig(**{**TINY.__dict__, "epochs": 1})
    train(GCSL_SPEC, reach_data, ENV, one, callbacks=no_eval(one), checkpoint=Checkpointer(out))
    other = Transitions(*(np.ascontiguousarray(x[::-1]) for x in reach_data))  # same shapes
    cases = [
        (GCSL_SPEC, other, TINY, "another dataset"),
        (DDPG_SPEC, reach_data, TINY, "a training of gcsl"),
        (
            GCSL_SPEC,
            reach_data,
            TrainConfig(**{**TINY.__dict__, "batch_size": 32}),
            "batch_size 64",
        ),
    ]
    for spec, data, cfg, msg in cases:
        with pytest.raises(UsageError, match=msg):
            resume = Checkpointer(out, resume=True)
            train(spec, data, ENV, cfg, callbacks=no_eval(cfg), checkpoint=resume)


def test_early_stopping_waits_for_min_epochs(reach_data):
    """A flat start (the do-nothing plateau of offline DDPG) must not end the training."""
    cfg = TrainConfig(**{**TINY.__dict__, "epochs": 6, "cycles": 1, "batches": 1, "patience": 1})
    short = train(GCSL_SPEC, reach_data, ENV, cfg, callbacks=no_eval(cfg))
    assert len(short.log) == 2  # epoch 1 did not beat epoch 0: stop
    cfg = TrainConfig(**{**cfg.__dict__, "min_epochs": 4})
    assert len(train(GCSL_SPEC, reach_data, ENV, cfg, callbacks=no_eval(cfg)).log) == 4


def test_resuming_a_stopped_run_trains_no_further(tmp_path, reach_data):
    """A run that early stopping ended is finished: --resume (e.g. by make_zoo.sh) must not
    train past the stop, only rewrite the same result."""
    cfg = TrainConfig(**{**TINY.__dict__, "epochs": 6, "cycles": 1, "batches": 1, "patience": 1})
    out = tmp_path / "a.safetensors"
    first = train(
        GCSL_SPEC, reach_data, ENV, cfg, callbacks=no_eval(cfg), checkpoint=Checkpointer(out)
    )
    assert len(first.log) == 2
    resume = Checkpointer(out, resume=True)
    again = train(GCSL_SPEC, reach_data, ENV, cfg, callbacks=no_eval(cfg), checkpoint=resume)
    assert len(again.log) == 2
    for (k, a), (_, b) in zip(first.agent.state_dict().items(), again.agent.state_dict().items()):
        assert torch.equal(a, b), k
    # a longer minimum makes the same state resumable again
    longer = TrainConfig(**{**cfg.__dict__, "min_epochs": 4})
    resume = Checkpointer(out, resume=True)
    more = train(GCSL_SPEC, reach_data, ENV, longer, callbacks=no_eval(longer), checkpoint=resume)
    assert len(more.log) == 4


def test_training_is_deterministic(reach_data):
    a = train(GCSL_SPEC, reach_data, ENV, TINY, callbacks=no_eval(TINY)).agent
    b = train(GCSL_SPEC, reach_data, ENV, TINY, callbacks=no_eval(TINY)).agent
    s = torch.as_tensor(np.asarray(reach_data.obs[:5, 0]), dtype=torch.float32)
    g = torch.as_tensor(np.asarray(reach_data.g[:5, 0]), dtype=torch.float32)
    assert torch.equal(a.act(s, g), b.act(s, g))


def test_bad_config_is_refused():
    with pytest.raises(UsageError, match="epochs"):
        TrainConfig(epochs=0)
    with pytest.raises(UsageError, match="relabel"):
        TrainConfig(relabel=1.5)


@pytest.mark.slow
def test_gofar_discriminator_separates_goal_reaching_pairs(reach_data):
    from robustcheck.agent import GCAgent
    from robustcheck.algos.gofar import GoFAR
    from robustcheck.algos.training import fit_normalizer

    torch.manual_seed(0)
    agent = GCAgent(10, 3, 4, critic=False)
    sampler = HERSampler(reach_data, relabel=0.0, seed=0)
    fit_normalizer(agent, reach_data, sampler, 0)
    algo = GoFAR(agent, TINY)
    for _ in range(150):
        b = sampler.sample(256)
        loss = algo.disc_loss(b)
        algo.disc_opt.zero_grad()
        loss.backward()
        algo.disc_opt.step()
    b = sampler.sample(1000)
    gn, agn = agent.g_norm(b.g), agent.g_norm(b.ag)
    at_goal = algo.disc.reward(gn, gn).mean().item()
    elsewhere = algo.disc.reward(agn, gn)
    far = (b.ag - b.g).norm(dim=-1) > 0.1
    assert at_goal > 0 > elsewhere[far].mean().item()


@pytest.mark.slow
def test_simsr_loss_is_zero_for_a_fixed_point_and_trains_down(reach_data):
    from robustcheck.algos.simsr import cosine_distance, simsr_loss, with_simsr

    z = torch.rand(4, 8)
    assert torch.allclose(cosine_distance(z, z), torch.zeros(4), atol=1e-6)
    spec = with_simsr(GCSL_SPEC, 1.0)
    assert spec.default_relabel == 1.0 and not spec.trains_critic
    cfg = TrainConfig(
        epochs=3, cycles=5, batches=10, batch_size=128, eval_episodes=1, eval_critic_updates=0
    )
    out = train(spec, reach_data, ENV, cfg, callbacks=no_eval(cfg))
    losses = [row.losses["simsr_loss"] for row in out.log]
    assert losses[-1] < losses[0]
    assert simsr_loss  # exported


def test_simsr_scale_multiplies_the_immediate_term(reach_data):
    """``M ← c·|Δr| + γ·M'``: with γ = 0 the loss is mean((M − c·term)²) for any c."""
    from robustcheck.agent import GCAgent
    from robustcheck.algos.simsr import cosine_distance, simsr_loss

    torch.manual_seed(0)
    agent = GCAgent(10, 3, 4)
    b = HERSampler(reach_data, relabel=0.5, seed=0).sample(64)

    def ones(agent, b, perm):
        return torch.ones(len(b.s))

    z = agent.encode(b.s, b.g)
    m = cosine_distance(z, z[torch.roll(torch.arange(64), 1)])
    for c in (1.0, 0.02):
        got = simsr_loss(agent, agent.encoder, b, gamma=0.0, pair_term=ones, scale=c)
        assert torch.allclose(got, (m - c).pow(2).mean(), atol=1e-6)
    # the scale reaches the loss from the training config, where checkpoints record it
    from robustcheck.algos.simsr import WithSimSR

    cfg = TrainConfig(extra={"simsr_scale": 0.02})
    assert WithSimSR(GCSL(agent, cfg), agent, cfg).scale == 0.02


def test_simsr_weight_matters_only_in_the_joint_loss(reach_data):
    """A separate Adam step on ψ is scale-invariant (its first step is lr·sign(g)), so the
    SimSR weight changes nothing; ``simsr_joint`` adds the weighted loss to the actor's."""
    from robustcheck.agent import GCAgent
    from robustcheck.algos.simsr import WithSimSR

    b = HERSampler(reach_data, relabel=1.0, seed=0).sample(64)

    def encoder_after_one_update(weight, joint):
        torch.manual_seed(0)
        agent = GCAgent(10, 3, 4, critic=False)
        w0 = agent.encoder[0].weight.detach().clone()
        cfg = TrainConfig(extra={"simsr_joint": True} if joint else {})
        algo = WithSimSR(GCSL(agent, cfg), agent, cfg, weight=weight)
        out = algo.update(b)
        assert out["simsr_loss"] > 0 and ("simsr_encoder" in algo.optimizers()) != joint
        return agent.encoder[0].weight.detach() - w0

    def relative_change(step_a, step_b):
        return ((step_a - step_b).abs().mean() / step_b.abs().mean()).item()

    # measured: 0.04 (Adam's eps only) vs 0.40
    assert relative_change(*(encoder_after_one_update(w, joint=False) for w in (0.1, 1.0))) < 0.1
    assert relative_change(*(encoder_after_one_update(w, joint=True) for w in (0.1, 1.0))) > 0.2


def test_gcsl_and_gofar_get_an_evaluation_critic(reach_data):
    cfg = TrainConfig(epochs=1, cycles=1, batches=2, batch_size=64, eval_critic_updates=40)
    out = train(GOFAR_SPEC, reach_data, ENV, cfg, callbacks=no_eval(cfg))
    assert out.agent.q is not None
    s = torch.as_tensor(np.asarray(reach_data.obs[:4, 0]), dtype=torch.float32)
    g = torch.as_tensor(np.asarray(reach_data.g[:4, 0]), dtype=torch.float32)
    assert out.agent.q(s, g, out.agent.act(s, g)).shape == (4, 1)


def test_early_stopping_keeps_the_best_epoch(tmp_path, reach_data):
    scores = iter([1.0, 5.0, 3.0, 2.0, 9.0, 9.0])
    snapshots = []

    class FakeEval(TrainCallback):
        def on_epoch_end(self, run, row):
            snapshots.append({k: v.clone() for k, v in run.agent.state_dict().items()})
            row.eval_return, row.eval_success = next(scores), 0.0

    cfg = TrainConfig(
        epochs=6, cycles=1, batches=2, batch_size=32, patience=2, eval_critic_updates=0
    )
    out = train(
        GCSL_SPEC,
        reach_data,
        ENV,
        cfg,
        callbacks=no_eval(cfg, evaluation=FakeEval()),
        checkpoint=Checkpointer(tmp_path / "a.safetensors"),
    )
    assert len(out.log) == 4  # best at epoch 1, no improvement at 2 and 3: stop
    for k, v in out.agent.state_dict().items():
        assert torch.equal(v, snapshots[1][k]), k
    from robustcheck.checkpoint import load_agent_file

    _, meta = load_agent_file(tmp_path / "a.safetensors")
    assert meta["selected_epoch"] == 1 and "patience 2" in meta["early_stopping"]
    assert "at epoch 2 (counted from 1); stopped after 4 epochs" in meta["early_stopping"]
    assert meta["final"]["eval_return"] == 5.0  # the selected epoch's row


def test_gofar_checkpoints_carry_the_trainer_networks_for_fine_tuning(tmp_path, reach_data):
    from robustcheck.algos.base import load_trainer_state
    from robustcheck.algos.gofar import GoFAR
    from robustcheck.checkpoint import load_agent_file, load_trainer_tensors

    cfg = TrainConfig(epochs=1, cycles=1, batches=3, batch_size=32, eval_critic_updates=0)
    out = tmp_path / "gofar.safetensors"
    nothing = TrainCallback()  # no evaluation at all
    checkpoint = Checkpointer(out)
    train(
        GOFAR_SPEC,
        reach_data,
        ENV,
        cfg,
        callbacks=no_eval(cfg, evaluation=nothing),
        checkpoint=checkpoint,
    )
    trainer = load_trainer_tensors(out)
    assert {k.split(".")[0] for k in trainer} == {"value", "value_target", "disc"}
    agent, _ = load_agent_file(out)  # the agent ignores them
    algo = GoFAR(agent, cfg)
    assert load_trainer_state(algo, trainer)
    assert torch.equal(algo.value.state_dict()["0.weight"], trainer["value.0.weight"])
    assert not load_trainer_state(GCSL(agent, cfg), trainer)  # nothing of GCSL's to restore


def test_algorithm_names_round_trip_and_unknown_ones_are_refused():
    for name in ALGOS + DEFENDED:
        parsed = AlgoName.parse(name)
        assert str(parsed) == name and AlgoName.parse(parsed) is parsed
    assert AlgoName.parse("gofar-simsr+sar+scaa") == AlgoName("gofar", True, ("sar", "scaa"))
    assert AlgoName.parse("gcsl+scaa") == AlgoName("gcsl", False, ("scaa",))
    assert AlgoName.parse("ddpg-simsr+sar").undefended == AlgoName("ddpg", True)
    # exactly the names of ALGOS + DEFENDED: SAR needs SimSR, defences in one order, once
    for bad in ("sac", "ddpg+sar", "ddpg-simsr+scaa+sar", "gcsl+scaa+scaa", "ddpg+", "+scaa",
                "ddpg-simsr-simsr", "DDPG", "gofar+sar+scaa", ""):  # fmt: skip
        msg = re.escape(f"unknown algorithm {bad!r}: choose one of ddpg, gcsl, gofar, ddpg-simsr")
        with pytest.raises(UsageError, match=msg):
            AlgoName.parse(bad)
    with pytest.raises(UsageError, match="unknown defence 'sra'"):
        AlgoName.parse("ddpg").defended("sra")
    # over every spelling of up to three defences: exactly ALGOS + DEFENDED parse

    suffixes = [""] + [
        "".join(f"+{d}" for d in ds)
        for n in (1, 2, 3)
        for ds in itertools.product(("sar", "sareg", "scaa"), repeat=n)
    ]
    spellings = [
        b + s + d for b in ("ddpg", "gcsl", "gofar") for s in ("", "-simsr") for d in suffixes
    ]
    accepted = set()
    for name in spellings:
        with contextlib.suppress(UsageError):
            accepted.add(str(AlgoName.parse(name)))
    assert accepted == set(ALGOS + DEFENDED) and len(ALGOS + DEFENDED) == 36


def test_a_callback_stops_training_early_and_a_resume_stays_stopped(tmp_path, reach_data):
    class StopAfter(TrainCallback):
        def __init__(self, epochs):
            self.epochs, self.seen = epochs, []

        def on_epoch_end(self, run, row):
            self.seen.append((row.epoch, row.eval_return))  # after NoEval: in order

        def should_stop(self, run):
            return len(run.log) >= self.epochs

    cfg = TrainConfig(epochs=5, cycles=1, batches=2, batch_size=32, eval_critic_updates=0)
    stop = StopAfter(2)
    out = tmp_path / "a.safetensors"
    first = train(GCSL_SPEC, reach_data, ENV, cfg, callbacks=[NoEval(), stop],
                  checkpoint=Checkpointer(out))  # fmt: skip
    assert [r.epoch for r in first.log] == [0, 1] and stop.seen == [(0, 0.0), (1, 0.0)]
    again = StopAfter(2)
    resumed = train(GCSL_SPEC, reach_data, ENV, cfg, callbacks=[NoEval(), again],
                    checkpoint=Checkpointer(out, resume=True))  # fmt: skip
    assert len(resumed.log) == 2 and again.seen == []  # stopped before any further epoch


def test_epoch_rows_keep_the_log_columns():
    row = EpochRow(3, {"critic_loss": 0.5, "actor_loss": 1.5}, train_s=2.0, eval_return=4.0,
                   eval_success=0.5, eval_distance=0.1)  # fmt: skip
    assert list(row.to_dict()) == ["epoch", "critic_loss", "actor_loss", "train_s",
                                   "eval_return", "eval_success", "eval_distance"]  # fmt: skip
    fix_row = {"epoch": 0, "actor_loss": 1.0, "train_s": 1.0, "eval_return": 9.0,
               "eval_success": 1.0, "req0_return": 5.0, "req1_return": 6.0}  # fmt: skip
    parsed = EpochRow.from_dict(fix_row)
    assert parsed.req_returns == [5.0, 6.0] and parsed.losses == {"actor_loss": 1.0}
    assert parsed.to_dict() == fix_row and list(parsed.to_dict()) == list(fix_row)
    assert EpochRow.from_dict(row.to_dict()) == row


def test_the_log_files_hold_one_row_per_epoch(tmp_path):
    out = tmp_path / "a.safetensors"
    rows = [
        EpochRow(0, {"actor_loss": 1.0}, 0.1, 2.0, 0.0, 0.3),
        EpochRow(1, {"actor_loss": 0.5}, 0.1, 3.0, 1.0, 0.2),
    ]
    write_log(out, rows)
    csv_lines = (tmp_path / "a.safetensors.log.csv").read_text().splitlines()
    assert csv_lines[0] == "epoch,actor_loss,train_s,eval_return,eval_success,eval_distance"
    assert csv_lines[2] == "1,0.5,0.1,3.0,1.0,0.2"
    import json

    logged = json.loads((tmp_path / "a.safetensors.log.json").read_text())
    assert [EpochRow.from_dict(r) for r in logged] == rows
