"""Scripted expert controllers for the Fetch tasks (batched, numpy).

Each expert maps a batch of raw observations and goals to actions in [−1, 1]. They are
proportional controllers over the Fetch observation layout: ``s[:, 0:3]`` gripper
position, ``s[:, 3:6]`` object position, ``s[:, 6:9]`` object − gripper (object tasks).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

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


def slide_expert(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Strike the puck toward the goal with a power that depends on the distance.

    Per row, from the current observation only: while the puck slides the gripper waits;
    when it rests farther than a strike can send it, the gripper pushes it (in contact)
    toward the goal; otherwise the gripper lines up a run-up behind it and strikes. The
    gripper hits with the corner of its fingers whose normal points at the goal, so the
    puck leaves along the goal direction.
    """
    grip, obj = s[:, 0:3], s[:, 3:6]
    n = len(s)
    d, dist = _unit(g[:, :2] - obj[:, :2])
    v_obj = (s[:, 14:16] + s[:, 20:22]) / STEP_DT
    puck_speed = np.linalg.norm(v_obj, axis=-1)
    v_along = (s[:, 20:22] * d).sum(-1) / STEP_DT
    # The finger corner facing the puck and its sideways offset from the centre line.
    corner = np.sign(d) * SLIDE_FINGER_HALF
    corner_along = (corner * d).sum(-1)
    aim = corner - corner_along[:, None] * d
    line0 = obj[:, :2] - aim
    rel = grip[:, :2] - line0
    along = (rel * d).sum(-1)
    perp = rel - along[:, None] * d
    lat = np.linalg.norm(perp, axis=-1)
    contact = -(SLIDE_PUCK_RADIUS + corner_along)
    carry = dist > SLIDE_MAX_STRIKE
    runup = np.where(carry, -contact + 0.01, SLIDE_RUNUP)
    behind = line0 - d * runup[:, None]
    z_obj = obj[:, 2]
    low = grip[:, 2] < z_obj + 0.012
    in_line = (along < contact + 0.01) & (along > -runup - 0.03) & (lat < 0.012)
    over = np.linalg.norm(behind - grip[:, :2], axis=-1) < 0.012
    resting = puck_speed < SLIDE_REST_SPEED
    ready = np.abs(along + runup) < 0.006
    carrying = carry & in_line & low & (puck_speed < SLIDE_CARRY_SPEED + 0.2)
    striking = ~carry & resting & in_line & low & ((ready & (lat < 0.003)) | (v_along > 0.05))
    waiting = ~resting & ~carrying
    descending = (in_line | over) & ~low
    target = np.empty_like(grip)
    hover_xy = np.where((grip[:, 2] > z_obj + 0.035)[:, None], behind, grip[:, :2])
    target[:, :2] = hover_xy
    target[:, 2] = z_obj + 0.07
    lining = in_line & low
    target[lining, :2] = behind[lining]
    target[lining, 2] = z_obj[lining]
    target[descending, :2] = behind[descending]
    target[descending, 2] = z_obj[descending]
    a = np.zeros((n, 4))
    a[:, :3] = (target - grip) * 20.0
    power = np.where(carrying, SLIDE_CARRY_SPEED, slide_power(dist))
    push = d * power[:, None] - perp * 20.0
    a[carrying | striking, :2] = push[carrying | striking]
    a[carrying | striking, 2] = ((z_obj - grip[:, 2]) * 20.0)[carrying | striking]
    a[waiting, :3] = 0.0
    a[dist < 0.01, :3] = 0.0
    a[:, 3] = -1.0
    return np.clip(a, -1.0, 1.0)


def slide_power(dist: np.ndarray) -> np.ndarray:
    """Strike action (along the goal direction) that slides the puck ``dist`` metres."""
    return np.interp(dist, SLIDE_TRAVEL, SLIDE_POWER)


STEP_DT = 0.04
"""Seconds per env step (20 substeps of 2 ms); velocities in the observation are × this."""
SLIDE_FINGER_HALF = np.array([0.0135, 0.0155])
"""Half extents (m) of the closed fingers' footprint in x and y around the grip site."""
SLIDE_PUCK_RADIUS = 0.025
"""The puck's radius (m)."""
SLIDE_RUNUP = 0.05
"""Gap (m) between fingers and puck from which a strike starts."""
SLIDE_MAX_STRIKE = 0.45
"""Farthest (m) a strike is asked to send the puck; farther goals are first pushed closer."""
SLIDE_CARRY_SPEED = 0.5
"""Position action while pushing the puck closer to a far goal."""
SLIDE_REST_SPEED = 0.02
"""Puck speed (m/s) under which it counts as resting."""
SLIDE_TRAVEL = np.array([0.0, 0.1, 0.2, 0.3, 0.45])
"""Calibration: slide distances (m) ..."""
SLIDE_POWER = np.array([0.1, 0.4, 0.6, 0.8, 1.0])
"""... and the strike actions that produce them."""


EXPERTS: dict[str, Expert] = {
    "FetchReach-v4": reach_expert,
    "FetchPush-v4": push_expert,
    "FetchPickAndPlace-v4": pick_and_place_expert,
    "FetchSlide-v4": slide_expert,
}
"""Expert per env id; the object tasks' experts land with the data-and-training issue."""


def get_expert(env_id: str) -> Expert:
    """The scripted expert of ``env_id`` (a :class:`UsageError` if there is none yet)."""
    from robustcheck.errors import UsageError

    if env_id not in EXPERTS:
        raise UsageError(
            f"no scripted expert for {env_id} yet (have: {', '.join(EXPERTS)}): "
            "collect with --expert-fraction 0"
        )
    return EXPERTS[env_id]
