"""robustcheck's hypothesis settings profiles, registered without importing torch.

Two profiles for slow RL properties (each example runs real MuJoCo episodes):
``robustcheck`` (12 examples) and ``robustcheck-fast`` (4), both with no deadline,
derandomised when ``$CI`` is set, the ``too_slow`` and ``function_scoped_fixture``
health checks off and reproduction blobs printed. The pytest plugin registers them when
pytest starts (so ``pytest --hypothesis-profile robustcheck`` works with nothing
imported first); :mod:`robustcheck.strategies` registers them at import too.

Example:
    >>> from hypothesis import settings
    >>> register_profiles()
    >>> settings.get_profile("robustcheck-fast").max_examples
    4
"""

from __future__ import annotations

import os
from typing import Any

PROFILES: tuple[str, ...] = ("robustcheck", "robustcheck-fast")
"""The settings profiles :func:`register_profiles` registers."""

MAX_EXAMPLES = {"robustcheck": 12, "robustcheck-fast": 4}
"""Examples per property of each profile."""


def common_settings() -> dict[str, Any]:
    """The settings both profiles share (read ``$CI`` when called)."""
    from hypothesis import HealthCheck

    return dict(
        deadline=None,
        derandomize=bool(os.environ.get("CI")),
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
        print_blob=True,
    )


def register_profiles() -> None:
    """Register (not load) both profiles with hypothesis."""
    from hypothesis import settings

    common = common_settings()
    for name in PROFILES:
        settings.register_profile(name, max_examples=MAX_EXAMPLES[name], **common)
