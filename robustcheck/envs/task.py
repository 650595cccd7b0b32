"""Any Gymnasium goal env as a :class:`GoalTask`: how to make it, its horizon and the
success test behind the paper's metric.

A *goal env* has a dict observation with ``observation``, ``achieved_goal`` and
``desired_goal``, a 1-D ``Box`` action space and a ``compute_reward(achieved_goal,
desired_goal, info)`` method (gymnasium-robotics' ``GoalEnv``: Fetch, the Shadow hand,
PointMaze, AntMaze, …). :func:`goal_task` turns what a user names (a registered id with
``make`` kwargs, an env factory, an env object) into a :class:`GoalTask` that says:

* the **horizon** ``T``: the spec's ``max_episode_steps`` (``make`` takes a
  ``max_episode_steps`` kwarg to change it);
* the metric's **reward** ``r_t = 1[success(ag_{t+1}, g)]``, where success means that the
  env's *sparse* ``compute_reward`` takes the value it has when the goal is met exactly,
  ``compute_reward(g, g)`` (Fetch and the hand: 0 out of {−1, 0}; the mazes: 1 out of
  {0, 1}). For a dense-reward variant (``reward_type`` other than ``"sparse"``) the
  sparse reward of the same env (``reward_type = "sparse"`` on a shallow copy) is used,
  and :attr:`GoalTask.reward_note` says so. An env that ends an episode
  (``terminated`` or ``truncated``) earns nothing after it;
* the **final success**: the env's own ``info["is_success"]`` (or ``info["success"]``,
  the mazes' key) at the episode's last step, or the metric's success test there when
  the env reports neither.

The discounted return ``Σ_t γ^t r_t`` (γ = 0.98) is at most :func:`max_return` ``(T)``.
"""

from __future__ import annotations

import contextlib
import copy
import importlib
import inspect
import io
import json
import math
import os
import sys
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robustcheck.envs.fetch import (
    EPISODE_STEPS,
    FAST_OBS_IDS,
    FETCH_ENV_IDS,
    SUCCESS_THRESHOLD,
    fresh_copy,
    install_fast_actions,
    install_fast_observations,
    install_fast_step,
    success_reward,
)
from robustcheck.errors import UsageError, did_you_mean

GAMMA = 0.98
"""Discount of the paper's metric (and of training)."""

KEYS = ("observation", "achieved_goal", "desired_goal")
"""The keys of a goal env's dict observation."""

SUCCESS_KEYS = ("is_success", "success")
"""The ``info`` keys a goal env reports success under (gymnasium-robotics: Fetch and the
hand say ``is_success``, the mazes ``success``)."""

_STANDARD_WRAPPERS = ("TimeLimit", "OrderEnforcing", "PassiveEnvChecker")
"""The wrappers ``gym.make`` adds by itself: an env object wrapped in nothing else is
re-made from its spec."""


def import_gym() -> Any:
    """gymnasium with the robotics envs registered.

    gymnasium-robotics prints a notice about its Adroit envs to stderr on import; it does
    not concern the goal envs, so the import runs with stderr captured.
    """
    import gymnasium as gym

    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics
    gym.register_envs(gymnasium_robotics)
    _route_mujoco_warnings()
    return gym


def _mujoco_warning(message: str) -> None:
    warnings.warn(f"MuJoCo: {message.strip()}", RuntimeWarning, stacklevel=2)


def _route_mujoco_warnings() -> None:
    """MuJoCo's own warning handler appends to ``MUJOCO_LOG.TXT`` in the working directory
    (an unstable simulation under a large attack, say): a file nobody asked for where the
    user happens to be. Route them to Python's ``warnings`` instead, unless the process
    has installed a handler of its own (which is left alone)."""
    import mujoco

    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)


