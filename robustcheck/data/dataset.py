"""Offline datasets in Minari's format.

robustcheck writes its datasets with ``minari.create_dataset_from_buffers`` (no jax
needed) and reads any Minari dataset whose observations are goal dicts (``observation`` /
``achieved_goal`` / ``desired_goal``), given as a directory or as a Minari id from the
local Minari store (``pointmaze/umaze-v2``; never downloaded). In memory a dataset is a
:class:`Transitions`: episodes padded to the longest one, with their lengths, what the
HER sampler draws from.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import warnings
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from robustcheck.envs import (
    FETCH_ENV_IDS,
    EnvLike,
    Episodes,
    GoalTask,
    bare_id,
    beyond_registered,
    goal_task,
    import_gym,
    registered_id,
)
from robustcheck.errors import UsageError

KEYS = ("observation", "achieved_goal", "desired_goal")

Success = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``success(ag, g) -> 0/1``: the env's success test (:meth:`GoalTask.success`)."""


class _Arrays(NamedTuple):
    obs: np.ndarray  # (N, T + 1, obs_dim)
    ag: np.ndarray  # (N, T + 1, goal_dim)
    g: np.ndarray  # (N, T, goal_dim)
    actions: np.ndarray  # (N, T, action_dim)


class Transitions(_Arrays):
    """``N`` episodes of at most ``T`` steps: obs/ag have ``T + 1`` entries, g and actions
    ``T``. ``lengths`` (``None``: all ``T``) says how many steps each episode has; entries
    past an episode's end repeat its last ones. ``success`` is the env's success test for
    relabelled rewards (``None``: the Fetch threshold ``‖ag − g‖ ≤ 0.05``).

    It is the tuple of its four arrays (``lengths`` and ``success`` ride along as
    attributes), so code that unpacks or rebuilds it from its arrays keeps working.
    """

    lengths: np.ndarray | None = None
    success: Success | None = None

    def __new__(
        cls,
        obs: np.ndarray,
        ag: np.ndarray,
        g: np.ndarray,
        actions: np.ndarray,
        lengths: np.ndarray | None = None,
        success: Success | None = None,
    ) -> Transitions:
        self = super().__new__(cls, obs, ag, g, actions)
        self.lengths = lengths
        self.success = success
        return self

    def __repr__(self) -> str:
        lengths = (
            "all"
            if self.lengths is None
            else f"{int(self.lengths.min())}–{int(self.lengths.max())}"
        )
        return (
            f"Transitions({self.n_episodes} episodes × ≤{self.horizon} steps, lengths {lengths}, "
            f"obs {self.obs.shape[-1]}, goal {self.g.shape[-1]}, action {self.actions.shape[-1]})"
        )

    @property
    def n_episodes(self) -> int:
        return int(self.obs.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[1])

    @property
    def n_transitions(self) -> int:
        """Steps in all episodes."""
        if self.lengths is None:
            return self.n_episodes * self.horizon
        return int(self.lengths.sum())

    def states(self) -> np.ndarray:
        """Every observation of every episode (``steps + 1`` each, padding left out), in
        episode order: ``(n, obs_dim)``."""
        if self.lengths is None:
            return self.obs.reshape(-1, self.obs.shape[-1])
        return self.obs[np.arange(self.horizon + 1) <= self.lengths[:, None]]

    @classmethod
    def from_episodes(cls, ep: Episodes) -> Transitions:
        T = ep.actions.shape[1]
        g = np.repeat(ep.goal[:, None], T, axis=1)
        lengths = ep.lengths if ep.short else None
        return cls(ep.obs, ep.achieved_goal, g, ep.actions, lengths, success_of(ep.task))


