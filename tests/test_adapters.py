"""Foreign agents: plain torch actors and stable-baselines3 zips as MLP agents, loaded
without unpickling, saved and loaded back in robustcheck's one checkpoint format.

The SB3 tests build tiny untrained-but-perturbed SB3 models on the real Fetch envs, save
them (and a ``VecNormalize`` file, with SB3's own ``save``), convert them through
:func:`robustcheck.agents.from_sb3` and compare with SB3's own ``predict`` / ``critic``
on real observations.
"""

from __future__ import annotations

import contextlib
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from robustcheck import agents
from robustcheck.agent import GCAgent
from robustcheck.agents import (
    ACHIEVED_GOAL_START,
    SB3_KEYS,
    InputPart,
    MLPAgent,
    TorchAgent,
    from_sb3,
    from_torch,
    read_vecnormalize,
    read_zip,
    sb3_policy_tensors,
)
from robustcheck.checkpoint import load_agent_file, load_tensors, save_tensors
from robustcheck.envs import FETCH_ENV_IDS, import_gym
from robustcheck.errors import CheckpointError, UsageError
from robustcheck.evaluation import Result, evaluate
from robustcheck.scan import scan
from robustcheck.zoo import CHECKOUT, read_manifest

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


def _sb3_class(algo: str) -> Any:
    if algo == "tqc":
        return pytest.importorskip("sb3_contrib").TQC
    sb3 = pytest.importorskip("stable_baselines3")
    return {"td3": sb3.TD3, "ddpg": sb3.DDPG, "sac": sb3.SAC}[algo]


def _sb3_model(algo: str, env_id: str, tmp_dir: Path, activation: Any = None) -> tuple[Any, Path]:
    cls = _sb3_class(algo)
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


