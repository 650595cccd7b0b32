"""Former home of the foreign-agent adapters, kept so old imports keep working.

Everything lives in :mod:`robustcheck.agents` (``rc.agents``) now: :class:`MLPAgent`,
:func:`from_sb3`, :func:`from_torch`, :func:`save`, :func:`load`, …
"""

from __future__ import annotations

from robustcheck.agents import (
    ACHIEVED_GOAL_START,
    SB3_KEYS,
    MLPAgent,
    TorchAgent,
    from_sb3,
    from_torch,
    load,
    save,
)

SB3Agent = MLPAgent
"""What :func:`from_sb3` returns (an :class:`MLPAgent` since checkpoints took any MLP)."""

__all__ = [
    "ACHIEVED_GOAL_START",
    "SB3_KEYS",
    "MLPAgent",
    "SB3Agent",
    "TorchAgent",
    "from_sb3",
    "from_torch",
    "load",
    "save",
]
