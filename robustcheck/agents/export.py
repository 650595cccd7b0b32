"""A fine-tuned agent handed back in its own format: :func:`export_sb3` writes a copy of the
stable-baselines3 zip it came from with the new weights, which ``SAC.load`` /
``TD3.load`` (``DDPG``, sb3-contrib's ``TQC``) load and run like any model.

What is written:

* every entry of the original archive byte for byte (``data``, the optimiser states,
  ``pytorch_variables.pth``, the version, system info: same names, order, dates and
  compression), except ``policy.pth``;
* ``policy.pth``: the original state dict, same keys in the same order and dtypes, in which
  only the tensors robustcheck trained are replaced (actor layers, critics: those of
  :func:`~robustcheck.agents.sb3.sb3_policy_tensors` whose values changed). SAC's and
  TQC's ``actor.log_std`` head (exploration noise, not the deterministic policy) is kept.
* **Target networks follow the new weights**: ``critic_target.*`` (and TD3's
  ``actor_target.*``) are set to the new online weights wherever those changed, as SB3
  itself initialises them. Kept stale, they would pull a continued SB3 training back
  toward the policy the fix replaced.

Nothing is unpickled: ``policy.pth`` is read with ``torch.load(weights_only=True)``
(tensors only) and written with ``torch.save``; every other entry is copied unread.

**Normalisation is not part of the zip.** An input trained behind ``VecNormalize`` keeps
its statistics through a fix (the agent's normaliser is never refitted), so the exported
zip runs with the input's own ``.pkl`` (:func:`load_hint` says so). An input without
one had its ``norm``-space ε measured in statistics of its clean rollouts before the
fix, which the hardened checkpoint records but a zip cannot carry: a scan of the
exported zip measures ε in statistics re-measured from its own clean rollouts.
"""

from __future__ import annotations

import io
import re
import zipfile
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from robustcheck.agent import LoadedAgent
from robustcheck.agents.sb3 import (
    _FAMILY,
    _FAMILY_NAME,
    _key_order,
    _read_entry,
    check_algorithm,
    read_zip,
    sb3_layout,
    sb3_policy_tensors,
)
from robustcheck.checkpoint import atomic_write_bytes
from robustcheck.errors import UsageError
from robustcheck.mlp import MLPAgent
from robustcheck.paths import check_writable

POLICY_ENTRY = "policy.pth"
"""The zip entry holding the policy's state dict."""


def _target_name(key: str) -> str | None:
    """The target network's copy of an online tensor (``critic.qf0.2.weight`` →
    ``critic_target.qf0.2.weight``, TD3's ``actor.mu.0.bias`` →
    ``actor_target.mu.0.bias``); ``None`` for SAC's actor (it has no target)."""
    if key.startswith("critic."):
        return "critic_target." + key[len("critic.") :]
    if re.match(r"actor\.mu\.\d+\.", key):
        return "actor_target." + key[len("actor.") :]
    return None


