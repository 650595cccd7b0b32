"""Scripted expert controllers for the Fetch tasks (batched, numpy).

Each expert maps a batch of raw observations and goals to actions in [−1, 1]. They are
stateless (each row's action depends only on its current observation and goal, so
episodes can be stepped in lockstep batches) and vectorised (no loop over rows).
Position actions move the gripper target by 0.05 m × ``a[:, :3]`` per step; ``a[:, 3]``
opens (+1) or closes (−1) the gripper (ignored in Push and Slide). They use the Fetch
observation layout: ``s[:, 0:3]`` gripper position, and in the object tasks ``s[:, 3:6]``
object position, ``s[:, 6:9]`` object − gripper, ``s[:, 9:11]`` finger joints (their sum
is the opening), ``s[:, 14:17]`` object velocity relative to the gripper and
``s[:, 20:23]`` gripper velocity (velocities × the 0.04 s step).

Success over seeds 10000..10199 (``robustcheck.envs.rollout``, final step): Push 1.0,
PickAndPlace 1.0, Slide 0.885 (its misses are mostly goals farther than the hardest
strike can slide the puck).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robustcheck.errors import UsageError

Expert = Callable[[np.ndarray, np.ndarray], np.ndarray]


def reach_expert(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Move the gripper straight at the goal (position actions are ×0.05 m per step)."""
    a = np.zeros((len(s), 4))
    a[:, :3] = np.clip((g - s[:, :3]) * 20.0, -1.0, 1.0)
    return a


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise unit vectors of ``v`` and their norms (a zero row stays zero)."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(norm, 1e-9), norm[:, 0]