def discounted_return(rewards: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """``Σ_t γ^t r_t`` over the last axis."""
    return (rewards * gamma ** np.arange(rewards.shape[-1])).sum(-1)


def max_return(horizon: int = EPISODE_STEPS, gamma: float = GAMMA) -> float:
    """The largest attainable discounted return over ``horizon`` steps (reward 1 at every
    step): ≈ 31.8 for the 50 steps of Fetch, ≈ 49.9 for PointMaze's 300.

    Example:
        >>> round(max_return(50), 2), round(max_return(300), 2)
        (31.79, 49.88)
    """
    return float((gamma ** np.arange(horizon)).sum())


def attainable_return(
    horizon: int = EPISODE_STEPS, env_kwargs: Mapping[str, Any] | None = None
) -> float:
    """The largest discounted return an env made with ``env_kwargs`` allows:
    :func:`max_return` over its horizon, or 1 for a maze made to end at its goal
    (``continuing_task=False``: the episode stops at the step that reaches it, whose
    reward is the only one, ``γ^t ≤ 1``).

    Example:
        >>> round(attainable_return(300), 2), attainable_return(300, {"continuing_task": False})
        (49.88, 1.0)
    """
    if (env_kwargs or {}).get("continuing_task") is False:
        return 1.0
    return max_return(horizon)


def bare_id(env_id: str) -> str:
    """``env_id`` without a ``module:`` part (``"my_envs:MyGoal-v0"`` → ``"MyGoal-v0"``),
    nothing imported: how two names of one registered env compare.

    Example:
        >>> bare_id("my_envs:MyGoal-v0"), bare_id("FetchReach-v4")
        ('MyGoal-v0', 'FetchReach-v4')
    """
    return env_id.rpartition(":")[2]


def registered_id(env_id: str) -> str:
    """The registry id of ``env_id``: itself, or for Gymnasium's ``"module:EnvId"`` (the
    module that registers a goal env of your own, as ``gym.make`` takes it) ``EnvId``, the
    module imported first. The ``module:`` form is kept everywhere else (reports, fixes),
    so a later process imports the module too.

    Example:
        >>> registered_id("FetchReach-v4"), registered_id("gymnasium_robotics:FetchReach-v4")
        ('FetchReach-v4', 'FetchReach-v4')
    """
    module, sep, name = env_id.rpartition(":")
    if not sep:
        return env_id
    try:
        _import_from_here(module)
    except Exception as e:  # (ImportError, or the module's own error while registering)
        first = (str(e).splitlines() or [""])[0]
        raise UsageError(
            f"env id {env_id!r}: cannot import {module!r} ({type(e).__name__}: {first}): "
            "make the module that registers the env importable (run from its directory, "
            "or set PYTHONPATH)"
        ) from None
    return name


def _import_from_here(module: str) -> None:
    """Import ``module`` as ``python -m`` would find it: from the working directory too,
    which the ``robustcheck`` console script does not put on ``sys.path`` (only for this
    import: the path is restored after)."""
    here = os.getcwd()
    if here in sys.path or "" in sys.path:
        importlib.import_module(module)
        return
    sys.path.insert(0, here)
    try:
        importlib.import_module(module)
    finally:
        with contextlib.suppress(ValueError):
            sys.path.remove(here)


def beyond_registered(env_id: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The make ``kwargs`` of ``env_id`` that differ from its registered ones (all of them
    for an id that is not registered): what a GoalTask, a checkpoint and a report record.

    Example:
        >>> beyond_registered("FetchReach-v4", {"reward_type": "sparse", "n_substeps": 10})
        {'n_substeps': 10}
    """
    gym = import_gym()
    env_id = registered_id(env_id)
    registered = gym.spec(env_id).kwargs if env_id in gym.registry else {}
    return {k: v for k, v in kwargs.items() if registered.get(k, object()) != v}


def split_obs(obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The agent's two inputs of a goal dict observation: ``(observation, desired_goal)``."""
    return obs["observation"], obs["desired_goal"]


def kwargs_text(kwargs: Mapping[str, Any] | None) -> str:
    """``make`` kwargs as canonical JSON (sorted keys): ``""`` for none.

    Example:
        >>> kwargs_text({"continuing_task": False})
        '{"continuing_task": false}'
    """
    if not kwargs:
        return ""
    return json.dumps(dict(kwargs), sort_keys=True, separators=(", ", ": "))


def check_env_kwargs(kwargs: Any, what: str = "env_kwargs") -> dict[str, Any]:
    """``kwargs`` as a dict with string keys whose values JSON can write (a checkpoint or a
    report records them), or a :class:`UsageError`."""
    if kwargs is None:
        return {}
    if not isinstance(kwargs, Mapping) or not all(isinstance(k, str) for k in kwargs):
        raise UsageError(
            f"{what} must be a mapping of keyword names to values, e.g. "
            f'{{"continuing_task": false}}, got {kwargs!r}'
        )
    try:
        json.dumps(dict(kwargs), allow_nan=False)
    except (TypeError, ValueError):
        raise UsageError(
            f"{what} must hold plain JSON values (numbers, strings, booleans, lists): "
            f"got {kwargs!r}; pass an env factory for anything else"
        ) from None
    return dict(kwargs)


@dataclass(frozen=True, eq=False)
class GoalTask:
    """One goal env as robustcheck runs it: how to make copies, the horizon, the dims and
    the metric's success test (module docstring). Build it with :func:`goal_task`.

    Example:
        >>> task = goal_task("PointMaze_UMaze-v3")
        >>> task.horizon, task.obs_dim, task.goal_dim, task.action_dim
        (300, 4, 2, 2)
        >>> task.success(np.zeros((1, 2)), np.zeros((1, 2))).tolist()
        [1.0]
    """

    env_id: str
    """The registered id (or, for a factory or an object without a spec, a label)."""
    env_kwargs: Mapping[str, Any]
    """The ``make`` kwargs beyond the registered ones (empty for the defaults)."""
    horizon: int
    """Steps per episode: the spec's ``max_episode_steps``."""
    obs_dim: int
    """Size of ``observation``."""
    goal_dim: int
    """Size of ``desired_goal`` (and ``achieved_goal``)."""
    action_dim: int
    """Size of the action."""
    action_low: np.ndarray
    """Lower bounds of the action space."""
    action_high: np.ndarray
    """Upper bounds of the action space."""
    reward_type: str | None
    """The env's ``reward_type`` (``sparse``/``dense``), if it has one."""
    reached_reward: float
    """The sparse ``compute_reward(g, g)``: the reward of a reached goal."""
    success_key: str | None
    """The ``info`` key the env reports success under (``None``: it reports none)."""
    achieved_goal_start: int | None
    """Where ``achieved_goal`` sits inside ``observation`` (``None``: it is not a slice of it)."""
    fast: bool
    """Whether the Fetch fast paths apply (a registered Fetch v4 id)."""
    factory: Callable[[], Any] = field(repr=False)
    """Makes one env to step (bare for registered ids, as given for factories)."""
    reward_env: Any = field(repr=False)
    """The object whose ``compute_reward`` gives the sparse reward."""
    single: bool = False
    """Only one env exists (an object that cannot be re-made): episodes run one at a time."""

    @property
    def key(self) -> tuple[Any, ...]:
        """What caches of this task's envs are keyed by."""
        if self.env_id.startswith("<"):
            return ("object", id(self))
        return ("id", self.env_id, kwargs_text(self.env_kwargs), self.horizon)

    @property
    def label(self) -> str:
        """The id, with its kwargs when there are any (what reports print)."""
        text = kwargs_text(self.env_kwargs)
        return f"{self.env_id} {text}" if text else self.env_id

    @property
    def uses_threshold(self) -> bool:
        """Whether the metric's reward is computed by the Fetch fast path
        (:func:`~robustcheck.envs.fetch.success_reward`, proven equal)."""
        return self.fast and getattr(self.reward_env, "distance_threshold", None) == (
            SUCCESS_THRESHOLD
        )

    @property
    def dense(self) -> bool:
        """Whether the env's own reward is not the sparse one the metric uses."""
        return self.reward_type is not None and self.reward_type != "sparse"

    @property
    def reward_note(self) -> str:
        """Which reward the metric used, in a sentence (reports repeat it)."""
        if self.uses_threshold:
            base = "r_t = 1[‖ag_{t+1} − g‖ ≤ 0.05] (the sparse compute_reward + 1)"
        else:
            reached = self.reached_reward + 0.0  # -0.0 prints as 0
            base = (
                f"r_t = 1[sparse compute_reward(ag_{{t+1}}, g) = {reached:g}, its value at a "
                "reached goal]"
            )
        if self.dense:
            base += f"; the env's own reward is {self.reward_type}, not used by the metric"
        return base

    @property
    def max_return(self) -> float:
        """The largest attainable discounted return (:func:`attainable_return`)."""
        return attainable_return(self.horizon, self.env_kwargs)

    def make(self) -> Any:
        """A new env of this task, ready to reset and step."""
        return self.factory()

    def success(self, achieved_goal: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The metric's 0/1 reward for achieved goals ``(..., goal_dim)`` and goals that
        broadcast to them (float32)."""
        ag = np.asarray(achieved_goal, dtype=np.float64)
        if self.uses_threshold:
            return success_reward(ag, np.asarray(goal))
        g = np.broadcast_to(np.asarray(goal, dtype=np.float64), ag.shape)
        if ag.size == 0:
            return np.zeros(ag.shape[:-1], np.float32)
        flat = self.reward_env.compute_reward(
            ag.reshape(-1, self.goal_dim), g.reshape(-1, self.goal_dim), {}
        )
        hit = np.asarray(flat, dtype=np.float64).reshape(ag.shape[:-1]) == self.reached_reward
        return hit.astype(np.float32)

    def env_reward(self, achieved_goal: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The env's own reward ``compute_reward(ag, g)`` (dense for dense variants), float32."""
        ag = np.asarray(achieved_goal, dtype=np.float64)
        g = np.broadcast_to(np.asarray(goal, dtype=np.float64), ag.shape)
        raw = _unwrapped_reward_owner(self)
        flat = raw.compute_reward(ag.reshape(-1, self.goal_dim), g.reshape(-1, self.goal_dim), {})
        return np.asarray(flat, dtype=np.float32).reshape(ag.shape[:-1])


def _unwrapped_reward_owner(task: GoalTask) -> Any:
    """The env whose ``compute_reward`` is the env's own (not the sparse twin)."""
    return getattr(task.reward_env, "_robustcheck_original", task.reward_env)


EnvLike = Any
"""What names an env: a registered id (``str``), a :class:`GoalTask`, a factory
(a callable returning a new env) or a Gymnasium env object."""

_TASKS: dict[tuple[str, str], GoalTask] = {}
_OBJECTS: dict[int, tuple[Any, int | None, GoalTask]] = {}
"""Tasks of env objects and factories by ``id()``, holding the object (so the id stays
its own); the oldest go past :data:`_MAX_OBJECTS`."""
_MAX_OBJECTS = 32


def goal_task(
    env: EnvLike, env_kwargs: Mapping[str, Any] | None = None, *, horizon: int | None = None
) -> GoalTask:
    """The :class:`GoalTask` of ``env``: a registered id made with ``env_kwargs``, a
    factory (called once per env copy), or an env object (re-made from its spec when it
    has one and only the wrappers ``gym.make`` adds; otherwise its episodes run on that
    one object). ``horizon`` overrides the spec's ``max_episode_steps`` (needed for an env
    without one). Tasks of registered ids are cached.

    Raises :class:`UsageError` naming the problem: an unknown or unmakeable id, kwargs the
    env does not take, an env that is not a goal env, no horizon.
    """
    if isinstance(env, GoalTask):
        if env_kwargs:
            raise UsageError(
                f"env_kwargs apply to an env id; {env.label} is a GoalTask already made"
            )
        return env
    kwargs = check_env_kwargs(env_kwargs)
    if horizon is not None and (
        not isinstance(horizon, int) or isinstance(horizon, bool) or horizon < 1
    ):
        raise UsageError(f"horizon must be an integer ≥ 1, got {horizon!r}")
    if isinstance(env, str):
        key = (env, kwargs_text(kwargs) + (f"|T={horizon}" if horizon else ""))
        task = _TASKS.get(key)
        if task is None:
            task = _TASKS[key] = _task_of_id(env, kwargs, horizon)
        return task
    if kwargs:
        raise UsageError("env_kwargs apply to an env id, not to an env object or a factory")
    known = _OBJECTS.get(id(env))
    if known is not None and known[0] is env and known[1] == horizon:
        return known[2]
    gym = import_gym()
    if isinstance(env, gym.Env):
        task = _task_of_object(env, horizon)
    elif callable(env):
        task = _task_of_factory(env, horizon)
    else:
        raise UsageError(
            f"cannot use {env!r} as an env: pass a registered id (e.g. PointMaze_UMaze-v3), "
            "a factory returning a Gymnasium env, or an env object"
        )
    while len(_OBJECTS) >= _MAX_OBJECTS:
        _OBJECTS.pop(next(iter(_OBJECTS)))
    _OBJECTS[id(env)] = (env, horizon, task)
    return task


def _hint(env_id: str, ids: list[str]) -> str:
    base = env_id.rsplit("-v", 1)[0]
    same = sorted(
        (i for i in ids if i.rsplit("-v", 1)[0] == base and i != env_id),
        key=lambda i: int(i.rsplit("-v", 1)[1]) if i.rsplit("-v", 1)[1].isdigit() else -1,
    )
    if same:
        return f" Did you mean {same[-1]!r}?"
    if env_id in FETCH_ENV_IDS:
        return ""
    close = did_you_mean(env_id, ids)
    if close:
        return close
    short = {e.split("-")[0].lower().removeprefix("fetch"): e for e in FETCH_ENV_IDS}
    guess = short.get(env_id.split("-")[0].lower().removeprefix("fetch"))
    return f" Did you mean {guess!r}?" if guess else ""


_EXAMPLES = "FetchReach-v4, PointMaze_UMaze-v3, AntMaze_UMaze-v5, HandReach-v3"


def _make_registered(gym: Any, env_id: str, kwargs: dict[str, Any]) -> Any:
    name = registered_id(env_id)
    if name not in gym.registry and name != env_id:  # (its module imported, registering none)
        raise UsageError(
            f"env id {env_id!r}: {env_id.rpartition(':')[0]} imports, but registers no env "
            f"{name!r}: register it there (gym.register({name!r}, entry_point=...))"
            f"{_hint(name, list(gym.registry))}"
        )
    if name not in gym.registry:
        raise UsageError(
            f"unknown env id {name!r}: no Gymnasium env is registered under it; robustcheck "
            f"runs any goal env, e.g. {_EXAMPLES} (one of your own: MODULE:ID, the module "
            f"that registers it, as gym.make takes it).{_hint(name, list(gym.registry))}"
        )
    _check_flags(gym, name, kwargs)
    try:
        return gym.make(env_id, **kwargs)
    except TypeError as e:
        first = str(e).split(" was raised", 1)[0]
        where = "--env-kwargs on the command line, env_kwargs= in Python"
        if "unexpected keyword argument" in first:  # a name it does not take
            raise UsageError(
                f"{env_id} does not take the kwargs {kwargs_text(kwargs)} ({first}): fix their "
                f"names ({where})"
            ) from None
        raise UsageError(  # a value of the wrong type ("50" for a number), a missing one
            f"cannot make {env_id} with the kwargs {kwargs_text(kwargs)} ({first}): check "
            f"them ({where})"
        ) from None
    except gym.error.DependencyNotInstalled as e:
        first = str(e).split(".", 1)[0]
        raise UsageError(
            f"unknown env id {env_id!r}: it is registered, but cannot be made here ({first}); "
            f"robustcheck runs the MuJoCo goal envs, e.g. {_EXAMPLES}."
            f"{_hint(env_id, list(gym.registry))}"
        ) from None
    except Exception as e:  # an env's own constructor error (bad kwarg values, missing assets)
        first = (str(e).splitlines() or [type(e).__name__])[0]
        raise UsageError(
            f"cannot make {env_id} with kwargs {kwargs_text(kwargs) or '{}'}: "
            f"{type(e).__name__}: {first}"
        ) from None


def _check_flags(gym: Any, env_id: str, kwargs: Mapping[str, Any]) -> None:
    """Refuse a non-boolean value for a kwarg whose default is a boolean: an env tests it
    for truth, so ``{"continuing_task": "false"}`` would silently make the continuing
    maze the user meant to switch off (and every threshold follow that one)."""
    spec = gym.spec(env_id)
    try:
        creator = spec.entry_point
        if isinstance(creator, str):
            creator = gym.envs.registration.load_env_creator(creator)
        defaults = {k: p.default for k, p in inspect.signature(creator).parameters.items()}
    except (ImportError, AttributeError, TypeError, ValueError):
        defaults = {}  # an entry point we cannot inspect: its constructor judges alone
    defaults.update(spec.kwargs)
    for key, value in kwargs.items():
        default = defaults.get(key)
        if isinstance(default, bool) and not isinstance(value, bool):
            raise UsageError(
                f"{env_id}'s {key} is a boolean (default {json.dumps(default)}), got "
                f"{value!r}: give true or false (JSON booleans, not strings or numbers)"
            )


def _strip(env: Any) -> Any:
    """The bare env under ``gym.make``'s own wrappers (time limit, order check, checker)."""
    spec = getattr(env, "spec", None)
    if spec is not None and tuple(getattr(spec, "additional_wrappers", None) or ()):
        return env  # wrappers the registration asks for: keep the stack
    return env.unwrapped


def _task_of_id(env_id: str, kwargs: dict[str, Any], horizon: int | None) -> GoalTask:
    gym = import_gym()
    made = _make_registered(gym, env_id, kwargs)
    steps = horizon or getattr(made.spec, "max_episode_steps", None)
    fast = env_id in FAST_OBS_IDS

    # a made env kept as it was made, to copy (Fetch only; dropped, and every env made,
    # once it turns out not copyable)
    templates: list[Any] = []
    copyable = [fast]

    def factory() -> Any:
        env = None
        if copyable[0]:
            if not templates:
                templates.append(_strip(gym.make(env_id, **kwargs)))
            env = fresh_copy(templates[0])
            if env is None:
                copyable[0] = False
                templates.clear()
        if env is None:
            env = _strip(gym.make(env_id, **kwargs))
        if fast:
            install_fast_observations(env)
            install_fast_actions(env)
            install_fast_step(env)
        return env

    probe = _strip(made)
    try:
        return _build(env_id, kwargs, probe, steps, factory, fast=fast, single=False)
    finally:
        probe.close()


def _wrapper_names(env: Any) -> list[str]:
    names = []
    while hasattr(env, "env") and env is not getattr(env, "unwrapped", env):
        names.append(type(env).__name__)
        env = env.env
    return names


def _task_of_object(env: Any, horizon: int | None) -> GoalTask:
    spec = getattr(env, "spec", None)
    steps = horizon or _time_limit(env)
    standard = all(n in _STANDARD_WRAPPERS for n in _wrapper_names(env))
    if spec is not None and spec.id in import_gym().registry and standard:
        extra = beyond_registered(spec.id, spec.kwargs)
        try:
            return goal_task(spec.id, check_env_kwargs(extra), horizon=steps)
        except UsageError:
            pass  # kwargs JSON cannot hold, or the id cannot be re-made: run on the object
    label = f"<{spec.id if spec is not None else type(env.unwrapped).__name__} object>"
    # no registered spec, or wrappers of its own: its episodes run one at a time on it
    return _build(label, {}, env, steps, lambda: env, fast=False, single=True)


def _task_of_factory(factory: Callable[[], Any], horizon: int | None) -> GoalTask:
    try:
        probe = factory()
    except UsageError:
        raise
    except Exception as e:
        first = (str(e).splitlines() or [type(e).__name__])[0]
        raise UsageError(
            f"the env factory {factory!r} failed: {type(e).__name__}: {first}"
        ) from None
    spec = getattr(probe, "spec", None)
    name = spec.id if spec is not None else getattr(factory, "__name__", type(factory).__name__)
    label = f"<{name} factory>"
    steps = horizon or _time_limit(probe)
    try:
        return _build(label, {}, probe, steps, factory, fast=False, single=False)
    finally:
        probe.close()


def _time_limit(env: Any) -> int | None:
    spec = getattr(env, "spec", None)
    steps = getattr(spec, "max_episode_steps", None) if spec is not None else None
    w = env
    while steps is None and hasattr(w, "env"):
        steps = getattr(w, "_max_episode_steps", None)
        w = w.env
    return steps


def _build(
    label: str,
    kwargs: dict[str, Any],
    env: Any,
    steps: int | None,
    factory: Callable[[], Any],
    *,
    fast: bool,
    single: bool,
) -> GoalTask:
    """Check that ``env`` is a goal env and probe it (a reset and three seeded steps)."""
    from gymnasium import spaces

    space = getattr(env, "observation_space", None)
    if not isinstance(space, spaces.Dict) or any(k not in space.spaces for k in KEYS):
        raise UsageError(
            f"{label} is not a goal-conditioned env: its observation space is "
            f"{type(space).__name__}, robustcheck needs a dict observation with "
            f"{', '.join(KEYS)} (a gymnasium-robotics GoalEnv), e.g. {_EXAMPLES}"
        )
    raw = env.unwrapped
    if not callable(getattr(raw, "compute_reward", None)):
        raise UsageError(
            f"{label} has no compute_reward(achieved_goal, desired_goal, info): robustcheck's "
            "metric needs it to tell a reached goal"
        )
    act = env.action_space
    if not isinstance(act, spaces.Box) or len(act.shape) != 1:
        raise UsageError(f"{label} has a {act} action space: robustcheck needs a 1-D Box")
    low, high = np.asarray(act.low, np.float64), np.asarray(act.high, np.float64)
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise UsageError(f"{label} has unbounded actions ({act}): robustcheck needs finite bounds")
    if getattr(raw, "reset_target", False) is True:  # gymnasium-robotics' mazes; (other
        # envs that move their goal are caught at the step that moves it)
        raise UsageError(
            f"{label} moves its goal once it is reached (reset_target=True): robustcheck "
            "evaluates fixed-goal episodes; make it with reset_target=False (on the command "
            "line: --env-kwargs '{\"reset_target\": false}')"
        )
    if steps is None:
        raise UsageError(
            f"{label} has no max_episode_steps: pass horizon= (or make it with "
            "max_episode_steps=N in its kwargs)"
        )
    if not isinstance(steps, int) or steps < 1:
        raise UsageError(f"{label}: max_episode_steps must be an integer ≥ 1, got {steps!r}")
    rtype = getattr(raw, "reward_type", None)
    reward_env = raw
    if isinstance(rtype, str) and rtype != "sparse":
        reward_env = copy.copy(raw)  # shares the model; only its compute_reward is used
        reward_env.reward_type = "sparse"
        reward_env._robustcheck_original = raw
    obs, _ = env.reset(seed=0)
    observations = [obs]
    rng = np.random.default_rng(0)
    success_key = None
    for _ in range(3):
        a = rng.uniform(low, high).astype(act.dtype)
        obs, _, terminated, truncated, info = env.step(a)
        observations.append(obs)
        success_key = success_key or next((k for k in SUCCESS_KEYS if k in info), None)
        if terminated or truncated:
            break
    gd = int(np.asarray(observations[0]["desired_goal"]).shape[-1])
    od = int(np.asarray(observations[0]["observation"]).shape[-1])
    goals = np.stack([np.asarray(o["desired_goal"], np.float64) for o in observations])
    achieved = np.stack([np.asarray(o["achieved_goal"], np.float64) for o in observations])
    reached = np.asarray(reward_env.compute_reward(goals, goals, {}), np.float64).reshape(-1)
    if not (np.all(reached == reached[0]) and math.isfinite(reached[0])):
        raise UsageError(
            f"{label}: compute_reward(g, g) is not one value ({reached.tolist()}): "
            "robustcheck cannot tell a reached goal"
        )
    pairs_ag = np.repeat(achieved, len(goals), axis=0)
    pairs_g = np.tile(goals, (len(achieved), 1))
    values = np.asarray(reward_env.compute_reward(pairs_ag, pairs_g, {}), np.float64)
    if len(set(values.tolist()) | {float(reached[0])}) > 2:
        raise UsageError(
            f"{label}: compute_reward is not sparse (it took {len(set(values.tolist()))} "
            "values on 16 goal pairs) and the env has no reward_type to switch: robustcheck's "
            "metric needs a success test; wrap the env to give a sparse reward"
        )
    starts = [
        k
        for k in range(od - gd + 1)
        if all(
            np.array_equal(np.asarray(o["observation"])[k : k + gd], o["achieved_goal"])
            for o in observations
        )
    ]
    return GoalTask(
        env_id=label,
        env_kwargs=kwargs,
        horizon=int(steps),
        obs_dim=od,
        goal_dim=gd,
        action_dim=int(act.shape[0]),
        action_low=low,
        action_high=high,
        reward_type=rtype if isinstance(rtype, str) else None,
        reached_reward=float(reached[0]),
        success_key=success_key,
        achieved_goal_start=starts[0] if starts else None,
        fast=fast,
        factory=factory,
        reward_env=reward_env,
        single=single,
    )


def check_env_id(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> str:
    """Return ``env_id`` if robustcheck can run it (a goal env that can be made here with
    ``env_kwargs``), else raise a :class:`UsageError`. The four Fetch ids pass at once;
    other ids are made once (the :class:`GoalTask` is cached)."""
    if not isinstance(env_id, str) or not env_id:
        raise UsageError(f"an env id must be a non-empty string, e.g. {_EXAMPLES}; got {env_id!r}")
    if env_id in FETCH_ENV_IDS and not env_kwargs:
        return env_id
    goal_task(env_id, env_kwargs)
    return env_id


def make_env(
    env: EnvLike, *, fast: bool = True, env_kwargs: Mapping[str, Any] | None = None
) -> Any:
    """One env of ``env`` ready to step: for a registered id the bare (unwrapped) env,
    with the Fetch fast observations and actions when ``fast`` (Fetch v4 ids only).

    The gymnasium wrappers (TimeLimit, order enforcing, the passive checker) are left
    out: robustcheck runs the horizon's steps itself.

    Example:
        >>> env = make_env("FetchReach-v4")
        >>> obs, _ = env.reset(seed=0)
        >>> s, g = split_obs(obs)
        >>> s.shape, g.shape
        ((10,), (3,))
    """
    if isinstance(env, str) and not fast:
        check_env_id(env, env_kwargs)
        return _strip(import_gym().make(env, **check_env_kwargs(env_kwargs)))
    return goal_task(env, env_kwargs).make()
