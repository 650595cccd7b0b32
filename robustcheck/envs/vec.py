"""Lockstep vectorised rollouts of any goal env on a thread pool.

Design notes (measured on the 2-core dev machine, see ``benchmarks/README.md``):

* ``mujoco.mj_step`` releases the GIL, so a thread pool stepping disjoint groups of envs
  runs physics in parallel without the ~1.5 ms per-step IPC of process-based vector envs.
* Each episode is reset with its own seed and owns its slot, so what an episode does
  depends only on its seed and its actions, never on how many episodes run beside it or
  on the thread count.
* An episode the env ends (``terminated`` or ``truncated``) stops there: its env is no
  longer stepped, its later observations repeat the last one and it earns no reward after.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from typing import Any, NamedTuple

import numpy as np

from robustcheck.envs.fetch import SUCCESS_THRESHOLD, success_reward
from robustcheck.envs.task import EnvLike, GoalTask, discounted_return, goal_task, make_env
from robustcheck.errors import UsageError


class Episodes(NamedTuple):
    """A batch of episodes stepped in lockstep (``N`` episodes, ``T`` steps at most).

    ``obs``/``achieved_goal`` hold ``T + 1`` entries (the reset observation first; after
    an episode ends they repeat its last one); ``goal`` is the episode's desired goal;
    ``seeds`` the reset seed of each episode; ``lengths`` the steps each one ran (``None``:
    all ``T``); ``success_flag`` the env's own success report at the last step (``None``:
    the Fetch test ``‖ag − g‖ < 0.05``); ``task`` the env's :class:`GoalTask` (``None``:
    the Fetch reward).
    """

    obs: np.ndarray  # (N, T + 1, obs_dim)
    achieved_goal: np.ndarray  # (N, T + 1, goal_dim)
    goal: np.ndarray  # (N, goal_dim)
    actions: np.ndarray  # (N, T, action_dim)
    seeds: np.ndarray  # (N,)
    lengths: np.ndarray | None = None  # (N,)
    success_flag: np.ndarray | None = None  # (N,)
    task: GoalTask | None = None
    terminated: np.ndarray | None = None  # (N,) bool: the env ended the episode

    def part(self, start: int, stop: int) -> Episodes:
        """Episodes ``start:stop`` (of a rollout that stepped several evaluations at once)."""

        def cut(x: np.ndarray | None) -> np.ndarray | None:
            return None if x is None else x[start:stop]

        return Episodes(
            self.obs[start:stop], self.achieved_goal[start:stop], self.goal[start:stop],
            self.actions[start:stop], self.seeds[start:stop], cut(self.lengths),
            cut(self.success_flag), self.task, cut(self.terminated),
        )  # fmt: skip

    @property
    def horizon(self) -> int:
        """``T``: the most steps an episode runs."""
        return int(self.actions.shape[1])

    @property
    def steps(self) -> np.ndarray:
        """Steps each episode ran (``(N,)``)."""
        if self.lengths is None:
            return np.full(len(self.obs), self.horizon, dtype=np.int64)
        return self.lengths

    @property
    def short(self) -> bool:
        """Whether some episode ended before ``T``."""
        return self.lengths is not None and bool((self.lengths < self.horizon).any())

    @property
    def rewards(self) -> np.ndarray:
        """The metric's 0/1 reward ``r_t`` for each step (``(N, T)``; 0 after an episode ends)."""
        ag, g = self.achieved_goal[:, 1:], self.goal[:, None]
        if self.task is None or self.task.uses_threshold:
            r = success_reward(ag, g)
        else:
            r = self.task.success(ag, g)
        if self.short:
            r = r * (np.arange(self.horizon) < self.steps[:, None])
        return r

    @property
    def returns(self) -> np.ndarray:
        """Discounted return ``Σ γ^t r_t`` of each episode (``(N,)``)."""
        return discounted_return(self.rewards)

    @property
    def final_achieved_goal(self) -> np.ndarray:
        """The achieved goal after each episode's last step (``(N, goal_dim)``)."""
        if not self.short:
            return self.achieved_goal[:, -1]
        return self.achieved_goal[np.arange(len(self.obs)), self.steps]

    @property
    def final_distance(self) -> np.ndarray:
        """``||achieved_goal_T − g||`` of each episode (at its last step)."""
        return np.linalg.norm(self.final_achieved_goal - self.goal, axis=-1)

    @property
    def final_success(self) -> np.ndarray:
        """1 where the goal is reached at the final step: the env's own ``is_success``
        (``success`` for the mazes; the metric's test for an env that reports neither)."""
        if self.success_flag is not None:
            return self.success_flag
        return (self.final_distance < SUCCESS_THRESHOLD).astype(np.float32)

    def states_and_goals(self) -> tuple[np.ndarray, np.ndarray]:
        """Every observation an episode went through (its ``steps + 1`` states, in order)
        and the goal beside each: ``((n, obs_dim), (n, goal_dim))``."""
        if not self.short:
            s = self.obs.reshape(-1, self.obs.shape[-1])
            return s, np.repeat(self.goal, self.obs.shape[1], axis=0)
        keep = np.arange(self.horizon + 1) <= self.steps[:, None]
        return self.obs[keep], np.repeat(self.goal, keep.sum(1), axis=0)

    def acted_states_and_goals(self) -> tuple[np.ndarray, np.ndarray]:
        """The observations the policy acted on (``steps`` per episode) and their goals."""
        keep = np.arange(self.horizon + 1) < self.steps[:, None]
        return self.obs[keep], np.repeat(self.goal, keep.sum(1), axis=0)


