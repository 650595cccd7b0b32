"""The agent model of the paper and the protocol every attacked agent satisfies.

``o0 = concat(norm(s), norm(g))``; encoder ψ = ``ReLU(W1 o0)`` (256 units, the paper's
representation layer); actor φ = two 256-unit ReLU layers and a tanh output; critic
ϱ(s, g, a) = a 3×256 ReLU MLP on ``concat(norm(s), norm(g), a)``. The normaliser
(mean/std of the training data, clipped to ±5 as in GoFAR) lives inside the agent, so
gradients flow from the raw observation through it.

All methods are differentiable: attacks take gradients through them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import torch
from torch import nn

from robustcheck.envs import bare_id
from robustcheck.errors import UsageError

HIDDEN = 256
CLIP_RANGE = 5.0
STD_EPS = 1e-2  # GoFAR's normaliser floors the std at 0.01
OWN_NORMALISER = "own normaliser"
"""The statistics source of an agent that normalises its input itself (the paper's o0)."""


@runtime_checkable
class Agent(Protocol):
    """What robustcheck needs of a goal-conditioned agent.

    ``encode``/``act``/``q`` take raw (unnormalised) batches ``s: (n, obs_dim)``,
    ``g: (n, goal_dim)`` and must not run under ``torch.no_grad``. ``q`` may be ``None``
    for agents without a critic (they cannot be SA-attacked). ``input_stats`` gives the
    per-dimension centre and scale of the agent's own input normalisation (zeros and ones
    for an agent that has none); attacks use it to measure ε in the normalised space. An
    agent may also say where those statistics come from in a ``stats_source`` attribute
    (``None``: it has none of its own); see :meth:`InputStats.own`.
    """

    obs_dim: int
    goal_dim: int
    action_dim: int

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor: ...

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor: ...

    @property
    def q(self) -> QFunction | None: ...

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]: ...


class QFunction(Protocol):
    """``q(s, g, a) -> (n, 1)``: a critic on raw observations."""

    def __call__(self, s: torch.Tensor, g: torch.Tensor, a: torch.Tensor) -> torch.Tensor: ...


def mlp(sizes: list[int], out_act: nn.Module | None = None) -> nn.Sequential:
    """Linear layers with ReLU between them (and ``out_act`` after the last, if given)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


class Normalizer(nn.Module):
    """``clip((x − mean) / max(std, 0.01), ±5)``, stats held as buffers (saved with the agent)."""

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, dim: int, clip: float = CLIP_RANGE):
        super().__init__()
        self.clip = clip
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def fit(self, x: torch.Tensor) -> None:
        """Set the stats from data ``x: (n, dim)``."""
        x = x.double()
        self.mean.copy_(x.mean(0).float())
        self.std.copy_(x.std(0, unbiased=False).clamp_min(STD_EPS).float())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / self.std).clamp(-self.clip, self.clip)


class Critic(nn.Module):
    """ϱ(s, g, a): a 3×256 ReLU MLP on the agent's normalised input and the action."""

    def __init__(
        self,
        in_dim: int,
        action_dim: int,
        norm: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    ):
        super().__init__()
        self.net = mlp([in_dim + action_dim, HIDDEN, HIDDEN, HIDDEN, 1])
        self._norm = [norm]  # shared with the agent; a list keeps it out of state_dict twice

    def forward(self, s: torch.Tensor, g: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([self._norm[0](s, g), a], -1))


