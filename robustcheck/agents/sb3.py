"""stable-baselines3 TD3/DDPG/SAC (and sb3-contrib TQC) ``MultiInputPolicy`` zips as
:class:`~robustcheck.mlp.MLPAgent`, read without unpickling anything.

* The weights come from the zip's ``policy.pth`` through ``torch.load(weights_only=True)``
  (tensors and plain containers only) and the networks are rebuilt from their shapes.
* The few settings the weights do not show (activation function, dict key order, gSDE,
  action bounds, DDPG's TD3 settings, TQC's policy class) are read from the readable JSON
  fields of the zip's ``data`` entry, never from its cloudpickled ``:serialized:`` blobs;
  so is the algorithm that saved it, and a PPO, A2C, DQN, … zip is refused by that name.
* A ``VecNormalize`` file (a pickle) is read by walking its opcodes
  (:mod:`robustcheck.safepickle`): its ``obs_rms`` mean/var, ``clip_obs`` and ``epsilon``
  become the agent's normaliser, so the agent's actions on raw observations equal SB3's
  ``model.predict(vec_normalize.normalize_obs(obs), deterministic=True)``.

SB3's ``CombinedExtractor`` concatenates the dict observation's parts in the ``Dict``
space's key order, ``[achieved_goal, desired_goal, observation]`` for the Fetch envs
(gymnasium sorts the keys); the agent takes only ``(s, g)`` and slices ``achieved_goal``
out of ``s`` (:data:`ACHIEVED_GOAL_START`).
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from robustcheck import safepickle
from robustcheck.envs import EnvLike, goal_task
from robustcheck.errors import CheckpointError, UsageError, not_a_file
from robustcheck.mlp import ACTIVATIONS, InputPart, MLPAgent, PartNormalizer

SB3_KEYS = ("achieved_goal", "desired_goal", "observation")
"""The keys of a Fetch dict observation in gymnasium's (sorted) ``Dict`` order, which is
the order SB3's ``CombinedExtractor`` concatenates them in."""

ACHIEVED_GOAL_START = {
    "FetchReach-v4": 0,  # achieved_goal = gripper position = observation[0:3]
    "FetchPush-v4": 3,  # achieved_goal = object position = observation[3:6]
    "FetchSlide-v4": 3,
    "FetchPickAndPlace-v4": 3,
}
"""Where each Fetch task's ``achieved_goal`` sits inside its ``observation`` vector."""

ALGOS = ("td3", "ddpg", "sac", "tqc")
"""The SB3 algorithms whose ``MultiInputPolicy`` converts."""
SUPPORTED = "TD3, DDPG, SAC and TQC"
""":data:`ALGOS` as messages name them."""

_POLICY_MODULES = {
    "stable_baselines3.td3.policies": "TD3",  # DDPG's policy is TD3's
    "stable_baselines3.sac.policies": "SAC",
    "sb3_contrib.tqc.policies": "TQC",
    "stable_baselines3.dqn.policies": "DQN",
    "sb3_contrib.qrdqn.policies": "QRDQN",
    "sb3_contrib.ars.policies": "ARS",
    "sb3_contrib.crossq.policies": "CrossQ",
    "sb3_contrib.common.recurrent.policies": "RecurrentPPO",
    "sb3_contrib.common.maskable.policies": "MaskablePPO",
}
"""The module of a zip's ``policy_class`` → the algorithm that saved it (PPO, A2C and
TRPO share ``stable_baselines3.common.policies``: their settings tell them apart)."""

UNSUPPORTED = {
    "PPO": "on-policy",
    "A2C": "on-policy",
    "TRPO": "on-policy",
    "RecurrentPPO": "on-policy, recurrent",
    "MaskablePPO": "on-policy, discrete actions",
    "DQN": "discrete actions",
    "QRDQN": "discrete actions",
    "ARS": "random search over a linear or MLP policy",
    "CrossQ": "batch-renormalised networks",
}
"""SB3 and sb3-contrib algorithms robustcheck does not convert, with why (what their
message says)."""
_FAMILY = {"td3": "td3", "ddpg": "td3", "sac": "sac", "tqc": "sac"}
_FAMILY_NAME = {"td3": "TD3/DDPG", "sac": "SAC/TQC"}

