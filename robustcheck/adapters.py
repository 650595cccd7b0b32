"""Adapters that let foreign agents be attacked and evaluated by robustcheck.

* :func:`from_torch` wraps a plain torch actor ``actor(concat(s, g)) -> action``.
* :func:`from_sb3` reads a stable-baselines3 TD3/DDPG/SAC policy (``MultiInputPolicy``
  on Fetch dict observations, e.g. trained with HER) from its ``.zip`` *without*
  unpickling anything: the weights come from ``policy.pth`` through
  ``torch.load(weights_only=True)`` and the network is rebuilt from their shapes. SB3's
  own ``predict`` runs under ``no_grad``; the adapter calls the networks directly so
  attacks can take gradients.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

import torch
from torch import nn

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

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.encoder(torch.cat([s, g], -1))

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.actor_net(torch.cat([s, g], -1))

    @property
    def q(self) -> Any:
        if self.critic_net is None:
            return None
        return lambda s, g, a: self.critic_net(torch.cat([s, g], -1), a)

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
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


class SB3Agent(nn.Module):
    """A stable-baselines3 TD3/DDPG/SAC ``MultiInputPolicy`` rebuilt from its weights.

    SB3's ``CombinedExtractor`` flattens the dict observation in sorted key order:
    ``[achieved_goal, desired_goal, observation]``. The agent's ``achieved_goal`` input
    is read from the observation's first three entries (gripper or object position, as
    the Fetch envs define it) so only ``(s, g)`` are needed.
    """

    def __init__(self, state: dict[str, torch.Tensor], algo: str, obs_dim: int, goal_dim: int):
        super().__init__()
        self.algo = algo
        self.obs_dim, self.goal_dim = obs_dim, goal_dim
        prefix = "actor.mu." if algo in ("td3", "ddpg") else "actor.latent_pi."
        self.actor_body = _mlp_from_state(state, prefix, final_act=algo in ("td3", "ddpg"))
        if algo == "sac":
            self.mu = _linear_from_state(state, "actor.mu.")
        self.action_dim = int(
            (state["actor.mu.weight"] if algo == "sac" else _last_weight(state, "actor.mu.")).shape[0]
        )
        self.critic_body = (
            _mlp_from_state(state, "critic.qf0.", final_act=False)
            if any(k.startswith("critic.qf0.") for k in state)
            else None
        )
        self.meta: dict[str, Any] = {"name": f"sb3-{algo}", "critic": "SB3 critic qf0"}

    def _features(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        ag = s[..., : self.goal_dim]
        return torch.cat([ag, g, s], -1)

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.actor_body[1](self.actor_body[0](self._features(s, g)))

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        x = self.actor_body(self._features(s, g))
        return torch.tanh(self.mu(x)) if self.algo == "sac" else x

    @property
    def q(self) -> Any:
        if self.critic_body is None:
            return None
        return lambda s, g, a: self.critic_body(torch.cat([self._features(s, g), a], -1))

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        z_s, z_g = torch.zeros(self.obs_dim), torch.zeros(self.goal_dim)
        return z_s, torch.ones(self.obs_dim), z_g, torch.ones(self.goal_dim)


def _layer_ids(state: dict[str, torch.Tensor], prefix: str) -> list[int]:
    ids = {int(k[len(prefix):].split(".")[0]) for k in state if k.startswith(prefix) and k.endswith(".weight")}
    return sorted(ids)


def _last_weight(state: dict[str, torch.Tensor], prefix: str) -> torch.Tensor:
    return state[f"{prefix}{_layer_ids(state, prefix)[-1]}.weight"]


def _linear_from_state(state: dict[str, torch.Tensor], prefix: str) -> nn.Linear:
    w, b = state[f"{prefix}weight"], state[f"{prefix}bias"]
    lin = nn.Linear(w.shape[1], w.shape[0])
    lin.load_state_dict({"weight": w, "bias": b})
    return lin


def _mlp_from_state(state: dict[str, torch.Tensor], prefix: str, final_act: bool) -> nn.Sequential:
    ids = _layer_ids(state, prefix)
    if not ids:
        raise CheckpointError(f"the SB3 policy has no layers under {prefix!r}")
    layers: list[nn.Module] = []
    for i, idx in enumerate(ids):
        layers.append(_linear_from_state(state, f"{prefix}{idx}."))
        if i < len(ids) - 1:
            layers.append(nn.ReLU())
    if final_act:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


def from_sb3(path: str | Path, env_id: str, algo: str | None = None) -> SB3Agent:
    """Load an SB3 TD3/DDPG/SAC ``.zip`` (MultiInputPolicy) without unpickling.

    ``algo`` is inferred from the weights (SAC has ``actor.latent_pi``) when not given.
    """
    from robustcheck.envs import check_env_id, vec_env

    check_env_id(env_id)
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            raw = z.read("policy.pth")
    except (zipfile.BadZipFile, KeyError, FileNotFoundError) as e:
        raise CheckpointError(f"{path} is not a stable-baselines3 model zip ({e})") from None
    try:
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as e:  # weights_only refuses anything but tensors
        raise CheckpointError(f"{path}: policy.pth is not a plain weights file ({e})") from None
    if algo is None:
        algo = "sac" if any(k.startswith("actor.latent_pi.") for k in state) else "td3"
    if algo not in ("td3", "ddpg", "sac"):
        raise UsageError(f"unsupported SB3 algorithm {algo!r}: td3, ddpg or sac")
    vec = vec_env(env_id, 1)
    agent = SB3Agent(state, algo, vec.obs_dim, vec.goal_dim)
    want_in = vec.obs_dim + 2 * vec.goal_dim
    got_in = agent.actor_body[0].in_features
    if got_in != want_in:
        raise UsageError(
            f"{path}: the policy takes {got_in} inputs, {env_id}'s dict observation flattens to "
            f"{want_in}; load it with the env it was trained on"
        )
    agent.meta["name"] = path.stem
    agent.eval()
    return agent
