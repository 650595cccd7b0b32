"""Fetch environments: the factory, (s, g) flattening, the success reward, and a
vectorised lockstep rollout that steps many episodes on both cores.

Design notes (measured on the 2-core dev machine, see ``benchmarks/README.md``):

* ``mujoco.mj_step`` releases the GIL, so a thread pool stepping disjoint groups of envs
  runs physics in parallel without the ~1.5 ms per-step IPC of process-based vector envs.
* gymnasium-robotics' ``generate_mujoco_observations`` looks every site and joint up by
  name on every step; :func:`install_fast_observations` replaces it, per instance, with
  the same arithmetic on cached ids. Observations stay bit-identical (tested).
* Each episode is reset with its own seed and owns its slot, so what an episode does
  depends only on its seed and its actions, never on how many episodes run beside it or
  on the thread count.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np

from robustcheck.errors import UsageError

FETCH_ENV_IDS = (
    "FetchReach-v4",
    "FetchPush-v4",
    "FetchSlide-v4",
    "FetchPickAndPlace-v4",
)
"""The gymnasium-robotics Fetch tasks robustcheck supports."""

EPISODE_STEPS = 50
"""``max_episode_steps`` of every Fetch v4 task."""

GAMMA = 0.98
"""Discount of the paper's metric (and of training)."""

SUCCESS_THRESHOLD = 0.05
"""Distance under which a goal counts as reached (the Fetch envs' ``distance_threshold``)."""


def check_env_id(env_id: str) -> str:
    """Return ``env_id`` if robustcheck supports it, else raise a :class:`UsageError`."""
    if env_id not in FETCH_ENV_IDS:
        short = {e.split("-")[0].lower().removeprefix("fetch"): e for e in FETCH_ENV_IDS}
        guess = short.get(env_id.split("-")[0].lower().removeprefix("fetch"))
        hint = f" Did you mean {guess!r}?" if guess else ""
        raise UsageError(
            f"unknown env id {env_id!r}: robustcheck supports {', '.join(FETCH_ENV_IDS)}.{hint}"
        )
    return env_id


def import_gym() -> Any:
    """gymnasium with the robotics envs registered.

    gymnasium-robotics prints a notice about its Adroit envs to stderr on import; it does
    not concern the Fetch tasks, so the import runs with stderr captured.
    """
    import gymnasium as gym

    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics
    gym.register_envs(gymnasium_robotics)
    return gym


def make_env(env_id: str, *, fast: bool = True) -> Any:
    """Build the bare (unwrapped) MuJoCo Fetch env for ``env_id``.

    The gymnasium wrappers (TimeLimit, order enforcing, the passive checker) are left
    out: robustcheck runs exactly :data:`EPISODE_STEPS` steps itself. With ``fast`` the
    observation builder is replaced by :func:`install_fast_observations`.

    Example:
        >>> env = make_env("FetchReach-v4")
        >>> obs, _ = env.reset(seed=0)
        >>> s, g = split_obs(obs)
        >>> s.shape, g.shape
        ((10,), (3,))
    """
    check_env_id(env_id)
    gym = import_gym()
    env = gym.make(env_id).unwrapped
    if fast:
        install_fast_observations(env)
    return env


