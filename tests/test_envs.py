"""The env factory, the Fetch fast paths (proven bit-identical to the generic path), and
the lockstep rollout."""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest

from robustcheck.envs import (
    FAST_OBS_IDS,
    VecFetch,
    check_env_id,
    discounted_return,
    goal_task,
    import_gym,
    make_env,
    rollout,
    success_reward,
)
from robustcheck.envs.fetch import fresh_copy
from robustcheck.errors import UsageError

STATE = ("qpos", "qvel", "mocap_pos", "mocap_quat", "ctrl", "act", "qacc_warmstart", "time")
"""What the next step is computed from (the warm start: what mj_step's solver starts at)."""


@pytest.mark.parametrize("env_id", FAST_OBS_IDS)
def test_fast_paths_are_bit_identical_to_the_stock_env(env_id):
    """Fast observations (``mat2euler`` on floats included), fast actions (``_set_action``,
    ``_step_callback``) and the lean ``step_obs`` of the lockstep stepper against the
    stock code: every observation and the whole simulator state, every step."""
    stock = import_gym().make(env_id)  # the full wrapper stack, stock code
    assert fresh_copy(stock.unwrapped) is not None  # so make_env's envs here are copies
    fast = make_env(env_id, fast=True)
    lean = make_env(env_id, fast=True)
    assert "_set_action" in vars(fast.unwrapped) and "_set_action" not in vars(stock.unwrapped)
    rng = np.random.default_rng(0)
    for seed in (0, 7):
        a, _ = stock.reset(seed=seed)
        b, _ = fast.reset(seed=seed)
        c, _ = lean.reset(seed=seed)
        for _ in range(50):
            for k in a:
                assert np.array_equal(a[k], b[k]) and np.array_equal(a[k], c[k]), k
            d1, d2, d3 = stock.unwrapped.data, fast.unwrapped.data, lean.data
            for field in STATE:
                assert np.array_equal(getattr(d1, field), getattr(d2, field)), field
                assert np.array_equal(getattr(d1, field), getattr(d3, field)), field
            act = rng.uniform(-1.2, 1.2, 4).astype(np.float32)  # beyond the box: clipped
            a = stock.step(act)[0]
            b = fast.step(act)[0]
            c = lean.step_obs(act)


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


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_unknown_env_id_is_a_usage_error_with_a_hint():
    with pytest.raises(UsageError, match="FetchReach-v4"):
        check_env_id("FetchReach-v1")  # registered, but needs mujoco-py
    with pytest.raises(UsageError, match=r"unknown env id 'fetchreach-v4'.*'FetchReach-v4'"):
        check_env_id("fetchreach-v4")
    with pytest.raises(UsageError, match="not a goal-conditioned env"):
        make_env("CartPole-v1")
    with pytest.raises(UsageError, match="does not take the kwargs"):
        check_env_id("PointMaze_UMaze-v3", {"no_such_kwarg": 1})
    # a string for a boolean flag would be truthy: the continuing maze under another name
    with pytest.raises(UsageError, match=r"continuing_task is a boolean .*got 'false': give true"):
        check_env_id("PointMaze_UMaze-v3", {"continuing_task": "false"})
    with pytest.raises(UsageError, match="reset_target is a boolean"):
        check_env_id("PointMaze_UMaze-v3", {"reset_target": 0})


