"""The env factory, the fast observation path, and the lockstep rollout."""

from __future__ import annotations

import numpy as np
import pytest

from robustcheck.envs import (
    FETCH_ENV_IDS,
    VecFetch,
    check_env_id,
    discounted_return,
    import_gym,
    make_env,
    rollout,
    success_reward,
)
from robustcheck.errors import UsageError


@pytest.mark.parametrize("env_id", FETCH_ENV_IDS)
def test_fast_observations_are_bit_identical_to_the_stock_env(env_id):
    stock = import_gym().make(env_id)  # the full wrapper stack, stock observation code
    fast = make_env(env_id, fast=True)
    rng = np.random.default_rng(0)
    for seed in (0, 7):
        a, _ = stock.reset(seed=seed)
        b, _ = fast.reset(seed=seed)
        for _ in range(50):
            for k in a:
                assert np.array_equal(a[k], b[k]), k
            act = rng.uniform(-1, 1, 4).astype(np.float32)
            a = stock.step(act)[0]
            b = fast.step(act)[0]


def test_vec_env_matches_single_envs():
    vec = VecFetch("FetchPush-v4", 3, workers=2)
    s, _, _ = vec.reset([5, 6, 7])
    singles = [make_env("FetchPush-v4", fast=False) for _ in range(3)]
    obs = [e.reset(seed=k)[0] for e, k in zip(singles, [5, 6, 7])]
    assert np.array_equal(s, np.stack([o["observation"] for o in obs]))
    acts = np.random.default_rng(1).uniform(-1, 1, (3, 4)).astype(np.float32)
    s, ag, _ = vec.step(acts)
    obs = [e.step(a)[0] for e, a in zip(singles, acts)]
    assert np.array_equal(s, np.stack([o["observation"] for o in obs]))
    assert np.array_equal(ag, np.stack([o["achieved_goal"] for o in obs]))


def _random_act(t, s, g, slots):
    # actions from a pure function of (slot, t): any grouping of episodes sees the same
    return np.stack([np.random.default_rng(k * 1000 + t).uniform(-1, 1, 4) for k in slots])


def test_rollout_does_not_depend_on_wave_size_or_workers():
    seeds = list(range(6))
    ref = rollout("FetchReach-v4", seeds, _random_act, wave=6, workers=1)
    for wave, workers in ((2, 2), (4, 1), (6, 2)):
        other = rollout("FetchReach-v4", seeds, _random_act, wave=wave, workers=workers)
        assert np.array_equal(ref.obs, other.obs)
        assert np.array_equal(ref.returns, other.returns)


def test_success_reward_is_env_reward_plus_one():
    env = make_env("FetchReach-v4")
    rng = np.random.default_rng(0)
    ag, g = rng.normal(size=(100, 3)) * 0.05, np.zeros((100, 3))
    assert np.array_equal(success_reward(ag, g), env.compute_reward(ag, g, None) + 1)


def test_discounted_return_maximum():
    assert discounted_return(np.ones(50)) == pytest.approx((1 - 0.98**50) / (1 - 0.98))


def test_unknown_env_id_is_a_usage_error_with_a_hint():
    with pytest.raises(UsageError, match="FetchReach-v4"):
        check_env_id("FetchReach-v1")
    with pytest.raises(UsageError, match="unknown env id"):
        make_env("CartPole-v1")


def test_dataset_round_trip_with_expert_mix(tmp_path):
    """Collect a mixed dataset (its Minari id must be valid), save, load back identically."""
    from robustcheck.data.collect import collect
    from robustcheck.data.dataset import load_dataset, save_dataset

    eps = collect("FetchPush-v4", 6, expert_fraction=0.5, seed=1)
    path = save_dataset(tmp_path / "d", eps, "FetchPush-v4", recipe={"policy": "mixed0.5"})
    data = load_dataset(path, "FetchPush-v4")
    assert np.array_equal(data.obs, eps.obs) and np.array_equal(data.actions, eps.actions)
    assert eps.final_success[:3].mean() > eps.final_success[3:].mean()  # experts first
    with pytest.raises(UsageError, match="collected on FetchPush-v4"):
        load_dataset(path, "FetchReach-v4")
