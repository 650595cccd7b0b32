"""Adapters that let foreign agents be attacked and evaluated by robustcheck.

* :func:`from_torch` wraps a plain torch actor ``actor(concat(s, g)) -> action``.
* :func:`from_sb3` reads a stable-baselines3 TD3/DDPG/SAC policy (``MultiInputPolicy``
  on Fetch dict observations, e.g. trained with HER) from its ``.zip`` *without*
  unpickling anything: the weights come from ``policy.pth`` through
  ``torch.load(weights_only=True)`` and the network is rebuilt from their shapes; the
  few settings the weights do not show (activation function, dict key order, gSDE) are
  read from the readable JSON fields of the zip's ``data`` file, never from its
  cloudpickled ``:serialized:`` blobs. SB3's own ``predict`` runs under ``no_grad``; the
  adapter calls the networks directly so attacks can take gradients.
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from robustcheck.envs import check_env_id, vec_env
from robustcheck.errors import CheckpointError, UsageError


class TorchAgent(nn.Module):
    """A plain torch actor as an :class:`~robustcheck.agent.Agent`.

    ``actor`` maps raw ``concat(s, g)`` to actions. The representation ψ for SCR attacks
    is ``encoder(x)`` if given, else the output of the actor's first ``Linear`` + its
    activation (the paper's layer 1). ``critic(concat(s, g), a)`` is optional.

    Example:
        >>> net = nn.Sequential(nn.Linear(13, 64), nn.ReLU(), nn.Linear(64, 4), nn.Tanh())
        >>> agent = from_torch(net, obs_dim=10, goal_dim=3)
        >>> agent.encode(torch.zeros(2, 10), torch.zeros(2, 3)).shape
        torch.Size([2, 64])
    """

    declares_meta = True
    """Its ``meta`` names it in reports (see :meth:`robustcheck.agent.LoadedAgent.of`)."""

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        goal_dim: int,
        action_dim: int,
        encoder: nn.Module | None = None,
        critic: nn.Module | None = None,
    ):
        super().__init__()
        self.actor_net, self.critic_net = actor, critic
        self.obs_dim, self.goal_dim, self.action_dim = obs_dim, goal_dim, action_dim
        if encoder is None:
            encoder = _first_layer(actor)
        self.encoder = encoder
        self.meta: dict[str, Any] = {"name": type(actor).__name__}
        """How reports name this agent (read through :meth:`LoadedAgent.of`)."""

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """ψ(s, g): the representation layer's output on ``concat(s, g)``."""
        return self.encoder(torch.cat([s, g], -1))

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """π(s, g) = ``actor(concat(s, g))``."""
        return self.actor_net(torch.cat([s, g], -1))

    @property
    def q(self) -> Any:
        """``q(s, g, a) = critic(concat(s, g), a)``, or ``None`` without a critic."""
        critic = self.critic_net
        if critic is None:
            return None
        return lambda s, g, a: critic(torch.cat([s, g], -1), a)

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Zeros and ones: the wrapped actor has no input normalisation of its own."""
        z_s, z_g = torch.zeros(self.obs_dim), torch.zeros(self.goal_dim)
        return z_s, torch.ones(self.obs_dim), z_g, torch.ones(self.goal_dim)


def _first_layer(net: nn.Module) -> nn.Module:
    if isinstance(net, nn.Sequential):
        mods = list(net)
        if mods and isinstance(mods[0], nn.Linear):
            return nn.Sequential(*mods[:2]) if len(mods) > 1 else mods[0]
    raise UsageError(
        "cannot find the representation layer of this actor (it is not an nn.Sequential "
        "starting with nn.Linear): pass encoder=... explicitly"
    )


def from_torch(
    actor: nn.Module,
    obs_dim: int,
    goal_dim: int,
    action_dim: int = 4,
    *,
    encoder: nn.Module | None = None,
    critic: nn.Module | None = None,
) -> TorchAgent:
    """Wrap a plain torch actor on raw ``concat(s, g)`` (see :class:`TorchAgent`)."""
    return TorchAgent(actor, obs_dim, goal_dim, action_dim, encoder, critic)


# -- stable-baselines3 ------------------------------------------------------------------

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

_ACTIVATIONS = (
    "ReLU",
    "Tanh",
    "ELU",
    "LeakyReLU",
    "SiLU",
    "GELU",
    "SELU",
    "CELU",
    "Mish",
    "Softplus",
    "Sigmoid",
    "ReLU6",
    "Hardtanh",
    "Hardswish",
)


class SB3Agent(nn.Module):
    """A stable-baselines3 TD3/DDPG/SAC ``MultiInputPolicy`` rebuilt from its weights.

    SB3's ``CombinedExtractor`` flattens the dict observation and concatenates the parts
    in the ``Dict`` space's key order, ``[achieved_goal, desired_goal, observation]`` for
    the Fetch envs (gymnasium sorts the keys). The agent takes only ``(s, g)``; it
    rebuilds ``achieved_goal`` as ``s[:, ag_start : ag_start + goal_dim]`` (the gripper
    position ``s[:, 0:3]`` on FetchReach, the object position ``s[:, 3:6]`` on the object
    tasks, see :data:`ACHIEVED_GOAL_START`).

    ``encode`` is the actor's first ``Linear`` + activation; ``act`` is the deterministic
    action (TD3/DDPG: ``mu``; SAC: ``tanh(mu(latent_pi))``, the mode of its squashed
    Gaussian) in ``[-1, 1]``, the Fetch action space, so SB3's unscaling is the identity;
    ``q`` is the critic's first Q-network ``qf0``.
    """

    declares_meta = True
    """Its ``meta`` names it in reports (see :meth:`robustcheck.agent.LoadedAgent.of`)."""

    def __init__(
        self,
        state: dict[str, torch.Tensor],
        algo: str,
        obs_dim: int,
        goal_dim: int,
        *,
        ag_start: int,
        key_order: Sequence[str] = SB3_KEYS,
        activation: type[nn.Module] = nn.ReLU,
    ):
        super().__init__()
        algo = algo.lower()
        if algo not in ("td3", "ddpg", "sac"):
            raise UsageError(f"unsupported SB3 algorithm {algo!r}: td3, ddpg or sac")
        if sorted(key_order) != sorted(SB3_KEYS):
            raise UsageError(
                f"the SB3 policy was trained on dict observations with keys {list(key_order)}, "
                f"a Fetch env has {list(SB3_KEYS)}"
            )
        if not 0 <= ag_start <= obs_dim - goal_dim:
            raise UsageError(f"ag_start={ag_start} does not fit an observation of {obs_dim}")
        self.algo = algo
        self.obs_dim, self.goal_dim = obs_dim, goal_dim
        self.ag_start = ag_start
        self.key_order = tuple(key_order)
        if algo == "sac":
            # latent_pi = [Linear, act] * k (an activation after every layer), mu = Linear
            self.actor_body = _mlp_from_state(state, "actor.latent_pi.", activation, last_act=True)
            self.mu: nn.Module = _linear_from_state(state, "actor.mu.")
            self.actor_net = nn.Sequential(self.actor_body, self.mu, nn.Tanh())
        else:
            # mu = [Linear, act] * k + Linear + Tanh
            body = _mlp_from_state(state, "actor.mu.", activation, last_act=False)
            self.actor_body = body
            self.actor_net = nn.Sequential(body, nn.Tanh())
        first = self.actor_body[0]
        assert isinstance(first, nn.Linear)
        if len(self.actor_body) < 2:
            raise UsageError("the SB3 actor has no hidden layer: there is no representation ψ")
        self.in_dim = first.in_features
        want = obs_dim + 2 * goal_dim
        if self.in_dim != want:
            raise UsageError(
                f"the SB3 policy takes {self.in_dim} inputs, the env's dict observation "
                f"flattens to {want}; load it with the env it was trained on"
            )
        last = self.mu if algo == "sac" else self.actor_body[-1]
        assert isinstance(last, nn.Linear)
        self.action_dim = last.out_features
        self.critic_body: nn.Sequential | None = None
        if any(k.startswith("critic.qf0.") for k in state):
            critic = _mlp_from_state(state, "critic.qf0.", activation, last_act=False)
            c_in, c_out = critic[0], critic[-1]
            assert isinstance(c_in, nn.Linear) and isinstance(c_out, nn.Linear)
            if (c_in.in_features, c_out.out_features) != (want + self.action_dim, 1):
                raise CheckpointError(
                    f"the SB3 critic qf0 maps {c_in.in_features} inputs to {c_out.out_features}"
                    f" outputs; expected {want + self.action_dim} to 1"
                )
            self.critic_body = critic
        self.meta: dict[str, Any] = {"name": f"sb3-{algo}", "critic": "SB3 critic qf0"}
        """How reports name this agent and its critic (read through :meth:`LoadedAgent.of`)."""

    def features(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """SB3's ``CombinedExtractor`` output for the dict observation of ``(s, g)``."""
        parts = {
            "achieved_goal": s[..., self.ag_start : self.ag_start + self.goal_dim],
            "desired_goal": g,
            "observation": s,
        }
        return torch.cat([parts[k] for k in self.key_order], -1)

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """ψ(s, g): the actor's first hidden layer (``Linear`` + activation)."""
        return self.actor_body[1](self.actor_body[0](self.features(s, g)))

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """The deterministic action, as ``model.predict(obs, deterministic=True)`` gives it."""
        return self.actor_net(self.features(s, g))

    @property
    def q(self) -> Any:
        """``qf0(features(s, g), a)``, or ``None`` if the zip holds no critic."""
        critic = self.critic_body
        if critic is None:
            return None
        return lambda s, g, a: critic(torch.cat([self.features(s, g), a], -1))

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Zeros and ones: an SB3 policy has no input normalisation of its own."""
        z_s, z_g = torch.zeros(self.obs_dim), torch.zeros(self.goal_dim)
        return z_s, torch.ones(self.obs_dim), z_g, torch.ones(self.goal_dim)

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """Same as :meth:`act`."""
        return self.act(s, g)


def _linear_from_state(state: dict[str, torch.Tensor], prefix: str) -> nn.Linear:
    w, b = state.get(f"{prefix}weight"), state.get(f"{prefix}bias")
    if w is None or w.dim() != 2 or (b is not None and b.shape != w.shape[:1]):
        raise CheckpointError(f"the SB3 policy has no linear layer {prefix.rstrip('.')!r}")
    lin = nn.Linear(w.shape[1], w.shape[0], bias=b is not None)
    lin.load_state_dict({"weight": w} if b is None else {"weight": w, "bias": b})
    return lin


def _mlp_from_state(
    state: dict[str, torch.Tensor], prefix: str, activation: type[nn.Module], last_act: bool
) -> nn.Sequential:
    """Rebuild SB3's ``create_mlp`` stack: ``Linear`` at indices 0, 2, 4, … with
    ``activation`` between them (and after the last one if ``last_act``)."""
    ids: set[int] = set()
    for k in state:
        if k.startswith(prefix):
            head = k[len(prefix) :].split(".")[0]
            if not head.isdigit():
                raise CheckpointError(f"unexpected SB3 parameter {k!r}")
            ids.add(int(head))
    if not ids:
        raise CheckpointError(f"the SB3 policy has no layers under {prefix.rstrip('.')!r}")
    order = sorted(ids)
    if order != list(range(0, 2 * len(order), 2)):
        raise CheckpointError(
            f"the SB3 layers under {prefix.rstrip('.')!r} are at {order}: only plain "
            "Linear/activation stacks (no LayerNorm, Dropout, …) are supported"
        )
    layers: list[nn.Module] = []
    prev: int | None = None
    for i, idx in enumerate(order):
        lin = _linear_from_state(state, f"{prefix}{idx}.")
        if prev is not None and lin.in_features != prev:
            raise CheckpointError(f"the SB3 layer {prefix}{idx} does not fit the one before it")
        prev = lin.out_features
        layers.append(lin)
        if last_act or i < len(order) - 1:
            layers.append(activation())
    return nn.Sequential(*layers)


def _read_data(z: zipfile.ZipFile, path: Path) -> dict[str, Any]:
    """The zip's ``data`` JSON (plain ``json``: its cloudpickled blobs are never decoded)."""
    try:
        raw = z.read("data")
    except KeyError:
        return {}
    try:
        data = json.loads(raw)
    except ValueError as e:
        raise CheckpointError(f"{path}: the 'data' entry is not JSON ({e})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: the 'data' entry is not a JSON object")
    return data


def _activation(data: dict[str, Any], path: Path) -> type[nn.Module]:
    kwargs = data.get("policy_kwargs")
    name = kwargs.get("activation_fn") if isinstance(kwargs, dict) else None
    if name is None:
        return nn.ReLU  # SB3's default for TD3, DDPG and SAC
    m = re.fullmatch(r"<class 'torch\.nn\.modules\.[\w.]*\.(\w+)'>", str(name))
    if m is None or m.group(1) not in _ACTIVATIONS:
        raise UsageError(
            f"{path}: activation_fn {name} is not one of torch.nn's {', '.join(_ACTIVATIONS)}; "
            "wrap the network yourself with robustcheck.agents.from_torch"
        )
    act: type[nn.Module] = getattr(nn, m.group(1))
    return act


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
            f"Fetch env has {list(SB3_KEYS)}"
        )
    return keys


