"""The data a fix fine-tunes on, for any agent (:func:`fine_tuning_data`).

In order: the dataset the user names (a directory or a Minari id); the agent's own noisy
rollouts when asked for (``rollouts=N``); the dataset the agent's checkpoint records,
where it exists; that dataset regenerated from its recorded ``collect`` recipe; and, for
an agent that records no data (one robustcheck did not train), its own rollouts.

Whatever robustcheck builds goes to its cache (:mod:`robustcheck.cache`), under a digest
of everything that determines the data, and is reused by the next fix that would build
the same bytes: never to a path a checkpoint names.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from filelock import FileLock

from robustcheck import cache
from robustcheck.agent import LoadedAgent
from robustcheck.data.collect import collect, recipe
from robustcheck.data.dataset import dataset_info, resolve_dataset, save_dataset
from robustcheck.errors import UsageError
from robustcheck.zoo import Zoo

ROLLOUT_EPISODES = 1000
"""Episodes of the agent's own rollouts a fix collects when nothing else is given (as the
zoo's FetchReach dataset size: 50 000 transitions on FetchReach)."""
ROLLOUT_NOISE = 0.2
"""Std of the Gaussian noise on the agent's actions in those rollouts (action units):
exploration around the policy being fine-tuned, as DDPG+HER collects."""
DATA_FORMAT = 1
"""Bumped when collection changes what a cached entry holds (old entries are then
never reused)."""
RECIPE_KEYS = ("env_id", "episodes", "expert_fraction", "seed")
"""What a recorded recipe must hold to be regenerated."""
EXPLORE_KEYS = ("expert_noise", "expert_random")
"""Recipe keys present only in datasets whose expert explored (``collect --expert-noise``)."""


@dataclass(frozen=True)
class FixData:
    """Where a fix's fine-tuning data is and where it came from."""

    path: Path
    """The dataset directory."""
    origin: str
    """``given``, ``recorded``, ``regenerated`` or ``rollouts``."""
    note: str
    """One line saying what the data is (printed, and recorded in the hardened agent)."""
    recipe: Mapping[str, Any] = field(default_factory=dict)
    """How it was made, for the data robustcheck built."""

    def provenance(self) -> dict[str, Any]:
        """What the hardened agent records of its data."""
        out: dict[str, Any] = {"path": str(self.path), "origin": self.origin, "note": self.note}
        if self.recipe:
            out["recipe"] = dict(self.recipe)
        return out


def weights_digest(agent: LoadedAgent) -> str:
    """sha256 of the agent's tensors (names, dtypes, shapes, values): what identifies the
    policy behind its rollouts, file-backed or not."""
    h = hashlib.sha256()
    sd = agent.agent.state_dict() if hasattr(agent.agent, "state_dict") else {}
    for name, t in sd.items():
        t = t.detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def check_rollout_settings(episodes: int | None, noise: float) -> None:
    """Bad ``--rollouts``/``--rollout-noise`` as a one-line error, before any work."""
    if episodes is not None and (isinstance(episodes, bool) or int(episodes) < 1):
        raise UsageError(f"--rollouts must be at least 1 episode, got {episodes}")
    if not (noise == noise and 0.0 <= noise < float("inf")):
        raise UsageError(f"--rollout-noise must be a finite number ≥ 0, got {noise}")


def check_source(dataset: str | None, rollouts: int | None) -> None:
    """Fine-tuning data named once, and a given dataset that is there (a directory or a
    Minari id), or a :class:`UsageError`: what a fix checks before any evaluation."""
    if dataset and rollouts is not None:
        raise UsageError("--dataset and --rollouts both name the fine-tuning data: give one")
    if dataset:
        resolve_dataset(dataset)


def fine_tuning_data(
    parent: LoadedAgent,
    env_id: str,
    *,
    env_kwargs: Mapping[str, Any] | None = None,
    dataset: str | None = None,
    rollouts: int | None = None,
    noise: float = ROLLOUT_NOISE,
    seed: int = 0,
    zoo: Zoo | None = None,
    say: Callable[[str], None] = print,
    progress: Callable[[int, int], None] | None = None,
    workers: int | None = None,
) -> FixData:
    """The fine-tuning data of ``parent`` on ``env_id`` (see the module docstring for the
    order); rollouts run on ``env_id`` made with ``env_kwargs``. ``progress(done,
    total)`` follows a collection, in episodes.

    Raises :class:`~robustcheck.errors.UsageError` for a ``dataset`` that does not exist,
    or ``dataset`` and ``rollouts`` given together."""
    check_rollout_settings(rollouts, noise)
    check_source(dataset, rollouts)
    if dataset:
        path = resolve_dataset(dataset)
        own = dataset_info(path).get("robustcheck_recipe") or {}  # (none: a foreign dataset)
        return FixData(path, "given", f"the dataset {dataset}", own)
    if rollouts is None:
        found = _recorded(parent, zoo or Zoo.discover(), say, progress, workers)
        if found is not None:
            return found
        rollouts = ROLLOUT_EPISODES
        say(
            f"{parent.name} records no training data: fine-tuning on {rollouts} of its own "
            f"rollouts (pass --dataset to use other data)"
        )
    return _rollouts(parent, env_id, env_kwargs, rollouts, noise, seed, say, progress, workers)


