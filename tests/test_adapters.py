"""Adapters: plain torch actors and stable-baselines3 zips loaded without unpickling.

The SB3 tests build tiny untrained-but-perturbed SB3 models on the real Fetch envs, save
them, load them back through :func:`robustcheck.adapters.from_sb3` and compare with SB3's
own ``predict`` / ``critic`` on real observations.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from robustcheck.adapters import ACHIEVED_GOAL_START, SB3_KEYS, from_sb3, from_torch
from robustcheck.envs import FETCH_ENV_IDS, import_gym
from robustcheck.errors import CheckpointError, UsageError
from robustcheck.evaluation import Result, evaluate

SCR = "scr-pgd(eps=0.1, target=state, neg=-s-g)"


def _real_obs(env_id: str, n: int = 48, seed: int = 0) -> dict[str, np.ndarray]:
    """``n`` real dict observations of ``env_id`` under random actions (batched by key)."""
    env = import_gym().make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for t in range(n):
        if t % 16 == 0:
            obs, _ = env.reset(seed=seed + t)
        out.append(obs)
        obs, *_ = env.step(env.action_space.sample())
    env.close()
    return {k: np.stack([o[k] for o in out]) for k in out[0]}


def _sg(obs: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    s = torch.as_tensor(obs["observation"], dtype=torch.float32)
    g = torch.as_tensor(obs["desired_goal"], dtype=torch.float32)
    return s, g


# -- the achieved-goal slice and key order, against the real envs ------------------------


@pytest.mark.parametrize("env_id", FETCH_ENV_IDS)
def test_achieved_goal_slice_matches_the_env(env_id):
    env = import_gym().make(env_id)
    assert list(env.observation_space.spaces) == list(SB3_KEYS)  # CombinedExtractor's order
    env.close()
    obs = _real_obs(env_id, n=20)
    k = ACHIEVED_GOAL_START[env_id]
    np.testing.assert_array_equal(obs["achieved_goal"], obs["observation"][:, k : k + 3])


# -- stable-baselines3 ---------------------------------------------------------------------


def _sb3_model(algo: str, env_id: str, tmp_dir: Path, activation: Any = None) -> tuple[Any, Path]:
    sb3 = pytest.importorskip("stable_baselines3")
    cls = {"td3": sb3.TD3, "ddpg": sb3.DDPG, "sac": sb3.SAC}[algo]
    policy_kwargs: dict[str, Any] = {"net_arch": [32, 24]}
    if activation is not None:
        policy_kwargs["activation_fn"] = activation
    env = import_gym().make(env_id)
    model = cls(
        "MultiInputPolicy",
        env,
        policy_kwargs=policy_kwargs,
        buffer_size=100,
        device="cpu",
        seed=0,
    )
    # Move every weight away from its initialisation so a loader that re-initialises
    # (or reads the wrong tensor) cannot pass.
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in model.policy.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen))
    path = tmp_dir / f"{algo}-{env_id}.zip"
    model.save(path)
    return model, path


@pytest.fixture(scope="module")
def sb3_models(tmp_path_factory):
    """TD3, DDPG (ReLU) and SAC (Tanh) on FetchReach, TD3 on FetchPush: (model, path)."""
    pytest.importorskip("stable_baselines3")
    tmp = tmp_path_factory.mktemp("sb3")
    return {
        ("td3", "FetchReach-v4"): _sb3_model("td3", "FetchReach-v4", tmp),
        ("ddpg", "FetchReach-v4"): _sb3_model("ddpg", "FetchReach-v4", tmp),
        ("sac", "FetchReach-v4"): _sb3_model("sac", "FetchReach-v4", tmp, nn.Tanh),
        ("td3", "FetchPush-v4"): _sb3_model("td3", "FetchPush-v4", tmp),
    }


CASES = [
    ("td3", "FetchReach-v4"),
    ("ddpg", "FetchReach-v4"),
    ("sac", "FetchReach-v4"),
    ("td3", "FetchPush-v4"),
]


@pytest.mark.parametrize(("algo", "env_id"), CASES)
def test_sb3_matches_predict_and_critic(sb3_models, algo, env_id):
    model, path = sb3_models[(algo, env_id)]
    agent = from_sb3(path, env_id)
    expect_algo = "td3" if algo == "ddpg" else algo  # DDPG's weights are TD3's
    assert agent.algo == expect_algo
    obs = _real_obs(env_id)
    s, g = _sg(obs)
    assert (agent.obs_dim, agent.goal_dim, agent.action_dim) == (s.shape[1], 3, 4)

    want, _ = model.predict(obs, deterministic=True)
    got = agent.act(s, g).detach().numpy()
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)

    obs_t, _ = model.policy.obs_to_tensor(obs)
    a = torch.as_tensor(want, dtype=torch.float32)
    with torch.no_grad():
        q_sb3 = model.critic(obs_t, a)[0]
        q_ours = agent.q(s, g, a)
    assert q_ours.shape == (len(s), 1)
    torch.testing.assert_close(q_ours, q_sb3, atol=1e-5, rtol=1e-5)

    z = agent.encode(s, g)
    assert z.shape == (len(s), 32)  # the first hidden layer's width
    assert agent.meta["name"] == path.stem and agent.meta["sb3_version"]


def test_sb3_reach_slice_is_not_the_push_slice(sb3_models):
    """On FetchPush the achieved goal is the object (s[3:6]); s[0:3] would be wrong."""
    model, path = sb3_models[("td3", "FetchPush-v4")]
    agent = from_sb3(path, "FetchPush-v4")
    assert agent.ag_start == 3
    obs = _real_obs("FetchPush-v4")
    s, g = _sg(obs)
    wrong = {**obs, "achieved_goal": obs["observation"][:, 0:3]}
    want_wrong, _ = model.predict(wrong, deterministic=True)
    got = agent.act(s, g).detach().numpy()
    assert np.abs(got - want_wrong).max() > 1e-3


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_sb3_gradients_reach_the_inputs(sb3_models, algo):
    _, path = sb3_models[(algo, "FetchReach-v4")]
    agent = from_sb3(path, "FetchReach-v4")
    s, g = _sg(_real_obs("FetchReach-v4", n=16))
    s.requires_grad_(True)
    g.requires_grad_(True)
    agent.act(s, g).pow(2).sum().backward()
    assert s.grad is not None and g.grad is not None
    assert s.grad.abs().sum() > 0 and g.grad.abs().sum() > 0
    assert s.grad[:, :3].abs().sum() > 0  # through both the observation and achieved_goal
    s.grad = None
    a = torch.zeros(len(s), 4)
    agent.q(s, g, a).sum().backward()
    assert s.grad is not None and s.grad.abs().sum() > 0


def test_sb3_evaluate_under_scr_attack(sb3_models):
    _, path = sb3_models[("td3", "FetchReach-v4")]
    agent = from_sb3(path, "FetchReach-v4")
    r = evaluate(agent, "FetchReach-v4", SCR, episodes=2)
    assert isinstance(r, Result)
    assert r.returns.shape == (1, 2) and np.isfinite(r.returns).all()
    assert r.agent == path.stem


def test_sb3_wrong_env_and_wrong_algo_are_refused(sb3_models):
    _, reach = sb3_models[("td3", "FetchReach-v4")]
    with pytest.raises(UsageError, match="inputs"):
        from_sb3(reach, "FetchPush-v4")
    with pytest.raises(UsageError, match="weights are those of a TD3/DDPG"):
        from_sb3(reach, "FetchReach-v4", algo="sac")
    with pytest.raises(UsageError, match="unsupported"):
        from_sb3(reach, "FetchReach-v4", algo="ppo")
    with pytest.raises(UsageError, match="unknown env id"):
        from_sb3(reach, "FetchReach-v9")
    assert from_sb3(reach, "FetchReach-v4", algo="ddpg").algo == "ddpg"


# -- malformed files: refused, nothing unpickled -------------------------------------------


def _mark(path: str) -> None:  # pragma: no cover - must never run
    Path(path).write_text("executed")


class _Payload:
    """Pickles to a call of :func:`_mark`: loading it unrestricted would write a file."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (_mark, (self.marker,))


