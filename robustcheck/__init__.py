"""robustcheck: adversarial robustness tests for goal-conditioned RL agents.

``import robustcheck as rc`` is light: torch and MuJoCo load on first use of
``rc.evaluate``, ``rc.load_agent``, ``rc.attacks`` and friends.

Example:
    >>> import robustcheck as rc
    >>> rc.__version__ == __import__("importlib.metadata").metadata.version("pytest-robustcheck")
    True
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.2.0"
"""The one version source (``pyproject.toml`` reads it)."""

_LAZY = {
    "evaluate": ("robustcheck.api", "evaluate"),
    "Result": ("robustcheck.evaluation", "Result"),
    "MAX_RETURN": ("robustcheck.evaluation", "MAX_RETURN"),
    "load_agent": ("robustcheck.zoo", "load_agent"),
    "Zoo": ("robustcheck.zoo", "Zoo"),
    "LoadedAgent": ("robustcheck.agent", "LoadedAgent"),
    "with_critic": ("robustcheck.api", "with_critic"),
    "assert_robust": ("robustcheck.assertions", "assert_robust"),
    "assert_more_robust": ("robustcheck.assertions", "assert_more_robust"),
    "assert_certified": ("robustcheck.assertions", "assert_certified"),
    "UsageError": ("robustcheck.errors", "UsageError"),
    "attacks": ("robustcheck.attacks", None),
    "envs": ("robustcheck.envs", None),
    "zoo": ("robustcheck.zoo", None),
    "agents": ("robustcheck.agents", None),
    "robustness_radius": ("robustcheck.radius", "robustness_radius"),
    "fix_agent": ("robustcheck.fix", "fix_agent"),
    "Requirement": ("robustcheck.fix", "Requirement"),
    "FixConfig": ("robustcheck.fix", "FixConfig"),
    "strategies": ("robustcheck.strategies", None),
    "wrappers": ("robustcheck.wrappers", None),
    "AdversarialObservation": ("robustcheck.wrappers", "AdversarialObservation"),
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'robustcheck' has no attribute {name!r}")
    module, attr = _LAZY[name]
    mod = importlib.import_module(module)
    value = mod if attr is None else getattr(mod, attr)
    globals()[name] = value
    return value