MAX_ENTRY_BYTES = 512 << 20
"""The largest zip entry read (a policy of 3 × 4096 units is ~200 MB): a zip bomb stops here."""


@dataclass(frozen=True)
class VecNormalizeStats:
    """The observation statistics of a ``VecNormalize`` file (read without unpickling)."""

    path: str
    """The file as given."""
    sha256: str
    """sha256 of the file."""
    norm_obs: bool
    """Whether VecNormalize normalised observations at all."""
    keys: tuple[str, ...]
    """The dict keys it normalised (``norm_obs_keys``)."""
    mean: dict[str, np.ndarray]
    """``obs_rms[key].mean`` per key (float64)."""
    var: dict[str, np.ndarray]
    """``obs_rms[key].var`` per key (float64)."""
    clip_obs: float
    """Normalised observations are clipped to ``±clip_obs``."""
    epsilon: float
    """``std = sqrt(var + epsilon)``."""

    @property
    def source(self) -> str:
        """The statistics' source as reports name it."""
        return f"VecNormalize file {Path(self.path).name} (sha256 {self.sha256[:12]}…)"

    def normalizer(self, key: str) -> PartNormalizer | None:
        """The normaliser VecNormalize applies to ``key`` (``None`` if it leaves it raw)."""
        if not self.norm_obs or key not in self.keys:
            return None
        std = np.sqrt(self.var[key] + self.epsilon)  # float64, exactly as VecNormalize
        return PartNormalizer(
            torch.from_numpy(self.mean[key]), torch.from_numpy(std), self.clip_obs
        )

    def to_json(self) -> dict[str, Any]:
        """What a checkpoint records about the file."""
        return {
            "file": Path(self.path).name,
            "sha256": self.sha256,
            "norm_obs": self.norm_obs,
            "keys": list(self.keys),
            "clip_obs": self.clip_obs,
            "epsilon": self.epsilon,
        }


def read_vecnormalize(path: str | Path) -> VecNormalizeStats:
    """The observation statistics of a ``VecNormalize.save`` file, read by walking the
    pickle's opcodes (:func:`robustcheck.safepickle.parse`): nothing is unpickled.
    Raises :class:`~robustcheck.errors.CheckpointError` naming what is wrong.

    Example:
        >>> st = read_vecnormalize("vecnormalize.pkl")  # doctest: +SKIP
        >>> st.source, st.clip_obs  # doctest: +SKIP
        ('VecNormalize file vecnormalize.pkl (sha256 3f2a9c…)', 10.0)
    """
    path = Path(path)
    what = f"VecNormalize file {path}"
    if not path.is_file():
        raise CheckpointError(not_a_file(path, what, "give the file VecNormalize.save wrote"))
    if path.stat().st_size > safepickle.MAX_BYTES:
        raise CheckpointError(f"{what} is {path.stat().st_size} bytes: not a VecNormalize file")
    data = path.read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    top = safepickle.parse(data, what)
    state = top.state if isinstance(top, safepickle.Call) else None
    if not isinstance(state, dict) or "obs_rms" not in state:
        raise CheckpointError(
            f"{what} is a pickle but not a VecNormalize (no obs_rms): give the file "
            "VecNormalize.save wrote"
        )
    obs_rms = state["obs_rms"]
    if not isinstance(obs_rms, dict):
        raise CheckpointError(
            f"{what} normalises a flat (non-dict) observation: a Fetch goal env's "
            "MultiInputPolicy needs the VecNormalize of its dict observation"
        )
    mean, var = {}, {}
    for key, rms in obs_rms.items():
        rstate = rms.state if isinstance(rms, safepickle.Call) else None
        if not isinstance(key, str) or not isinstance(rstate, dict):
            raise CheckpointError(f"{what}: obs_rms[{key!r}] is not a RunningMeanStd")
        try:
            m = safepickle.ndarray(rstate["mean"]).astype(np.float64).reshape(-1)
            v = safepickle.ndarray(rstate["var"]).astype(np.float64).reshape(-1)
        except (KeyError, ValueError) as e:
            raise CheckpointError(
                f"{what}: obs_rms[{key!r}] has no numeric mean/var ({e})"
            ) from None
        if (
            m.shape != v.shape
            or not (np.isfinite(m).all() and np.isfinite(v).all())
            or (v < 0).any()
        ):
            raise CheckpointError(f"{what}: obs_rms[{key!r}] mean/var are malformed")
        mean[key], var[key] = m, v
    try:
        clip_obs = safepickle.number(state.get("clip_obs", 10.0))
        epsilon = safepickle.number(state.get("epsilon", 1e-8))
    except ValueError as e:
        raise CheckpointError(f"{what}: clip_obs/epsilon are not numbers ({e})") from None
    if not (np.isfinite(clip_obs) and clip_obs > 0 and np.isfinite(epsilon) and epsilon >= 0):
        raise CheckpointError(f"{what}: clip_obs {clip_obs} / epsilon {epsilon} out of range")
    norm_obs = state.get("norm_obs", True)
    keys = state.get("norm_obs_keys")
    keys = list(mean) if keys is None else keys
    if not isinstance(norm_obs, bool) or not (
        isinstance(keys, list) and all(isinstance(k, str) and k in mean for k in keys)
    ):
        raise CheckpointError(f"{what}: norm_obs / norm_obs_keys are malformed")
    return VecNormalizeStats(
        str(path), sha, norm_obs, tuple(keys), mean, var, float(clip_obs), float(epsilon)
    )