def find_recorded(parent: LoadedAgent, zoo: Zoo) -> Path | None:
    """The dataset the checkpoint records, where it is on this machine: its path as
    recorded, beside each zoo directory (zoo manifests name paths from the repository
    root), or where it was when the agent trained (another working directory); ``None``
    when it records none or it is in none of those places."""
    info = parent.meta.get("dataset") or {}
    if not info.get("path"):
        return None
    path = Path(info["path"])
    beside = [] if path.is_absolute() else [d.path.parent / path for d in zoo.dirs]
    candidates = [path, *beside]
    if info.get("resolved"):
        candidates.append(Path(info["resolved"]))
    return next((c for c in candidates if c.exists()), None)


def check_recorded(parent: LoadedAgent, zoo: Zoo) -> None:
    """A :class:`UsageError` when the agent's recorded training data (the fine-tuning data
    when none is given) is not on this machine and no recipe can regenerate it: what a
    fix checks before its first evaluation, not minutes into it."""
    info = parent.meta.get("dataset") or {}
    rec = dict(info.get("recipe") or {})
    if (not info.get("path") and not rec) or find_recorded(parent, zoo) is not None:
        return
    if any(k not in rec for k in RECIPE_KEYS) or rec.get("agent"):
        raise UsageError(
            f"{parent.name}'s dataset {info.get('path')} is missing and its metadata has no "
            "recipe to regenerate it: pass --dataset (or --rollouts N: its own rollouts)"
        )


def _recorded(
    parent: LoadedAgent,
    zoo: Zoo,
    say: Callable[[str], None],
    progress: Callable[[int, int], None] | None,
    workers: int | None,
) -> FixData | None:
    """The dataset the checkpoint records (a zoo recipe's relative path is taken beside
    each zoo directory too, since zoo manifests name paths from the repository root), or
    that dataset regenerated into the cache from its recipe; ``None`` when it records
    none."""
    meta = parent.meta
    info = meta.get("dataset") or {}
    rec = dict(info.get("recipe") or {})
    if not info.get("path") and not rec:
        return None
    found = find_recorded(parent, zoo)
    if found is not None:
        return FixData(found, "recorded", f"its training data {found}")
    check_recorded(parent, zoo)
    made = {k: rec.get(k) for k in (*RECIPE_KEYS, "env_kwargs")}
    made |= {k: rec[k] for k in EXPLORE_KEYS if k in rec}  # (older entries' keys unchanged)
    key = {"recipe": made, "v": DATA_FORMAT}
    path = cache.entry("datasets", f"{rec['env_id']}-{rec.get('policy', 'data')}", key)
    note = f"its training data, regenerated from the recorded recipe ({rec.get('command')})"

    def build() -> None:
        say(
            f"{parent.name}'s dataset {info.get('path')} is missing: regenerating it from its "
            f"recipe ({rec.get('command')}) into {path}"
        )
        total = int(rec["episodes"])
        eps = collect(
            rec["env_id"],
            total,
            expert_fraction=float(rec["expert_fraction"]),
            seed=int(rec["seed"]),
            env_kwargs=rec.get("env_kwargs"),
            expert_noise=float(rec.get("expert_noise", 0.0)),
            expert_random=float(rec.get("expert_random", 0.0)),
            workers=workers,
            progress=_counter(progress, total),
        )
        save_dataset(path, eps, rec["env_id"], recipe=rec)

    _cached(path, build, say)
    return FixData(path, "regenerated", note, rec)


def _rollouts(
    parent: LoadedAgent,
    env_id: str,
    env_kwargs: Mapping[str, Any] | None,
    episodes: int,
    noise: float,
    seed: int,
    say: Callable[[str], None],
    progress: Callable[[int, int], None] | None,
    workers: int | None,
) -> FixData:
    """``episodes`` of the agent's own rollouts with ``N(0, noise²)`` on its actions,
    seeded, cached under the digest of its weights and these settings. (Relabelled with
    HER at training time, as every dataset is.)"""
    env_kwargs = dict(env_kwargs) if env_kwargs else None
    weights = weights_digest(parent)
    rec = recipe(env_id, episodes, 0.0, seed, env_kwargs=env_kwargs, agent=parent.name, noise=noise)
    rec["agent_weights_sha256"] = weights
    key = {"rollouts": rec, "v": DATA_FORMAT}
    path = cache.entry("datasets", f"{env_id}-{parent.name}-rollouts", key)
    note = (
        f"{episodes} rollouts of {parent.name} itself with N(0, {noise:g}²) action noise "
        f"(seed {seed}), relabelled with HER"
    )

    def build() -> None:
        say(f"collecting {episodes} noisy rollouts of {parent.name} into {path}")
        eps = collect(
            env_id,
            episodes,
            seed=seed,
            policy=parent,
            noise=noise,
            env_kwargs=env_kwargs,
            workers=workers,
            progress=_counter(progress, episodes),
        )
        save_dataset(path, eps, env_id, recipe=rec)

    _cached(path, build, say)
    return FixData(path, "rollouts", note, rec)


def _cached(path: Path, build: Callable[[], None], say: Callable[[str], None]) -> None:
    """Build the cache entry at ``path`` once: a second process waits for the first
    (a lock beside it) and reuses what it wrote; the write itself is atomic."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(path) + ".lock"):
        if path.exists():
            say(f"reusing the cached dataset {path}")
            return
        build()


def _counter(
    progress: Callable[[int, int], None] | None, total: int
) -> Callable[[int], None] | None:
    """collect's ``progress(k)`` (k more episodes) as ``progress(done, total)``."""
    if progress is None:
        return None
    done = 0

    def tick(k: int) -> None:
        nonlocal done
        done += k
        progress(done, total)

    return tick