def push_expert(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Push the block to the goal along the table from behind it.

    Three phases, picked per row from the current observation only: hover over the point
    behind the block (opposite the goal direction) at a safe height, descend there, then
    push through the block toward the goal, steering out any lateral offset.
    """
    grip, obj = s[:, 0:3], s[:, 3:6]
    d, dist = _unit(g[:, :2] - obj[:, :2])
    rel = grip[:, :2] - obj[:, :2]
    along = (rel * d).sum(-1)
    perp = rel - along[:, None] * d
    lat = np.linalg.norm(perp, axis=-1)
    behind = obj[:, :2] - d * PUSH_BEHIND
    z_obj = obj[:, 2]
    low = grip[:, 2] < z_obj + 0.012
    in_line = (along < -0.025) & (along > -PUSH_BEHIND - 0.03)
    aligned = in_line & (lat < 0.012)
    over = np.linalg.norm(behind - grip[:, :2], axis=-1) < 0.012
    pushing = in_line & (lat < PUSH_LATERAL) & low
    descending = (aligned | over) & ~low
    target = np.empty_like(grip)
    # Hover toward the behind point; rise first when low (not to knock the block).
    hover_xy = np.where((grip[:, 2] > z_obj + 0.035)[:, None], behind, grip[:, :2])
    target[:, :2] = hover_xy
    target[:, 2] = z_obj + 0.07
    target[descending, :2] = behind[descending]
    target[descending, 2] = z_obj[descending]
    push_xy = g[:, :2] - d * PUSH_CONTACT - perp * 0.5
    target[pushing, :2] = push_xy[pushing]
    target[pushing, 2] = z_obj[pushing]
    a = np.zeros((len(s), 4))
    gain = np.where(pushing, 10.0, 20.0)[:, None]
    a[:, :3] = (target - grip) * gain
    speed = np.linalg.norm(a[:, :3], axis=-1, keepdims=True)
    a[:, :3] *= np.where(
        pushing[:, None], np.minimum(1.0, PUSH_SPEED / np.maximum(speed, 1e-9)), 1.0
    )
    a[dist < 0.01, :3] = 0.0
    a[:, 3] = -1.0
    return np.clip(a, -1.0, 1.0)


PUSH_BEHIND = 0.06
"""Distance behind the block's centre (m) where the gripper lines up before pushing."""
PUSH_CONTACT = 0.04
"""Gripper-centre to block-centre distance (m) while pushing (finger + half block)."""
PUSH_LATERAL = 0.02
"""Largest sideways offset (m) of the gripper from the push line before it lines up again."""
PUSH_SPEED = 0.7
"""Largest position action while pushing (0.035 m per step)."""


def pick_and_place_expert(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Grasp the block from above and carry it to the (possibly mid-air) goal.

    Per row, from the current observation only: carry when the block sits between closed
    fingers; otherwise close when the open gripper surrounds the block, descend onto it
    when lined up above it with the fingers open, and else hover above it opening the
    fingers.
    """
    grip, obj, rel = s[:, 0:3], s[:, 3:6], s[:, 6:9]
    width = s[:, 9] + s[:, 10]
    xy_off = np.linalg.norm(rel[:, :2], axis=-1)
    held = (np.linalg.norm(rel, axis=-1) < 0.02) & (width > 0.02) & (width < PICK_HELD_WIDTH)
    at_block = (xy_off < 0.012) & (np.abs(rel[:, 2]) < 0.008)
    above = (xy_off < 0.012) & ~at_block & (width > PICK_OPEN_WIDTH)
    target = obj + np.array([0.0, 0.0, PICK_HOVER])
    target[above] = obj[above]
    target[at_block] = grip[at_block]
    target[held] = (g - rel)[held]
    a = np.zeros((len(s), 4))
    a[:, :3] = (target - grip) * 20.0
    a[:, 3] = np.where(held | at_block, -1.0, 1.0)
    return np.clip(a, -1.0, 1.0)


PICK_HOVER = 0.06
"""Height (m) above the block where the gripper lines up and opens before descending."""
PICK_OPEN_WIDTH = 0.08
"""Finger opening (m, sum of both fingers) needed before descending onto the block."""
PICK_HELD_WIDTH = 0.053
"""Finger opening (m) under which fingers closed around the block hold it (block: 0.05)."""


def slide_launch(disp: np.ndarray) -> np.ndarray:
    """Puck velocity (m/s) from which table friction alone brings it ``disp`` (m) further.

    MuJoCo's default pyramidal friction cone bounds ``|f_x| + |f_y| <= μN``: a sliding puck
    first loses only its larger velocity component (at ``μg``), then slides diagonally
    with both components shrinking at ``μg/2``. Integrating gives, with ``x`` the axis of
    the larger component, ``D_x = |v|² / 2μg`` and ``D_y = v_x v_y / μg``; this inverts it.
    """
    big = np.abs(disp[:, 0]) >= np.abs(disp[:, 1])
    d_major = np.where(big, np.abs(disp[:, 0]), np.abs(disp[:, 1]))
    d_minor = np.where(big, np.abs(disp[:, 1]), np.abs(disp[:, 0]))
    a2, b2 = 2.0 * SLIDE_DECEL * d_major, 2.0 * SLIDE_DECEL * d_minor
    plus, minus = np.sqrt(a2 + b2), np.sqrt(np.maximum(a2 - b2, 0.0))
    v_major, v_minor = (plus + minus) / 2.0, (plus - minus) / 2.0
    v = np.stack([np.where(big, v_major, v_minor), np.where(big, v_minor, v_major)], -1)
    return v * np.sign(disp)


def slide_landing(v: np.ndarray) -> np.ndarray:
    """Displacement (m) a puck sliding at ``v`` (m/s) covers before friction stops it."""
    big = np.abs(v[:, 0]) >= np.abs(v[:, 1])
    major = (v**2).sum(-1) / (2.0 * SLIDE_DECEL)
    minor = np.abs(v[:, 0] * v[:, 1]) / SLIDE_DECEL
    disp = np.stack([np.where(big, major, minor), np.where(big, minor, major)], -1)
    return disp * np.sign(v)


def _strike_line(grip: np.ndarray, puck: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, ...]:
    """Geometry of the strike that launches a puck resting at ``puck`` onto ``g``.

    Returns ``(d, v_need, along, perp, lat, start, runup)``: the strike direction and the
    launch speed, the gripper's position along the strike line (0 where its finger corner
    touches the puck, negative behind it), its sideways offset (vector and norm), the
    run-up point where a strike starts, and the run-up length.
    """
    d, v_need = _unit(slide_launch(g - puck))
    corner = np.sign(d) * SLIDE_FINGER_HALF
    # Near the x axis the puck leaves a little wide of the strike line: aim inside it.
    theta = np.arctan2(d[:, 1], d[:, 0])
    skew = np.sign(theta) * np.interp(np.abs(theta), SLIDE_SKEW_AT, SLIDE_SKEW)
    cos, sin = np.cos(skew), np.sin(skew)
    d = np.stack([cos * d[:, 0] + sin * d[:, 1], cos * d[:, 1] - sin * d[:, 0]], -1)
    # Hit with the finger corner facing the puck, lined up with the puck's centre: the
    # contact normal then points along the strike (a glancing hit spins the puck).
    corner_along = (corner * d).sum(-1)
    line0 = puck - (corner - corner_along[:, None] * d)
    rel = grip - line0
    along = (rel * d).sum(-1) + SLIDE_PUCK_RADIUS + corner_along
    perp = rel - (rel * d).sum(-1, keepdims=True) * d
    runup = np.where(v_need > SLIDE_FAR, SLIDE_RUNUP_FAR, SLIDE_RUNUP)
    start = line0 - d * (SLIDE_PUCK_RADIUS + corner_along + runup)[:, None]
    return d, v_need, along, perp, np.linalg.norm(perp, axis=-1), start, runup


def slide_expert(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Strike the puck once so that table friction stops it on the goal.

    Per row, from the current observation only: a resting puck is struck, from a short
    run-up, along the launch velocity that makes it slide onto the goal
    (:func:`slide_launch`, which models MuJoCo's pyramidal friction) with a calibrated
    power (:func:`slide_power`); the strike ends once the puck is fast enough. Otherwise
    the gripper lines up at the run-up point (descending from above, not to knock the
    puck), or, while the puck slides, hovers toward the run-up point of its predicted
    rest point (:func:`slide_landing`) for a second strike should it stop short.
    """
    grip, obj = s[:, 0:3], s[:, 3:6]
    v_obj = (s[:, 14:16] + s[:, 20:22]) / STEP_DT
    resting = np.linalg.norm(v_obj, axis=-1) < SLIDE_REST_SPEED
    z_obj = obj[:, 2]
    low = grip[:, 2] < z_obj + 0.012
    high = grip[:, 2] > z_obj + 0.035
    # The strike from where the puck is now.
    d, v_need, along, perp, lat, start, runup = _strike_line(grip[:, :2], obj[:, :2], g[:, :2])
    v_grip = (s[:, 20:22] * d).sum(-1) / STEP_DT
    v_puck = (v_obj * d).sum(-1)
    in_line = (along < 0.01) & (along > -runup - 0.1) & (lat < 0.012) & low
    ready = resting & (np.abs(along + runup) < 0.006) & (lat < 0.003)
    follow = (v_grip > 0.05) & (along > -runup - 0.01) & (v_puck < v_need * SLIDE_CUTOFF)
    striking = in_line & (ready | follow)
    lining = in_line & resting & ~striking
    descending = resting & ~low & (np.linalg.norm(start - grip[:, :2], axis=-1) < 0.012)
    # Otherwise rise, then head for the run-up point of where the puck will come to rest.
    rest = obj[:, :2] + np.where(resting[:, None], 0.0, slide_landing(v_obj))
    start_rest = _strike_line(grip[:, :2], rest, g[:, :2])[5]
    target = np.empty_like(grip)
    target[:, :2] = np.where(high[:, None], start_rest, grip[:, :2])
    target[:, 2] = z_obj + 0.07
    down = lining | descending
    target[down, :2] = start[down]
    target[down, 2] = z_obj[down]
    a = np.zeros((len(s), 4))
    a[:, :3] = (target - grip) * 20.0
    push = d * slide_power(v_need)[:, None] - perp * 20.0
    a[striking, :2] = push[striking]
    a[striking, 2] = ((z_obj - grip[:, 2]) * 20.0)[striking]
    a[np.linalg.norm(g[:, :2] - obj[:, :2], axis=-1) < 0.01, :3] = 0.0
    a[:, 3] = -1.0
    return np.clip(a, -1.0, 1.0)


def slide_power(v: np.ndarray) -> np.ndarray:
    """Strike action (along the strike direction) that launches the puck at ``v`` m/s."""
    return np.interp(v, SLIDE_EXIT_SPEED, SLIDE_POWER)


STEP_DT = 0.04
"""Seconds per env step (20 substeps of 2 ms); velocities in the observation are × this."""
SLIDE_DECEL = 0.981
"""Friction deceleration (m/s²) of a puck sliding along an axis (friction 0.1 × g)."""
SLIDE_FINGER_HALF = np.array([0.0135, 0.0155])
"""Half extents (m) of the closed fingers' footprint in x and y around the grip site."""
SLIDE_PUCK_RADIUS = 0.025
"""The puck's radius (m)."""
SLIDE_RUNUP = 0.03
"""Gap (m) between finger corner and puck from which a strike starts."""
SLIDE_FAR = 1.08
"""Launch speed (m/s) above which the strike is at full power from the longer run-up."""
SLIDE_RUNUP_FAR = 0.04
"""Run-up (m) of full-power strikes (measured: launches ~1.1 m/s, vs ~1.04 from 0.03)."""
SLIDE_CUTOFF = 0.9
"""A strike stops once the puck moves at this fraction of its launch speed."""
SLIDE_REST_SPEED = 0.02
"""Puck speed (m/s) under which it counts as resting."""
SLIDE_EXIT_SPEED = np.array([0.0, 0.24, 0.46, 0.575, 0.68, 0.79, 0.84, 0.87, 0.91, 0.96, 1.04])
"""Calibration (fitted on seeds 20000..20255): puck launch speeds (m/s) ..."""
SLIDE_POWER = np.array([0.0, 0.2, 0.4, 0.51, 0.6, 0.69, 0.75, 0.8, 0.88, 0.94, 1.0])
"""... and the strike actions that produce them."""
SLIDE_SKEW_AT = np.radians([0.0, 5.0, 15.0, 25.0, 35.0, 45.0])
"""Calibration: strike directions (rad from the x axis, either side) ..."""
SLIDE_SKEW = np.radians([1.2, 1.2, 0.75, 0.3, 0.1, 0.0])
"""... and how far (rad) toward the x axis the strike is turned there."""


EXPERTS: dict[str, Expert] = {
    "FetchReach-v4": reach_expert,
    "FetchPush-v4": push_expert,
    "FetchPickAndPlace-v4": pick_and_place_expert,
    "FetchSlide-v4": slide_expert,
}
"""Expert per env id (all four Fetch tasks)."""


def get_expert(env_id: str) -> Expert:
    """The scripted expert of ``env_id``: the Fetch tasks only (a :class:`UsageError`
    for any other env)."""
    if env_id not in EXPERTS:
        raise UsageError(
            f"no scripted expert for {env_id}: the experts are the Fetch tasks' only "
            f"({', '.join(EXPERTS)}); collect {env_id} with --expert-fraction 0 (random "
            "policy) or --policy agent --agent AGENT --noise SIGMA"
        )
    return EXPERTS[env_id]
