"""Shared fixtures: small real-env data and random-weight agents (fast, deterministic)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from robustcheck.agent import GCAgent
from robustcheck.data.collect import collect
from robustcheck.data.dataset import Transitions


@pytest.fixture(scope="session")
def _session_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("robustcheck-cache")


@pytest.fixture(autouse=True)
def _robustcheck_cache(_session_cache, monkeypatch):
    """Every test (and its subprocesses) caches into a session temp dir, never ~/.cache."""
    monkeypatch.setenv("ROBUSTCHECK_CACHE", str(_session_cache))
    # stable-baselines3's learn() makes a log folder in the system temp dir unless told
    monkeypatch.setenv("SB3_LOGDIR", str(_session_cache / "sb3-logs"))
    return _session_cache


@pytest.fixture(scope="session")
def reach_episodes():
    """40 random-policy FetchReach episodes (real MuJoCo)."""
    return collect("FetchReach-v4", 40, seed=123)


@pytest.fixture(scope="session")
def reach_data(reach_episodes) -> Transitions:
    """Those episodes as training transitions."""
    return Transitions.from_episodes(reach_episodes)


@pytest.fixture(scope="session")
def reach_agent(reach_episodes) -> GCAgent:
    """A random-weight FetchReach agent whose normaliser is fitted on real observations."""
    torch.manual_seed(0)
    agent = GCAgent(10, 3, 4)
    s = torch.as_tensor(reach_episodes.obs.reshape(-1, 10), dtype=torch.float32)
    g = torch.as_tensor(np.repeat(reach_episodes.goal, 51, 0), dtype=torch.float32)
    agent.fit_normalizer(s, g)
    agent.eval()
    return agent


@pytest.fixture(scope="session")
def reach_batch(reach_episodes):
    """A batch of 256 real (s, g) pairs."""
    s = torch.as_tensor(reach_episodes.obs[:, :-1].reshape(-1, 10)[:256], dtype=torch.float32)
    g = torch.as_tensor(np.repeat(reach_episodes.goal, 50, 0)[:256], dtype=torch.float32)
    return s, g


@pytest.fixture(scope="session")
def make_sb3_zips():
    """The factory :func:`_make_sb3_zips` (random-weight SB3 models saved by the test)."""
    return _make_sb3_zips


def _make_sb3_zips(directory, net_arch, seed):
    """An SB3 SAC and TD3 ``MultiInputPolicy`` on FetchReach with random weights (the
    initialisation moved by ``0.3 · N(0, 1)`` from a seeded generator), saved in
    ``directory``: ``{"sac": (model, path), "td3": (model, path)}``."""
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    from robustcheck.envs import import_gym

    gen = torch.Generator().manual_seed(seed)
    out = {}
    for algo, cls in (("sac", sb3.SAC), ("td3", sb3.TD3)):
        model = cls("MultiInputPolicy", import_gym().make("FetchReach-v4"),
                    policy_kwargs={"net_arch": list(net_arch)}, buffer_size=100,
                    device="cpu", seed=0)  # fmt: skip
        with torch.no_grad():
            for p in model.policy.parameters():
                p.add_(0.3 * torch.randn(p.shape, generator=gen))
        model.save(directory / f"{algo}.zip")
        out[algo] = (model, directory / f"{algo}.zip")
    return out
