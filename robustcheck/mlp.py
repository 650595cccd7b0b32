""":class:`MLPAgent`: any MLP policy, described by its own architecture.

A goal-conditioned MLP agent is

1. an **input assembly**: the actor's input is the concatenation of *parts*, each a slice
   of the observation ``s`` or of the desired goal ``g`` under a dict-observation key
   (SB3's ``CombinedExtractor`` takes ``[achieved_goal, desired_goal, observation]``,
   with ``achieved_goal`` a slice of ``s``; a plain torch actor takes ``[s, g]``);
2. an optional **normaliser** per part: ``clip((x − mean) / std, ±clip)`` (VecNormalize's
   ``std = sqrt(var + ε)``, GoFAR's std floored at 0.01), with the statistics' source;
3. an **actor**: ``Linear`` layers and parameter-free activations, an optional ``tanh``
   squashing and an action scaling ``low + (a + 1)/2 · (high − low)``; the representation
   ψ is its first ``encoder_layers`` modules (the first hidden layer);
4. optional **critics** on ``concat(features, action)`` (SB3's TD3/SAC have two; TQC's
   output quantiles, averaged into Q). Attacks use the first one.

:meth:`MLPAgent.architecture` writes all this as JSON and :meth:`MLPAgent.from_architecture`
rebuilds it from that JSON and the tensors alone: a checkpoint needs no code and no pickle.

Example:
    >>> from torch import nn
    >>> net = nn.Sequential(nn.Linear(13, 32), nn.ReLU(), nn.Linear(32, 4), nn.Tanh())
    >>> agent = MLPAgent(10, 3, net)
    >>> agent.act(torch.zeros(2, 10), torch.zeros(2, 3)).shape, agent.squash
    (torch.Size([2, 4]), 'tanh')
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple, Protocol, cast

import torch
from torch import nn

from robustcheck.errors import CheckpointError, UsageError

ARCH_KIND = "mlp"
"""``architecture.kind`` of an :class:`MLPAgent` checkpoint (GCAgent checkpoints have no
``architecture``)."""
ARCH_VERSION = 1
"""Version of the ``architecture`` JSON schema."""

ACTIVATIONS: dict[str, tuple[str, ...]] = {
    "ReLU": (),
    "Tanh": (),
    "Sigmoid": (),
    "SiLU": (),
    "SELU": (),
    "Mish": (),
    "Hardswish": (),
    "ReLU6": (),
    "Identity": (),
    "ELU": ("alpha",),
    "CELU": ("alpha",),
    "LeakyReLU": ("negative_slope",),
    "GELU": ("approximate",),
    "Softplus": ("beta", "threshold"),
    "Hardtanh": ("min_val", "max_val"),
}
"""The parameter-free torch activations an MLP checkpoint may name, with the settings
(constructor arguments) it records for each."""

SOURCES = ("observation", "desired_goal")
"""Where an input part is sliced from: the state ``s`` or the desired goal ``g``."""


@dataclass(frozen=True)
class InputPart:
    """One part of the actor's input: ``source[start:stop]`` under a dict-observation key.

    Example:
        >>> InputPart("achieved_goal", "observation", 0, 3).width
        3
    """

    key: str
    """The dict-observation key the part stands for (``achieved_goal``, …)."""
    source: str
    """``observation`` (a slice of ``s``) or ``desired_goal`` (a slice of ``g``)."""
    start: int
    """First index of the slice."""
    stop: int
    """One past the last index."""

    @property
    def width(self) -> int:
        """Number of inputs the part contributes."""
        return self.stop - self.start

    def to_json(self) -> dict[str, Any]:
        """The part as checkpoint JSON."""
        return {"key": self.key, "from": self.source, "start": self.start, "stop": self.stop}


def default_inputs(obs_dim: int, goal_dim: int) -> list[InputPart]:
    """``[s, g]``: the input of a plain torch actor on ``concat(s, g)``."""
    return [
        InputPart("observation", "observation", 0, obs_dim),
        InputPart("desired_goal", "desired_goal", 0, goal_dim),
    ]


class PartNormalizer(nn.Module):
    """``clip((x − mean) / std, ±clip)`` for one input part (no clip when ``clip`` is None)."""

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, clip: float | None = None):
        super().__init__()
        # float64, as VecNormalize computes: a dimension of tiny variance would lose
        # every digit of (x − mean) to float32 rounding
        mean = torch.as_tensor(mean, dtype=torch.float64).reshape(-1)
        std = torch.as_tensor(std, dtype=torch.float64).reshape(-1)
        if mean.shape != std.shape:
            raise UsageError(
                f"normaliser mean {tuple(mean.shape)} and std {tuple(std.shape)} differ"
            )
        if not (torch.isfinite(mean).all() and torch.isfinite(std).all() and (std > 0).all()):
            raise UsageError("normaliser statistics must be finite with std > 0")
        if clip is not None and not (math.isfinite(clip) and clip > 0):
            raise UsageError(f"normaliser clip must be a finite number > 0, got {clip}")
        self.register_buffer("mean", mean.clone())
        self.register_buffer("std", std.clone())
        self.clip = None if clip is None else float(clip)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The normalised part, in float64 (the caller casts it to the actor's dtype)."""
        y = (x.double() - self.mean) / self.std
        return y if self.clip is None else y.clamp(-self.clip, self.clip)


