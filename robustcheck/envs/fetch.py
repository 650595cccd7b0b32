"""The Fetch tasks' constants and fast paths: optimisations proven bit-identical.

robustcheck runs any Gymnasium goal env (:mod:`robustcheck.envs.task`); for the
gymnasium-robotics Fetch v4 tasks these shortcuts apply, each checked against the generic
path by ``tests/test_envs.py``:

* :func:`install_fast_observations` replaces the per-step name lookups of
  ``generate_mujoco_observations`` by cached ids (the same arithmetic in the same order:
  bit-identical observations over whole episodes, for every id of :data:`FAST_OBS_IDS`);
* :func:`install_fast_actions` does the same for ``_set_action`` (actuator and mocap
  writes) and ``_step_callback`` (the blocked gripper's joint writes): the same writes, in
  the same order, from cached ids (bit-identical states over whole episodes);
* :func:`fresh_copy` builds a new env by copying a made one's compiled model and state
  instead of compiling the MJCF file again (×5–7; bit-identical episodes);
* :func:`success_reward` computes the metric's reward ``1[||ag − g|| ≤ 0.05]`` directly,
  which equals the generic definition (the sparse ``compute_reward`` at its reached value)
  for every pair of goals.
"""

from __future__ import annotations

import copy
import math
import types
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
            object_rot = mat2euler(data.site_xmat[obj])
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


_EPS4 = np.finfo(np.float64).eps * 4.0  # gymnasium-robotics' rotations._EPS4


def mat2euler(xmat: np.ndarray) -> np.ndarray:
    """gymnasium-robotics' ``rotations.mat2euler`` of one row-major 3×3 matrix (MuJoCo's
    ``xmat`` row), on scalars: the same float64 operations in the same order, without the
    array indexing and ``np.where`` around them (~25 µs a step on FetchPush). The angles
    stay numpy's ``arctan2`` (``math.atan2`` differs from it in the last bit on about one
    rotation in six); bit-identity is tested on random and gimbal-locked rotations."""
    m00, m01, m02, m10, m11, m12, _, _, m22 = xmat.tolist()
    cy = math.sqrt(m22 * m22 + m12 * m12)  # (correctly rounded, as np.sqrt)
    atan2 = np.arctan2
    if cy > _EPS4:
        return np.array([-atan2(m12, m22), -atan2(-m02, cy), -atan2(m01, m00)])
    return np.array([0.0, -atan2(-m02, cy), -atan2(-m10, m11)])


def install_fast_step(env: Any) -> None:
    """Give ``env`` a ``step_obs(action) -> obs`` that does what its ``step`` does to the
    simulation and returns the same observation, without the reward, ``is_success`` and
    termination flags the lockstep stepper never reads (it computes the metric's reward
    itself, :func:`success_reward`): ``BaseRobotEnv.step``'s own calls, in its order."""
    low, high, shape = env.action_space.low, env.action_space.high, env.action_space.shape

    def step_obs(action: np.ndarray) -> dict[str, np.ndarray]:
        if np.shape(action) != shape:
            raise ValueError("Action dimension mismatch")
        action = np.clip(action, low, high)
        env._set_action(action)
        env._mujoco_step(action)
        env._step_callback()
        if env.render_mode == "human":
            env.render()
        return env._get_obs()

    env.step_obs = step_obs


def _definitions(env: Any, name: str) -> list[Any]:
    """``name`` as each class of ``env``'s MRO defines it itself, most derived first."""
    return [cls.__dict__[name] for cls in type(env).__mro__ if name in cls.__dict__]