def _vecnormalize(env_id: str, path: Path, steps: int = 200) -> tuple[Any, Path]:
    """A ``VecNormalize`` whose statistics come from ``steps`` random steps of the real env
    (several episodes, so every dimension varies), saved with SB3's own ``save``."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: import_gym().make(env_id)]), clip_obs=5.0)
    venv.seed(0)
    venv.action_space.seed(0)
    venv.reset()
    for _ in range(steps):
        venv.step(np.array([venv.action_space.sample()]))
    venv.save(str(path))
    return venv, path


@pytest.fixture(scope="module")
def sb3_models(tmp_path_factory):
    """TD3, DDPG (ReLU), SAC (Tanh) and TQC on FetchReach, TD3 on FetchPush: (model, path);
    and ("vecnormalize", env) → (VecNormalize, file)."""
    pytest.importorskip("stable_baselines3")
    tmp = tmp_path_factory.mktemp("sb3")
    out = {
        ("td3", "FetchReach-v4"): _sb3_model("td3", "FetchReach-v4", tmp),
        ("ddpg", "FetchReach-v4"): _sb3_model("ddpg", "FetchReach-v4", tmp),
        ("sac", "FetchReach-v4"): _sb3_model("sac", "FetchReach-v4", tmp, nn.Tanh),
        ("td3", "FetchPush-v4"): _sb3_model("td3", "FetchPush-v4", tmp),
        ("vecnormalize", "FetchReach-v4"): _vecnormalize("FetchReach-v4", tmp / "vn-reach.pkl"),
        ("vecnormalize", "FetchPush-v4"): _vecnormalize("FetchPush-v4", tmp / "vn-push.pkl", 60),
    }
    with contextlib.suppress(pytest.skip.Exception):  # TQC needs sb3-contrib
        out[("tqc", "FetchReach-v4")] = _sb3_model("tqc", "FetchReach-v4", tmp)
    return out


def _model(sb3_models, algo, env_id):
    if (algo, env_id) not in sb3_models:
        pytest.skip(f"{algo} needs sb3-contrib")
    return sb3_models[(algo, env_id)]


CASES = [
    ("td3", "FetchReach-v4"),
    ("ddpg", "FetchReach-v4"),
    ("sac", "FetchReach-v4"),
    ("tqc", "FetchReach-v4"),
    ("td3", "FetchPush-v4"),
]


@pytest.mark.parametrize(("algo", "env_id"), CASES)
def test_sb3_matches_predict_and_critic(sb3_models, algo, env_id):
    model, path = _model(sb3_models, algo, env_id)
    agent = from_sb3(path, env_id)
    assert isinstance(agent, MLPAgent)
    assert agent.algo == algo  # DDPG (TD3's weights) told apart by its settings, TQC by critics
    obs = _real_obs(env_id)
    s, g = _sg(obs)
    assert (agent.obs_dim, agent.goal_dim, agent.action_dim) == (s.shape[1], 3, 4)

    want, _ = model.predict(obs, deterministic=True)
    got = agent.act(s, g).detach().numpy()
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)

    obs_t, _ = model.policy.obs_to_tensor(obs)
    a = torch.as_tensor(want, dtype=torch.float32)
    with torch.no_grad():
        q_sb3 = model.critic(obs_t, a)
        q_sb3 = [q_sb3[:, j].mean(-1, keepdim=True) for j in range(q_sb3.shape[1])] if (
            algo == "tqc") else list(q_sb3)  # fmt: skip
        q_ours = agent.q(s, g, a)
        q_all = agent.q_all(s, g, a)
    assert q_ours.shape == (len(s), 1)
    torch.testing.assert_close(q_ours, q_sb3[0], atol=1e-5, rtol=1e-5)
    assert len(q_all) == len(q_sb3) == (1 if algo == "ddpg" else 2)  # every Q-network kept
    for mine, theirs in zip(q_all, q_sb3):
        torch.testing.assert_close(mine, theirs, atol=1e-5, rtol=1e-5)

    z = agent.encode(s, g)
    assert z.shape == (len(s), 32)  # the first hidden layer's width
    assert agent.meta["name"] == path.stem and agent.meta["sb3_version"]
    assert agent.meta["path"] == str(path) and agent.meta["sha256"] == _sha256(path)
    assert agent.stats_source is None  # no normaliser of its own


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_sb3_with_vecnormalize_matches_predict_on_normalized_obs(sb3_models, algo):
    model, path = _model(sb3_models, algo, "FetchReach-v4")
    venv, vn_path = sb3_models[("vecnormalize", "FetchReach-v4")]
    agent = from_sb3(path, "FetchReach-v4", vecnormalize=vn_path)
    obs = _real_obs("FetchReach-v4")
    norm_obs = venv.normalize_obs(obs)
    want, _ = model.predict(norm_obs, deterministic=True)
    assert np.abs(want - model.predict(obs, deterministic=True)[0]).max() > 1e-2  # it matters
    # the env's own float64 observations, as SB3 gets them
    s64 = torch.as_tensor(obs["observation"])
    g64 = torch.as_tensor(obs["desired_goal"])
    np.testing.assert_allclose(agent.act(s64, g64).detach().numpy(), want, atol=1e-5, rtol=0)
    # robustcheck's evaluation feeds float32: the same to float32 rounding
    s, g = _sg(obs)
    np.testing.assert_allclose(agent.act(s, g).detach().numpy(), want, atol=1e-4, rtol=0)

    obs_t, _ = model.policy.obs_to_tensor(norm_obs)
    a = torch.as_tensor(want, dtype=torch.float32)
    with torch.no_grad():
        for mine, theirs in zip(agent.q_all(s64, g64, a), model.critic(obs_t, a)):
            torch.testing.assert_close(mine, theirs, atol=1e-5, rtol=1e-5)

    st = read_vecnormalize(vn_path)
    assert st.clip_obs == 5.0 and st.epsilon == venv.epsilon and st.keys == tuple(SB3_KEYS)
    for key in SB3_KEYS:
        np.testing.assert_array_equal(st.mean[key], venv.obs_rms[key].mean)
        np.testing.assert_array_equal(st.var[key], venv.obs_rms[key].var)
    assert agent.stats_source == st.source and st.sha256 in agent.meta["vecnormalize"]["sha256"]
    assert "VecNormalize file vn-reach.pkl (sha256 " in agent.stats_source
    s_mean, _, _, g_std = agent.input_stats()  # the observation's and goal's own
    np.testing.assert_allclose(s_mean.numpy(), venv.obs_rms["observation"].mean, rtol=1e-6)
    np.testing.assert_allclose(
        g_std.numpy(), np.sqrt(venv.obs_rms["desired_goal"].var + venv.epsilon), rtol=1e-6
    )


def test_vecnormalize_of_another_env_is_refused(sb3_models):
    _, path = sb3_models[("td3", "FetchReach-v4")]
    _, push_vn = sb3_models[("vecnormalize", "FetchPush-v4")]
    with pytest.raises(UsageError, match="has statistics of 25 values for 'observation'"):
        from_sb3(path, "FetchReach-v4", vecnormalize=push_vn)


# -- one checkpoint format for any MLP policy ------------------------------------------------


@pytest.mark.parametrize(("algo", "vn"), [("sac", True), ("td3", False), ("tqc", True)])
def test_converted_sb3_agent_round_trips(sb3_models, tmp_path, algo, vn):
    _, path = _model(sb3_models, algo, "FetchReach-v4")
    vn_path = sb3_models[("vecnormalize", "FetchReach-v4")][1] if vn else None
    agent = from_sb3(path, "FetchReach-v4", vecnormalize=vn_path)
    out = agents.save(agent, tmp_path / "a.safetensors")  # env_id from its metadata
    loaded, meta = load_agent_file(out)
    assert isinstance(loaded, MLPAgent)
    s, g = _sg(_real_obs("FetchReach-v4", n=32))
    assert torch.equal(loaded.act(s, g), agent.act(s, g))
    assert torch.equal(loaded.encode(s, g), agent.encode(s, g))
    a = agent.act(s, g).detach()
    for mine, theirs in zip(loaded.q_all(s, g, a), agent.q_all(s, g, a), strict=True):
        assert torch.equal(mine, theirs)
    assert loaded.stats_source == agent.stats_source
    assert loaded.architecture() == agent.architecture() == meta["architecture"]
    assert meta["algo"] == algo and meta["env_id"] == "FetchReach-v4"
    assert meta["source"]["sha256"] == _sha256(path) and meta["has_critic"]
    assert meta["critic"].startswith("SB3 ") and loaded.meta["critic"] == meta["critic"]
    # the file alone: safetensors tensors + JSON, nothing else
    tensors, raw = load_tensors(out)
    assert set(tensors) == set(agent.state_dict())
    json.dumps(raw)
    la = agents.load(out)
    assert la.sha256 == _sha256(out) and la.name == "a" and la.path == str(out)


def test_torch_sequential_round_trips_with_identical_actions(tmp_path):
    torch.manual_seed(3)
    net = nn.Sequential(
        nn.Linear(13, 48), nn.LeakyReLU(0.2), nn.Linear(48, 32), nn.ELU(), nn.Linear(32, 4),
        nn.Tanh(),
    )  # fmt: skip
    critic = nn.Sequential(nn.Linear(17, 24), nn.ReLU(), nn.Linear(24, 1))
    agent = from_torch(net, obs_dim=10, goal_dim=3, critic=critic)
    assert isinstance(agent, MLPAgent) and agent.squash == "tanh"
    path = agents.save(agent, tmp_path / "mine.safetensors", env_id="FetchReach-v4")
    la = agents.load(path)
    s, g = _sg(_real_obs("FetchReach-v4", n=32))
    assert torch.equal(la.agent.act(s, g), net(torch.cat([s, g], -1)))
    assert torch.equal(la.agent.act(s, g), agent.act(s, g))
    a = agent.act(s, g).detach()
    assert torch.equal(la.agent.q(s, g, a), critic(torch.cat([s, g, a], -1)))
    arch = la.meta["architecture"]
    assert arch["actor"]["layers"][1] == {"act": "LeakyReLU", "negative_slope": 0.2}
    assert arch["actor"]["sizes"] == [13, 48, 32, 4] and arch["stats_source"] == "none"
    assert la.env_id == "FetchReach-v4" and la.meta["algo"] == "torch"
    with pytest.raises(UsageError, match="already exists"):
        agents.save(agent, path, env_id="FetchReach-v4")
    agents.save(agent, path, env_id="FetchReach-v4", overwrite=True)


def test_save_refuses_what_it_cannot_record(tmp_path):
    class Actor(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return x[:, :4]

    odd = from_torch(Actor(), obs_dim=10, goal_dim=3, encoder=nn.Identity())
    assert isinstance(odd, TorchAgent)
    with pytest.raises(UsageError, match=r"not an nn\.Sequential"):
        agents.save(odd, tmp_path / "a.safetensors", env_id="FetchReach-v4")
    norm_layer = nn.Sequential(nn.Linear(13, 8), nn.LayerNorm(8), nn.Linear(8, 4))
    wrapped = from_torch(norm_layer, obs_dim=10, goal_dim=3)
    assert isinstance(wrapped, TorchAgent)  # in memory only
    with pytest.raises(UsageError, match="LayerNorm is not a torch activation"):
        agents.save(wrapped, tmp_path / "a.safetensors", env_id="FetchReach-v4")
    mlp = from_torch(nn.Sequential(nn.Linear(13, 8), nn.ReLU(), nn.Linear(8, 4)), 10, 3)
    with pytest.raises(UsageError, match="pass env_id"):
        agents.save(mlp, tmp_path / "a.safetensors")
    with pytest.raises(UsageError, match=r"dims are \(10, 3, 4\), FetchPush-v4's are"):
        agents.save(mlp, tmp_path / "a.safetensors", env_id="FetchPush-v4")
    with pytest.raises(UsageError, match=r"must end in \.safetensors"):
        agents.save(mlp, tmp_path / "a.pt", env_id="FetchReach-v4")
    assert not list(tmp_path.iterdir())  # nothing written


def test_malformed_architecture_is_refused(tmp_path):
    mlp = from_torch(nn.Sequential(nn.Linear(13, 8), nn.ReLU(), nn.Linear(8, 4)), 10, 3)
    path = agents.save(mlp, tmp_path / "a.safetensors", env_id="FetchReach-v4")
    tensors, meta = load_tensors(path)
    meta.pop("format"), meta.pop("tensor_sha256")
    cases = [
        (["actor", "layers", 0, "linear"], [13, 9], "takes 8 inputs after one giving 9"),
        (["actor", "layers", 0, "bias"], False, "weights do not fit the architecture"),
        (["actor", "layers", 1, "act"], "Softmax", "unknown activation 'Softmax'"),
        (["inputs", 0, "stop"], 99, "does not fit"),
        (["version"], 7, "upgrade robustcheck"),
    ]
    for keys, value, message in cases:
        bad = json.loads(json.dumps(meta))
        node = bad["architecture"]
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
        save_tensors(path, tensors, bad)
        with pytest.raises(CheckpointError, match=message):
            load_agent_file(path)


def test_zoo_checkpoints_still_load_as_gcagents():
    """The 256-unit GCAgent format is unchanged: every zoo agent loads into a GCAgent with
    exactly its stored tensors."""
    if not (CHECKOUT / "manifest.json").exists():
        pytest.skip("no repository checkout zoo")
    entries = read_manifest(CHECKOUT)
    assert entries
    for name, entry in entries.items():
        agent, meta = load_agent_file(CHECKOUT / entry["file"])
        assert type(agent) is GCAgent, name
        tensors, _ = load_tensors(CHECKOUT / entry["file"])
        state = agent.state_dict()
        assert all(torch.equal(state[k], tensors[k]) for k in state), name
        assert "architecture" not in meta


@pytest.mark.parametrize(("algo", "env_id"), CASES)
def test_sb3_weights_map_back_to_the_zips_own_names(sb3_models, algo, env_id):
    """What an SB3 exporter writes back equals policy.pth's actor and critic exactly."""
    _, path = _model(sb3_models, algo, env_id)
    agent = from_sb3(path, env_id)
    theirs = {
        k: v
        for k, v in read_zip(path).state.items()
        if k.startswith(("actor.", "critic.")) and not k.startswith("actor.log_std.")
    }  # SAC's log-std head is not the deterministic policy: an exporter keeps the zip's
    ours = sb3_policy_tensors(agent)
    assert set(ours) == set(theirs)
    assert all(torch.equal(ours[k], theirs[k]) for k in ours)
    with pytest.raises(UsageError, match="no stable-baselines3 form"):
        sb3_policy_tensors(
            from_torch(nn.Sequential(nn.Linear(13, 4), nn.ReLU(), nn.Linear(4, 4)), 10, 3)
        )