@pytest.mark.parametrize("env_id", ["FetchReach-v4", "FetchPush-v4", "FetchReachDense-v4"])
def test_fetch_threshold_reward_is_the_generic_success_test(env_id):
    """The fast reward 1[‖ag − g‖ ≤ 0.05] equals the generic definition, the sparse
    compute_reward at its value for a reached goal, on points around the threshold."""
    task = goal_task(env_id)
    assert task.uses_threshold and task.reached_reward == 0.0
    rng = np.random.default_rng(0)
    g = rng.normal(size=(2000, 3))
    direction = rng.normal(size=(2000, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    ag = g + direction * rng.uniform(0.0, 0.1, (2000, 1))
    generic = (task.reward_env.compute_reward(ag, g, {}) == task.reached_reward).astype(np.float32)
    assert np.array_equal(success_reward(ag, g), generic)
    assert 0.2 < generic.mean() < 0.8


def _stock_fetch_reach():
    return import_gym().make("FetchReach-v4")  # every wrapper, the stock observations


def test_fetch_fast_rollout_equals_the_generic_path():
    """A rollout of the id (bare envs, fast observations, the threshold reward, the
    distance test) equals one of a factory of stock envs (all wrappers, stock
    observations, the generic success test and info['is_success'])."""
    seeds = list(range(5))
    fast = rollout("FetchReach-v4", seeds, _random_act, wave=5, workers=1)
    generic = rollout(_stock_fetch_reach, seeds, _random_act, wave=5, workers=1)
    assert goal_task(_stock_fetch_reach).fast is False
    assert np.array_equal(fast.obs, generic.obs)
    assert np.array_equal(fast.achieved_goal, generic.achieved_goal)
    assert np.array_equal(fast.returns, generic.returns)
    assert np.array_equal(fast.final_success, generic.final_success)
    assert np.array_equal(fast.final_distance, generic.final_distance)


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


def test_exploring_expert_is_seeded_in_the_box_and_recorded():
    """--expert-noise / --expert-random: an expert that always takes the random action is
    the random policy of the same seed, step for step; a noisy one stays in the action
    box, is reproducible, and differs from the noiseless script; the recipe says so."""
    from robustcheck.data.collect import collect, recipe

    always_random = collect("FetchPush-v4", 3, expert_fraction=1.0, expert_random=1.0, seed=4)
    assert np.array_equal(always_random.actions, collect("FetchPush-v4", 3, seed=4).actions)
    noisy = collect("FetchPush-v4", 4, expert_fraction=0.5, expert_noise=0.2, seed=4)
    again = collect("FetchPush-v4", 4, expert_fraction=0.5, expert_noise=0.2, seed=4, workers=1)
    plain = collect("FetchPush-v4", 4, expert_fraction=0.5, seed=4)
    assert np.array_equal(noisy.actions, again.actions)
    assert np.abs(noisy.actions).max() <= 1.0
    first = noisy.actions[:2, 0] - plain.actions[:2, 0]  # same reset state, so only the noise
    assert 0.02 < float(first.std()) < 0.4
    assert np.array_equal(noisy.actions[2:], plain.actions[2:])  # random episodes untouched
    rec = recipe("FetchPush-v4", 4, 0.5, 4, expert_noise=0.2, expert_random=0.3)
    assert rec["policy"] == "mixed0.5-n0.2-r0.3" and rec["expert_random"] == 0.3
    assert "expert_noise" not in recipe("FetchPush-v4", 4, 0.5, 4)  # old recipes unchanged
    with pytest.raises(UsageError, match="--expert-fraction"):
        collect("FetchPush-v4", 2, expert_noise=0.1)


def test_fast_hdf5_reader_equals_minaris(tmp_path):
    """The direct HDF5 reader gives exactly what Minari's own reader gives, in its order."""
    from robustcheck.data.collect import collect
    from robustcheck.data.dataset import (
        _data_dir,
        _read_hdf5,
        _read_minari,
        dataset_info,
        save_dataset,
    )

    eps = collect("FetchReach-v4", 12, seed=2)
    path = save_dataset(tmp_path / "d", eps, "FetchReach-v4", recipe={"policy": "random"})
    fast = _read_hdf5(_data_dir(path), dataset_info(path))
    slow = _read_minari(_data_dir(path))
    assert fast is not None and len(fast) == len(slow) == 12
    for (o1, a1), (o2, a2) in zip(fast, slow, strict=True):
        assert np.array_equal(a1, a2) and all(np.array_equal(o1[k], o2[k]) for k in o2)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("dict_obs", [False, True])
def test_minari_dataset_that_is_not_fetch_shaped_is_refused(tmp_path, dict_obs):
    """A valid Minari dataset of another env gets a clear error, not a KeyError."""
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer

    from robustcheck.data.dataset import _datasets_root, load_dataset

    T = 5
    obs: Any = np.zeros((T + 1, 3), np.float32)
    env = gym.make("Pendulum-v1")
    if dict_obs:  # dict observations without the Fetch keys
        obs = {"position": obs}
        env = gym.wrappers.TransformObservation(
            env, lambda o: {"position": o}, gym.spaces.Dict({"position": env.observation_space})
        )
    buf = EpisodeBuffer(id=0, observations=obs, actions=np.zeros((T, 1), np.float32),
                        rewards=[0.0] * T, terminations=[False] * T,
                        truncations=[False] * (T - 1) + [True])  # fmt: skip
    with _datasets_root(tmp_path):
        minari.create_dataset_from_buffers(
            "test/pendulum-v0", [buf], env=env, author="t", author_email="t@t", code_permalink="t"
        )
    with pytest.raises(UsageError, match="Fetch-shaped dict observations"):
        load_dataset(tmp_path / "test" / "pendulum-v0")


def test_mujoco_warnings_become_python_warnings_not_a_file_in_the_cwd(tmp_path):
    """An unstable simulation (a huge velocity) makes MuJoCo warn: robustcheck routes it
    to ``warnings`` instead of MuJoCo's ``MUJOCO_LOG.TXT`` in the working directory."""
    code = (
        "import numpy as np\n"
        "from robustcheck.envs import import_gym\n"
        "env = import_gym().make('FetchReach-v4'); env.reset(seed=0)\n"
        "env.unwrapped.data.qvel[:] = 1e30\n"
        "env.step(np.zeros(4))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "RuntimeWarning: MuJoCo: Nan, Inf or huge value" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_mat2euler_on_floats_equals_the_stock_one_at_the_branch():
    """Both branches of gymnasium-robotics' mat2euler, the degenerate one (cy ≈ 0: the
    x axis along ±z) included, on random and on gimbal-locked rotations."""
    from gymnasium_robotics.utils import rotations

    from robustcheck.envs.fetch import mat2euler

    rng = np.random.default_rng(0)
    mats = [rotations.euler2mat(rng.uniform(-np.pi, np.pi, 3)) for _ in range(2000)]
    mats += [rotations.euler2mat(np.array([a, s * np.pi / 2, b]))
             for a, b, s in rng.uniform(-np.pi, np.pi, (20, 3))]  # fmt: skip
    for m in mats:
        assert np.array_equal(mat2euler(m.reshape(9)), rotations.mat2euler(m)), m


def test_threads_take_envs_from_one_queue_and_keep_their_order():
    """The stepping threads share the envs dynamically; results come back in env order,
    and an env's error reaches the caller once no thread is stepping any more."""
    import threading

    vec = VecFetch("FetchReach-v4", 2, workers=2)
    seen: set[str] = set()

    def fn(i: int) -> int:
        seen.add(threading.current_thread().name)
        time.sleep(0.001)  # long enough for the helper thread to take some envs
        return i * i

    assert vec._map(fn, list(range(40))) == [i * i for i in range(40)]
    assert len(seen) == 2  # the caller and the pool's thread both stepped
    running = []

    def fails(i: int) -> int:
        running.append(i)
        if i == 7:
            raise ValueError("env 7")
        time.sleep(0.001)
        return i

    with pytest.raises(ValueError, match="env 7"):
        vec._map(fails, list(range(40)))
    n = len(running)
    time.sleep(0.05)
    assert len(running) == n  # nothing kept stepping after the error came back
    assert n < 12  # and the other thread stopped taking envs once env 7 failed
    vec.close()


def test_fresh_copies_own_their_state_and_refuse_unknown_attributes():
    """A copy steps on its own model and data: stepping it leaves its template and its
    siblings as made. A template not as made, or with an attribute the copy was not
    written for, is made, not copied (its state could otherwise end up shared)."""
    template = import_gym().make("FetchPickAndPlace-v4").unwrapped
    before = template.data.qpos.copy()
    a, b = fresh_copy(template), fresh_copy(template)
    assert a.model is not template.model and a.data is not b.data
    assert a.mujoco_renderer.data is a.data and a.action_space is not b.action_space
    a.reset(seed=1)
    for _ in range(5):
        a.step(np.ones(4, np.float32))
    assert np.array_equal(template.data.qpos, before) and np.array_equal(b.data.qpos, before)
    assert not np.array_equal(a.data.qpos, before)
    template.extra_state = np.zeros(3)
    assert fresh_copy(template) is None
    # a template that was stepped, or whose space was sampled (a seeded RNG every copy
    # would share), is not copied either
    stepped = import_gym().make("FetchReach-v4").unwrapped
    stepped.reset(seed=0)
    stepped.step(np.zeros(4, np.float32))
    sampled = import_gym().make("FetchReach-v4").unwrapped
    sampled.action_space.sample()
    assert fresh_copy(stepped) is None and fresh_copy(sampled) is None