# -- the zip ---------------------------------------------------------------------------------


def _read_entry(z: zipfile.ZipFile, name: str, path: Path) -> bytes:
    info = z.getinfo(name)
    if info.file_size > MAX_ENTRY_BYTES:
        raise CheckpointError(
            f"{path}: {name} unpacks to {info.file_size} bytes (a zip bomb?): refused"
        )
    with z.open(info) as f:
        raw = f.read(MAX_ENTRY_BYTES + 1)
    if len(raw) > MAX_ENTRY_BYTES:
        raise CheckpointError(
            f"{path}: {name} unpacks to more than {MAX_ENTRY_BYTES} bytes: refused"
        )
    return raw


@dataclass(frozen=True)
class SB3Zip:
    """What a stable-baselines3 model zip holds that robustcheck reads."""

    path: Path
    """The zip as given."""
    state: dict[str, torch.Tensor]
    """``policy.pth``: the policy's state dict."""
    data: dict[str, Any]
    """The ``data`` entry's JSON (its ``:serialized:`` blobs are never decoded)."""
    version: str | None
    """``_stable_baselines3_version``."""
    sha256: str
    """sha256 of the zip file."""


def read_zip(path: str | Path) -> SB3Zip:
    """Read an SB3 zip's weights and readable settings (nothing unpickled; entries larger
    than :data:`MAX_ENTRY_BYTES` refused). Raises
    :class:`~robustcheck.errors.CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path} is not a stable-baselines3 model zip (no such file)")
    try:
        raw_zip = path.read_bytes()
        with zipfile.ZipFile(io.BytesIO(raw_zip)) as z:
            names = set(z.namelist())
            if "policy.pth" not in names:
                raise CheckpointError(
                    f"{path} is not a stable-baselines3 model zip (it has no policy.pth): "
                    "give the file model.save() wrote"
                )
            raw = _read_entry(z, "policy.pth", path)
            data_raw = _read_entry(z, "data", path) if "data" in names else None
            version = None
            if "_stable_baselines3_version" in names:
                raw_version = _read_entry(z, "_stable_baselines3_version", path)
                version = raw_version.decode("utf-8", "replace").strip()[:64]
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, RuntimeError) as e:
        raise CheckpointError(f"{path} is not a stable-baselines3 model zip ({e})") from None
    data = _parse_data(data_raw, path)
    try:
        # weights_only: torch's restricted loader admits tensors and plain containers only
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as e:  # whatever torch says, the file is refused
        first = (str(e).splitlines() or [type(e).__name__])[0][:200]
        raise CheckpointError(
            f"{path}: policy.pth is not a plain weights file ({first}); robustcheck never "
            "unpickles objects"
        ) from None
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise CheckpointError(f"{path}: policy.pth is not a state dict of tensors")
    return SB3Zip(path, state, data, version, hashlib.sha256(raw_zip).hexdigest())


def _parse_data(raw: bytes | None, path: Path) -> dict[str, Any]:
    """The zip's ``data`` JSON (plain ``json``: its cloudpickled blobs are never decoded)."""
    if raw is None:
        return {}
    try:
        data = json.loads(raw)
    except ValueError as e:
        raise CheckpointError(f"{path}: the 'data' entry is not JSON ({e})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: the 'data' entry is not a JSON object")
    return data


