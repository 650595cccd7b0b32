"""Checkpoints: safetensors weights + JSON metadata, validated on load.

A checkpoint is one ``.safetensors`` file. Its header metadata holds a single JSON
document (key ``robustcheck``) with the env id, dims, algorithm, training and dataset
recipes, the robustcheck version, and the sha256 of the tensor payload, so a truncated
or edited file is refused. Nothing is ever unpickled: a pickle (or a torch ``.pt``)
handed in as a checkpoint is recognised and refused with a clear message.

Two kinds of agent share the format. A :class:`~robustcheck.agent.GCAgent` (the paper's
fixed 256-unit architecture) is identified by the absence of an ``architecture`` entry;
an :class:`~robustcheck.mlp.MLPAgent` (any MLP policy: an imported SB3 model, a
torch ``nn.Sequential``) records its whole architecture there as JSON (input parts,
normaliser, actor layers, squashing and action bounds, critics), so loading it needs the
file alone.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load, save

from robustcheck import __version__
from robustcheck.agent import GCAgent
from robustcheck.envs import check_env_id
from robustcheck.errors import CheckpointError
from robustcheck.mlp import ARCH_KIND, MLPAgent

FORMAT = "robustcheck-agent/1"

_UMASK = os.umask(0)
os.umask(_UMASK)  # read once: files are written with the user's usual permissions


def _meta_digest(meta: dict[str, Any]) -> str:
    """sha256 of the metadata (canonical JSON, without its own digest): with
    ``tensor_sha256`` inside it, one check covers weights and metadata alike."""
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _tensor_digest(tensors: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().contiguous().cpu()
        h.update(name.encode())
        h.update(str(t.dtype).encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def file_sha256(path: str | os.PathLike[str]) -> str:
    """sha256 of a whole file (what reports record to identify an agent)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file + rename: readers never see a partial file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; an output is an ordinary file
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_tensors(
    path: str | os.PathLike[str], tensors: dict[str, torch.Tensor], meta: dict
) -> None:
    """Atomically write ``tensors`` and JSON ``meta`` (sha256 of the tensors added)."""
    tensors = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
    meta = {**meta, "format": FORMAT, "tensor_sha256": _tensor_digest(tensors)}
    meta["meta_sha256"] = _meta_digest(meta)
    atomic_write_bytes(path, save(tensors, metadata={"robustcheck": json.dumps(meta)}))


def _sniff(path: Path, head: bytes) -> None:
    """Name what a non-safetensors file is (never by unpickling it)."""
    if (head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05")) or head[
        :2
    ] == b"PK":
        kind = "a pickle" if head[:1] == b"\x80" else "a zip archive (torch.save / SB3 .zip)"
        hint = (
            " For a stable-baselines3 zip, convert it: `robustcheck import MODEL.zip --env "
            "ENV_ID --out agent.safetensors` (or pass it with its env id; "
            "`robustcheck.agents.from_sb3`)."
            if head[:2] == b"PK"
            else ""
        )
        raise CheckpointError(
            f"{path} is {kind}, not a robustcheck checkpoint: robustcheck never unpickles "
            f"files. Save agents with robustcheck (safetensors).{hint}"
        )
    other = next((k for magic, k in _OTHER_FILES if head.lstrip()[: len(magic)] == magic), None)
    if other:  # (a report or a plot given as the agent)
        raise CheckpointError(
            f"{path} is {other}, not a robustcheck checkpoint: give a .safetensors agent, a zoo "
            "name or an SB3 zip"
        )


_OTHER_FILES = ((b"\x89PNG", "a PNG image"), (b"{", "JSON"), (b"[", "JSON"), (b"#", "text"))
"""Leading bytes of files a user may pass as an agent by mistake."""


def load_tensors(path: str | os.PathLike[str]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read and validate a checkpoint written by :func:`save_tensors`."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(
            f"{path} is a directory, not a checkpoint: give the .safetensors file (or an SB3 "
            ".zip) in it"
        )
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist (give a zoo name or a path)")
    data = path.read_bytes()
    # A safetensors file is an 8-byte header length and then a JSON header ("{").
    if data[8:9] != b"{":
        _sniff(path, data[:8])
    if len(data) <= 8:  # (not even a header after its length)
        raise CheckpointError(f"{path} is truncated ({len(data)} bytes): re-save or re-download it")
    (header_len,) = struct.unpack("<Q", data[:8])
    if header_len > len(data) - 8:
        raise CheckpointError(
            f"{path} is truncated or not a safetensors file (its first 8 bytes announce a "
            f"{header_len}-byte header; {len(data) - 8} bytes follow): re-save or re-download it"
        )
    try:
        header = json.loads(data[8 : 8 + header_len])
        tensors = load(data)
    except (SafetensorError, ValueError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{path} is not a valid safetensors file ({e}): re-save it") from None
    raw_meta = (header.get("__metadata__") or {}).get("robustcheck")
    if raw_meta is None:
        raise CheckpointError(
            f"{path} is a safetensors file without robustcheck metadata: save agents with "
            "robustcheck.checkpoint.save_agent"
        )
    try:
        meta = json.loads(raw_meta)
    except ValueError:
        raise CheckpointError(f"{path} has malformed robustcheck metadata: re-save it") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path} has robustcheck metadata that is not an object: re-save it")
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path} has format {meta.get('format')!r}, expected {FORMAT!r}")
    if _tensor_digest(tensors) != meta.get("tensor_sha256"):
        raise CheckpointError(
            f"{path} failed its integrity check (weights do not match the recorded sha256): "
            "the file was modified or corrupted; re-train or re-download it"
        )
    # files written before the metadata digest existed carry none: their metadata is
    # marked unverified, and nothing is written where it points (see fix's dataset lookup)
    if "meta_sha256" in meta:
        if meta["meta_sha256"] != _meta_digest(meta):
            raise CheckpointError(
                f"{path} failed its integrity check (its metadata was edited after it was "
                "saved): re-train or re-download it"
            )
        meta["meta_verified"] = True
    else:
        meta["meta_verified"] = False
    return tensors, meta


