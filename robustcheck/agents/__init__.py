"""Bring your own agent: any MLP policy as a robustcheck agent, saved in one format.

``rc.agents`` converts foreign agents into :class:`MLPAgent`, whose checkpoint records
its own architecture (input parts and key order, normaliser statistics and their source,
actor layers, squashing and action bounds, critics) beside the weights, so loading needs
only the ``.safetensors`` file: no code, no pickle.

* :func:`from_sb3` converts a stable-baselines3 TD3/DDPG/SAC (or sb3-contrib TQC)
  ``MultiInputPolicy`` zip, optionally with its ``VecNormalize`` file, reading nothing
  by unpickling (the CLI: ``robustcheck import model.zip --env FetchReach-v4 --out
  agent.safetensors``).
* :func:`from_torch` wraps a torch actor on ``concat(s, g)``: an ``nn.Sequential`` MLP
  becomes an :class:`MLPAgent`.
* :func:`export_sb3` hands a fine-tuned SB3 conversion back as an SB3 zip: a copy of
  the original archive in which only the trained policy weights are replaced.
* :func:`save` writes any of these (and robustcheck's own :class:`~robustcheck.agent.GCAgent`)
  as a checkpoint; :func:`load` reads a checkpoint of either kind, or converts an SB3 zip.

Example:
    >>> import robustcheck as rc
    >>> from torch import nn
    >>> net = nn.Sequential(nn.Linear(13, 64), nn.ReLU(), nn.Linear(64, 4), nn.Tanh())
    >>> agent = rc.agents.from_torch(net, obs_dim=10, goal_dim=3)
    >>> rc.agents.save(agent, "mine.safetensors", env_id="FetchReach-v4")  # doctest: +SKIP
    PosixPath('mine.safetensors')
    >>> rc.agents.load("mine.safetensors").agent.describe()["actor"]  # doctest: +SKIP
    '13→64→4 (ReLU; output tanh)'
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from robustcheck import checkpoint as _checkpoint
from robustcheck.agent import GCAgent, LoadedAgent
from robustcheck.agents.export import export_sb3
from robustcheck.agents.sb3 import (
    ACHIEVED_GOAL_START,
    ALGOS,
    SB3_KEYS,
    VecNormalizeStats,
    from_sb3,
    read_vecnormalize,
    read_zip,
    sb3_layout,
    sb3_policy_tensors,
)
from robustcheck.agents.torchnet import TorchAgent, from_torch, to_mlp
from robustcheck.envs import bare_id, check_env_id, goal_task
from robustcheck.errors import UsageError, not_a_file
from robustcheck.mlp import (
    ACTIVATIONS,
    InputPart,
    MLPAgent,
    PartNormalizer,
    default_inputs,
)
from robustcheck.paths import check_writable

__all__ = [
    "ACHIEVED_GOAL_START",
    "ACTIVATIONS",
    "ALGOS",
    "SB3_KEYS",
    "InputPart",
    "MLPAgent",
    "PartNormalizer",
    "TorchAgent",
    "VecNormalizeStats",
    "default_inputs",
    "export_sb3",
    "from_sb3",
    "from_torch",
    "is_sb3_zip",
    "load",
    "read_vecnormalize",
    "read_zip",
    "save",
    "sb3_layout",
    "sb3_policy_tensors",
    "to_mlp",
]

_VOLATILE = (
    "path",
    "sha256",
    "format",
    "tensor_sha256",
    "robustcheck_version",
    "stats_source",
    "vecnormalize",  # the file as given on this machine; ``source`` records its sha256
)
"""Metadata that describes one file or one evaluation, not the agent: never carried over."""


def is_sb3_zip(ref: str | Path) -> bool:
    """Whether ``ref`` names a stable-baselines3 model zip: a ``.zip`` path (existing or
    not), or an existing zip archive holding ``policy.pth`` whatever its name."""
    path = Path(ref)
    if path.suffix.lower() == ".zip":
        return True
    if not path.is_file():
        return False
    try:
        with open(path, "rb") as f:
            if f.read(2) != b"PK":
                return False
        with zipfile.ZipFile(path) as z:
            return "policy.pth" in z.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def check_out_path(path: str | Path, *, overwrite: bool = False, flag: str = "path") -> Path:
    """Refuse a checkpoint output path before any work: not ``.safetensors``, a
    directory, in a directory that is missing or takes no new file, or an existing file
    without ``overwrite``."""
    out = Path(path)
    if out.suffix != ".safetensors":
        raise UsageError(f"{flag} {out} must end in .safetensors (robustcheck's checkpoint format)")
    check_writable(out, flag)
    overwrite_hint = "--overwrite" if flag.startswith("--") else "overwrite=True"  # (CLI or API)
    if out.exists() and not overwrite:
        raise UsageError(f"{out} already exists: choose another path or pass {overwrite_hint}")
    return out


def save(
    agent: Any,
    path: str | Path,
    env_id: str | None = None,
    *,
    overwrite: bool = False,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Save an agent as a robustcheck checkpoint; returns the path.

    ``agent``: an :class:`MLPAgent` (e.g. from :func:`from_sb3`), a torch actor wrapped by
    :func:`from_torch`, a :class:`~robustcheck.agent.GCAgent`, or a
    :class:`~robustcheck.agent.LoadedAgent` of one (its metadata is kept). ``env_id``
    (default: the agent's metadata's) is recorded and the agent's dims are checked
    against it. An existing file is refused unless ``overwrite``; the file is written
    atomically. ``meta`` adds metadata (e.g. ``{"command": ...}``).

    Raises :class:`~robustcheck.errors.UsageError` for an agent that has no checkpoint
    form (:func:`to_mlp` says why), a missing or unknown env id, or a bad path.
    """
    base: dict[str, Any]
    if isinstance(agent, LoadedAgent):
        raw, base = agent.agent, dict(agent.meta)
    else:
        raw, base = agent, dict(getattr(agent, "meta", None) or {})
    env_id = env_id or base.get("env_id")
    if not env_id:
        raise UsageError("pass env_id=...: a checkpoint records the env its agent acts in")
    check_env_id(str(env_id))
    out = check_out_path(path, overwrite=overwrite)
    if not isinstance(raw, GCAgent):
        raw = to_mlp(raw)
    vec = goal_task(str(env_id))
    want, have = (
        (vec.obs_dim, vec.goal_dim, vec.action_dim),
        (raw.obs_dim, raw.goal_dim, raw.action_dim),
    )
    if want != have:
        raise UsageError(
            f"the agent's (obs, goal, action) dims are {have}, {env_id}'s are {want}: save it "
            "with the env it acts in"
        )
    bad = next((k for k, t in raw.state_dict().items() if not bool(t.isfinite().all())), None)
    if bad is not None:  # (its every action would be NaN: nothing to test, nothing to keep)
        raise UsageError(
            f"the agent's tensor {bad} holds NaN or inf: fix the model before saving it"
        )
    carried = {k: v for k, v in base.items() if k not in _VOLATILE}
    record: dict[str, Any] = {**carried, "env_id": str(env_id)}
    if isinstance(raw, MLPAgent):
        record["algo"] = raw.algo
        record.setdefault("name", raw.meta.get("name"))
    else:
        record.setdefault("algo", "unknown")
    record.update(meta or {})
    _checkpoint.save_agent(out, raw, record)
    return out