# -- settings from the data JSON -------------------------------------------------------------


def _activation(data: dict[str, Any], path: Path) -> type[nn.Module]:
    """``policy_kwargs.activation_fn`` as SB3's JSON prints it (``"<class
    'torch.nn.modules.activation.ELU'>"``): any of :data:`~robustcheck.mlp.ACTIVATIONS`.
    SB3 builds it with no arguments (``activation_fn()``), so the torch defaults are the
    settings the checkpoint records (ELU's ``alpha=1.0``, GELU's ``approximate='none'``)."""
    kwargs = data.get("policy_kwargs")
    name = kwargs.get("activation_fn") if isinstance(kwargs, dict) else None
    if name is None:
        return nn.ReLU  # SB3's default for TD3, DDPG, SAC and TQC
    m = re.fullmatch(r"<class '(torch\.nn\.modules\.[\w.]+)\.(\w+)'>", str(name))
    # torch.nn's own class, by module too: a user class of the same name may compute anything
    act = getattr(nn, m.group(2), None) if m is not None else None
    if m is None or m.group(2) not in ACTIVATIONS or getattr(act, "__module__", "") != m.group(1):
        raise UsageError(
            f"{path}: activation_fn {name} is not one of torch.nn's {', '.join(ACTIVATIONS)}; "
            "wrap the network yourself with robustcheck.agents.from_torch"
        )
    return cast(type[nn.Module], act)


def model_algorithm(data: dict[str, Any]) -> str | None:
    """The algorithm that saved an SB3 zip (``"PPO"``, ``"SAC"``, ``"DQN"``, …), read from
    its ``data`` JSON (the policy class's module, printed in plain text beside its
    cloudpickled blob, and the algorithm's settings): ``None`` when they do not say (a
    policy class of the user's own)."""
    policy_class = data.get("policy_class")
    module = policy_class.get("__module__") if isinstance(policy_class, dict) else None
    if module == "stable_baselines3.common.policies":  # ActorCriticPolicy: PPO, A2C, TRPO
        if "cg_damping" in data:
            return "TRPO"
        return "PPO" if "clip_range" in data else "A2C"
    return _POLICY_MODULES.get(str(module))


def check_algorithm(data: dict[str, Any], what: str) -> None:
    """Refuse a zip whose ``data`` JSON names an algorithm robustcheck does not convert
    (:data:`UNSUPPORTED`), with that name: its weights would only show that they are not
    a TD3/SAC actor's. ``what`` names the model in the message."""
    name = model_algorithm(data)
    if name in UNSUPPORTED:
        article = "an" if name[0] in "AEIOU" else "a"  # (an A2C, an ARS)
        raise UsageError(
            f"{what} is {article} {name} model ({UNSUPPORTED[name]}): robustcheck imports "
            f"{SUPPORTED} models (MultiInputPolicy)"
        )


def _key_order(data: dict[str, Any], path: Path) -> tuple[str, ...]:
    space = data.get("observation_space")
    text = space.get("spaces") if isinstance(space, dict) else None
    if not isinstance(text, str):
        return SB3_KEYS  # the gymnasium default: sorted keys
    keys = tuple(re.findall(r"'(\w+)':", text))
    if not keys:
        return SB3_KEYS
    if sorted(keys) != sorted(SB3_KEYS):
        raise UsageError(
            f"{path}: the policy was trained on dict observations with keys {list(keys)}, a "
            f"goal env has {list(SB3_KEYS)}"
        )
    return keys