def check_meta(meta: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """The fields an agent is built from, checked for type and range (a
    :class:`CheckpointError` naming the field)."""
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise CheckpointError(f"{path} metadata lacks {', '.join(missing)}: re-save it")
    for key in ("env_id", "algo"):
        if not isinstance(meta[key], str) or not meta[key]:
            raise CheckpointError(f"{path} metadata {key} must be a name, got {meta[key]!r}")
    for key in ("obs_dim", "goal_dim", "action_dim"):
        value = meta[key]
        if not isinstance(value, int) or isinstance(value, bool) or not 0 < value <= 100_000:
            raise CheckpointError(
                f"{path} metadata {key} must be a positive integer, got {value!r}: re-save it"
            )
    if meta.get("finished") is False:
        raise CheckpointError(
            f"{path} is an unfinished training (stopped after {meta.get('epochs_done')} "
            "epoch(s)): continue it with the same `robustcheck train` command and --resume"
        )


TRAINER_PREFIX = "trainer."
"""Tensors of the networks only the training algorithm uses (GoFAR's value and
discriminator), kept so ``robustcheck fix`` can warm-start them; ignored by the agent."""


def save_agent(
    path: str | os.PathLike[str],
    agent: Any,
    meta: dict,
    trainer: dict[str, torch.Tensor] | None = None,
) -> None:
    """Save a :class:`~robustcheck.agent.GCAgent` or an
    :class:`~robustcheck.mlp.MLPAgent` (its ``architecture`` recorded) with its
    metadata (and ``trainer`` tensors, stored under :data:`TRAINER_PREFIX`)."""
    if isinstance(agent, MLPAgent):
        has_critic = len(agent.critics) > 0
        extra: dict[str, Any] = {"architecture": agent.architecture()}
        if agent.meta.get("critic"):
            extra["critic"] = agent.meta["critic"]
    else:
        has_critic, extra = agent.critic is not None, {}
    meta = {
        "obs_dim": agent.obs_dim,
        "goal_dim": agent.goal_dim,
        "action_dim": agent.action_dim,
        "has_critic": has_critic,
        "robustcheck_version": __version__,
        **extra,
        **meta,
    }
    tensors = dict(agent.state_dict())
    tensors.update({TRAINER_PREFIX + k: v for k, v in (trainer or {}).items()})
    save_tensors(path, tensors, meta)


def load_trainer_tensors(path: str | os.PathLike[str]) -> dict[str, torch.Tensor]:
    """The training algorithm's own networks stored in a checkpoint (may be empty)."""
    tensors, _ = load_tensors(path)
    n = len(TRAINER_PREFIX)
    return {k[n:]: v for k, v in tensors.items() if k.startswith(TRAINER_PREFIX)}


REQUIRED_META = ("env_id", "obs_dim", "goal_dim", "action_dim", "algo")


def load_agent_file(path: str | os.PathLike[str]) -> tuple[Any, dict[str, Any]]:
    """Load a checkpoint into a :class:`~robustcheck.agent.GCAgent` or, when it records an
    ``architecture``, an :class:`~robustcheck.mlp.MLPAgent`; returns (agent, meta)
    with ``meta["path"]`` and ``meta["sha256"]`` (of the file) added."""
    tensors, meta = load_tensors(path)
    check_meta(meta, path)
    check_env_id(meta["env_id"])
    tensors = {k: v for k, v in tensors.items() if not k.startswith(TRAINER_PREFIX)}
    if "architecture" in meta:
        arch = meta["architecture"]
        if not isinstance(arch, dict) or arch.get("kind") != ARCH_KIND:
            kind = arch.get("kind") if isinstance(arch, dict) else arch
            raise CheckpointError(
                f"{path} describes an agent of kind {kind!r}, this robustcheck loads "
                f"{ARCH_KIND!r} agents: upgrade robustcheck"
            )
        try:
            dims = int(meta["obs_dim"]), int(meta["goal_dim"]), int(meta["action_dim"])
        except (TypeError, ValueError):
            raise CheckpointError(f"{path} metadata has malformed dims: re-save it") from None
        mlp = MLPAgent.from_architecture(
            arch,
            tensors,
            obs_dim=dims[0],
            goal_dim=dims[1],
            action_dim=dims[2],
            algo=str(meta["algo"]),
            meta={k: meta[k] for k in ("name", "critic") if meta.get(k)},
            what=str(path),
        )
        meta["path"] = str(path)
        meta["sha256"] = file_sha256(path)
        mlp.meta.update(path=meta["path"], sha256=meta["sha256"], env_id=meta["env_id"])
        return mlp, meta
    agent = GCAgent(
        int(meta["obs_dim"]),
        int(meta["goal_dim"]),
        int(meta["action_dim"]),
        critic=bool(meta.get("has_critic", True)),
    )
    try:
        agent.load_state_dict(tensors, strict=True)
    except RuntimeError as e:
        # torch's first line names no tensor; its details (one line each) do
        lines = [x.strip() for x in str(e).splitlines()[1:] if x.strip()]
        detail = "; ".join(lines)[:300] or (str(e).splitlines() or ["shape mismatch"])[0]
        raise CheckpointError(
            f"{path}: weights do not fit the agent its metadata describes ({detail})"
        ) from None
    agent.eval()
    meta["path"] = str(path)
    meta["sha256"] = file_sha256(path)
    return agent, meta
