"""The Fetch tasks' constants and fast paths: optimisations proven bit-identical.

robustcheck runs any Gymnasium goal env (:mod:`robustcheck.envs.task`); for the
gymnasium-robotics Fetch v4 tasks two shortcuts apply, each checked against the generic
path by ``tests/test_envs.py``:

* :func:`install_fast_observations` replaces the per-step name lookups of
  ``generate_mujoco_observations`` by cached ids (the same arithmetic in the same order:
  bit-identical observations over whole episodes, for every id of :data:`FAST_OBS_IDS`);
* :func:`success_reward` computes the metric's reward ``1[||ag − g|| ≤ 0.05]`` directly,
  which equals the generic definition (the sparse ``compute_reward`` at its reached value)
  for every pair of goals.
"""

from __future__ import annotations

from typing import Any

import numpy as np

FETCH_ENV_IDS = (
    "FetchReach-v4",
    "FetchPush-v4",
    "FetchSlide-v4",
    "FetchPickAndPlace-v4",
)
"""The four gymnasium-robotics Fetch tasks of the paper (the zoo's envs)."""

FAST_OBS_IDS = (
    *FETCH_ENV_IDS,
    "FetchReachDense-v4",
    "FetchPushDense-v4",
    "FetchSlideDense-v4",
    "FetchPickAndPlaceDense-v4",
)
"""The ids whose envs get :func:`install_fast_observations` (bit-identity is tested for
each one)."""

EPISODE_STEPS = 50
"""``max_episode_steps`` of every Fetch v4 task (other envs: their spec's, see
:attr:`robustcheck.envs.GoalTask.horizon`)."""

SUCCESS_THRESHOLD = 0.05
"""Distance under which a Fetch goal counts as reached (the Fetch envs' ``distance_threshold``)."""


def success_reward(achieved_goal: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The metric's 0/1 reward on Fetch: ``1[||achieved − goal|| ≤ 0.05]`` (= env reward + 1)."""
    d = np.linalg.norm(achieved_goal - goal, axis=-1)
    return (d <= SUCCESS_THRESHOLD).astype(np.float32)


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