ActFn = Callable[[int, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``act(t, s, g, slots) -> actions``: a batch of actions for the episodes of a wave.

``s``: (n, obs_dim) observations, ``g``: (n, goal_dim) desired goals, ``slots``: the
index of each row in the whole run (0..N-1), so per-episode state (noise streams) can be
looked up independently of how episodes are grouped into waves. Rows of episodes that
have ended are passed too (their last observation); their actions are ignored.
"""


def default_workers() -> int:
    """Threads for stepping envs: the cores this process may use, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return max(1, min(8, n))


_SWITCH_INTERVAL = 1e-4

Obs = dict[str, np.ndarray]


class VecGoalEnv:
    """``n`` envs of one goal task stepped in lockstep by a thread pool.

    ``env``: a registered id (made with ``env_kwargs``), a :class:`GoalTask`, a factory or
    an env object (an object that cannot be re-made gives one env: ``n`` must be 1).

    Example:
        >>> vec = VecGoalEnv("FetchReach-v4", n=2, workers=1)
        >>> s, ag, g = vec.reset([0, 1])
        >>> s.shape
        (2, 10)
        >>> s, ag, g = vec.step(np.zeros((2, 4), dtype=np.float32))
    """

    def __init__(
        self,
        env: EnvLike,
        n: int,
        *,
        workers: int | None = None,
        fast: bool = True,
        env_kwargs: Mapping[str, Any] | None = None,
    ):
        self.task = goal_task(env, env_kwargs)
        self.env_id = self.task.env_id
        if self.task.single and n != 1:
            raise UsageError(f"{self.task.label} is one env object: it steps one episode at a time")
        if fast or not self.task.fast:
            self.envs = [self.task.make() for _ in range(n)]
        else:
            self.envs = [make_env(self.task.env_id, fast=False, env_kwargs=self.task.env_kwargs)
                         for _ in range(n)]  # fmt: skip
        self.workers = max(1, min(workers or default_workers(), n))
        # the calling thread steps envs too, so the pool has one thread fewer
        self._pool = ThreadPoolExecutor(self.workers - 1) if self.workers > 1 else None
        # the Fetch fast path's step_obs skips the reward and the flags step() computes
        # (robot envs never end an episode themselves: their flags are constant False)
        self._fast_step = [getattr(e, "step_obs", None) for e in self.envs]
        self.obs_dim = self.task.obs_dim
        self.goal_dim = self.task.goal_dim
        self.action_dim = self.task.action_dim
        self._active = n
        self._last: list[Obs] = []

    def _map(self, fn: Callable[[int], Any], idx: Sequence[int] | np.ndarray) -> list[Any]:
        if self._pool is None or len(idx) < 2:
            return [fn(int(i)) for i in idx]
        out: list[Any] = [None] * len(idx)
        # Each thread takes the next env from one shared iterator (its next() is atomic
        # under the GIL) rather than a fixed half: a lockstep step waits for its slowest
        # thread, and envs in contact cost more than free ones (+6 % on 2 threads,
        # benchmarks/README.md). Every env's step is its own, so the order changes nothing.
        todo = enumerate(idx)
        failed: list[bool] = []

        def work() -> None:
            for j, i in todo:
                if failed:  # another thread's env raised: stop taking envs
                    return
                try:
                    out[j] = fn(int(i))
                except BaseException:
                    failed.append(True)
                    raise

        # The Python part of a step (~0.2 ms) holds the GIL; with the default 5 ms switch
        # interval a thread leaving mj_step waits for it and two threads gain only ~1.1x.
        # At 0.1 ms they gain ~1.7x (measured, benchmarks/README.md).
        interval = sys.getswitchinterval()
        sys.setswitchinterval(_SWITCH_INTERVAL)
        try:
            helpers = [self._pool.submit(work) for _ in range(min(self.workers, len(idx)) - 1)]
            try:
                work()
            finally:  # no helper may still be stepping when this returns or raises
                wait(helpers)
            for h in helpers:
                h.result()  # (re-raises a helper's exception)
            return out
        finally:
            sys.setswitchinterval(interval)

    @staticmethod
    def _stack(obs: list[Obs]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        obs = self._map(lambda i: self.envs[i].reset(seed=int(seeds[i]))[0], range(self._active))
        self._last = list(obs)
        return self._stack(obs)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step every active env with its row of ``actions``; returns ``(s, ag, g)``."""
        actions = np.asarray(actions, dtype=np.float32)
        obs = self._map(lambda i: self._obs_after(i, actions[i]), range(self._active))
        self._last = list(obs)
        return self._stack(obs)

    def _obs_after(self, i: int, action: np.ndarray) -> Obs:
        """Env ``i``'s observation after one step with ``action``."""
        fast = self._fast_step[i]
        return fast(action) if fast is not None else self.envs[i].step(action)[0]

    def step_live(
        self, actions: np.ndarray, live: np.ndarray, flags: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step the active envs whose ``live`` entry is true (the others keep their last
        observation); returns ``(s, ag, g, done, success)``: ``done`` where the env
        ended the episode on this step, ``success`` its ``info`` success report (the
        metric's test when it reports none; zeros when ``flags`` is false)."""
        actions = np.asarray(actions, dtype=np.float32)
        key = self.task.success_key
        idx = np.flatnonzero(live[: self._active])
        done = np.zeros(self._active, dtype=bool)
        success = np.zeros(self._active, dtype=np.float32)

        def one(i: int) -> tuple[Obs, bool, float | None]:
            fast = self._fast_step[i]
            if fast is not None and not flags:
                return fast(actions[i]), False, None
            obs, _, terminated, truncated, info = self.envs[i].step(actions[i])
            flag = float(info[key]) if (flags and key is not None and key in info) else None
            return obs, bool(terminated or truncated), flag

        for i, (obs, ended, flag) in zip(idx, self._map(one, idx)):
            self._last[i] = obs
            done[i] = ended
            if flags:
                success[i] = (
                    flag
                    if flag is not None
                    else float(self.task.success(obs["achieved_goal"], obs["desired_goal"]))
                )
        s, ag, g = self._stack(self._last[: self._active])
        return s, ag, g, done, success

    def close(self) -> None:
        """Stop the thread pool and close the envs (never an env object the user owns)."""
        if self._pool is not None:
            self._pool.shutdown()
        if not self.task.single:
            for env in self.envs:
                env.close()


VecFetch = VecGoalEnv
"""The name of :class:`VecGoalEnv` when it ran the Fetch tasks only."""

_POOLS: dict[tuple[Any, ...], VecGoalEnv] = {}
_MAX_POOLS = 16


def vec_env(
    env: EnvLike,
    n: int,
    workers: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> VecGoalEnv:
    """A cached :class:`VecGoalEnv` with at least ``n`` envs (an env costs ~5 ms to build
    on the Fetch ids, a copy of a made one, and ~25 ms to make elsewhere)."""
    task = goal_task(env, env_kwargs)
    n = 1 if task.single else n
    workers = 1 if task.single else (workers or default_workers())
    key = (task.key, workers)
    vec = _POOLS.get(key)
    if vec is None or len(vec.envs) < n:
        if vec is not None:
            vec.close()
        while len(_POOLS) >= _MAX_POOLS:
            _POOLS.pop(next(iter(_POOLS))).close()
        vec = _POOLS[key] = VecGoalEnv(task, n, workers=workers)
    return vec


def rollout(
    env: EnvLike,
    seeds: Sequence[int] | np.ndarray,
    act: ActFn,
    *,
    wave: int = 64,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> Episodes:
    """Run one episode per seed, ``wave`` episodes in lockstep at a time, for the task's
    horizon (an episode the env ends stops there).

    ``act`` is called once per step with the whole wave (one batched policy/attack call);
    ``progress(k)`` is told after each wave how many episodes finished.
    """
    task = goal_task(env, env_kwargs)
    seed_arr = np.asarray(list(seeds), dtype=np.int64)
    n = len(seed_arr)
    wave = 1 if task.single else wave
    vec = vec_env(task, min(wave, max(n, 1)), workers)
    T = task.horizon
    obs = np.zeros((n, T + 1, vec.obs_dim))
    ag = np.zeros((n, T + 1, vec.goal_dim))
    goal = np.zeros((n, vec.goal_dim))
    actions = np.zeros((n, T, vec.action_dim), dtype=np.float32)
    lengths = np.full(n, T, dtype=np.int64)
    terminated = np.zeros(n, dtype=bool)
    generic = not task.fast
    flags = np.zeros(n, dtype=np.float32)
    for start in range(0, n, wave):
        slots = np.arange(start, min(start + wave, n))
        s, a_g, g = vec.reset(seed_arr[slots])
        obs[slots, 0], ag[slots, 0], goal[slots] = s, a_g, g
        live = np.ones(len(slots), dtype=bool)
        for t in range(T):
            a = np.asarray(act(t, s, g, slots), dtype=np.float32)
            if live.all():
                actions[slots, t] = a
            else:
                actions[slots[live], t] = a[live]
            s, a_g, g_now, done, flag = vec.step_live(a, live, flags=generic)
            obs[slots, t + 1], ag[slots, t + 1] = s, a_g
            if generic:
                flags[slots[live]] = flag[live]
                if not np.array_equal(g_now[live], g[live]):
                    raise UsageError(
                        f"{task.label} moved its desired goal during an episode (at step "
                        f"{t + 1}): robustcheck evaluates fixed-goal episodes; make the env "
                        "with reset_target false (--env-kwargs '{\"reset_target\": false}')"
                    )
            ended = live & done
            if ended.any():
                lengths[slots[ended]] = t + 1
                terminated[slots[ended]] = True
                live &= ~done
                if not live.any():
                    obs[slots, t + 2 :] = s[:, None]
                    ag[slots, t + 2 :] = a_g[:, None]
                    break
        if progress is not None:
            progress(len(slots))
    if not generic:
        return Episodes(obs, ag, goal, actions, seed_arr, task=task)
    return Episodes(obs, ag, goal, actions, seed_arr, lengths, flags, task, terminated)
