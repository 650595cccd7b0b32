"""Where robustcheck keeps what it can rebuild: datasets a fix collected or regenerated.

One directory, chosen by robustcheck and never by a file it reads: ``$ROBUSTCHECK_CACHE``
when set, else ``$XDG_CACHE_HOME/robustcheck``, else ``~/.cache/robustcheck``. Entries are
named by a digest of everything that determines their content, so a cached entry is
reused only where rebuilding it would give the same bytes, and deleting the directory
loses nothing but time.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

CACHE_ENV = "ROBUSTCHECK_CACHE"
"""Environment variable naming the cache directory (read, never written)."""


def cache_root() -> Path:
    """The cache directory (not created here)."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "robustcheck"


def digest(key: Mapping[str, Any]) -> str:
    """A short, stable digest of a JSON-able ``key`` (its canonical JSON's sha256).

    Example:
        >>> digest({"b": 1, "a": [2, 3]}) == digest({"a": [2, 3], "b": 1})
        True
    """
    text = json.dumps(key, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def entry(kind: str, label: str, key: Mapping[str, Any]) -> Path:
    """The cache path of one entry: ``<root>/<kind>/<label>-<digest(key)>`` (``label``
    made file-name safe; it is for people, the digest is what identifies the entry).

    Example:
        >>> entry("datasets", "FetchReach-v4 agent", {"seed": 0}).parent.name
        'datasets'
    """
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or kind
    return cache_root() / kind / f"{safe}-{digest(key)}"