def _bounds(data: dict[str, Any], key: str, n: int) -> list[float] | None:
    """``action_space.low``/``high`` from the data JSON (numpy's printed form)."""
    space = data.get("action_space")
    text = space.get(key) if isinstance(space, dict) else None
    if isinstance(text, list):
        values = text
    elif isinstance(text, str):
        values = text.strip().strip("[]").split()
    else:
        return None
    try:
        out = [float(v) for v in values]
    except (TypeError, ValueError):
        return None
    return out if len(out) == n else None


def vecnormalize_hint(meta: Mapping[str, Any]) -> str | None:
    """What to tell about an SB3 zip agent loaded without a VecNormalize file (``meta``: a
    loaded agent's) when it solves nothing: a policy trained behind ``VecNormalize`` that
    gets raw observations fails as an untrained one does. ``None`` for any other agent.

    Example:
        >>> vecnormalize_hint({"path": "m.zip", "source": {"kind": "stable-baselines3"}})
        'if it was trained behind VecNormalize, pass --vecnormalize FILE'
    """
    source = meta.get("source")
    if not isinstance(source, Mapping) or source.get("kind") != "stable-baselines3":
        return None
    if source.get("vecnormalize") or not str(meta.get("path") or "").lower().endswith(".zip"):
        return None
    return "if it was trained behind VecNormalize, pass --vecnormalize FILE"


def _check_supported(data: dict[str, Any], state: dict[str, torch.Tensor], path: Path) -> None:
    kwargs = data.get("policy_kwargs")
    kwargs = kwargs if isinstance(kwargs, dict) else {}
    sde = data.get("use_sde") in (True, "True") or kwargs.get("use_sde") in (True, "True")
    if sde or "actor.log_std" in state:
        raise UsageError(f"{path}: gSDE policies (use_sde=True) are not supported")
    extractor = kwargs.get("features_extractor_class")
    if extractor is not None and "CombinedExtractor" not in str(extractor):
        raise UsageError(
            f"{path}: features_extractor_class {extractor} is not supported, only SB3's "
            "CombinedExtractor (the MultiInputPolicy default)"
        )
    params = [
        k for k in state if ".features_extractor." in k or k.startswith("features_extractor.")
    ]
    if params:
        raise UsageError(
            f"{path}: the feature extractor has weights ({params[0]}): only SB3's "
            "CombinedExtractor on flat Box observations is supported"
        )


def sb3_layout(state: dict[str, torch.Tensor]) -> str:
    """``sac`` (SAC/TQC: ``actor.latent_pi``) or ``td3`` (TD3/DDPG: ``actor.mu.<i>``):
    how a ``policy.pth`` names its actor's layers."""
    if any(k.startswith("actor.latent_pi.") for k in state):
        return "sac"
    if any(k.startswith("actor.mu.") for k in state):
        return "td3"
    raise CheckpointError(
        "policy.pth holds no TD3/DDPG/SAC actor (nor TQC's, which is SAC's): no "
        "'actor.mu' or 'actor.latent_pi' weights"
    )


def _infer_algo(zipped: SB3Zip, algo: str | None) -> str:
    state, data, path = zipped.state, zipped.data, zipped.path
    check_algorithm(data, str(path))
    if any(k.startswith("actor.latent_pi.") for k in state):
        family = "sac"
        policy_class = data.get("policy_class")
        module = policy_class.get("__module__") if isinstance(policy_class, dict) else ""
        # TQC's actor is SAC's; its critics output quantiles
        is_tqc = "tqc" in str(module) or (_critic_out(state) or 1) > 1
        found = "tqc" if is_tqc else "sac"
    elif any(k.startswith("actor.mu.") for k in state):
        family = "td3"
        ddpg = data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0
        found = "ddpg" if ddpg else "td3"
    else:
        raise CheckpointError(
            f"{path}: policy.pth holds no TD3/DDPG/SAC actor (nor TQC's, which is SAC's): no "
            "'actor.mu' or 'actor.latent_pi' weights"
        )
    if algo is None:
        return found
    algo = algo.lower()
    if algo not in ALGOS:
        raise UsageError(f"unsupported SB3 algorithm {algo!r}: {', '.join(ALGOS)}")
    if _FAMILY[algo] != family:
        raise UsageError(
            f"{path}: algo={algo!r} was given but the weights are those of a "
            f"{_FAMILY_NAME[family]} policy"
        )
    return algo