def _zip(path: Path, entries: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, raw in entries.items():
            z.writestr(name, raw)
    return path


def test_zip_without_policy_is_refused(tmp_path):
    path = _zip(tmp_path / "m.zip", {"data": b"{}"})
    with pytest.raises(CheckpointError, match="not a stable-baselines3 model zip"):
        from_sb3(path, "FetchReach-v4")


def test_non_zip_and_missing_files_are_refused(tmp_path):
    path = tmp_path / "m.zip"
    path.write_bytes(b"this is not a zip archive at all")
    with pytest.raises(CheckpointError, match="not a stable-baselines3 model zip"):
        from_sb3(path, "FetchReach-v4")
    with pytest.raises(CheckpointError, match="not a stable-baselines3 model zip"):
        from_sb3(tmp_path / "absent.zip", "FetchReach-v4")
    with pytest.raises(CheckpointError):
        from_sb3(tmp_path, "FetchReach-v4")  # a directory


def test_pickled_object_in_policy_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "marker"
    buf = io.BytesIO()
    torch.save({"x": _Payload(marker)}, buf)
    assert b"_mark" in buf.getvalue()  # the payload really is in the file
    path = _zip(tmp_path / "evil.zip", {"policy.pth": buf.getvalue(), "data": b"{}"})
    with pytest.raises(CheckpointError, match="not a plain weights file"):
        from_sb3(path, "FetchReach-v4")
    assert not marker.exists()


def test_non_sb3_weights_and_bad_data_are_refused(tmp_path):
    buf = io.BytesIO()
    torch.save({"net.0.weight": torch.zeros(4, 16)}, buf)
    path = _zip(tmp_path / "m.zip", {"policy.pth": buf.getvalue()})
    with pytest.raises(CheckpointError, match="no TD3/DDPG/SAC actor"):
        from_sb3(path, "FetchReach-v4")
    buf = io.BytesIO()
    torch.save([torch.zeros(3)], buf)
    path = _zip(tmp_path / "l.zip", {"policy.pth": buf.getvalue()})
    with pytest.raises(CheckpointError, match="state dict of tensors"):
        from_sb3(path, "FetchReach-v4")
    buf = io.BytesIO()
    torch.save({"actor.mu.0.weight": torch.zeros(32, 16), "actor.mu.0.bias": torch.zeros(32)}, buf)
    path = _zip(tmp_path / "d.zip", {"policy.pth": buf.getvalue(), "data": b"\x80not json"})
    with pytest.raises(CheckpointError, match="not JSON"):
        from_sb3(path, "FetchReach-v4")


# -- plain torch actors --------------------------------------------------------------------


def test_from_torch_sequential_actor():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(13, 32), nn.ReLU(), nn.Linear(32, 4), nn.Tanh())
    agent = from_torch(net, obs_dim=10, goal_dim=3)
    s, g = torch.randn(5, 10), torch.randn(5, 3)
    assert agent.encode(s, g).shape == (5, 32)
    assert agent.act(s, g).shape == (5, 4)
    assert agent.q is None
    z_s, one_s, z_g, one_g = agent.input_stats()
    assert z_s.shape == one_s.shape == (10,) and z_g.shape == one_g.shape == (3,)
    r = evaluate(agent, "FetchReach-v4", "uniform(eps=0.1)", episodes=2)
    assert isinstance(r, Result) and r.returns.shape == (1, 2)


def test_from_torch_needs_an_encoder_for_other_modules():
    class Actor(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return x[:, :4]

    with pytest.raises(UsageError, match="encoder"):
        from_torch(Actor(), obs_dim=10, goal_dim=3)
    enc = nn.Identity()
    assert from_torch(Actor(), obs_dim=10, goal_dim=3, encoder=enc).encoder is enc