def success_of(task: GoalTask | None) -> Success | None:
    """The relabelling reward's success test of ``task`` (``None`` for the Fetch threshold)."""
    if task is None or task.uses_threshold:
        return None
    return task.success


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
    env_id: EnvLike,
    *,
    recipe: dict[str, Any],
    overwrite: bool = False,
) -> Path:
    """Write ``episodes`` as a Minari dataset in directory ``path``.

    The dataset is built in a sibling temp dir and renamed into place, so an interrupted
    collection leaves nothing half-written. ``recipe`` (the collect command's arguments)
    is stored in the description as JSON, to regenerate the data exactly. Each episode
    keeps its own length; one the env ended is stored as terminated, the others as
    truncated at the horizon. Rewards are the env's own ``compute_reward``.
    """
    import minari
    from minari.data_collector import EpisodeBuffer

    path = Path(path).resolve()  # minari mis-joins relative roots
    if path.exists() and not overwrite:
        raise UsageError(f"{path} already exists: choose another --out or pass --overwrite")
    task = episodes.task if episodes.task is not None else goal_task(env_id)
    gym = import_gym()
    tmp_root = path.parent / f".{path.name}.tmp"
    shutil.rmtree(tmp_root, ignore_errors=True)
    N = len(episodes.actions)
    if task.uses_threshold:
        rewards = episodes.rewards - 1.0  # the env's sparse reward; computed once, not per episode
    else:
        rewards = task.env_reward(episodes.achieved_goal[:, 1:], episodes.goal[:, None])
    lengths = episodes.steps
    ended = episodes.terminated if episodes.terminated is not None else np.zeros(N, bool)
    buffers = []
    for i in range(N):
        L = int(lengths[i])
        obs = {
            "observation": episodes.obs[i, : L + 1],
            "achieved_goal": episodes.achieved_goal[i, : L + 1],
            "desired_goal": np.repeat(episodes.goal[i][None], L + 1, axis=0),
        }
        done = bool(ended[i])
        buffers.append(
            EpisodeBuffer(
                id=i,
                seed=int(episodes.seeds[i]),
                observations=obs,
                actions=episodes.actions[i, :L],
                rewards=list(rewards[i, :L]),
                terminations=[False] * (L - 1) + [done],
                truncations=[False] * (L - 1) + [not done],
            )
        )
    # Minari ids allow letters, digits, "_" and "-" only ("mixed0.1" → "mixed0_1").
    policy = re.sub(r"[^A-Za-z0-9_]", "_", str(recipe.get("policy", "data")))
    name = re.sub(r"[^A-Za-z0-9_]", "_", task.env_id.split("-")[0].strip("<>"))
    dataset_id = f"robustcheck/{name}-{policy}-v0"
    env: Any = None
    spaces: dict[str, Any] = {}
    if registered_id(task.env_id) in gym.registry:
        env = gym.make(task.env_id, **dict(task.env_kwargs))
    else:  # a factory's or an object's env: no spec to record, only its spaces
        made = task.make()
        spaces = {"observation_space": made.observation_space, "action_space": made.action_space}
    with _datasets_root(tmp_root), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            env=env,
            algorithm_name=str(recipe.get("policy", "unknown")),
            author="robustcheck",
            author_email="robustcheck@localhost",
            code_permalink="robustcheck collect",
            description=json.dumps({"robustcheck_recipe": recipe}),
            **spaces,
        )
    built = tmp_root / dataset_id
    if path.exists():
        shutil.rmtree(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    os.replace(built, path)
    shutil.rmtree(tmp_root, ignore_errors=True)
    return path


_MINARI_ID = re.compile(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*-v\d+$")


def minari_root() -> Path:
    """The local Minari store: ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``
    (what Minari itself reads; nothing is created or downloaded)."""
    env = os.environ.get("MINARI_DATASETS_PATH")
    return Path(env) if env else Path.home() / ".minari" / "datasets"


def resolve_dataset(ref: str | os.PathLike[str]) -> Path:
    """The directory of a dataset given as a path, or as a Minari id
    (``pointmaze/umaze-v2``) looked up in the local Minari store (:func:`minari_root`).
    Nothing is ever downloaded: a missing id is a :class:`UsageError` that says how to get
    it.

    Example:
        >>> resolve_dataset("no/such-v0")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        robustcheck.errors.UsageError: no dataset no/such-v0: neither a directory nor ...
    """
    path = Path(ref)
    if path.exists():
        return path
    text = str(ref)
    if _MINARI_ID.match(text):
        local = minari_root() / text
        if local.exists():
            return local
        raise UsageError(
            f"no dataset {text}: neither a directory nor a Minari dataset in the local store "
            f"{minari_root()} (robustcheck never downloads; run `minari download {text}` "
            "yourself, or pass a dataset directory)"
        )
    raise UsageError(
        f"--dataset {text} does not exist: pass a dataset directory (robustcheck collect "
        "--out) or a Minari id in the local store, e.g. pointmaze/umaze-v2"
    )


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
    """Minari metadata of a dataset (a directory or a local Minari id), plus the
    robustcheck recipe if it has one."""
    meta = json.loads((_data_dir(resolve_dataset(path)) / "metadata.json").read_text())
    try:
        meta["robustcheck_recipe"] = json.loads(meta.get("description") or "")["robustcheck_recipe"]
    except (ValueError, KeyError, TypeError):
        meta["robustcheck_recipe"] = None
    return meta


def _spec_env(info: dict[str, Any]) -> tuple[str | None, dict[str, Any]]:
    """The env id and kwargs a dataset's metadata records (``None`` if it records none)."""
    if not info.get("env_spec"):
        return None, {}
    try:
        spec = json.loads(info["env_spec"])
        return spec.get("id"), dict(spec.get("kwargs") or {})
    except (ValueError, AttributeError, TypeError):
        return None, {}


def dataset_env_kwargs(path: str | os.PathLike[str], env_id: str) -> dict[str, Any] | None:
    """The make kwargs a dataset collected on ``env_id`` records beyond the registered
    ones (``{"continuing_task": False}``), or ``None``: what ``train`` makes its
    evaluation env with unless told otherwise."""
    spec_env, kwargs = _spec_env(dataset_info(path))
    same = spec_env == bare_id(env_id)  # (Minari records a MODULE:ID env's bare id)
    return (beyond_registered(env_id, kwargs) or None) if same else None


def load_dataset(
    path: str | os.PathLike[str],
    env_id: EnvLike | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> Transitions:
    """Load a Minari dataset with goal dict observations into :class:`Transitions`:
    ``path`` is a directory or a Minari id in the local store (:func:`resolve_dataset`).

    Episodes may differ in length (they are padded to the longest, with their lengths).
    The relabelling reward uses the success test of ``env_id`` (default: the dataset's
    own env), the Fetch threshold for the Fetch tasks.

    Raises :class:`UsageError` if the directory is not a Minari dataset, if its
    observations lack the goal keys, or if its env does not match ``env_id``.
    """
    path = resolve_dataset(path)
    data_dir = _data_dir(path)
    info = dataset_info(path)
    spec_env, spec_kwargs = _spec_env(info)
    recipe_env = (info.get("robustcheck_recipe") or {}).get("env_id")
    if spec_env is not None and recipe_env and bare_id(recipe_env) == spec_env:
        spec_env = recipe_env  # a MODULE:ID env (Minari records the bare id): the module too
    task = goal_task(env_id, env_kwargs) if env_id is not None else None
    want = task.env_id if task is not None else None
    known = want is not None and spec_env is not None and not want.startswith("<")
    if known and bare_id(str(spec_env)) != bare_id(str(want)):
        raise UsageError(
            f"dataset {path} was collected on {spec_env}, not {want}: pass a dataset of "
            f"{want} (robustcheck collect --env {want})"
        )
    columns = _read_hdf5(data_dir, info) if info.get("data_format") == "hdf5" else None
    if columns is None:
        columns = _read_minari(data_dir)
    if not columns:
        raise UsageError(f"dataset {path} has no episodes")
    if any(k not in columns[0][0] for k in KEYS):
        raise UsageError(
            f"dataset {path} does not have goal dict observations (Fetch-shaped dict "
            f"observations: needs keys {', '.join(KEYS)})"
        )
    columns = [(o, a) for o, a in columns if len(a) > 0]
    lengths = np.array([len(a) for _, a in columns], dtype=np.int64)
    T = int(lengths.max())
    if task is None and spec_env is not None and spec_env not in FETCH_ENV_IDS:
        task = _dataset_task(spec_env, spec_kwargs)
    success = success_of(task)
    if bool((lengths == T).all()):
        obs = np.stack([o["observation"] for o, _ in columns]).astype(np.float64)
        ag = np.stack([o["achieved_goal"] for o, _ in columns]).astype(np.float64)
        g = np.stack([o["desired_goal"][:-1] for o, _ in columns]).astype(np.float64)
        actions = np.stack([a for _, a in columns]).astype(np.float32)
        return Transitions(obs, ag, g, actions, None, success)

    def pad(x: np.ndarray, n: int, dtype: Any, edge: bool = True) -> np.ndarray:
        x = np.asarray(x, dtype=dtype)
        width = [(0, n - len(x))] + [(0, 0)] * (x.ndim - 1)
        return np.pad(x, width, mode="edge" if edge else "constant")

    obs = np.stack([pad(o["observation"], T + 1, np.float64) for o, _ in columns])
    ag = np.stack([pad(o["achieved_goal"], T + 1, np.float64) for o, _ in columns])
    g = np.stack([pad(o["desired_goal"][:-1], T, np.float64) for o, _ in columns])
    actions = np.stack([pad(a, T, np.float32, edge=False) for _, a in columns])
    return Transitions(obs, ag, g, actions, lengths, success)


def _dataset_task(env_id: str, kwargs: dict[str, Any]) -> GoalTask | None:
    """The task of a dataset's own env, for its success test (``None`` if it cannot be
    made here: the caller then names the env)."""
    try:
        return goal_task(env_id, kwargs)
    except UsageError:
        try:
            return goal_task(env_id)
        except UsageError:
            return None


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