def _critic_out(state: dict[str, torch.Tensor]) -> int | None:
    ids = _layer_ids(state, "critic.qf0.")
    if not ids:
        return None
    w = state.get(f"critic.qf0.{max(ids)}.weight")
    return None if w is None or w.dim() != 2 else int(w.shape[0])


# -- weights -> modules ----------------------------------------------------------------------


def _linear(state: dict[str, torch.Tensor], prefix: str) -> nn.Linear:
    w, b = state.get(f"{prefix}weight"), state.get(f"{prefix}bias")
    if w is None or w.dim() != 2 or (b is not None and b.shape != w.shape[:1]):
        raise CheckpointError(f"the SB3 policy has no linear layer {prefix.rstrip('.')!r}")
    lin = nn.Linear(w.shape[1], w.shape[0], bias=b is not None)
    with torch.no_grad():
        lin.weight.copy_(w.float())
        if b is not None:
            assert lin.bias is not None
            lin.bias.copy_(b.float())
    return lin


def _layer_ids(state: dict[str, torch.Tensor], prefix: str) -> list[int]:
    ids: set[int] = set()
    for k in state:
        if k.startswith(prefix):
            head = k[len(prefix) :].split(".")[0]
            if not head.isdigit():
                raise CheckpointError(f"unexpected SB3 parameter {k!r}")
            ids.add(int(head))
    return sorted(ids)


def _mlp(
    state: dict[str, torch.Tensor], prefix: str, activation: type[nn.Module], last_act: bool
) -> list[nn.Module]:
    """SB3's ``create_mlp`` stack: ``Linear`` at indices 0, 2, 4, … with ``activation``
    between them (and after the last one if ``last_act``)."""
    order = _layer_ids(state, prefix)
    if not order:
        raise CheckpointError(f"the SB3 policy has no layers under {prefix.rstrip('.')!r}")
    if order != list(range(0, 2 * len(order), 2)):
        raise CheckpointError(
            f"the SB3 layers under {prefix.rstrip('.')!r} are at {order}: only plain "
            "Linear/activation stacks (no LayerNorm, Dropout, …) are supported"
        )
    layers: list[nn.Module] = []
    prev: int | None = None
    for i, idx in enumerate(order):
        lin = _linear(state, f"{prefix}{idx}.")
        if prev is not None and lin.in_features != prev:
            raise CheckpointError(f"the SB3 layer {prefix}{idx} does not fit the one before it")
        prev = lin.out_features
        layers.append(lin)
        if last_act or i < len(order) - 1:
            layers.append(activation())
    return layers


def _input_parts(
    keys: Sequence[str], obs_dim: int, goal_dim: int, ag_start: int
) -> list[InputPart]:
    where = {
        "achieved_goal": InputPart("achieved_goal", "observation", ag_start, ag_start + goal_dim),
        "desired_goal": InputPart("desired_goal", "desired_goal", 0, goal_dim),
        "observation": InputPart("observation", "observation", 0, obs_dim),
    }
    return [where[k] for k in keys]


def achieved_goal_start(env_id: EnvLike) -> int:
    """Where ``achieved_goal`` sits inside ``observation`` for ``env_id``: the Fetch table
    (:data:`ACHIEVED_GOAL_START`), else where the env's own observations show it
    (:attr:`robustcheck.envs.GoalTask.achieved_goal_start`: PointMaze 0, HandReach 48).

    Raises :class:`~robustcheck.errors.UsageError` for an env whose achieved goal is not
    part of its observation vector (AntMaze: the torso's x, y are left out)."""
    name = getattr(env_id, "env_id", env_id)
    if isinstance(name, str) and name in ACHIEVED_GOAL_START:
        return ACHIEVED_GOAL_START[name]
    task = goal_task(env_id)
    if task.achieved_goal_start is None:
        raise UsageError(
            f"in {task.label} achieved_goal is not a slice of observation: an SB3 policy that "
            "reads achieved_goal cannot run on robustcheck's (observation, desired_goal) "
            "inputs; train it without achieved_goal in its observation, or on another env"
        )
    return task.achieved_goal_start