def install_fast_actions(env: Any) -> None:
    """Replace ``env._set_action`` and ``env._step_callback`` by lookup-free twins.

    The stock ``_set_action`` builds the 9-vector (mocap delta, fixed rotation, gripper)
    and hands it to ``ctrl_set_action`` and ``mocap_set_action``, which loop over the
    actuators and the equality constraints in Python and re-derive the welded bodies each
    step; ``_step_callback`` resolves the finger joints by name. These twins keep the
    9-vector code (the base class's own method), cache the actuator addresses, the
    mocap/body pairs and the finger joints' qpos addresses once, and perform the same
    writes in the same order with the same arithmetic, so the state is bit-identical
    (``tests/test_envs.py`` checks qpos, qvel, mocap and ctrl over whole episodes).
    """
    import mujoco

    model, data = env.model, env.data
    # the MuJoCo Fetch env's _set_action calls its base's (BaseFetchEnv), which builds the
    # 9-vector: that one is kept as it is
    vector_of = types.MethodType(_definitions(env, "_set_action")[1], env)
    n_mocap = int(model.nmocap)
    # ctrl_set_action: actuator i takes action[i] (torque) or qpos[adr_i] + action[i]
    n_act = len(data.ctrl)
    biased = [int(model.actuator_biastype[i]) != 0 for i in range(n_act)]
    ctrl_adr = [int(model.jnt_qposadr[model.actuator_trnid[i, 0]]) for i in range(n_act)]
    # reset_mocap2body_xpos: every weld between a mocap body and the body it moves
    welds = []
    for eq_type, a, b in zip(model.eq_type, model.eq_obj1id, model.eq_obj2id, strict=True):
        if eq_type != mujoco.mjtEq.mjEQ_WELD:
            continue
        mocap = int(model.body_mocapid[a])
        body = int(b) if mocap != -1 else int(a)
        mocap = mocap if mocap != -1 else int(model.body_mocapid[b])
        welds.append((mocap, body))
    names = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")
    finger_adr = [
        int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)])
        for n in names
    ]

    def _set_action(action: np.ndarray) -> None:
        vector = vector_of(action)
        ctrl_part = vector[n_mocap * 7 :]
        if n_act:
            for i in range(ctrl_part.shape[0]):
                data.ctrl[i] = data.qpos[ctrl_adr[i]] + ctrl_part[i] if biased[i] else ctrl_part[i]
        if n_mocap:
            mocap = vector[: n_mocap * 7].reshape(n_mocap, 7)
            for m, body in welds:
                data.mocap_pos[m][:] = data.xpos[body]
                data.mocap_quat[m][:] = data.xquat[body]
            data.mocap_pos[:] = data.mocap_pos + mocap[:, :3]
            data.mocap_quat[:] = data.mocap_quat + mocap[:, 3:]

    def _step_callback() -> None:
        if env.block_gripper:
            for adr in finger_adr:
                data.qpos[adr : adr + 1] = 0.0
            # The stock code calls mj_forward here. Of its results only the position
            # stage's are read before the next mj_step recomputes all of them from qpos,
            # qvel, ctrl, mocap and the warm start (which only mj_step writes): the
            # observation's site poses and Jacobians, the mocap welds' body poses. Those
            # two stages give the same bits; the constraint solve (~80 % of it) is skipped.
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)

    env._set_action = _set_action
    env._step_callback = _step_callback


_FRESH_FIELDS = frozenset({
    "gripper_extra_height", "block_gripper", "has_object", "target_in_the_air",
    "target_offset", "obj_range", "target_range", "distance_threshold", "reward_type",
    "_mujoco", "_utils", "fullpath", "n_substeps", "initial_qpos", "width", "height", "model",
    "data", "_model_names", "initial_gripper_xpos", "initial_time",
    "initial_qvel", "goal", "action_space", "observation_space", "render_mode",
    "mujoco_renderer", "_ezpickle_args", "_ezpickle_kwargs", "spec",
})  # fmt: skip
"""The attributes of a gymnasium-robotics 1.4 MuJoCo Fetch env as ``__init__`` leaves it
(and ``height_offset``, a float, on the tasks with an object)."""
_RENDERER_FIELDS = frozenset({
    "model", "data", "_viewers", "viewer", "default_cam_config", "width", "height",
    "max_geom", "_vopt", "camera_id",
})  # fmt: skip
"""The attributes of gymnasium's ``MujocoRenderer`` before it first renders (a copy gets
its own model, data and viewer dicts)."""


def fresh_copy(template: Any) -> Any | None:
    """A new Fetch env equal to ``template`` as its ``__init__`` left it, without that
    ``__init__``: compiling the MJCF model is most of making an env (~25 ms); a copy
    takes ~5 ms (``benchmarks/bench_env_make.py``). ``template`` must be a bare env that
    was never reset or stepped.

    The copy owns everything a step or a render writes: its model (the render callback
    moves the target site), its data (the state after ``_env_setup``, by ``mj_copyData``),
    the arrays, spaces and renderer. Read-only parts are shared: the name tables, the spec.
    Returns ``None`` (make the env instead) when ``template`` has attributes other than the
    ones this copy was written for, so a gymnasium-robotics that adds state cannot end up
    shared between copies. ``tests/test_envs.py`` checks whole episodes of copies against
    made envs for every id of :data:`FAST_OBS_IDS`.
    """
    import mujoco

    fields = vars(template)
    renderer = fields.get("mujoco_renderer")
    if set(fields) - {"height_offset"} != _FRESH_FIELDS or set(vars(renderer)) != _RENDERER_FIELDS:
        return None
    # as made: never stepped (its clock is where setup left it) and no space seeded yet
    # (a seeded space's RNG would be shared by every copy)
    spaces = (template.action_space, *template.observation_space.spaces.values())
    if template.data.time != template.initial_time or any(sp._np_random for sp in spaces):
        return None
    env = object.__new__(type(template))
    env.__dict__.update(fields)
    env.model = copy.copy(template.model)  # mj_copyModel
    env.data = mujoco.MjData(env.model)
    mujoco.mj_copyData(env.data, env.model, template.data)
    for name in ("initial_qpos", "initial_qvel", "initial_gripper_xpos", "goal"):
        setattr(env, name, np.copy(fields[name]))
    env.action_space = copy.deepcopy(template.action_space)
    env.observation_space = copy.deepcopy(template.observation_space)
    env._ezpickle_kwargs = dict(template._ezpickle_kwargs)
    view = copy.copy(renderer)
    view.model, view.data, view._viewers, view.viewer = env.model, env.data, {}, None
    view.default_cam_config = copy.deepcopy(renderer.default_cam_config)
    view._vopt = dict(renderer._vopt)
    env.mujoco_renderer = view
    return env