# -- layers <-> JSON ---------------------------------------------------------------------------


def activation_spec(module: nn.Module) -> dict[str, Any]:
    """The JSON of one activation module (``UsageError`` if it is not one of
    :data:`ACTIVATIONS`, exactly: subclasses may compute anything)."""
    name = type(module).__name__
    if name not in ACTIVATIONS or type(module) is not getattr(nn, name):
        raise UsageError(
            f"{type(module).__name__} is not a torch activation robustcheck can record "
            f"({', '.join(ACTIVATIONS)})"
        )
    spec: dict[str, Any] = {"act": name}
    for attr in ACTIVATIONS[name]:
        spec[attr] = getattr(module, attr)
    return spec


def layers_spec(net: nn.Sequential) -> list[dict[str, Any]]:
    """The JSON of an ``nn.Sequential`` of ``Linear`` layers and activations: one entry
    per module, ``{"linear": [in, out], "bias": true}`` or ``{"act": "ReLU", …}``."""
    out: list[dict[str, Any]] = []
    for m in net:
        if type(m) is nn.Linear:
            out.append({"linear": [m.in_features, m.out_features], "bias": m.bias is not None})
        elif isinstance(m, nn.Sequential):
            out.extend(layers_spec(m))
        else:
            out.append(activation_spec(m))
    return out


def flatten(net: nn.Sequential) -> nn.Sequential:
    """``net`` with nested ``nn.Sequential`` blocks spliced in (same modules, same weights)."""
    mods: list[nn.Module] = []
    for m in net:
        mods.extend(flatten(m) if isinstance(m, nn.Sequential) else [m])
    return nn.Sequential(*mods)


def _build_layers(spec: Any, what: str) -> nn.Sequential:
    if not isinstance(spec, list) or not spec:
        raise CheckpointError(f"{what}: expected a non-empty list of layers")
    mods: list[nn.Module] = []
    for i, entry in enumerate(spec):
        if not isinstance(entry, dict):
            raise CheckpointError(f"{what}[{i}] is not a JSON object")
        if "linear" in entry:
            dims = entry["linear"]
            if not (
                isinstance(dims, list)
                and len(dims) == 2
                and all(isinstance(d, int) and not isinstance(d, bool) and d > 0 for d in dims)
            ):
                raise CheckpointError(f"{what}[{i}]: linear needs [in, out] positive integers")
            mods.append(nn.Linear(dims[0], dims[1], bias=bool(entry.get("bias", True))))
        elif "act" in entry:
            name = entry["act"]
            if name not in ACTIVATIONS:
                raise CheckpointError(
                    f"{what}[{i}]: unknown activation {name!r} ({', '.join(ACTIVATIONS)})"
                )
            kwargs = {k: entry[k] for k in ACTIVATIONS[name] if k in entry}
            try:
                mods.append(getattr(nn, name)(**kwargs))
            except (TypeError, ValueError) as e:
                raise CheckpointError(f"{what}[{i}]: bad {name} settings ({e})") from None
        else:
            raise CheckpointError(f"{what}[{i}] is neither a linear layer nor an activation")
    return nn.Sequential(*mods)