def test_sb3_reach_slice_is_not_the_push_slice(sb3_models):
    """On FetchPush the achieved goal is the object (s[3:6]); s[0:3] would be wrong."""
    model, path = sb3_models[("td3", "FetchPush-v4")]
    agent = from_sb3(path, "FetchPush-v4")
    assert agent.inputs[0] == InputPart("achieved_goal", "observation", 3, 6)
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
    with pytest.raises(UsageError, match="weights are those of a TD3/DDPG"):
        from_sb3(reach, "FetchReach-v4", algo="tqc")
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


def test_zip_bomb_is_refused_before_unpacking(tmp_path, monkeypatch):
    monkeypatch.setattr(agents.sb3, "MAX_ENTRY_BYTES", 1 << 20)
    path = tmp_path / "bomb.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("policy.pth", b"\0" * (4 << 20))  # 4 MiB of zeros in a few kB
    assert path.stat().st_size < 64 << 10
    with pytest.raises(CheckpointError, match="zip bomb"):
        from_sb3(path, "FetchReach-v4")


def _pickle(obj: Any, protocol: int = 4) -> bytes:
    import pickle

    return pickle.dumps(obj, protocol=protocol)


def test_malformed_vecnormalize_files_are_refused_without_unpickling(tmp_path):
    marker = tmp_path / "marker"
    cases = {
        "random.pkl": (b"\x80\x04" + bytes(range(256)) * 4, "not a readable pickle"),
        "text.pkl": (b"obs_rms = 1\n", "no pickle protocol header"),
        "dict.pkl": (_pickle({"clip_obs": 10.0}), "not a VecNormalize"),
        "evil.pkl": (_pickle(_Payload(marker)), "not a VecNormalize"),
        "truncated.pkl": (_pickle({"obs_rms": {"observation": 1}})[:-5], "not a readable pickle"),
    }
    for name, (raw, message) in cases.items():
        path = tmp_path / name
        path.write_bytes(raw)
        with pytest.raises(CheckpointError, match=message):
            read_vecnormalize(path)
    assert not marker.exists()
    with pytest.raises(CheckpointError, match="does not exist"):
        read_vecnormalize(tmp_path / "absent.pkl")


