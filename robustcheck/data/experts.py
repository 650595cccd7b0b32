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


EXPERTS: dict[str, Expert] = {"FetchReach-v4": reach_expert}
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
