"""Foreign agents fine-tuned and handed back: an :class:`MLPAgent` (an SB3 SAC/TD3
conversion, a torch actor) trained by robustcheck's algorithms through ``WarmStart``, and
:func:`robustcheck.agents.export_sb3` writing the new weights into a copy of the original
zip that SB3 itself loads (every other entry byte for byte)."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from robustcheck import agents
from robustcheck.agent import InputStats
from robustcheck.algos.callbacks import CallbackList, FitEvalCritic, TrainCallback
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.registry import BASE_SPECS
from robustcheck.algos.training import WarmStart, train
from robustcheck.defenses.registry import get_algorithm
from robustcheck.envs import import_gym
from robustcheck.errors import UsageError
from robustcheck.mlp import MLPAgent, policy_parameters

ENV = "FetchReach-v4"
TINY = TrainConfig(epochs=1, cycles=2, batches=3, batch_size=64, eval_critic_updates=0)


class NoEval(TrainCallback):
    """Stands in for the clean evaluation (no rollouts)."""

    def on_epoch_end(self, run, row):
        row.eval_return, row.eval_success = 0.0, 0.0


@pytest.fixture(scope="module")
def zips(tmp_path_factory, make_sb3_zips) -> dict[str, tuple[Any, Path]]:
    """An SB3 SAC and TD3 ``MultiInputPolicy`` on FetchReach, random weights, saved."""
    tmp = tmp_path_factory.mktemp("foreign")
    made = make_sb3_zips(tmp, [32, 24], seed=3)
    return {algo: (type(model), path) for algo, (model, path) in made.items()}


def _obs(n: int = 24) -> dict[str, np.ndarray]:
    env = import_gym().make(ENV)
    env.action_space.seed(2)
    obs, _ = env.reset(seed=2)
    rows = []
    for t in range(n):
        if t % 8 == 0:
            obs, _ = env.reset(seed=2 + t)
        rows.append(obs)
        obs, *_ = env.step(env.action_space.sample())
    return {k: np.stack([o[k] for o in rows]) for k in rows[0]}


def _act(agent: MLPAgent, obs: dict[str, np.ndarray]) -> np.ndarray:
    s, g = torch.as_tensor(obs["observation"]), torch.as_tensor(obs["desired_goal"])
    with torch.no_grad():
        return agent.act(s, g).numpy()


def _entries(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {i.filename: z.read(i) for i in z.infolist()}


def _policy(path: Path) -> dict[str, torch.Tensor]:
    raw = _entries(path)["policy.pth"]
    return torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)


def _perturb(agent: MLPAgent, seed: int) -> None:
    """Move every actor and critic weight, as a fine-tuning would."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in [*agent.actor.parameters(), *agent.critics.parameters()]:
            p.add_(0.05 * torch.randn(p.shape, generator=gen))


# -- export_sb3 ------------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_export_writes_the_new_weights_and_copies_every_other_entry(zips, tmp_path, algo):
    cls, path = zips[algo]
    agent = agents.from_sb3(path, ENV)
    _perturb(agent, 11)
    out = tmp_path / "hardened.zip"
    summary = agents.export_sb3(path, agent, out)

    obs = _obs()
    loaded = cls.load(out, device="cpu")
    want, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(want, _act(agent, obs), atol=1e-5, rtol=0)
    before, after = _entries(path), _entries(out)
    assert list(after) == list(before)  # same entries, same order
    for name in before:
        if name != "policy.pth":
            assert after[name] == before[name], name
    with zipfile.ZipFile(path) as a, zipfile.ZipFile(out) as b:
        for x, y in zip(a.infolist(), b.infolist()):
            assert (x.date_time, x.compress_type) == (y.date_time, y.compress_type)

    old, new = _policy(path), _policy(out)
    assert list(new) == list(old)
    trained = agents.sb3_policy_tensors(agent)
    assert sorted(summary["replaced"]) == sorted(trained)
    for k, v in new.items():
        assert v.dtype == old[k].dtype
        if k in trained:
            assert torch.equal(v, trained[k].to(v.dtype)), k
        elif k.startswith(("critic_target.", "actor_target.")):
            online = k.replace("critic_target.", "critic.").replace("actor_target.", "actor.")
            assert torch.equal(v, new[online]), f"{k} follows the new weights"
            assert k in summary["targets"]
        else:  # SAC's log_std head and anything else robustcheck does not train
            assert torch.equal(v, old[k]), k
    if algo == "sac":
        assert any(k.startswith("actor.log_std.") for k in new)
    # the critic SB3 loads is the one robustcheck trained
    s, g = torch.as_tensor(obs["observation"]), torch.as_tensor(obs["desired_goal"])
    a = torch.as_tensor(want)
    obs_t = {k: torch.as_tensor(v) for k, v in obs.items()}
    with torch.no_grad():
        q_sb3 = loaded.policy.critic(obs_t, a)[0].numpy()
        q_rc = agent.q(s, g, a).numpy()
    np.testing.assert_allclose(q_sb3, q_rc, atol=1e-4, rtol=0)


