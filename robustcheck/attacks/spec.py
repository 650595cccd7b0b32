"""Spec strings: ``scr-pgd(eps=0.1, target=state, neg=-s-g)`` ⇄ attack objects.

The same strings are used by the CLI, the pytest plugin, hypothesis strategies and the
reports; :func:`parse` is the inverse of ``str(attack)``.
"""

from __future__ import annotations

import re
from dataclasses import fields
from typing import Any

from robustcheck.attacks.base import Attack
from robustcheck.attacks.kinds import KINDS
from robustcheck.errors import UsageError

_SPEC = re.compile(r"^\s*([a-z][a-z0-9-]*)\s*(?:\((.*)\))?\s*$", re.IGNORECASE | re.DOTALL)
_ALIASES = {"clean": "none", "nature": "none", "worst-of": "worst"}


def _value(key: str, raw: str, default: Any) -> Any:
    raw = raw.strip()
    if key in ("random_start",):
        low = raw.lower()
        if low in ("true", "1", "yes"):
            return True
        if low in ("false", "0", "no"):
            return False
        raise UsageError(f"{key} must be true or false, got {raw!r}")
    if key == "steps":
        try:
            return int(raw)
        except ValueError:
            raise UsageError(f"steps must be an integer, got {raw!r}") from None
    if key in ("eps", "eps_goal", "step"):
        try:
            return float(raw)
        except ValueError:
            raise UsageError(f"{key} must be a number, got {raw!r}") from None
    return raw


def parse(spec: str | Attack) -> Attack:
    """Parse a spec string (an :class:`Attack` passes through).

    Example:
        >>> a = parse("scr-pgd(eps=0.1, target=state, neg=-s-g)")
        >>> str(a)
        'scr-pgd(eps=0.1, target=state, neg=-s-g)'
        >>> parse(str(a)) == a
        True
    """
    if isinstance(spec, Attack):
        return spec
    m = _SPEC.match(str(spec))
    if not m:
        raise UsageError(
            f"cannot parse attack spec {spec!r}: write it as kind(key=value, ...), "
            f"e.g. scr-pgd(eps=0.1, target=state, neg=-s-g)"
        )
    kind = _ALIASES.get(m.group(1).lower(), m.group(1).lower())
    cls = KINDS.get(kind)
    if cls is None:
        raise UsageError(f"unknown attack {m.group(1)!r}: choose one of {', '.join(KINDS)}")
    allowed = {f.name: f.default for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    body = (m.group(2) or "").strip()
    for part in filter(None, (p.strip() for p in body.split(","))):
        if "=" not in part:
            raise UsageError(f"attack spec {spec!r}: expected key=value, got {part!r}")
        key, raw = (x.strip() for x in part.split("=", 1))
        key = key.replace("-", "_").lower()
        if key not in allowed:
            raise UsageError(
                f"attack {kind!r} has no parameter {key!r}: it takes {', '.join(allowed)}"
            )
        kwargs[key] = _value(key, raw, allowed[key])
    return cls(**kwargs)


def parse_many(specs: str | list[str]) -> list[Attack]:
    """Parse a list of specs, or one string of specs separated by ``;``."""
    if isinstance(specs, str):
        specs = [s for s in specs.split(";") if s.strip()]
    return [parse(s) for s in specs]
