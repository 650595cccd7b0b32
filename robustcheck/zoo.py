"""The agent zoo: trained checkpoints in ``agents/`` and their manifest.

``agents/manifest.json`` lists every agent by name (``<env id>/<algo>``, e.g.
``FetchReach-v4/ddpg``) with its file, the exact ``robustcheck collect`` /
``robustcheck train`` commands that made it, and its measured clean return.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from robustcheck.errors import UsageError

DEFAULT_AGENT = "FetchReach-v4/ddpg"
"""The embedded default: what ``robustcheck scan`` attacks with no arguments."""


def zoo_dir() -> Path:
    """``$ROBUSTCHECK_ZOO`` if set, else the repository's ``agents/``."""
    env = os.environ.get("ROBUSTCHECK_ZOO")
    return Path(env) if env else Path(__file__).resolve().parents[1] / "agents"


def manifest(root: Path | None = None) -> dict[str, dict[str, Any]]:
    """The zoo manifest: ``{name: entry}``."""
    path = (root or zoo_dir()) / "manifest.json"
    if not path.exists():
        return {}
    return json.loads(path.read_text())["agents"]


def write_manifest_entry(name: str, entry: dict[str, Any], root: Path | None = None) -> None:
    """Add or replace one manifest entry (atomically)."""
    root = root or zoo_dir()
    entries = manifest(root)
    entries[name] = entry
    _write_manifest(entries, root)


def _write_manifest(entries: dict[str, dict[str, Any]], root: Path) -> None:
    from robustcheck.checkpoint import atomic_write_bytes

    doc = {"agents": dict(sorted(entries.items()))}
    atomic_write_bytes(root / "manifest.json", (json.dumps(doc, indent=2) + "\n").encode())


def remove_from_zoo(name: str, root: Path | None = None) -> list[Path]:
    """Drop ``name`` from the manifest and delete its checkpoint, training logs and cached
    scan (git history keeps them); returns the deleted files.

    Refused for the embedded default (``robustcheck scan`` needs it) and for an agent that
    a hardened agent in the zoo was fixed from (its Table 3 baseline): remove that first.
    """
    from robustcheck.results import scan_path

    root = root or zoo_dir()
    entries = manifest(root)
    if name not in entries:
        raise UsageError(f"{name!r} is not in the zoo: `robustcheck zoo list` names them")
    if name == DEFAULT_AGENT:
        raise UsageError(
            f"{name} is the embedded default of `robustcheck scan` and cannot be removed: "
            "replace it instead (`robustcheck zoo add FetchReach-v4/ddpg NEW.safetensors`)"
        )
    children = sorted(n for n, e in entries.items() if (e.get("parent") or {}).get("name") == name)
    if children:
        raise UsageError(
            f"{name} is the parent of {', '.join(children)}: remove "
            f"{'that' if len(children) == 1 else 'those'} first (`robustcheck zoo remove NAME`)"
        )
    entry = entries.pop(name)
    _write_manifest(entries, root)
    ckpt = root / entry["file"]
    candidates = [ckpt, *(ckpt.with_name(ckpt.name + s) for s in (".log.csv", ".log.json"))]
    removed = []
    for path in [*candidates, scan_path(name, root)]:
        if path.is_file():
            path.unlink()
            removed.append(path)
    return removed


def resolve(name_or_path: str) -> tuple[Path, str]:
    """A zoo name or a checkpoint path → (file, display name)."""
    entries = manifest()
    if name_or_path in entries:
        return zoo_dir() / entries[name_or_path]["file"], name_or_path
    path = Path(name_or_path)
    if path.suffix == ".safetensors" or path.exists():
        return path, path.stem if path.exists() else name_or_path
    known = ", ".join(entries) or "(the zoo is empty)"
    raise UsageError(f"{name_or_path!r} is neither a zoo agent nor a file: zoo agents are {known}")


def load_agent_with_meta(name_or_path: str) -> tuple[Any, dict[str, Any]]:
    """Load a zoo agent or checkpoint file; returns ``(agent, metadata)``."""
    from robustcheck.checkpoint import load_agent_file

    path, name = resolve(name_or_path)
    agent, meta = load_agent_file(path)
    meta["name"] = name
    agent.meta = meta
    return agent, meta


def load_agent(name_or_path: str) -> Any:
    """Load a zoo agent (``"FetchReach-v4/ddpg"``) or a checkpoint path.

    Example:
        >>> import robustcheck as rc
        >>> agent = rc.load_agent("FetchReach-v4/ddpg")  # doctest: +SKIP
    """
    return load_agent_with_meta(name_or_path)[0]


def planned() -> dict[str, list[str]]:
    """The zoo robustcheck sets out to ship: ``plain``, every task × algorithm (with and
    without SimSR), and ``defended``, the paper's Table 3 pairs (``agents/make_zoo.sh`` and
    ``agents/make_defended.sh`` build them)."""
    from robustcheck.algos import ALGOS
    from robustcheck.envs import FETCH_ENV_IDS
    from robustcheck.results import paper_numbers

    return {
        "plain": [f"{env}/{algo}" for env in FETCH_ENV_IDS for algo in ALGOS],
        "defended": sorted(paper_numbers().get("table3", {})),
    }


def add_to_zoo(
    name: str, checkpoint: str | Path, *, seeds: list[int] | None = None, episodes: int = 10
) -> dict[str, Any]:
    """Measure a checkpoint's clean return (the paper's protocol: 5 seeds × 10 episodes)
    and record it in the manifest with the commands that made it."""
    from robustcheck.checkpoint import load_agent_file
    from robustcheck.evaluation import evaluate

    root = zoo_dir()
    path = Path(checkpoint).resolve()
    try:
        rel = path.relative_to(root.resolve())
    except ValueError:
        raise UsageError(f"{checkpoint} is not inside the zoo directory {root}") from None
    agent, meta = load_agent_file(path)
    seeds = seeds or [0, 1, 2, 3, 4]
    clean = evaluate(agent, meta["env_id"], None, episodes=episodes, seeds=seeds)
    recipe = (meta.get("dataset") or {}).get("recipe") or {}
    entry = {
        "file": str(rel),
        "env_id": meta["env_id"],
        "algo": meta["algo"],
        "seed": meta.get("train", {}).get("seed"),
        "sha256": meta["sha256"],
        "collect_command": recipe.get("command"),
        "train_command": meta.get("command"),
        "epochs": meta.get("epochs_done"),
        "critic": meta.get("critic"),
        "clean": {
            "mean": clean.mean,
            "std": clean.std,
            "success_rate": clean.success_rate,
            "seeds": seeds,
            "episodes": episodes,
            "command": f"robustcheck zoo add {name} {rel} --seeds {','.join(map(str, seeds))}",
        },
    }
    if "fix" in meta:  # hardened by `robustcheck fix`: its command, and the parent's recipe
        parent = meta.get("parent") or {}
        entry["fix_command"] = entry.pop("train_command")
        entry["fix_status"] = meta["fix"].get("status")
        entry["parent"] = {k: parent.get(k) for k in ("name", "sha256", "algo")}
        parent_entry = manifest(root).get(str(parent.get("name")), {})
        entry["train_command"] = parent_entry.get("train_command")
    write_manifest_entry(name, entry, root)
    return entry