def export_sb3(
    original_zip: str | Path,
    agent: MLPAgent | LoadedAgent,
    out_zip: str | Path,
    *,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Write ``agent``'s weights into a copy of ``original_zip`` at ``out_zip`` (see the
    module docstring for exactly what changes); returns a summary: ``out``, ``replaced``
    (the policy tensors given new values), ``targets`` (target tensors set to them) and
    ``kept`` (entries copied byte for byte).

    ``agent`` is the zip's own conversion (:func:`~robustcheck.agents.from_sb3`) after
    fine-tuning, e.g. ``robustcheck fix``'s hardened checkpoint loaded with
    :func:`~robustcheck.agents.load`: its layers must have the zip's names and shapes and
    its inputs the zip's observation key order. The output is written atomically; an
    existing file is refused unless ``overwrite``, and so is the original itself.

    Raises :class:`~robustcheck.errors.UsageError` for an agent that does not fit the
    zip, and :class:`~robustcheck.errors.CheckpointError` for a file that is not an SB3
    zip.

    Example:
        >>> hardened = rc.agents.load("hardened.safetensors").agent  # doctest: +SKIP
        >>> export_sb3("model.zip", hardened, "hardened.zip")["replaced"][:2]  # doctest: +SKIP
        ['actor.latent_pi.0.weight', 'actor.latent_pi.0.bias']
        >>> SAC.load("hardened.zip").predict(obs, deterministic=True)  # doctest: +SKIP
    """
    raw = agent.agent if isinstance(agent, LoadedAgent) else agent
    if not isinstance(raw, MLPAgent):
        raise UsageError(
            f"a {type(raw).__name__} has no stable-baselines3 form: export the MLP agent "
            "converted from the zip (robustcheck.agents.from_sb3, or its fixed checkpoint)"
        )
    src, out = Path(original_zip), Path(out_zip)
    if out.suffix.lower() != ".zip":
        raise UsageError(f"{out} must end in .zip (a stable-baselines3 model file)")
    same = out.resolve() == src.resolve() or (out.exists() and src.exists() and out.samefile(src))
    if same:
        raise UsageError(f"{out} is the original zip: write the export to another path")
    check_writable(out, "the export")
    if out.exists() and not overwrite:
        raise UsageError(f"{out} already exists: choose another path or pass overwrite=True")
    zipped = read_zip(src)
    check_algorithm(zipped.data, str(src))  # a PPO zip: named, not "no actor weights"
    state = zipped.state
    keys = _key_order(zipped.data, src)
    have = tuple(p.key for p in raw.inputs)
    if have != keys:
        raise UsageError(
            f"the agent takes {list(have)}, {src.name}'s policy {list(keys)}: export the "
            "agent converted from this zip"
        )
    layout = sb3_layout(state)
    family = _FAMILY.get(raw.algo)
    if family is not None and family != layout:
        raise UsageError(
            f"the agent is a {_FAMILY_NAME[family]} policy and {src.name} a "
            f"{_FAMILY_NAME[layout]} one: export the agent converted from this zip"
        )
    new = sb3_policy_tensors(raw, layout)
    misfit = [
        k for k, v in new.items() if k not in state or tuple(state[k].shape) != tuple(v.shape)
    ]
    if misfit:
        k = misfit[0]
        shape = tuple(state[k].shape) if k in state else "absent"
        raise UsageError(
            f"the agent's {k} {tuple(new[k].shape)} does not fit {src.name} ({shape}): export "
            "the agent converted from this zip"
        )
    policy: OrderedDict[str, torch.Tensor] = OrderedDict(state)
    replaced, targets = [], []
    for k, v in new.items():
        old = state[k]
        if torch.equal(v.to(old.dtype), old):
            continue
        policy[k] = v.to(old.dtype).contiguous()
        replaced.append(k)
        t = _target_name(k)
        if t is not None and t in state and state[t].shape == old.shape:
            policy[t] = v.to(state[t].dtype).contiguous().clone()
            targets.append(t)
    buf = io.BytesIO()
    torch.save(policy, buf)
    payload = buf.getvalue()
    kept = []
    mem = io.BytesIO()
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(mem, "w") as zout:
        for info in zin.infolist():
            data = (
                payload if info.filename == POLICY_ENTRY else _read_entry(zin, info.filename, src)
            )
            copy = zipfile.ZipInfo(info.filename, date_time=info.date_time)
            copy.compress_type = info.compress_type
            copy.external_attr, copy.create_system = info.external_attr, info.create_system
            copy.comment, copy.extra = info.comment, info.extra
            zout.writestr(copy, data)
            if info.filename != POLICY_ENTRY:
                kept.append(info.filename)
        zout.comment = zin.comment
    atomic_write_bytes(out, mem.getvalue())
    return {"out": str(out), "replaced": replaced, "targets": targets, "kept": kept}


def _count(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


def describe_export(summary: Mapping[str, Any]) -> str:
    """What an :func:`export_sb3` ``summary`` changed, counted by kind: the online actor
    and critic tensors given new values, the target-network copies set to them
    (``critic_target.*``, TD3's ``actor_target.*``) and the entries copied unread.

    Example:
        >>> print(describe_export({"replaced": ["actor.mu.weight", "critic.qf0.0.weight"],
        ...     "targets": ["critic_target.qf0.0.weight"], "kept": ["data"]}))
        ... # doctest: +NORMALIZE_WHITESPACE
        1 actor and 1 critic tensors replaced, 1 target-network tensor set to them,
        1 other entry copied byte for byte
    """
    replaced = list(summary["replaced"])
    actor = sum(k.startswith("actor.") for k in replaced)
    targets = len(summary["targets"])
    return (
        f"{actor} actor and {len(replaced) - actor} critic tensors replaced, "
        f"{_count(targets, 'target-network tensor', 'target-network tensors')} set to them, "
        f"{_count(len(summary['kept']), 'other entry', 'other entries')} copied byte for byte"
    )


def load_hint(vecnormalize: str | Path | None = None) -> str:
    """How SB3 runs an exported zip: ``SAC.load`` / ``TD3.load``, and, for an input
    trained behind ``VecNormalize`` (``vecnormalize``: its file), with that same file:
    the zip does not hold the statistics, and the fix left them unchanged.

    Example:
        >>> print(load_hint("vn.pkl"))  # doctest: +NORMALIZE_WHITESPACE
        stable-baselines3: SAC.load / TD3.load it, with VecNormalize.load('vn.pkl', venv)
        for its observations (the input's statistics: the fix left them unchanged)
    """
    hint = "stable-baselines3: SAC.load / TD3.load it"
    if vecnormalize is None:
        return hint
    return (
        f"{hint}, with VecNormalize.load({str(vecnormalize)!r}, venv) for its observations "
        "(the input's statistics: the fix left them unchanged)"
    )
