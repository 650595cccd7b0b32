"""Goal envs: any Gymnasium goal env as a :class:`GoalTask` (factory, horizon, the
metric's success test), lockstep vectorised rollouts, and the Fetch fast paths.

* :mod:`robustcheck.envs.task`: :func:`goal_task` resolves a registered id with ``make``
  kwargs, a factory or an env object; the metric's reward and horizon come from the env.
* :mod:`robustcheck.envs.vec`: :class:`VecGoalEnv` steps many envs of one task in lockstep
  on a thread pool (``mj_step`` releases the GIL); :func:`rollout` runs seeded episodes.
* :mod:`robustcheck.envs.fetch`: the Fetch tasks' constants and their fast paths
  (lookup-free observations, the 0.05 threshold), proven bit-identical to the generic path.
"""

from robustcheck.envs.fetch import (
    EPISODE_STEPS,
    FAST_OBS_IDS,
    FETCH_ENV_IDS,
    SUCCESS_THRESHOLD,
    install_fast_actions,
    install_fast_observations,
    install_fast_step,
    success_reward,
)
from robustcheck.envs.task import (
    GAMMA,
    KEYS,
    SUCCESS_KEYS,
    EnvLike,
    GoalTask,
    attainable_return,
    bare_id,
    beyond_registered,
    check_env_id,
    check_env_kwargs,
    discounted_return,
    goal_task,
    import_gym,
    kwargs_text,
    make_env,
    max_return,
    registered_id,
    split_obs,
)
from robustcheck.envs.vec import (
    ActFn,
    Episodes,
    VecFetch,
    VecGoalEnv,
    default_workers,
    rollout,
    vec_env,
)

__all__ = [
    "EPISODE_STEPS",
    "FAST_OBS_IDS",
    "FETCH_ENV_IDS",
    "GAMMA",
    "KEYS",
    "SUCCESS_KEYS",
    "SUCCESS_THRESHOLD",
    "ActFn",
    "EnvLike",
    "Episodes",
    "GoalTask",
    "VecFetch",
    "VecGoalEnv",
    "attainable_return",
    "bare_id",
    "beyond_registered",
    "check_env_id",
    "check_env_kwargs",
    "default_workers",
    "discounted_return",
    "goal_task",
    "import_gym",
    "install_fast_actions",
    "install_fast_observations",
    "install_fast_step",
    "kwargs_text",
    "make_env",
    "max_return",
    "registered_id",
    "rollout",
    "split_obs",
    "success_reward",
    "vec_env",
]