def split_obs(obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The agent's two inputs of a Fetch dict observation: ``(observation, desired_goal)``."""
    return obs["observation"], obs["desired_goal"]


def success_reward(achieved_goal: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The metric's 0/1 reward: ``1[||achieved − goal|| ≤ 0.05]`` (= env reward + 1)."""
    d = np.linalg.norm(achieved_goal - goal, axis=-1)
    return (d <= SUCCESS_THRESHOLD).astype(np.float32)


def discounted_return(rewards: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """``Σ_t γ^t r_t`` over the last axis."""
    return (rewards * gamma ** np.arange(rewards.shape[-1])).sum(-1)


def install_fast_observations(env: Any) -> None:
    """Replace ``env.generate_mujoco_observations`` by a lookup-free twin.

    The stock method resolves site and joint names through ``mj_name2id`` and builds
    per-joint arrays on each call (~0.3–0.4 ms a step). This one caches the ids once and
    performs the same floating-point operations in the same order, so the observation is
    bit-identical (``tests/test_envs.py`` checks it over whole episodes).
    """
    import mujoco
    from gymnasium_robotics.utils import rotations

    model, data = env.model, env.data
    site = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)  # noqa: E731
    grip = site("robot0:grip")
    robot_joints = [n for n in env._model_names.joint_names if n.startswith("robot")]
    # Only the two finger joints (the last robot joints) reach the observation.
    finger_ids = [env._model_names.joint_name2id[n] for n in robot_joints[-2:]]
    qpos_adr = np.array([model.jnt_qposadr[j] for j in finger_ids])
    qvel_adr = np.array([model.jnt_dofadr[j] for j in finger_ids])
    obj = site("object0") if env.has_object else -1
    empty = np.zeros(0)

    def generate_mujoco_observations() -> tuple[np.ndarray, ...]:
        dt = env.n_substeps * model.opt.timestep
        grip_pos = data.site_xpos[grip]
        jacp = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, None, grip)
        grip_velp = (jacp @ data.qvel) * dt
        gripper_state = data.qpos[qpos_adr]
        gripper_vel = data.qvel[qvel_adr] * dt
        if obj >= 0:
            object_pos = data.site_xpos[obj]
            object_rot = rotations.mat2euler(data.site_xmat[obj].reshape(3, 3))
            ojacp, ojacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, ojacp, ojacr, obj)
            object_velp = (ojacp @ data.qvel) * dt
            object_velr = (ojacr @ data.qvel) * dt
            object_rel_pos = object_pos - grip_pos
            object_velp -= grip_velp
        else:
            object_pos = object_rot = object_velp = object_velr = object_rel_pos = empty
        return (
            grip_pos,
            object_pos,
            object_rel_pos,
            gripper_state,
            object_rot,
            object_velp,
            object_velr,
            grip_velp,
            gripper_vel,
        )

    env.generate_mujoco_observations = generate_mujoco_observations


class Episodes(NamedTuple):
    """A batch of complete episodes stepped in lockstep (``N`` episodes, ``T`` steps).

    ``obs``/``achieved_goal`` hold ``T + 1`` entries (the reset observation first);
    ``goal`` is the episode's desired goal; ``seeds`` the reset seed of each episode.
    """

    obs: np.ndarray  # (N, T + 1, obs_dim)
    achieved_goal: np.ndarray  # (N, T + 1, goal_dim)
    goal: np.ndarray  # (N, goal_dim)
    actions: np.ndarray  # (N, T, action_dim)
    seeds: np.ndarray  # (N,)

    @property
    def rewards(self) -> np.ndarray:
        """The metric's 0/1 reward ``r_t`` for each step (``(N, T)``)."""
        return success_reward(self.achieved_goal[:, 1:], self.goal[:, None])

    @property
    def returns(self) -> np.ndarray:
        """Discounted return ``Σ γ^t r_t`` of each episode (``(N,)``)."""
        return discounted_return(self.rewards)

    @property
    def final_distance(self) -> np.ndarray:
        """``||achieved_goal_T − g||`` of each episode."""
        return np.linalg.norm(self.achieved_goal[:, -1] - self.goal, axis=-1)

    @property
    def final_success(self) -> np.ndarray:
        """1 where the goal is reached at the final step (the Fetch envs' ``is_success``)."""
        return (self.final_distance < SUCCESS_THRESHOLD).astype(np.float32)


