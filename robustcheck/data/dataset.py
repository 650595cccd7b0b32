"""Offline datasets in Minari's format.

robustcheck writes its datasets with ``minari.create_dataset_from_buffers`` (no jax
needed) and reads any Minari dataset whose observations are Fetch-shaped dicts
(``observation`` / ``achieved_goal`` / ``desired_goal``). In memory a dataset is a
:class:`Transitions` of equal-length episodes, what the HER sampler draws from.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from robustcheck.envs import Episodes, import_gym
from robustcheck.errors import UsageError

KEYS = ("observation", "achieved_goal", "desired_goal")


class Transitions(NamedTuple):
    """``N`` episodes of ``T`` steps: obs/ag have ``T + 1`` entries, g and actions ``T``."""

    obs: np.ndarray  # (N, T + 1, obs_dim)
    ag: np.ndarray  # (N, T + 1, goal_dim)
    g: np.ndarray  # (N, T, goal_dim)
    actions: np.ndarray  # (N, T, action_dim)

    @property
    def n_episodes(self) -> int:
        return int(self.obs.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[1])

    @classmethod
    def from_episodes(cls, ep: Episodes) -> Transitions:
        T = ep.actions.shape[1]
        g = np.repeat(ep.goal[:, None], T, axis=1)
        return cls(ep.obs, ep.achieved_goal, g, ep.actions)


@contextmanager
def _datasets_root(root: Path):
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def save_dataset(
    path: str | os.PathLike[str],
    episodes: Episodes,
    env_id: str,
    *,
    recipe: dict[str, Any],
    overwrite: bool = False,
) -> Path:
    """Write ``episodes`` as a Minari dataset in directory ``path``.

    The dataset is built in a sibling temp dir and renamed into place, so an interrupted
    collection leaves nothing half-written. ``recipe`` (the collect command's arguments)
    is stored in the description as JSON, to regenerate the data exactly.
    """
    import minari
    from minari.data_collector import EpisodeBuffer

    path = Path(path).resolve()  # minari mis-joins relative roots
    if path.exists() and not overwrite:
        raise UsageError(f"{path} already exists: choose another --out or pass --overwrite")
    gym = import_gym()
    tmp_root = path.parent / f".{path.name}.tmp"
    shutil.rmtree(tmp_root, ignore_errors=True)
    N, T = episodes.actions.shape[:2]
    rewards = episodes.rewards - 1.0  # the env's sparse reward; computed once, not per episode
    buffers = []
    for i in range(N):
        obs = {
            "observation": episodes.obs[i],
            "achieved_goal": episodes.achieved_goal[i],
            "desired_goal": np.repeat(episodes.goal[i][None], T + 1, axis=0),
        }
        buffers.append(
            EpisodeBuffer(
                id=i,
                seed=int(episodes.seeds[i]),
                observations=obs,
                actions=episodes.actions[i],
                rewards=list(rewards[i]),
                terminations=[False] * T,
                truncations=[False] * (T - 1) + [True],
            )
        )
    # Minari ids allow letters, digits, "_" and "-" only ("mixed0.1" → "mixed0_1").
    policy = re.sub(r"[^A-Za-z0-9_]", "_", str(recipe.get("policy", "data")))
    dataset_id = f"robustcheck/{env_id.split('-')[0]}-{policy}-v0"
    with _datasets_root(tmp_root), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            env=gym.make(env_id),
            algorithm_name=str(recipe.get("policy", "unknown")),
            author="robustcheck",
            author_email="robustcheck@localhost",
            code_permalink="robustcheck collect",
            description=json.dumps({"robustcheck_recipe": recipe}),
        )
    built = tmp_root / dataset_id
    if path.exists():
        shutil.rmtree(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    os.replace(built, path)
    shutil.rmtree(tmp_root, ignore_errors=True)
    return path


def _data_dir(path: Path) -> Path:
    if (path / "data" / "metadata.json").is_file():
        return path / "data"
    if (path / "metadata.json").is_file():
        return path
    raise UsageError(
        f"{path} is not a Minari dataset (no data/metadata.json): pass the directory "
        "`robustcheck collect --out` wrote, or a Minari dataset directory"
    )


def dataset_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Minari metadata of a dataset, plus the robustcheck recipe if it has one."""
    meta = json.loads((_data_dir(Path(path)) / "metadata.json").read_text())
    try:
        meta["robustcheck_recipe"] = json.loads(meta.get("description") or "")["robustcheck_recipe"]
    except (ValueError, KeyError, TypeError):
        meta["robustcheck_recipe"] = None
    return meta


def load_dataset(path: str | os.PathLike[str], env_id: str | None = None) -> Transitions:
    """Load a Minari dataset with Fetch-shaped dict observations into :class:`Transitions`.

    Raises :class:`UsageError` if the directory is not a Minari dataset, if its
    observations lack the Fetch keys, if episodes differ in length, or if its env does
    not match ``env_id``.
    """
    path = Path(path)
    data_dir = _data_dir(path)
    info = dataset_info(path)
    spec_env = None
    if info.get("env_spec"):
        try:
            spec_env = json.loads(info["env_spec"]).get("id")
        except (ValueError, AttributeError):
            spec_env = None
    if env_id is not None and spec_env is not None and spec_env != env_id:
        raise UsageError(
            f"dataset {path} was collected on {spec_env}, not {env_id}: pass a dataset of "
            f"{env_id} (robustcheck collect --env {env_id})"
        )
    columns = _read_hdf5(data_dir, info) if info.get("data_format") == "hdf5" else None
    if columns is None:
        columns = _read_minari(data_dir)
    if not columns:
        raise UsageError(f"dataset {path} has no episodes")
    if any(k not in columns[0][0] for k in KEYS):
        raise UsageError(
            f"dataset {path} does not have Fetch-shaped dict observations "
            f"(needs keys {', '.join(KEYS)})"
        )
    lengths = {len(actions) for _, actions in columns}
    if len(lengths) != 1:
        raise UsageError(f"dataset {path} has episodes of different lengths {sorted(lengths)}")
    obs = np.stack([o["observation"] for o, _ in columns]).astype(np.float64)
    ag = np.stack([o["achieved_goal"] for o, _ in columns]).astype(np.float64)
    g = np.stack([o["desired_goal"][:-1] for o, _ in columns]).astype(np.float64)
    actions = np.stack([a for _, a in columns]).astype(np.float32)
    return Transitions(obs, ag, g, actions)


Columns = list[tuple[dict[str, np.ndarray], np.ndarray]]


def _read_minari(data_dir: Path) -> Columns:
    """Each episode's observation dict and actions, through Minari (any storage format)."""
    import minari

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = minari.MinariDataset(data_dir)
        episodes = list(ds.iterate_episodes())
    out: Columns = []
    for ep in episodes:
        if not isinstance(ep.observations, dict):
            return [({}, ep.actions)]  # not dict observations: reported by the caller
        out.append((ep.observations, ep.actions))
    return out


def _read_hdf5(data_dir: Path, info: dict[str, Any]) -> Columns | None:
    """The same columns read straight from Minari's HDF5 file, episodes in id order as
    Minari iterates them: about 2x faster (it skips building Minari's episode objects,
    and rewards, terminations and truncations). ``None`` when the file is not laid out as
    expected, so Minari's reader decides."""
    import h5py

    file = data_dir / "main_data.hdf5"
    n = info.get("total_episodes")
    if not file.is_file() or not isinstance(n, int):
        return None
    out: Columns = []
    with h5py.File(file, "r") as f:
        for i in range(n):
            ep = f.get(f"episode_{i}")
            if ep is None or "actions" not in ep or "observations" not in ep:
                return None
            group = ep["observations"]
            if not isinstance(group, h5py.Group):
                return [({}, ep["actions"][()])]  # not dict observations
            out.append(({k: group[k][()] for k in KEYS if k in group}, ep["actions"][()]))
    return out