def _check_supported(data: dict[str, Any], state: dict[str, torch.Tensor], path: Path) -> None:
    kwargs = data.get("policy_kwargs")
    kwargs = kwargs if isinstance(kwargs, dict) else {}
    if data.get("use_sde") is True or kwargs.get("use_sde") is True or "actor.log_std" in state:
        raise UsageError(f"{path}: gSDE policies (use_sde=True) are not supported")
    extractor = kwargs.get("features_extractor_class")
    if extractor is not None and "CombinedExtractor" not in str(extractor):
        raise UsageError(
            f"{path}: features_extractor_class {extractor} is not supported, only SB3's "
            "CombinedExtractor (the MultiInputPolicy default)"
        )


def _infer_algo(state: dict[str, torch.Tensor], algo: str | None, path: Path) -> str:
    if any(k.startswith("actor.latent_pi.") for k in state):
        found = "sac"
    elif any(k.startswith("actor.mu.") for k in state):
        found = "td3"
    else:
        raise CheckpointError(
            f"{path}: policy.pth holds no TD3/DDPG/SAC actor (no 'actor.mu' or "
            "'actor.latent_pi' weights)"
        )
    if algo is None:
        return found
    algo = algo.lower()
    if algo not in ("td3", "ddpg", "sac"):
        raise UsageError(f"unsupported SB3 algorithm {algo!r}: td3, ddpg or sac")
    if (algo == "sac") != (found == "sac"):
        raise UsageError(
            f"{path}: algo={algo!r} was given but the weights are those of a "
            f"{'SAC' if found == 'sac' else 'TD3/DDPG'} policy"
        )
    return algo