def first_hidden_layer(modules: Sequence[nn.Module]) -> int:
    """How many of an actor's modules are its first hidden layer, the representation ψ
    SCR attacks: its first ``Linear`` and every module up to the next ``Linear`` (the
    activation, and any normalisation or dropout around it), all of them when there is
    no second ``Linear``.

    Example:
        >>> first_hidden_layer([nn.Linear(3, 4), nn.ReLU(), nn.Linear(4, 2), nn.Tanh()])
        2
        >>> first_hidden_layer([nn.Linear(3, 4), nn.Dropout(), nn.ReLU(), nn.Linear(4, 2)])
        3
    """
    nxt = (i for i, m in enumerate(modules) if i > 0 and isinstance(m, nn.Linear))
    return next(nxt, len(modules))


def _linears(net: nn.Sequential) -> list[nn.Linear]:
    return [m for m in net if isinstance(m, nn.Linear)]


def _check_mlp(net: nn.Sequential, what: str) -> tuple[int, int]:
    """``(in, out)`` of a Linear/activation stack whose layers fit each other."""
    lins = _linears(net)
    if not lins:
        raise UsageError(f"{what} has no Linear layer")
    for a, b in itertools.pairwise(lins):
        if b.in_features != a.out_features:
            raise UsageError(
                f"{what}: a Linear layer takes {b.in_features} inputs after one giving "
                f"{a.out_features}"
            )
    layers_spec(net)  # every module is recordable
    return lins[0].in_features, lins[-1].out_features


def _sizes(net: nn.Sequential) -> list[int]:
    lins = _linears(net)
    return [lins[0].in_features, *(lin.out_features for lin in lins)]


class ThreatStats(Protocol):
    """Per-dimension centre and scale of the input (:class:`robustcheck.agent.InputStats`
    has them): the units of ``norm``-space ε."""

    @property
    def s_mean(self) -> torch.Tensor: ...
    @property
    def s_std(self) -> torch.Tensor: ...
    @property
    def g_mean(self) -> torch.Tensor: ...
    @property
    def g_std(self) -> torch.Tensor: ...


_STAT_NAMES = ("s_mean", "s_std", "g_mean", "g_std")


class _Stats(NamedTuple):
    s_mean: torch.Tensor
    s_std: torch.Tensor
    g_mean: torch.Tensor
    g_std: torch.Tensor


EVAL_CRITIC_HIDDEN = (256, 256, 256)
"""Hidden widths of the evaluation critic :meth:`MLPAgent.fresh_critics` gives an agent
without one (the paper's critic ϱ)."""


def policy_parameters(agent: Any) -> list[nn.Parameter]:
    """The parameters an actor optimiser steps, each once: ψ's then the rest of the
    actor's. A :class:`~robustcheck.agent.GCAgent` keeps them apart (``encoder``,
    ``actor``); an :class:`MLPAgent`'s ``actor`` holds both (:meth:`MLPAgent.policy_parameters`)."""
    if isinstance(agent, MLPAgent):
        return agent.policy_parameters()
    return [*agent.encoder.parameters(), *agent.actor.parameters()]


