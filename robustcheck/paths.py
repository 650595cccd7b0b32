"""Output paths checked before any work: one definition of "can this be written here".

A path that only fails when the file is finally written costs the user the whole run
(a scan, a fix, an hour of collection) and ends in a traceback. So every output is
tried up front: its directory must exist and be a directory, and a file must be
creatable in it (probed with a temporary file that is removed at once: permissions,
read-only mounts and pseudo-filesystems such as ``/proc`` all refuse it the same way).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from robustcheck.errors import UsageError


def check_writable(path: str | Path, flag: str, *, directory: bool = False) -> Path:
    """Refuse an output ``path`` (named by ``flag`` in the message) that cannot be
    written, with one line naming the fix; returns it as a :class:`Path`. A file path must
    not be a directory and its directory must exist; ``directory=True``: an output
    directory, made later with its parents, so its nearest existing ancestor must be a
    writable directory.

    Example:
        >>> check_writable("/proc/x.json", "--json")
        Traceback (most recent call last):
        ...
        robustcheck.errors.UsageError: cannot write /proc/x.json (--json): ...
    """
    out = Path(path)
    if directory:
        if out.exists() and not out.is_dir():
            raise UsageError(f"{flag} {out} is a file: give a directory")
        parent = next(p for p in (out, *out.parents) if p.exists())
    else:
        if out.is_dir():
            raise UsageError(f"{flag} {out} is a directory: give a file path")
        parent = out.parent
        if not parent.exists():
            raise UsageError(f"cannot write {out}: directory {parent} does not exist")
    if not parent.is_dir():
        raise UsageError(f"cannot write {out} ({flag}): {parent} is a file, not a directory")
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".robustcheck-probe-")
    except OSError as e:
        why = e.strerror or type(e).__name__
        raise UsageError(
            f"cannot write {out} ({flag}): no file can be made in {parent} ({why}); "
            "choose another path"
        ) from None
    os.close(fd)
    os.unlink(probe)
    return out