def test_export_of_an_unchanged_conversion_changes_no_tensor(zips, tmp_path):
    _, path = zips["sac"]
    out = tmp_path / "same.zip"
    summary = agents.export_sb3(path, agents.load(path, ENV), out)
    assert summary["replaced"] == [] and summary["targets"] == []
    old, new = _policy(path), _policy(out)
    assert list(new) == list(old) and all(torch.equal(new[k], old[k]) for k in old)


def test_export_refuses_what_does_not_fit(zips, tmp_path, reach_agent):
    _, sac = zips["sac"]
    _, td3 = zips["td3"]
    agent = agents.from_sb3(sac, ENV)
    with pytest.raises(UsageError, match="no stable-baselines3 form"):
        agents.export_sb3(sac, reach_agent, tmp_path / "x.zip")
    with pytest.raises(UsageError, match="SAC/TQC policy"):
        agents.export_sb3(td3, agent, tmp_path / "x.zip")  # SAC weights into a TD3 zip
    net = nn.Sequential(nn.Linear(16, 8), nn.ReLU(), nn.Linear(8, 8), nn.ReLU(), nn.Linear(8, 4))
    wide = MLPAgent(10, 3, net, inputs=agent.inputs, squash="tanh")  # the zip's keys, not widths
    with pytest.raises(UsageError, match="does not fit"):
        agents.export_sb3(sac, wide, tmp_path / "x.zip")
    other = MLPAgent(10, 3, nn.Sequential(nn.Linear(13, 8), nn.ReLU(), nn.Linear(8, 4)))
    with pytest.raises(UsageError, match=r"takes \['observation', 'desired_goal'\]"):
        agents.export_sb3(sac, other, tmp_path / "x.zip")
    with pytest.raises(UsageError, match="original zip"):
        agents.export_sb3(sac, agent, sac)
    (tmp_path / "taken.zip").write_bytes(b"")
    with pytest.raises(UsageError, match="already exists"):
        agents.export_sb3(sac, agent, tmp_path / "taken.zip")
    with pytest.raises(UsageError, match=r"\.zip"):
        agents.export_sb3(sac, agent, tmp_path / "x.safetensors")
    assert not (tmp_path / "x.zip").exists()


# -- fine-tuning an MLPAgent -----------------------------------------------------------------