ActFn = Callable[[int, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``act(t, s, g, slots) -> actions``: a batch of actions for the live episodes.

``s``: (n, obs_dim) observations, ``g``: (n, goal_dim) desired goals, ``slots``: the
index of each row in the whole run (0..N-1), so per-episode state (noise streams) can be
looked up independently of how episodes are grouped into waves.
"""


def default_workers() -> int:
    """Threads for stepping envs: the cores this process may use, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return max(1, min(8, n))


_SWITCH_INTERVAL = 1e-4


class VecFetch:
    """``n`` bare Fetch envs of one task stepped in lockstep by a thread pool.

    Example:
        >>> vec = VecFetch("FetchReach-v4", n=2, workers=1)
        >>> s, ag, g = vec.reset([0, 1])
        >>> s.shape
        (2, 10)
        >>> s, ag, g = vec.step(np.zeros((2, 4), dtype=np.float32))
    """

    def __init__(self, env_id: str, n: int, *, workers: int | None = None, fast: bool = True):
        self.env_id = check_env_id(env_id)
        self.envs = [make_env(env_id, fast=fast) for _ in range(n)]
        self.workers = max(1, min(workers or default_workers(), n))
        self._pool = ThreadPoolExecutor(self.workers) if self.workers > 1 else None
        space = self.envs[0].observation_space
        self.obs_dim = int(space["observation"].shape[0])
        self.goal_dim = int(space["desired_goal"].shape[0])
        self.action_dim = int(self.envs[0].action_space.shape[0])
        self._active = n

    def _map(self, fn: Callable[[int], dict[str, np.ndarray]]) -> list[dict[str, np.ndarray]]:
        idx = range(self._active)
        if self._pool is None:
            return [fn(i) for i in idx]
        chunks = np.array_split(np.arange(self._active), self.workers)
        # The Python part of a step (~0.2 ms) holds the GIL; with the default 5 ms switch
        # interval a thread leaving mj_step waits for it and two threads gain only ~1.1x.
        # At 0.1 ms they gain ~1.7x (measured, benchmarks/README.md).
        interval = sys.getswitchinterval()
        sys.setswitchinterval(_SWITCH_INTERVAL)
        try:
            parts = self._pool.map(lambda c: [fn(int(i)) for i in c], chunks)
            return [o for part in parts for o in part]
        finally:
            sys.setswitchinterval(interval)

    @staticmethod
    def _stack(obs: list[dict[str, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.stack([o["observation"] for o in obs]),
            np.stack([o["achieved_goal"] for o in obs]),
            np.stack([o["desired_goal"] for o in obs]),
        )

    def reset(self, seeds: Sequence[int] | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reset the first ``len(seeds)`` envs, env ``i`` with ``seeds[i]``."""
        if len(seeds) > len(self.envs):
            raise ValueError(f"{len(seeds)} seeds for {len(self.envs)} envs")
        self._active = len(seeds)
        return self._stack(self._map(lambda i: self.envs[i].reset(seed=int(seeds[i]))[0]))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step every active env with its row of ``actions``; returns ``(s, ag, g)``."""
        actions = np.asarray(actions, dtype=np.float32)
        return self._stack(self._map(lambda i: self.envs[i].step(actions[i])[0]))

    def close(self) -> None:
        """Stop the thread pool and close the envs."""
        if self._pool is not None:
            self._pool.shutdown()
        for env in self.envs:
            env.close()


_POOLS: dict[tuple[str, int], VecFetch] = {}


def vec_env(env_id: str, n: int, workers: int | None = None) -> VecFetch:
    """A cached :class:`VecFetch` with at least ``n`` envs (building envs costs ~10 ms each)."""
    workers = workers or default_workers()
    key = (check_env_id(env_id), workers)
    vec = _POOLS.get(key)
    if vec is None or len(vec.envs) < n:
        if vec is not None:
            vec.close()
        vec = _POOLS[key] = VecFetch(env_id, n, workers=workers)
    return vec


def rollout(
    env_id: str,
    seeds: Sequence[int] | np.ndarray,
    act: ActFn,
    *,
    wave: int = 64,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> Episodes:
    """Run one full episode per seed, ``wave`` episodes in lockstep at a time.

    ``act`` is called once per step with the whole wave (one batched policy/attack call);
    ``progress(k)`` is told after each wave how many episodes finished.
    """
    seed_arr = np.asarray(list(seeds), dtype=np.int64)
    n = len(seed_arr)
    vec = vec_env(env_id, min(wave, max(n, 1)), workers)
    T = EPISODE_STEPS
    obs = np.zeros((n, T + 1, vec.obs_dim))
    ag = np.zeros((n, T + 1, vec.goal_dim))
    goal = np.zeros((n, vec.goal_dim))
    actions = np.zeros((n, T, vec.action_dim), dtype=np.float32)
    for start in range(0, n, wave):
        slots = np.arange(start, min(start + wave, n))
        s, a_g, g = vec.reset(seed_arr[slots])
        obs[slots, 0], ag[slots, 0], goal[slots] = s, a_g, g
        for t in range(T):
            a = np.asarray(act(t, s, g, slots), dtype=np.float32)
            actions[slots, t] = a
            s, a_g, g = vec.step(a)
            obs[slots, t + 1], ag[slots, t + 1] = s, a_g
        if progress is not None:
            progress(len(slots))
    return Episodes(obs, ag, goal, actions, seed_arr)
