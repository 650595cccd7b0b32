"""The training loop, DDPG/GCSL and the HER sampler."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from robustcheck.algos.common import TrainConfig, train
from robustcheck.algos.ddpg import DDPG
from robustcheck.algos.gcsl import GCSL
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler

TINY = TrainConfig(
    epochs=2, cycles=2, batches=3, batch_size=64, eval_episodes=1, eval_critic_updates=12
)


@pytest.fixture(scope="module")
def reach_data(reach_episodes):
    return Transitions.from_episodes(reach_episodes)


def no_eval(agent):
    return {"eval_return": 0.0, "eval_success": 0.0}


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

    def factory(agent, cfg):
        algo = DDPG(agent, cfg)
        captured["algo"] = algo
        return algo

    train(factory, reach_data, "FetchReach-v4", TINY, evaluate_fn=no_eval)
    algo = captured["algo"]
    assert torch.equal(algo.target.s_norm.std, algo.agent.s_norm.std)
    assert not torch.equal(algo.agent.s_norm.std, torch.ones_like(algo.agent.s_norm.std))


@pytest.mark.parametrize("algo", [DDPG, GCSL])
def test_resumed_training_equals_uninterrupted(tmp_path, reach_data, algo):
    full = train(
        algo,
        reach_data,
        "FetchReach-v4",
        TINY,
        out=tmp_path / "full.safetensors",
        evaluate_fn=no_eval,
    )
    half_cfg = TrainConfig(**{**TINY.__dict__, "epochs": 1})
    train(
        algo,
        reach_data,
        "FetchReach-v4",
        half_cfg,
        out=tmp_path / "part.safetensors",
        evaluate_fn=no_eval,
    )
    resumed = train(
        algo,
        reach_data,
        "FetchReach-v4",
        TINY,
        out=tmp_path / "part.safetensors",
        resume=True,
        evaluate_fn=no_eval,
    )
    for (k, a), (_, b) in zip(full.agent.state_dict().items(), resumed.agent.state_dict().items()):
        assert torch.equal(a, b), k
    assert [r["epoch"] for r in resumed.log] == [0, 1]


def test_resume_refuses_another_dataset_algorithm_or_settings(tmp_path, reach_data):
    from robustcheck.errors import UsageError

    out = tmp_path / "a.safetensors"
    one = TrainConfig(**{**TINY.__dict__, "epochs": 1})
    train(GCSL, reach_data, "FetchReach-v4", one, out=out, evaluate_fn=no_eval)
    other = Transitions(*(np.ascontiguousarray(x[::-1]) for x in reach_data))  # same shapes
    cases = [
        (GCSL, other, TINY, "another dataset"),
        (DDPG, reach_data, TINY, "a training of gcsl"),
        (GCSL, reach_data, TrainConfig(**{**TINY.__dict__, "batch_size": 32}), "batch_size 64"),
    ]
    for algo, data, cfg, msg in cases:
        with pytest.raises(UsageError, match=msg):
            train(algo, data, "FetchReach-v4", cfg, out=out, resume=True, evaluate_fn=no_eval)


def test_early_stopping_waits_for_min_epochs(reach_data):
    """A flat start (the do-nothing plateau of offline DDPG) must not end the training."""
    cfg = TrainConfig(**{**TINY.__dict__, "epochs": 6, "cycles": 1, "batches": 1, "patience": 1})
    short = train(GCSL, reach_data, "FetchReach-v4", cfg, evaluate_fn=no_eval)
    assert len(short.log) == 2  # epoch 1 did not beat epoch 0: stop
    cfg = TrainConfig(**{**cfg.__dict__, "min_epochs": 4})
    assert len(train(GCSL, reach_data, "FetchReach-v4", cfg, evaluate_fn=no_eval).log) == 4


def test_resuming_a_stopped_run_trains_no_further(tmp_path, reach_data):
    """A run that early stopping ended is finished: --resume (e.g. by make_zoo.sh) must not
    train past the stop, only rewrite the same result."""
    cfg = TrainConfig(**{**TINY.__dict__, "epochs": 6, "cycles": 1, "batches": 1, "patience": 1})
    out = tmp_path / "a.safetensors"
    first = train(GCSL, reach_data, "FetchReach-v4", cfg, out=out, evaluate_fn=no_eval)
    assert len(first.log) == 2
    again = train(GCSL, reach_data, "FetchReach-v4", cfg, out=out, resume=True, evaluate_fn=no_eval)
    assert len(again.log) == 2
    for (k, a), (_, b) in zip(first.agent.state_dict().items(), again.agent.state_dict().items()):
        assert torch.equal(a, b), k
    # a longer minimum makes the same state resumable again
    longer = TrainConfig(**{**cfg.__dict__, "min_epochs": 4})
    more = train(
        GCSL, reach_data, "FetchReach-v4", longer, out=out, resume=True, evaluate_fn=no_eval
    )
    assert len(more.log) == 4


def test_training_is_deterministic(reach_data):
    a = train(GCSL, reach_data, "FetchReach-v4", TINY, evaluate_fn=no_eval).agent
    b = train(GCSL, reach_data, "FetchReach-v4", TINY, evaluate_fn=no_eval).agent
    s = torch.as_tensor(np.asarray(reach_data.obs[:5, 0]), dtype=torch.float32)
    g = torch.as_tensor(np.asarray(reach_data.g[:5, 0]), dtype=torch.float32)
    assert torch.equal(a.act(s, g), b.act(s, g))


def test_bad_config_is_refused():
    from robustcheck.errors import UsageError

    with pytest.raises(UsageError, match="epochs"):
        TrainConfig(epochs=0)
    with pytest.raises(UsageError, match="relabel"):
        TrainConfig(relabel=1.5)


def test_gofar_discriminator_separates_goal_reaching_pairs(reach_data):
    from robustcheck.agent import GCAgent
    from robustcheck.algos.common import fit_normalizer
    from robustcheck.algos.gofar import GoFAR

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


def test_simsr_loss_is_zero_for_a_fixed_point_and_trains_down(reach_data):
    from robustcheck.algos.simsr import cosine_distance, simsr_loss, with_simsr

    z = torch.rand(4, 8)
    assert torch.allclose(cosine_distance(z, z), torch.zeros(4), atol=1e-6)
    factory = with_simsr(GCSL, 1.0)
    assert factory.default_relabel == 1.0 and not factory.trains_critic
    cfg = TrainConfig(
        epochs=3, cycles=5, batches=10, batch_size=128, eval_episodes=1, eval_critic_updates=0
    )
    out = train(factory, reach_data, "FetchReach-v4", cfg, evaluate_fn=no_eval)
    losses = [row["simsr_loss"] for row in out.log]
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
    from robustcheck.algos.gofar import GoFAR

    cfg = TrainConfig(epochs=1, cycles=1, batches=2, batch_size=64, eval_critic_updates=40)
    out = train(GoFAR, reach_data, "FetchReach-v4", cfg, evaluate_fn=no_eval)
    assert out.agent.q is not None
    s = torch.as_tensor(np.asarray(reach_data.obs[:4, 0]), dtype=torch.float32)
    g = torch.as_tensor(np.asarray(reach_data.g[:4, 0]), dtype=torch.float32)
    assert out.agent.q(s, g, out.agent.act(s, g)).shape == (4, 1)


def test_early_stopping_keeps_the_best_epoch(tmp_path, reach_data):
    scores = iter([1.0, 5.0, 3.0, 2.0, 9.0, 9.0])
    snapshots = []

    def fake_eval(agent):
        snapshots.append({k: v.clone() for k, v in agent.state_dict().items()})
        return {"eval_return": next(scores), "eval_success": 0.0}

    cfg = TrainConfig(
        epochs=6, cycles=1, batches=2, batch_size=32, patience=2, eval_critic_updates=0
    )
    out = train(
        GCSL,
        reach_data,
        "FetchReach-v4",
        cfg,
        out=tmp_path / "a.safetensors",
        evaluate_fn=fake_eval,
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
    from robustcheck.algos.common import _load_trainer_state
    from robustcheck.algos.gofar import GoFAR
    from robustcheck.checkpoint import load_agent_file, load_trainer_tensors

    cfg = TrainConfig(epochs=1, cycles=1, batches=3, batch_size=32, eval_critic_updates=0)
    out = tmp_path / "gofar.safetensors"
    train(GoFAR, reach_data, "FetchReach-v4", cfg, out=out, evaluate_fn=lambda a: {})
    trainer = load_trainer_tensors(out)
    assert {k.split(".")[0] for k in trainer} == {"value", "value_target", "disc"}
    agent, _ = load_agent_file(out)  # the agent ignores them
    algo = GoFAR(agent, cfg)
    assert _load_trainer_state(algo, trainer)
    assert torch.equal(algo.value.state_dict()["0.weight"], trainer["value.0.weight"])
    assert not _load_trainer_state(GCSL(agent, cfg), trainer)  # nothing of GCSL's to restore