class MLPCritic(nn.Module):
    """An :class:`MLPAgent`'s critics as the training algorithms see one critic: called as
    ``critic(s, g, a)`` it is critic 0's Q-value (what attacks and the actor's loss use);
    its parameters are every critic's (what the critic optimiser steps); :meth:`all` gives
    each critic's Q. A view: it shares the agent's critic modules."""

    def __init__(self, agent: MLPAgent):
        super().__init__()
        self.nets = agent.critics
        self._agent = [agent]  # a list: not a submodule (no cycle in modules())

    def forward(self, s: torch.Tensor, g: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """Critic 0's ``Q(s, g, a)``, ``(n, 1)``."""
        return self._agent[0].q_all(s, g, a, first_only=True)[0]

    def all(self, s: torch.Tensor, g: torch.Tensor, a: torch.Tensor) -> list[torch.Tensor]:
        """Every critic's ``Q(s, g, a)``."""
        return self._agent[0].q_all(s, g, a)


# -- the agent -------------------------------------------------------------------------------


class MLPAgent(nn.Module):
    """Any MLP goal-conditioned policy: input parts → normaliser → actor (+ critics).

    Args:
        obs_dim, goal_dim: sizes of ``s`` and ``g``.
        actor: ``nn.Sequential`` of ``Linear`` layers and :data:`ACTIVATIONS` (nested
            Sequentials are flattened); a trailing ``nn.Tanh`` becomes ``squash="tanh"``.
        inputs: the parts concatenated into the actor's input (default ``[s, g]``).
        normalizers: per part, a :class:`PartNormalizer` or ``None`` (default: none).
        stats_source: where the normaliser's statistics come from (default ``"own
            normaliser"`` when there is one; ``None`` without one).
        squash: ``"tanh"`` or ``None``, applied after the actor.
        action_low, action_high: the action space bounds; a squashed action in [−1, 1] is
            mapped onto them (as SB3's ``unscale_action``). Default ±1.
        critics: ``nn.Sequential`` Q-networks on ``concat(features, action in [−1, 1])``
            with one output (a Q-value) or several (quantiles, averaged).
        encoder_layers: how many leading actor modules form ψ (default: the first
            ``Linear`` and the activation after it).
        algo: what made the policy (``sac``, ``td3``, ``torch``, …).
        meta: how reports name it (``name``, ``critic``, ``path``, ``sha256``, …).
    """

    declares_meta: ClassVar[bool] = True
    """Its ``meta`` names it in reports (see :meth:`robustcheck.agent.LoadedAgent.of`)."""

    _low: torch.Tensor
    _high: torch.Tensor

    def __init__(
        self,
        obs_dim: int,
        goal_dim: int,
        actor: nn.Sequential,
        *,
        inputs: Sequence[InputPart] | None = None,
        normalizers: Sequence[PartNormalizer | None] | None = None,
        stats_source: str | None = None,
        squash: str | None = None,
        action_low: Sequence[float] | None = None,
        action_high: Sequence[float] | None = None,
        critics: Sequence[nn.Sequential] = (),
        encoder_layers: int | None = None,
        algo: str = "mlp",
        meta: Mapping[str, Any] | None = None,
    ):
        super().__init__()
        if not isinstance(actor, nn.Sequential):
            raise UsageError("the actor must be an nn.Sequential of Linear layers and activations")
        actor = flatten(actor)
        if squash is None and len(actor) and type(actor[-1]) is nn.Tanh:
            actor, squash = nn.Sequential(*list(actor)[:-1]), "tanh"
        if squash not in (None, "tanh"):
            raise UsageError(f"squash must be 'tanh' or None, got {squash!r}")
        in_dim, action_dim = _check_mlp(actor, "the actor")
        if not isinstance(actor[0], nn.Linear) or not isinstance(actor[-1], nn.Linear):
            raise UsageError(
                "the actor must start with a Linear layer and end with one (then an optional Tanh)"
            )
        self.obs_dim, self.goal_dim, self.action_dim = int(obs_dim), int(goal_dim), action_dim
        parts = list(inputs) if inputs is not None else default_inputs(obs_dim, goal_dim)
        for p in parts:
            size = obs_dim if p.source == "observation" else goal_dim
            if p.source not in SOURCES or not 0 <= p.start < p.stop <= size:
                raise UsageError(
                    f"input part {p.key!r} takes {p.source}[{p.start}:{p.stop}], which does not "
                    f"fit a {p.source} of {size}"
                )
        self.inputs = tuple(parts)
        self.in_dim = sum(p.width for p in parts)
        if in_dim != self.in_dim:
            raise UsageError(
                f"the actor takes {in_dim} inputs, its input parts "
                f"({', '.join(p.key for p in parts)}) give {self.in_dim}"
            )
        norms = list(normalizers) if normalizers is not None else [None] * len(parts)
        if len(norms) != len(parts):
            raise UsageError(f"{len(norms)} normalisers for {len(parts)} input parts")
        self.norms = nn.ModuleDict()
        for i, (p, n) in enumerate(zip(parts, norms)):
            if n is None:
                continue
            if n.mean.numel() != p.width:
                raise UsageError(
                    f"the normaliser of {p.key!r} has {n.mean.numel()} statistics for "
                    f"{p.width} inputs"
                )
            self.norms[str(i)] = n
        if stats_source is None and len(self.norms):
            stats_source = "own normaliser"
        self.stats_source: str | None = stats_source if len(self.norms) else None
        """Where the normaliser's statistics come from; ``None`` without a normaliser."""
        self.actor = actor
        self.squash = squash
        low = [-1.0] * action_dim if action_low is None else [float(x) for x in action_low]
        high = [1.0] * action_dim if action_high is None else [float(x) for x in action_high]
        if len(low) != action_dim or len(high) != action_dim:
            raise UsageError(f"action bounds of {len(low)}/{len(high)} values for {action_dim}")
        if not all(
            math.isfinite(lo) and math.isfinite(hi) and lo < hi for lo, hi in zip(low, high)
        ):
            raise UsageError("action bounds must be finite with low < high")
        self.action_low, self.action_high = low, high
        self._scaled = squash is not None and (
            any(x != -1.0 for x in low) or any(x != 1.0 for x in high)
        )
        self.register_buffer("_low", torch.tensor(low), persistent=False)
        self.register_buffer("_high", torch.tensor(high), persistent=False)
        self.critics = nn.ModuleList()
        outs = set()
        for j, c in enumerate(critics):
            if not isinstance(c, nn.Sequential):
                raise UsageError("critics must be nn.Sequential Q-networks")
            c = flatten(c)
            c_in, c_out = _check_mlp(c, f"critic {j}")
            if c_in != self.in_dim + action_dim:
                raise UsageError(
                    f"critic {j} takes {c_in} inputs; features + action are "
                    f"{self.in_dim} + {action_dim}"
                )
            outs.add(c_out)
            self.critics.append(c)
        if len(outs) > 1:
            raise UsageError(f"the critics have different output sizes {sorted(outs)}")
        if encoder_layers is None:
            encoder_layers = first_hidden_layer(list(actor))
        if not 1 <= encoder_layers < len(actor):
            raise UsageError(
                f"the representation ψ needs a hidden layer: encoder_layers={encoder_layers} "
                f"of an actor with {len(actor)} modules"
            )
        self.encoder_layers = int(encoder_layers)
        self.algo = str(algo)
        self.meta: dict[str, Any] = dict(meta or {})
        """How reports name this agent and its critic (read through :meth:`LoadedAgent.of`)."""
        self.meta.setdefault("name", f"mlp-{self.algo}")
        if len(self.critics):
            self.meta.setdefault("critic", f"{self.algo} critic 0 of {len(self.critics)}")

    @property
    def threat_stats(self) -> ThreatStats | None:
        """For an agent without a normaliser: the statistics :meth:`input_stats` reports
        (set by :meth:`set_threat_stats`), so a fine-tuning's attacks (SCAA's twins,
        SAReg's balls) and every later evaluation measure ε in the ``norm`` space the
        fix was verified in. Saved in the checkpoint with their source."""
        if not hasattr(self, "threat_s_mean"):
            return None
        return _Stats(*(cast(torch.Tensor, getattr(self, f"threat_{n}")) for n in _STAT_NAMES))

    def set_threat_stats(self, stats: ThreatStats, source: str) -> None:
        """Measure this agent's ``norm``-space ε in ``stats`` (it has no normaliser; the
        actions do not change): what a fix of a foreign agent records, so the hardened
        agent is scanned later in the threat model it was verified in, not in statistics
        of its own new rollouts. ``source`` says where they came from."""
        if len(self.norms):
            raise UsageError("the agent has a normaliser: its ε is measured in its statistics")
        for name in _STAT_NAMES:
            t = getattr(stats, name)
            want = self.obs_dim if name.startswith("s") else self.goal_dim
            if tuple(t.shape) != (want,):
                raise UsageError(
                    f"threat statistics {name} have shape {tuple(t.shape)}, not ({want},)"
                )
            self.register_buffer(f"threat_{name}", t.detach().clone().float())
        self.stats_source = str(source)

    # -- the Agent protocol ----------------------------------------------------------------
    def features(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """The actor's (normalised) input assembled from ``(s, g)``."""
        dtype = next(self.actor.parameters()).dtype
        normalised = len(self.norms) > 0
        out = []
        for i, p in enumerate(self.inputs):
            x = (s if p.source == "observation" else g)[..., p.start : p.stop]
            if str(i) in self.norms:
                x = self._norm(i)(x)
            out.append(x.double() if normalised else x.to(dtype))
        return torch.cat(out, -1).to(dtype)

    def _norm(self, i: int) -> PartNormalizer:
        return cast(PartNormalizer, self.norms[str(i)])

    def _critic(self, j: int) -> nn.Sequential:
        return cast(nn.Sequential, self.critics[j])

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """ψ(s, g): the output of the actor's first hidden layer."""
        x = self.features(s, g)
        for m in list(self.actor)[: self.encoder_layers]:
            x = m(x)
        return x

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """The deterministic action, in the env's action space."""
        a = self.actor(self.features(s, g))
        if self.squash == "tanh":
            a = torch.tanh(a)
        if self._scaled:
            a = self._low + 0.5 * (a + 1.0) * (self._high - self._low)
        return a

    def _critic_action(self, a: torch.Tensor) -> torch.Tensor:
        if self._scaled:
            return 2.0 * (a - self._low) / (self._high - self._low) - 1.0
        return a

    def q_all(
        self, s: torch.Tensor, g: torch.Tensor, a: torch.Tensor, *, first_only: bool = False
    ) -> list[torch.Tensor]:
        """Every critic's Q-value ``(n, 1)`` (quantile outputs averaged); with
        ``first_only``, critic 0's alone."""
        x = torch.cat([self.features(s, g), self._critic_action(a)], -1)
        critics = list(self.critics)[:1] if first_only else list(self.critics)
        return [c(x).mean(-1, keepdim=True) for c in critics]

    @property
    def q(self) -> Any:
        """The first critic ``q(s, g, a) -> (n, 1)`` (what SA attacks use), or ``None``."""
        if not len(self.critics):
            return None
        first = self._critic(0)

        def q0(s: torch.Tensor, g: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
            x = torch.cat([self.features(s, g), self._critic_action(a)], -1)
            return first(x).mean(-1, keepdim=True)

        return q0

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per-dimension ``(s_mean, s_std, g_mean, g_std)`` of the normaliser (zeros and
        ones where a dimension is not normalised; the widest part covering a dimension
        wins, so ``observation`` beats an ``achieved_goal`` slice of it). An agent without
        a normaliser reports its :attr:`threat_stats` when they are set (fine-tuning)."""
        if self.threat_stats is not None and not len(self.norms):
            st = self.threat_stats
            return st.s_mean, st.s_std, st.g_mean, st.g_std
        # on the agent's device: attacks (evaluation's, SCAA's twins, SAReg's balls) build
        # their ε-ball from these beside the inputs
        dev, dims = next(self.actor.parameters()).device, (self.obs_dim, self.goal_dim)
        s_mean, g_mean = (torch.zeros(n, device=dev) for n in dims)
        s_std, g_std = (torch.ones(n, device=dev) for n in dims)
        order = sorted(range(len(self.inputs)), key=lambda i: self.inputs[i].width)
        for i in order:
            p = self.inputs[i]
            if str(i) not in self.norms:
                continue
            norm = self._norm(i)
            mean, std = (s_mean, s_std) if p.source == "observation" else (g_mean, g_std)
            mean[p.start : p.stop] = norm.mean.detach().float()
            std[p.start : p.stop] = norm.std.detach().float()
        return s_mean, s_std, g_mean, g_std

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """Same as :meth:`act`."""
        return self.act(s, g)

    # -- the training surface (what robustcheck's algorithms fine-tune) ----------------------
    @property
    def encoder(self) -> nn.Sequential:
        """ψ's modules: the actor's first :attr:`encoder_layers` modules (the first hidden
        layer and its activation), **shared**, not copied, in a fresh ``nn.Sequential``
        (not a submodule: the weights stay under ``actor.*``). SimSR trains these and copies
        them into its target encoder, which takes :meth:`normalize`'s output."""
        return nn.Sequential(*list(self.actor)[: self.encoder_layers])

    @property
    def head(self) -> nn.Sequential:
        """The rest of the actor after :attr:`encoder` (shared modules, as ``encoder``);
        ``head(encoder(normalize(s, g)))`` is the actor's output before squashing."""
        return nn.Sequential(*list(self.actor)[self.encoder_layers :])

    def policy_parameters(self) -> list[nn.Parameter]:
        """The parameters of ψ and the rest of the actor, each once: what an actor
        optimiser steps (``encoder`` and ``head`` together are ``actor``)."""
        return list(self.actor.parameters())

    @property
    def critic(self) -> MLPCritic | None:
        """Every critic as one module (``critic(s, g, a)`` is critic 0's Q, its parameters
        are all critics'), or ``None`` without critics: the DDPG-style fine-tuning trains
        them all toward one clipped double-Q target (:meth:`q_all`)."""
        return MLPCritic(self) if len(self.critics) else None

    def normalize(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """The encoder's input, :meth:`features` (the normalised parts, or the raw ones
        without a normaliser): what ``GCAgent.normalize`` is to a GCAgent."""
        return self.features(s, g)

    def g_norm(self, x: torch.Tensor) -> torch.Tensor:
        """Goal-space vectors (desired or achieved goals) through the desired goal's
        normaliser, as GoFAR's discriminator takes them; unchanged without one."""
        dtype = next(self.actor.parameters()).dtype
        for i, p in enumerate(self.inputs):
            full = p.source == "desired_goal" and p.start == 0 and p.stop == self.goal_dim
            if full and str(i) in self.norms:
                return self._norm(i)(x).to(dtype)
        return x.to(dtype)

    def fresh_critics(self) -> None:
        """Re-initialise every critic in place (same layers), or give an agent without one
        a 3×256 ReLU Q-network on ``concat(features, action)``: the start of an evaluation
        critic ``Q^π`` fitted from scratch (:mod:`robustcheck.algos.eval_critic`)."""
        if not len(self.critics):
            width = self.in_dim + self.action_dim
            layers: list[nn.Module] = []
            for a, b in itertools.pairwise([width, *EVAL_CRITIC_HIDDEN, 1]):
                layers += [nn.Linear(a, b), nn.ReLU()]
            self.critics.append(nn.Sequential(*layers[:-1]))
            return
        for c in self.critics:
            for m in c.modules():
                if isinstance(m, nn.Linear):
                    m.reset_parameters()

    # -- description -------------------------------------------------------------------------
    @property
    def critic_outputs(self) -> int:
        """Outputs per critic: 1 (a Q-value) or the number of quantiles (0: no critic)."""
        return _linears(self._critic(0))[-1].out_features if len(self.critics) else 0

    def describe(self) -> dict[str, str]:
        """What a person wants to know about the agent, as short lines (``import`` prints
        them)."""
        acts = sorted({m["act"] for m in layers_spec(self.actor) if "act" in m}) or ["none"]
        out = {
            "algorithm": self.algo,
            "inputs": " + ".join(f"{p.key}[{p.width}]" for p in self.inputs),
            "actor": "→".join(map(str, _sizes(self.actor)))
            + f" ({', '.join(acts)}; output {self.squash or 'linear'})",
            "stats source": self.stats_source or "none",
        }
        if len(self.critics):
            sizes = "→".join(map(str, _sizes(self._critic(0))))
            quant = f", {self.critic_outputs} quantiles averaged" if self.critic_outputs > 1 else ""
            out["critics"] = f"{len(self.critics)} × {sizes}{quant} (attacks use critic 0)"
        else:
            out["critics"] = "none (SA attacks are not available)"
        return out

    # -- checkpoint JSON ----------------------------------------------------------------------
    def architecture(self) -> dict[str, Any]:
        """The architecture as checkpoint JSON (weights are :meth:`state_dict`)."""
        parts = []
        for i, p in enumerate(self.inputs):
            entry = p.to_json()
            if str(i) in self.norms:
                clip = self._norm(i).clip
                entry["norm"] = {"clip": clip}
            parts.append(entry)
        critics = None
        if len(self.critics):
            critics = {
                "count": len(self.critics),
                "input": "features+action",
                "layers": [layers_spec(self._critic(j)) for j in range(len(self.critics))],
                "outputs": self.critic_outputs,
                "reduce": "mean",
                "attack_uses": 0,
            }
        return {
            "kind": ARCH_KIND,
            "version": ARCH_VERSION,
            "inputs": parts,
            "stats_source": self.stats_source or "none",
            **({"threat_stats": True} if self.threat_stats is not None else {}),
            "actor": {
                "layers": layers_spec(self.actor),
                "sizes": _sizes(self.actor),
                "squash": self.squash,
                "action_low": self.action_low,
                "action_high": self.action_high,
            },
            "encoder_layers": self.encoder_layers,
            "critics": critics,
        }

    @classmethod
    def from_architecture(
        cls,
        arch: Mapping[str, Any],
        tensors: Mapping[str, torch.Tensor],
        *,
        obs_dim: int,
        goal_dim: int,
        action_dim: int,
        algo: str = "mlp",
        meta: Mapping[str, Any] | None = None,
        what: str = "the checkpoint",
    ) -> MLPAgent:
        """Rebuild an agent from :meth:`architecture` JSON and its ``state_dict`` tensors
        (strictly: every tensor used, every shape checked). Raises
        :class:`~robustcheck.errors.CheckpointError` naming what does not fit."""
        if not isinstance(arch, Mapping) or arch.get("kind") != ARCH_KIND:
            raise CheckpointError(f"{what}: architecture is not an MLP description")
        if arch.get("version") != ARCH_VERSION:
            raise CheckpointError(
                f"{what}: MLP architecture version {arch.get('version')!r}, this robustcheck "
                f"reads version {ARCH_VERSION}: upgrade robustcheck"
            )
        try:
            parts: list[InputPart] = []
            norms: list[PartNormalizer | None] = []
            raw_inputs = arch["inputs"]
            if not isinstance(raw_inputs, list) or not raw_inputs:
                raise CheckpointError(f"{what}: architecture.inputs must be a non-empty list")
            for i, p in enumerate(raw_inputs):
                part = InputPart(str(p["key"]), str(p["from"]), int(p["start"]), int(p["stop"]))
                parts.append(part)
                norm = p.get("norm")
                if norm is None:
                    norms.append(None)
                    continue
                mean, std = tensors.get(f"norms.{i}.mean"), tensors.get(f"norms.{i}.std")
                if mean is None or std is None:
                    raise CheckpointError(
                        f"{what}: the normaliser of input {part.key!r} is missing"
                    )
                clip = norm.get("clip")
                norms.append(PartNormalizer(mean, std, None if clip is None else float(clip)))
            actor_spec = arch["actor"]
            actor = _build_layers(actor_spec["layers"], f"{what}: actor.layers")
            critic_spec = arch.get("critics")
            critics = []
            if critic_spec is not None:
                layer_specs = critic_spec["layers"]
                if not isinstance(layer_specs, list) or len(layer_specs) != critic_spec["count"]:
                    raise CheckpointError(f"{what}: critics.layers does not match critics.count")
                for j, spec in enumerate(layer_specs):
                    critics.append(_build_layers(spec, f"{what}: critics.layers[{j}]"))
            source = arch.get("stats_source")
            agent = cls(
                obs_dim,
                goal_dim,
                actor,
                inputs=parts,
                normalizers=norms,
                stats_source=None if source in (None, "none") else str(source),
                squash=actor_spec.get("squash"),
                action_low=actor_spec.get("action_low"),
                action_high=actor_spec.get("action_high"),
                critics=critics,
                encoder_layers=int(arch.get("encoder_layers", 2)),
                algo=algo,
                meta=meta,
            )
        except CheckpointError:
            raise
        except UsageError as e:
            raise CheckpointError(f"{what}: {e}") from None
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise CheckpointError(
                f"{what}: malformed MLP architecture ({type(e).__name__}: {e})"
            ) from None
        if agent.action_dim != action_dim:
            raise CheckpointError(
                f"{what}: the actor gives {agent.action_dim} actions, its metadata {action_dim}"
            )
        if arch.get("threat_stats"):
            found = [tensors.get(f"threat_{n}") for n in _STAT_NAMES]
            if any(t is None for t in found) or len(agent.norms):
                raise CheckpointError(f"{what}: its threat statistics are missing or misplaced")
            try:
                agent.set_threat_stats(_Stats(*cast(list[torch.Tensor], found)), str(source))
            except UsageError as e:
                raise CheckpointError(f"{what}: {e}") from None
        try:
            agent.load_state_dict(dict(tensors), strict=True)
        except RuntimeError as e:
            first = str(e).splitlines()[0] if str(e) else "shape mismatch"
            raise CheckpointError(
                f"{what}: weights do not fit the architecture ({first})"
            ) from None
        return agent.eval()