def test_vecnormalize_with_object_arrays_is_refused(tmp_path, sb3_models):
    """An obs_rms whose arrays are not plain numbers (an object array) is refused."""
    _, vn_path = sb3_models[("vecnormalize", "FetchReach-v4")]
    raw = vn_path.read_bytes()
    assert b"RunningMeanStd" in raw
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(raw.replace(b"\x8c\x02f8", b"\x8c\x02O8", 1))  # the first dtype: objects
    with pytest.raises(CheckpointError):
        read_vecnormalize(bad)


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
    # the bare module is no agent: the error names the wrapper, before any work
    with pytest.raises(UsageError, match=r"Sequential is not an agent .*from_torch"):
        evaluate(net, "FetchReach-v4", None, episodes=2)


def test_other_modules_run_every_attack_but_scr_without_an_encoder():
    class Actor(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.tanh(x[:, :4])

    agent = from_torch(Actor(), obs_dim=10, goal_dim=3)  # action_dim: one call on zeros
    assert agent.action_dim == 4
    assert evaluate(agent, "FetchReach-v4", "uniform(eps=0.1)", episodes=1).returns.shape == (1, 1)
    for attack in ("scr-pgd(eps=0.1)", "worst(eps=0.1)"):  # refused before any episode
        with pytest.raises(UsageError, match=r"pass encoder=\.\.\. to from_torch"):
            evaluate(agent, "FetchReach-v4", attack, episodes=1)
    enc = nn.Identity()
    assert from_torch(Actor(), obs_dim=10, goal_dim=3, encoder=enc).encoder is enc


def test_the_inferred_encoder_is_the_whole_first_hidden_layer():
    """SCR attacks the first hidden layer's output: after its activation, whatever sits
    between (dropout, normalisation), up to the next Linear."""
    drop = nn.Sequential(nn.Linear(13, 8), nn.Dropout(0.5), nn.ReLU(), nn.Linear(8, 4), nn.Tanh())
    enc = from_torch(drop, obs_dim=10, goal_dim=3).encoder
    assert isinstance(enc, nn.Sequential) and list(enc) == list(drop)[:3]
    plain = nn.Sequential(nn.Linear(13, 8), nn.ReLU(), nn.Linear(8, 4))
    assert list(from_torch(plain, obs_dim=10, goal_dim=3).encoder) == list(plain)[:2]
    single = nn.Sequential(nn.Linear(13, 4))  # one layer: it is its own representation
    assert from_torch(single, obs_dim=10, goal_dim=3).encoder is single[0]


def test_from_torch_evaluates_one_deterministic_policy_in_eval_mode():
    torch.manual_seed(0)
    drop = nn.Sequential(nn.Linear(13, 64), nn.Dropout(0.5), nn.ReLU(), nn.Linear(64, 4), nn.Tanh())
    norm = nn.Sequential(nn.Linear(13, 16), nn.BatchNorm1d(16), nn.ReLU(), nn.Linear(16, 4))
    for net in (drop, norm):
        agent = from_torch(net, obs_dim=10, goal_dim=3)
        # each call in eval mode (dropout off, batch-norm statistics frozen) ...
        a, b = (evaluate(agent, "FetchReach-v4", None, episodes=2) for _ in range(2))
        assert np.array_equal(a.final_distance, b.final_distance)
        assert net.training and all(m.training for m in net)  # ... the user's mode kept

    class Branches(nn.Module):  # output layer declared first, s and g in their own branches
        def __init__(self):
            super().__init__()
            self.out = nn.Linear(32, 4)
            self.s, self.g = nn.Linear(10, 16), nn.Linear(3, 16)

        def forward(self, x):
            h = torch.cat([self.s(x[:, :10]), self.g(x[:, 10:])], -1)
            return torch.tanh(self.out(torch.relu(h)))

    class WithValueHead(Branches):  # a value head declared last: not the action count
        def __init__(self):
            super().__init__()
            self.value = nn.Linear(32, 1)

    for cls in (Branches, WithValueHead):
        agent = from_torch(cls(), obs_dim=10, goal_dim=3)  # its forward says: 4 actions
        assert agent.action_dim == 4
        evaluate(agent, "FetchReach-v4", "uniform(eps=0.1)", episodes=1)
    # the action count comes from the last Linear: a 2-action PointMaze actor
    maze = from_torch(nn.Sequential(nn.Linear(6, 8), nn.ReLU(), nn.Linear(8, 2)), 4, 2)
    assert maze.action_dim == 2


def test_a_policy_that_returns_the_wrong_thing_is_named_before_any_episode(tmp_path):
    class Returns(nn.Module):
        def __init__(self, fn):
            super().__init__()
            self.fn = fn

        def forward(self, x):
            return self.fn(x)

    cases = [
        (lambda x: torch.tanh(x[:, :4]).numpy(), 4, "returned a ndarray: return a float torch"),
        (lambda x: torch.tanh(x[0, :4]), 4, r"shape \(4,\) for a batch of 2"),
        (lambda x: x[:, :4].long(), 4, "returned a torch.int64 tensor"),
        (lambda x: torch.full((len(x), 4), float("nan")), 4, "NaN or inf actions on zero inputs"),
    ]
    for fn, dim, message in cases:
        agent = from_torch(Returns(fn), 10, 3, action_dim=dim, encoder=nn.Identity())
        with pytest.raises(UsageError, match=message):
            evaluate(agent, "FetchReach-v4", None, episodes=1)
        with pytest.raises(UsageError, match=message):  # a scan: before its statistics
            scan(agent, "FetchReach-v4", [0.1], episodes=1)
    ran = []  # no representation layer: refused before any evaluation of the scan
    bare = from_torch(Returns(lambda x: torch.tanh(x[:, :4])), 10, 3, action_dim=4)
    with pytest.raises(UsageError, match="pass encoder="):
        scan(bare, "FetchReach-v4", [0.1], episodes=1, on_result=ran.append)
    assert ran == []
    # NaN only on real observations (the gripper sits above 0.5 m): stopped at that step
    late = Returns(lambda x: torch.where(x[:, :1] > 0.5, float("nan"), torch.tanh(x[:, :4])))
    with pytest.raises(UsageError, match="NaN or inf actions at step 0"):
        evaluate(from_torch(late, 10, 3, action_dim=4, encoder=nn.Identity()), "FetchReach-v4")
    # weights that are NaN are not saved
    net = nn.Sequential(nn.Linear(13, 8), nn.ReLU(), nn.Linear(8, 4))
    with torch.no_grad():
        net[2].bias[0] = float("nan")
    with pytest.raises(UsageError, match=r"tensor actor.2.bias holds NaN or inf"):
        agents.save(from_torch(net, 10, 3), tmp_path / "nan.safetensors", env_id="FetchReach-v4")
    assert not (tmp_path / "nan.safetensors").exists()


def test_from_torch_refuses_an_actor_of_other_inputs_when_wrapped():
    sb3_layout = nn.Sequential(nn.Linear(16, 64), nn.ReLU(), nn.Linear(64, 4), nn.Tanh())
    with pytest.raises(UsageError, match=r"first Linear takes 16 inputs.*= 13.*from_sb3"):
        from_torch(sb3_layout, obs_dim=10, goal_dim=3)
    for bad in ({"obs_dim": 0}, {"obs_dim": -1}, {"goal_dim": 2.5}):
        with pytest.raises(UsageError, match="must be an integer ≥ 1"):
            from_torch(sb3_layout, **({"obs_dim": 13, "goal_dim": 3} | bad))
    with pytest.raises(UsageError, match=r"wraps a torch nn\.Module, got function"):
        from_torch(lambda x: x, 10, 3)


def test_action_bounds_scale_the_squashed_action_and_map_back_for_the_critic(tmp_path):
    torch.manual_seed(1)
    actor = nn.Sequential(nn.Linear(13, 16), nn.ReLU(), nn.Linear(16, 4))
    critic = nn.Sequential(nn.Linear(17, 8), nn.ReLU(), nn.Linear(8, 1))
    low, high = [0.0, -2.0, -1.0, 1.0], [2.0, 2.0, 3.0, 1.5]
    agent = MLPAgent(10, 3, actor, squash="tanh", action_low=low, action_high=high,
                     critics=[critic])  # fmt: skip
    s, g = torch.randn(6, 10), torch.randn(6, 3)
    unit = torch.tanh(actor(torch.cat([s, g], -1)))
    lo, hi = torch.tensor(low), torch.tensor(high)
    torch.testing.assert_close(agent.act(s, g), lo + 0.5 * (unit + 1) * (hi - lo))  # SB3's unscale
    torch.testing.assert_close(agent.q(s, g, agent.act(s, g)), critic(torch.cat([s, g, unit], -1)))
    path = agents.save(agent, tmp_path / "b.safetensors", env_id="FetchReach-v4")
    assert torch.equal(agents.load(path).agent.act(s, g), agent.act(s, g))
    with pytest.raises(UsageError, match="low < high"):
        MLPAgent(10, 3, actor, squash="tanh", action_low=high, action_high=low)
    with pytest.raises(UsageError, match="gives 4 actions, action_dim is 3"):
        from_torch(actor, 10, 3, action_dim=3)