def from_sb3(
    path: str | Path,
    env_id: EnvLike,
    algo: str | None = None,
    *,
    vecnormalize: str | Path | None = None,
) -> MLPAgent:
    """Convert an SB3 TD3/DDPG/SAC/TQC ``MultiInputPolicy`` zip into an
    :class:`~robustcheck.mlp.MLPAgent`, without unpickling.

    ``algo`` is inferred when not given (SAC/TQC have ``actor.latent_pi``; TQC's critics
    output quantiles; DDPG is TD3 with ``policy_delay=1`` and no target noise).
    ``vecnormalize``: the ``VecNormalize.save`` file the policy was trained behind; its
    statistics become the agent's normaliser (``stats_source`` names the file and its
    sha256), so ``agent.act(s, g)`` on raw observations equals SB3's
    ``model.predict(vec_normalize.normalize_obs(obs), deterministic=True)``.

    Raises :class:`~robustcheck.errors.CheckpointError` for a file that is not an SB3 zip
    or whose ``policy.pth`` holds anything but tensors, and
    :class:`~robustcheck.errors.UsageError` for a policy that does not fit ``env_id`` or
    uses what cannot be rebuilt (gSDE, a custom feature extractor or activation).

    Example:
        >>> agent = from_sb3("sac_her_reach.zip", "FetchReach-v4")  # doctest: +SKIP
        >>> rc.evaluate(agent, "FetchReach-v4", "scr-pgd(eps=0.1)")  # doctest: +SKIP
    """
    task = goal_task(env_id)
    env_id = task.env_id
    if algo is not None and algo.lower() not in ALGOS:
        raise UsageError(f"unsupported SB3 algorithm {algo!r}: {', '.join(ALGOS)}")
    stats = read_vecnormalize(vecnormalize) if vecnormalize is not None else None
    zipped = read_zip(path)
    path = zipped.path
    state, data = zipped.state, zipped.data
    algo = _infer_algo(zipped, algo)
    _check_supported(data, state, path)
    activation = _activation(data, path)
    keys = _key_order(data, path)
    vec = task
    obs_dim, goal_dim = vec.obs_dim, vec.goal_dim
    if _FAMILY[algo] == "sac":
        # latent_pi = [Linear, act] * k (an activation after every layer), mu = Linear
        body = _mlp(state, "actor.latent_pi.", activation, last_act=True)
        mods = [*body, _linear(state, "actor.mu.")]
    else:
        # mu = [Linear, act] * k + Linear + Tanh
        mods = _mlp(state, "actor.mu.", activation, last_act=False)
    if len(mods) < 3:
        raise UsageError(f"{path}: the SB3 actor has no hidden layer: there is no representation ψ")
    first, last = mods[0], mods[-1]
    assert isinstance(first, nn.Linear) and isinstance(last, nn.Linear)
    want = obs_dim + 2 * goal_dim
    if first.in_features != want:
        raise UsageError(
            f"{path}: the SB3 policy takes {first.in_features} inputs, the {env_id} dict "
            f"observation flattens to {want}; load it with the env it was trained on"
        )
    action_dim = last.out_features
    if action_dim != vec.action_dim:
        raise UsageError(
            f"{path}: the SB3 policy gives {action_dim} actions, {env_id} takes {vec.action_dim}"
        )
    n_critics = 0
    while _layer_ids(state, f"critic.qf{n_critics}."):
        n_critics += 1
    critics = []
    for j in range(n_critics):
        c = nn.Sequential(*_mlp(state, f"critic.qf{j}.", activation, last_act=False))
        c_in, c_out = c[0], c[-1]
        assert isinstance(c_in, nn.Linear) and isinstance(c_out, nn.Linear)
        outputs_ok = c_out.out_features == 1 or algo == "tqc"
        if c_in.in_features != want + action_dim or not outputs_ok:
            raise CheckpointError(
                f"{path}: the SB3 critic qf{j} maps {c_in.in_features} inputs to "
                f"{c_out.out_features} outputs; expected {want + action_dim} to 1"
            )
        critics.append(c)
    parts = _input_parts(keys, obs_dim, goal_dim, achieved_goal_start(task))
    norms = None
    if stats is not None:
        for p in parts:
            if stats.norm_obs and p.key in stats.keys and stats.mean[p.key].size != p.width:
                raise UsageError(
                    f"{stats.path} has statistics of {stats.mean[p.key].size} values for "
                    f"{p.key!r}, the policy's {p.key} has {p.width}: give the VecNormalize "
                    "file saved with this model"
                )
        norms = [stats.normalizer(p.key) for p in parts]
    sha = zipped.sha256
    source: dict[str, Any] = {
        "kind": "stable-baselines3",
        "file": path.name,
        "sha256": sha,
        "sb3_version": zipped.version,
        "algo": algo,
        "vecnormalize": None if stats is None else stats.to_json(),
    }
    gamma = data.get("gamma")
    if isinstance(gamma, (int, float)) and not isinstance(gamma, bool) and 0 < gamma < 1:
        source["gamma"] = float(gamma)  # its critics' discount: fine-tuning keeps it
    critic_note = None
    if critics:
        kind = "quantile critic" if algo == "tqc" else "critic"
        critic_note = f"SB3 {kind} qf0 (of {len(critics)})"
    meta: dict[str, Any] = {
        "name": path.stem,
        "algo": algo,
        "env_id": task.env_id,
        **({"env_kwargs": dict(task.env_kwargs)} if task.env_kwargs else {}),
        "path": str(path),
        "sha256": sha,
        "source": source,
    }
    if zipped.version is not None:
        meta["sb3_version"] = zipped.version
    if critic_note:
        meta["critic"] = critic_note
    if stats is not None:
        meta["vecnormalize"] = {"path": stats.path, "sha256": stats.sha256}
    agent = MLPAgent(
        obs_dim,
        goal_dim,
        nn.Sequential(*mods),
        inputs=parts,
        normalizers=norms,
        stats_source=stats.source if stats is not None else None,
        squash="tanh",
        action_low=_bounds(data, "low", action_dim),
        action_high=_bounds(data, "high", action_dim),
        critics=critics,
        encoder_layers=2,
        algo=algo,
        meta=meta,
    )
    return agent.eval()