def test_the_training_surface_shares_the_agents_modules(zips):
    agent = agents.from_sb3(zips["sac"][1], ENV)
    assert [id(m) for m in agent.encoder] == [id(m) for m in list(agent.actor)[:2]]
    assert [id(m) for m in agent.head] == [id(m) for m in list(agent.actor)[2:]]
    ids = [id(p) for p in policy_parameters(agent)]
    assert len(ids) == len(set(ids)) == len(list(agent.actor.parameters()))
    critic = agent.critic
    assert critic is not None
    assert {id(p) for p in critic.parameters()} == {id(p) for p in agent.critics.parameters()}
    s, g = torch.randn(5, 10), torch.randn(5, 3)
    a = agent.act(s, g)
    assert torch.equal(critic(s, g, a), agent.q(s, g, a))
    assert len(critic.all(s, g, a)) == 2
    x = agent.normalize(s, g)
    assert torch.equal(agent.head(agent.encoder(x)), agent.actor(x))
    assert torch.equal(agent.g_norm(g), g)  # no normaliser: identity
    assert "encoder" not in dict(agent.named_children())  # a view, not saved twice


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_ddpg_fine_tunes_an_sb3_actor_critic_and_both_critics(zips, reach_data, tmp_path, algo):
    cls, path = zips[algo]
    parent = agents.from_sb3(path, ENV)
    before = {k: v.clone() for k, v in parent.state_dict().items()}
    out = train(
        BASE_SPECS["ddpg"],
        reach_data,
        ENV,
        TINY,
        callbacks=[NoEval()],
        warm_start=WarmStart(parent, warmup_updates=2),
    )
    tuned = out.agent
    assert isinstance(tuned, MLPAgent) and tuned is not parent
    assert all(torch.equal(v, parent.state_dict()[k]) for k, v in before.items()), "input kept"
    after = tuned.state_dict()
    for prefix in ("actor.0.", "critics.0.", "critics.1."):
        assert any(not torch.equal(after[k], before[k]) for k in before if k.startswith(prefix)), (
            f"{prefix} was trained"
        )
    saved = agents.save(tuned, tmp_path / "tuned.safetensors", ENV)
    reloaded = agents.load(saved).agent
    exported = tmp_path / "tuned.zip"
    agents.export_sb3(path, reloaded, exported)
    obs = _obs(8)
    got, _ = cls.load(exported, device="cpu").predict(obs, deterministic=True)
    np.testing.assert_allclose(got, _act(tuned, obs), atol=1e-5, rtol=0)


def test_defended_algorithms_train_an_mlp_agent(zips, reach_data):
    """SCAA's twins, SAReg's balls, SimSR+SAR on ψ and GoFAR's value on the features."""
    parent = agents.from_sb3(zips["td3"][1], ENV)
    stats = InputStats(
        torch.zeros(10), torch.full((10,), 0.1), torch.zeros(3), torch.full((3,), 0.1), "test"
    )
    for name in ("ddpg+sareg+scaa", "ddpg-simsr+sar", "gofar", "gcsl+scaa"):
        out = train(
            get_algorithm(name),
            reach_data,
            ENV,
            TINY,
            callbacks=[NoEval()],
            warm_start=WarmStart(parent, warmup_updates=2, stats=stats),
        )
        assert isinstance(out.agent, MLPAgent), name
        own = InputStats.own(out.agent)  # the training attacks' ε units, with their source
        assert own is not None and own.source == "test", name
        assert torch.equal(own.s_std, stats.s_std) and torch.equal(own.g_mean, stats.g_mean)
        assert parent.threat_stats is None
        assert np.isfinite(out.log[-1].losses["actor_loss"]), name


def test_gcsl_fine_tunes_a_critic_less_torch_actor_and_fits_it_a_critic(reach_data, tmp_path):
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(13, 32), nn.ReLU(), nn.Linear(32, 4), nn.Tanh())
    parent = agents.from_torch(net, obs_dim=10, goal_dim=3)
    assert parent.critic is None and parent.q is None
    cfg = TrainConfig(epochs=1, cycles=2, batches=3, batch_size=64, eval_critic_updates=6)
    out = train(
        BASE_SPECS["gcsl"],
        reach_data,
        ENV,
        cfg,
        callbacks=CallbackList([NoEval(), FitEvalCritic(cfg.eval_critic_updates)]),
        warm_start=WarmStart(parent),
    )
    tuned = out.agent
    assert isinstance(tuned, MLPAgent) and tuned.q is not None and parent.q is None
    assert not torch.equal(tuned.actor[0].weight, parent.actor[0].weight)
    reloaded = agents.load(agents.save(tuned, tmp_path / "bc.safetensors", ENV)).agent
    s, g = torch.randn(4, 10), torch.randn(4, 3)
    a = tuned.act(s, g)
    assert torch.allclose(reloaded.q(s, g, a), tuned.q(s, g, a))


def test_a_warm_start_of_another_env_is_refused(zips, reach_data):
    push = MLPAgent(25, 3, nn.Sequential(nn.Linear(28, 8), nn.ReLU(), nn.Linear(8, 4)))
    with pytest.raises(UsageError, match="dataset of the agent's env"):
        train(BASE_SPECS["gcsl"], reach_data, ENV, TINY, callbacks=[NoEval()],
              warm_start=WarmStart(push))  # fmt: skip