def load(
    path: str | Path,
    env_id: str | None = None,
    *,
    vecnormalize: str | Path | None = None,
    algo: str | None = None,
) -> LoadedAgent:
    """Load an agent file with its metadata (``path`` and ``sha256`` of the file as given).

    A ``.safetensors`` checkpoint of either kind loads as it is; an SB3 ``.zip`` is
    converted on the fly (:func:`from_sb3`: it needs ``env_id``, and takes
    ``vecnormalize`` and ``algo``). The agent's report name is the file's stem.
    """
    p = Path(path)
    if is_sb3_zip(p):
        if not p.is_file():
            raise UsageError(not_a_file(p, str(p), "give the path of a stable-baselines3 zip"))
        if env_id is None:
            raise UsageError(
                f"{p} is read as a stable-baselines3 zip: give the env id it was trained on "
                "(env_id=..., or --env ENV_ID on the command line) to convert it"
            )
        agent = from_sb3(p, env_id, algo, vecnormalize=vecnormalize)
        return LoadedAgent(agent, dict(agent.meta))
    given = [n for n, v in (("vecnormalize", vecnormalize), ("algo", algo)) if v is not None]
    if given:
        raise UsageError(
            f"{' and '.join(given)} apply to stable-baselines3 zips only, and {p} is not one"
        )
    agent, meta = _checkpoint.load_agent_file(p)
    recorded = meta.get("env_id")
    if env_id and recorded and bare_id(str(env_id)) != bare_id(str(recorded)):
        raise UsageError(  # (a checkpoint is not converted for an env: env_id would be unused)
            f"{p} is an agent of {recorded}, not {env_id}: drop env_id (it converts SB3 zips)"
        )
    return LoadedAgent(agent, {**meta, "name": p.stem})