class GCAgent(nn.Module):
    """The paper's goal-conditioned agent: normaliser → encoder ψ → actor φ (+ critic ϱ).

    Example:
        >>> agent = GCAgent(obs_dim=10, goal_dim=3, action_dim=4)
        >>> s, g = torch.zeros(5, 10), torch.zeros(5, 3)
        >>> agent.encode(s, g).shape, agent.act(s, g).shape, agent.q(s, g, agent.act(s, g)).shape
        (torch.Size([5, 256]), torch.Size([5, 4]), torch.Size([5, 1]))
    """

    stats_source: ClassVar[str] = OWN_NORMALISER
    """ε in the ``norm`` space is measured in this agent's own normaliser's units."""

    def __init__(self, obs_dim: int, goal_dim: int, action_dim: int, critic: bool = True):
        super().__init__()
        self.obs_dim, self.goal_dim, self.action_dim = obs_dim, goal_dim, action_dim
        self.s_norm = Normalizer(obs_dim)
        self.g_norm = Normalizer(goal_dim)
        self.encoder = nn.Sequential(nn.Linear(obs_dim + goal_dim, HIDDEN), nn.ReLU())
        self.actor = mlp([HIDDEN, HIDDEN, HIDDEN, action_dim], nn.Tanh())
        self.critic = Critic(obs_dim + goal_dim, action_dim, self.normalize) if critic else None

    # -- the Agent protocol -------------------------------------------------------------
    def normalize(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """``o0 = concat(norm(s), norm(g))``."""
        return torch.cat([self.s_norm(s), self.g_norm(g)], -1)

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """ψ(s, g): the 256-unit first-layer representation."""
        return self.encoder(self.normalize(s, g))

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """π(s, g) = φ(ψ(s, g)) ∈ [−1, 1]^action_dim."""
        return self.actor(self.encode(s, g))

    @property
    def q(self) -> Critic | None:
        """The critic ϱ(s, g, a), or ``None`` if this agent was built without one."""
        return self.critic

    s_norm: Normalizer
    g_norm: Normalizer

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(s_mean, s_std, g_mean, g_std)`` of the normaliser."""
        return self.s_norm.mean, self.s_norm.std, self.g_norm.mean, self.g_norm.std

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.act(s, g)

    def fit_normalizer(self, s: torch.Tensor, g: torch.Tensor) -> None:
        """Set the normaliser's stats from training observations and goals."""
        self.s_norm.fit(s)
        self.g_norm.fit(g)


def check_finite(actions: Any, name: str, where: str) -> None:
    """A :class:`UsageError` if any action (a tensor or an array) is NaN or inf: no env is
    stepped with one."""
    if not bool(torch.as_tensor(actions).isfinite().all()):
        raise UsageError(
            f"{name}'s policy returned NaN or inf actions {where}: check its weights and its "
            "input handling (robustcheck never steps an env with them)"
        )


@dataclass(frozen=True)
class LoadedAgent:
    """An agent with its metadata: what a checkpoint or a zoo entry loads into.

    The metadata travels beside the agent rather than as an attribute on a module, so
    reports can name the agent, its file's sha256 and its critic without guessing.

    Example:
        >>> la = LoadedAgent(GCAgent(10, 3, 4), {"name": "mine", "env_id": "FetchReach-v4"})
        >>> la.name, la.env_id, la.sha256
        ('mine', 'FetchReach-v4', None)
    """

    agent: Agent
    """The agent itself (the :class:`Agent` protocol)."""
    meta: Mapping[str, Any] = field(default_factory=dict)
    """Its checkpoint metadata (``name``, ``env_id``, ``sha256``, ``critic``, ``path``, …)."""

    @classmethod
    def of(cls, agent: Agent | LoadedAgent) -> LoadedAgent:
        """``agent`` as a :class:`LoadedAgent`: passed through, or wrapped with the
        metadata an adapter declares (its ``meta`` attribute), or with its type's name."""
        if isinstance(agent, LoadedAgent):
            return agent
        missing = [a for a in ("obs_dim", "goal_dim", "act") if not hasattr(agent, a)]
        if missing:  # (a bare torch actor knows neither its input layout nor its sizes)
            raise UsageError(
                f"a {type(agent).__name__} is not an agent (no {', '.join(missing)}): wrap a "
                "torch actor with rc.agents.from_torch(actor, obs_dim, goal_dim), or pass a "
                "zoo name, a checkpoint or an SB3 zip"
            )
        declared = getattr(type(agent), "declares_meta", False) and getattr(agent, "meta", None)
        return cls(agent, dict(declared) if declared else {"name": type(agent).__name__})

    @property
    def name(self) -> str:
        """How reports name the agent."""
        return str(self.meta.get("name", type(self.agent).__name__))

    @property
    def env_id(self) -> str | None:
        """The env the agent was trained for, when its metadata says."""
        return self._text("env_id")

    def env_kwargs_on(
        self, env_id: object, given: Mapping[str, Any] | None = None
    ) -> Mapping[str, Any] | None:
        """The make kwargs an evaluation of this agent on ``env_id`` uses: ``given`` when
        given (as given: the env's maker validates them); else, on its own env id, the
        kwargs it was trained with (its metadata's
        ``env_kwargs``: a maze made to end at its goal); else ``None`` (the registered
        ones). One rule for every command and API that makes its env.

        Example:
            >>> a = LoadedAgent(None, {"env_id": "E", "env_kwargs": {"continuing_task": False}})
            >>> a.env_kwargs_on("E"), a.env_kwargs_on("F"), a.env_kwargs_on("E", {})
            ({'continuing_task': False}, None, {})
        """
        if given is not None:
            return given
        recorded = self.meta.get("env_kwargs")
        own = self.env_id
        if recorded and isinstance(env_id, str) and own and bare_id(env_id) == bare_id(own):
            return dict(recorded)
        return None

    @property
    def sha256(self) -> str | None:
        """sha256 of the checkpoint file it was loaded from, if any."""
        return self._text("sha256")

    @property
    def path(self) -> str | None:
        """The checkpoint file it was loaded from, if any."""
        return self._text("path")

    @property
    def critic(self) -> str | None:
        """What the agent's critic is (reports name the critic an SA attack used)."""
        return self._text("critic")

    def _text(self, key: str) -> str | None:
        value = self.meta.get(key)
        return None if value is None else str(value)

    def renamed(self, name: str) -> LoadedAgent:
        """The same agent under another report name."""
        return LoadedAgent(self.agent, {**self.meta, "name": name})


@dataclass(frozen=True)
class InputStats:
    """Per-dimension centre and scale of an agent's input, and where they came from: the
    units of ε in the ``norm`` space (one unit of ε = one std of that dimension).

    Example:
        >>> st = InputStats.own(GCAgent(10, 3, 4))
        >>> st.source, tuple(st.s_std.shape)
        ('own normaliser', (10,))
    """

    s_mean: torch.Tensor
    """Centre of each state dimension."""
    s_std: torch.Tensor
    """Scale of each state dimension."""
    g_mean: torch.Tensor
    """Centre of each goal dimension."""
    g_std: torch.Tensor
    """Scale of each goal dimension."""
    source: str
    """Where they come from (reports print it): ``own normaliser``, a VecNormalize file,
    a dataset, or the agent's seeded clean rollouts."""

    @classmethod
    def own(cls, agent: Agent) -> InputStats | None:
        """The agent's own statistics, or ``None`` when it has no normaliser of its own
        (its ``stats_source`` is ``None``, or, without one, its ``input_stats`` are zeros
        and ones): ε in ``norm`` space then needs statistics from elsewhere."""
        s_mean, s_std, g_mean, g_std = agent.input_stats()
        declared = getattr(agent, "stats_source", "")
        if declared is None:
            return None
        if not declared:
            identity = all(bool((t == 0).all()) for t in (s_mean, g_mean)) and all(
                bool((t == 1).all()) for t in (s_std, g_std)
            )
            if identity:
                return None
            declared = "the agent's input_stats()"
        return cls(s_mean, s_std, g_mean, g_std, str(declared))

    @classmethod
    def from_data(cls, s: torch.Tensor, g: torch.Tensor, source: str) -> InputStats:
        """Mean and std (floored at the normaliser's 0.01) of observed states ``s: (n,
        obs_dim)`` and goals ``g: (n, goal_dim)``."""
        s, g = s.double(), g.double()
        return cls(
            s.mean(0).float(),
            s.std(0, unbiased=False).clamp_min(STD_EPS).float(),
            g.mean(0).float(),
            g.std(0, unbiased=False).clamp_min(STD_EPS).float(),
            source,
        )


TRANSFERRED = ", transferred"
"""How a critic note ends when the SA attack went through another agent's critic."""


def is_transferred(critic: str | None) -> bool:
    """Whether a report's critic note names another agent's critic (:func:`with_critic`)."""
    return bool(critic) and str(critic).endswith(TRANSFERRED)


class AgentWrapper(nn.Module):
    """An agent that is ``inner`` but for what a subclass overrides: the one delegation
    of the :class:`Agent` protocol (the certified bound looks through it to the network)."""

    def __init__(self, agent: Agent):
        super().__init__()
        self.inner = agent
        self.obs_dim, self.goal_dim, self.action_dim = (
            agent.obs_dim,
            agent.goal_dim,
            agent.action_dim,
        )
        # (None says "no normaliser of its own"; absent and "" say "look at input_stats")
        self.stats_source: str | None = getattr(agent, "stats_source", "")

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.inner.encode(s, g)

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.inner.act(s, g)

    @property
    def q(self) -> QFunction | None:
        return self.inner.q

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.inner.input_stats()

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.act(s, g)


class WithInputStats(AgentWrapper):
    """An agent whose ``norm``-space ε is measured with ``stats`` (it has none of its own):
    everything else is the wrapped agent's."""

    def __init__(self, agent: Agent, stats: InputStats):
        super().__init__(agent)
        self.stats = stats
        self.stats_source = stats.source

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        st = self.stats
        return st.s_mean, st.s_std, st.g_mean, st.g_std


class WithCritic(AgentWrapper):
    """An agent whose SA attacks go through another agent's critic (a transfer attack):
    its policy, encoder and statistics are its own. The other agent is held whole, so its
    critic keeps the normaliser it was trained with (and moves with it to a device)."""

    def __init__(self, agent: Agent, critic_of: Agent):
        super().__init__(agent)
        self.critic_of = critic_of

    @property
    def q(self) -> QFunction | None:
        return self.critic_of.q


def with_critic(agent: Agent | LoadedAgent, critic_of: Agent | LoadedAgent) -> LoadedAgent:
    """``agent`` with SA attacks crafted through ``critic_of``'s critic instead of its own:
    the check that a hardened agent's robustness is not its own critic's flat gradients
    (gradient masking), or an SA attack on an agent without a critic (GCSL, GoFAR) through
    one trained on the same task. Its reports name the critic used; a
    :class:`UsageError` if ``critic_of`` has no critic or its sizes or env differ.

    Example:
        >>> a = LoadedAgent(GCAgent(10, 3, 4, critic=False), {"name": "gcsl"})
        >>> b = LoadedAgent(GCAgent(10, 3, 4), {"name": "ddpg", "critic": "its TD critic"})
        >>> t = with_critic(a, b)
        >>> t.agent.q is b.agent.q, t.name, t.critic
        (True, 'gcsl', 'critic of ddpg (its TD critic), transferred')
    """
    own, other = LoadedAgent.of(agent), LoadedAgent.of(critic_of)
    if other.agent.q is None:
        raise UsageError(
            f"{other.name} has no critic to attack {own.name} through: give an agent with "
            "one (DDPG, or a GCSL/GoFAR agent trained with an evaluation critic)"
        )
    sizes = [(x.agent.obs_dim, x.agent.goal_dim, x.agent.action_dim) for x in (own, other)]
    if sizes[0] != sizes[1]:
        raise UsageError(
            f"{other.name}'s critic takes (obs, goal, action) sizes {sizes[1]} and {own.name} "
            f"acts on {sizes[0]}: give a critic of an agent of the same env"
        )
    envs = [x.env_id for x in (own, other)]
    if envs[0] and envs[1] and bare_id(envs[0]) != bare_id(envs[1]):
        raise UsageError(
            f"{other.name} was trained on {envs[1]} and {own.name} on {envs[0]}: give a "
            "critic of an agent of the same env"
        )
    # what the critic's inputs are normalised with, where it is not its own normaliser
    # (an SB3 zip's VecNormalize file, or nothing: a zip given without its file)
    src = getattr(other.agent, "stats_source", "")
    stats = "its inputs not normalised" if src is None else f"its inputs normalised with {src}"
    said = [n for n in (other.critic, stats if src != OWN_NORMALISER and src != "" else "") if n]
    note = f" ({'; '.join(said)})" if said else ""
    meta = {**own.meta, "critic": f"critic of {other.name}{note}{TRANSFERRED}"}
    return LoadedAgent(WithCritic(own.agent, other.agent), meta)
