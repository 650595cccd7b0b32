"""robustcheck's pytest plugin. Light at import: torch and MuJoCo load only when a
fixture needs them. (Fixtures, assertions and reports land with the plugin issue.)"""

from __future__ import annotations

from typing import Any

from robustcheck.options import EVAL_OPTIONS


def pytest_addoption(parser: Any) -> None:
    group = parser.getgroup("robustcheck", "adversarial robustness of goal-conditioned agents")
    for opt in EVAL_OPTIONS:
        group.addoption(
            f"--robustcheck-{opt.name}",
            dest=f"robustcheck_{opt.dest}",
            default=None,
            type=opt.type,
            help=f"{opt.help} (default {opt.default})",
        )
        parser.addini(f"robustcheck_{opt.dest}", opt.help, default=None)


def pytest_configure(config: Any) -> None:
    config.addinivalue_line(
        "markers", "robustness(**defaults): per-test defaults for robustcheck evaluations"
    )