def from_sb3(path: str | Path, env_id: str, algo: str | None = None) -> SB3Agent:
    """Load an SB3 TD3/DDPG/SAC ``.zip`` (``MultiInputPolicy``) without unpickling.

    ``algo`` (``"td3"``, ``"ddpg"`` or ``"sac"``) is inferred from the weights (SAC has
    ``actor.latent_pi``) when not given. Raises :class:`~robustcheck.errors.CheckpointError`
    for a file that is not an SB3 zip or whose ``policy.pth`` holds anything but tensors,
    and :class:`~robustcheck.errors.UsageError` for a policy that does not fit ``env_id``
    or uses what the adapter cannot rebuild (gSDE, a custom feature extractor or
    activation). Observation statistics of a ``VecNormalize`` wrapper are not part of the
    zip and are not applied.

    Example:
        >>> agent = from_sb3("td3_her_reach.zip", "FetchReach-v4")  # doctest: +SKIP
        >>> rc.evaluate(agent, "FetchReach-v4", "scr-pgd(eps=0.1)")  # doctest: +SKIP
    """
    check_env_id(env_id)
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            raw = z.read("policy.pth")
            data = _read_data(z, path)
            try:
                version = z.read("_stable_baselines3_version").decode("utf-8", "replace")
            except KeyError:
                version = None
    except (zipfile.BadZipFile, KeyError, OSError) as e:
        raise CheckpointError(f"{path} is not a stable-baselines3 model zip ({e})") from None
    try:
        # weights_only: the restricted unpickler admits tensors and plain containers only
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as e:
        raise CheckpointError(f"{path}: policy.pth is not a plain weights file ({e})") from None
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise CheckpointError(f"{path}: policy.pth is not a state dict of tensors")
    algo = _infer_algo(state, algo, path)
    _check_supported(data, state, path)
    vec = vec_env(env_id, 1)
    agent = SB3Agent(
        state,
        algo,
        vec.obs_dim,
        vec.goal_dim,
        ag_start=ACHIEVED_GOAL_START[env_id],
        key_order=_key_order(data, path),
        activation=_activation(data, path),
    )
    agent.meta["name"] = path.stem
    if version is not None:
        agent.meta["sb3_version"] = version.strip()
    agent.eval()
    return agent