def sb3_policy_tensors(agent: MLPAgent, algo: str | None = None) -> dict[str, torch.Tensor]:
    """The agent's actor and critic weights under the names of SB3's ``policy.pth``
    (``actor.latent_pi.<i>``/``actor.mu`` for SAC and TQC, ``actor.mu.<i>`` for TD3 and
    DDPG, ``critic.qf<j>.<i>``): what an exporter writes back into a copy of the original
    zip. For an unchanged conversion they equal the zip's own tensors exactly. SAC's and
    TQC's ``actor.log_std`` head (the exploration noise, not the deterministic policy) and
    the target networks are not part of the agent: an exporter keeps the zip's own.

    ``algo`` (default ``agent.algo``) names the SB3 layout; the exporter takes it from
    the zip the agent is written back into.

    Raises :class:`~robustcheck.errors.UsageError` for an agent that is not an SB3
    conversion (``algo`` not one of :data:`ALGOS`)."""
    algo = agent.algo if algo is None else algo
    family = _FAMILY.get(algo)
    if family is None:
        raise UsageError(f"a {algo!r} agent has no stable-baselines3 form: only SB3 conversions do")
    out: dict[str, torch.Tensor] = {}

    def put(prefix: str, lin: nn.Linear) -> None:
        # CPU copies: the zip's own tensors are CPU ones, whatever device fine-tuned the agent
        out[f"{prefix}weight"] = lin.weight.detach().cpu().clone()
        if lin.bias is not None:
            out[f"{prefix}bias"] = lin.bias.detach().cpu().clone()

    linears = [i for i, m in enumerate(agent.actor) if isinstance(m, nn.Linear)]
    for i in linears:
        if family == "sac":
            prefix = "actor.mu." if i == linears[-1] else f"actor.latent_pi.{i}."
        else:
            prefix = f"actor.mu.{i}."
        put(prefix, cast(nn.Linear, agent.actor[i]))
    for j, critic in enumerate(agent.critics):
        for i, m in enumerate(cast(nn.Sequential, critic)):
            if isinstance(m, nn.Linear):
                put(f"critic.qf{j}.{i}.", m)
    return out
