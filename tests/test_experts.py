"""The scripted experts: success on the real envs, and well-formed batched actions."""

from __future__ import annotations

import numpy as np
import pytest

from robustcheck.data.experts import EXPERTS, get_expert
from robustcheck.envs import FETCH_ENV_IDS, rollout
from robustcheck.errors import UsageError

SEEDS = np.arange(30) + 10_000

# Measured on these 30 seeds: Push 1.0, PickAndPlace 1.0, Slide 0.83 (over seeds
# 10000..10199: 1.0, 1.0, 0.885). Rollouts are deterministic for fixed seeds; the
# thresholds leave room for floating-point differences between machines.
MIN_SUCCESS = {
    "FetchPush-v4": 0.9,
    "FetchPickAndPlace-v4": 0.9,
    "FetchSlide-v4": 0.65,
}


@pytest.mark.parametrize("env_id", list(MIN_SUCCESS))
def test_expert_solves_its_task(env_id: str) -> None:
    expert = get_expert(env_id)
    ep = rollout(env_id, SEEDS, lambda t, s, g, slots: expert(s, g))
    assert ep.final_success.mean() >= MIN_SUCCESS[env_id]
    assert np.all(np.abs(ep.actions) <= 1.0)


def test_every_fetch_task_has_an_expert() -> None:
    assert set(EXPERTS) == set(FETCH_ENV_IDS)
    with pytest.raises(UsageError):
        get_expert("FetchNothing-v4")


@pytest.mark.parametrize("env_id", FETCH_ENV_IDS)
@pytest.mark.parametrize("n", [1, 7])
def test_actions_are_batched_and_bounded(env_id: str, n: int) -> None:
    rng = np.random.default_rng(n)
    has_object = env_id != "FetchReach-v4"
    s = rng.normal(0.0, 0.2, (n, 25 if has_object else 10))
    s[:, 0:3] += [1.3, 0.75, 0.42]
    if has_object:
        s[:, 3:6] += [1.3, 0.75, 0.42]
        s[:, 6:9] = s[:, 3:6] - s[:, 0:3]
        s[:, 9:11] = rng.uniform(0.0, 0.05, (n, 2))
    g = s[:, 3:6].copy() if has_object else s[:, 0:3].copy()
    g[1:] += rng.normal(0.0, 0.5, (n - 1, 3))  # row 0: the goal already reached
    a = EXPERTS[env_id](s, g)
    assert a.shape == (n, 4)
    assert np.all(np.isfinite(a))
    assert np.all(np.abs(a) <= 1.0)
