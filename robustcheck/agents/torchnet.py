"""Plain torch actors as agents: an MLP ``nn.Sequential`` becomes an
:class:`~robustcheck.mlp.MLPAgent` (and can be saved); anything else is wrapped
in memory as a :class:`TorchAgent`."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, ClassVar

import torch
from torch import nn

from robustcheck.errors import UsageError
from robustcheck.mlp import MLPAgent, first_hidden_layer


class TorchAgent(nn.Module):
    """A torch actor that is not a plain MLP, as an :class:`~robustcheck.agent.Agent`
    (in memory only: only MLP policies have a checkpoint format).

    ``actor`` maps raw ``concat(s, g)`` to actions. The representation ψ for SCR attacks
    is ``encoder(x)`` if given, else the output of an ``nn.Sequential`` actor's first
    hidden layer (its first ``Linear`` up to the next one: the paper's layer 1); an actor
    without either runs every attack but SCR.
    ``critic(concat(s, g), a)`` is optional.

    Example:
        >>> class Actor(nn.Module):
        ...     def forward(self, x):
        ...         return torch.tanh(x[:, :4])
        >>> agent = TorchAgent(Actor(), 10, 3, 4, encoder=nn.Identity())
        >>> agent.encode(torch.zeros(2, 10), torch.zeros(2, 3)).shape
        torch.Size([2, 13])
    """

    declares_meta: ClassVar[bool] = True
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
        self.encoder = encoder if encoder is not None else _first_layer(actor)
        self.meta: dict[str, Any] = {"name": type(actor).__name__}
        """How reports name this agent (read through :meth:`LoadedAgent.of`)."""

    def encode(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """ψ(s, g): the representation layer's output on ``concat(s, g)``."""
        if self.encoder is None:
            raise UsageError(
                "SCR attacks need the actor's representation layer, and this actor is not an "
                "nn.Sequential starting with nn.Linear: pass encoder=... to from_torch"
            )
        with evaluating(self.encoder):
            return self.encoder(torch.cat([s, g], -1))

    def act(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """π(s, g) = ``actor(concat(s, g))``, in eval mode."""
        with evaluating(self.actor_net):
            return self.actor_net(torch.cat([s, g], -1))

    @property
    def q(self) -> Any:
        """``q(s, g, a) = critic(concat(s, g), a)``, or ``None`` without a critic."""
        critic = self.critic_net
        if critic is None:
            return None

        def q(s: torch.Tensor, g: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
            with evaluating(critic):
                return critic(torch.cat([s, g], -1), a)

        return q

    def input_stats(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Zeros and ones: the wrapped actor has no input normalisation of its own."""
        z_s, z_g = torch.zeros(self.obs_dim), torch.zeros(self.goal_dim)
        return z_s, torch.ones(self.obs_dim), z_g, torch.ones(self.goal_dim)


@contextmanager
def evaluating(module: nn.Module) -> Iterator[None]:
    """``module`` (and its submodules) in eval mode for the block, then each back in the
    mode it had: the agent's calls see one deterministic policy, the user's training loop
    its own modes."""
    modes = [(m, m.training) for m in module.modules()]
    module.eval()
    try:
        yield
    finally:
        for m, mode in modes:
            m.training = mode


def _first_layer(net: nn.Module) -> nn.Module | None:
    """The first hidden layer: the first ``Linear`` and every module after it up to the
    next ``Linear`` (its activation, and any normalisation or dropout around it: with
    ``Linear, Dropout, ReLU`` the representation is after the ReLU, not the dropout), or
    ``None`` when the actor's layers are not visible (then SCR attacks need an explicit
    encoder)."""
    if isinstance(net, nn.Sequential):
        mods = list(net)
        if mods and isinstance(mods[0], nn.Linear):
            block = mods[: first_hidden_layer(mods)]
            return nn.Sequential(*block) if len(block) > 1 else block[0]
    return None


def _linears(net: nn.Module) -> list[nn.Linear]:
    return [m for m in net.modules() if isinstance(m, nn.Linear)]


def from_torch(
    actor: nn.Module,
    obs_dim: int,
    goal_dim: int,
    action_dim: int | None = None,
    *,
    encoder: nn.Module | None = None,
    critic: nn.Module | None = None,
) -> MLPAgent | TorchAgent:
    """Wrap a torch actor on raw ``concat(s, g)``.

    The agent runs its modules in eval mode (dropout off, batch-norm statistics frozen),
    restoring their own mode after each call: a test evaluates one deterministic policy,
    and a module still in training keeps training. ``action_dim`` defaults to the last
    ``Linear``'s outputs of an ``nn.Sequential`` (else the actor is called once on zeros
    to see), whose first ``Linear`` must take ``obs_dim + goal_dim`` inputs.

    An ``nn.Sequential`` of ``Linear`` layers and activations (a trailing ``Tanh``
    squashes) becomes an :class:`~robustcheck.mlp.MLPAgent`, which
    :func:`robustcheck.agents.save` can write; so does ``critic`` when it is such an
    ``nn.Sequential`` on ``concat(s, g, a)``. Anything else (another module, an explicit
    ``encoder``, a ``critic(concat(s, g), a)`` module) is wrapped in memory as a
    :class:`TorchAgent`.

    Example:
        >>> net = nn.Sequential(nn.Linear(13, 64), nn.ReLU(), nn.Linear(64, 4), nn.Tanh())
        >>> agent = from_torch(net, obs_dim=10, goal_dim=3)
        >>> type(agent).__name__, agent.encode(torch.zeros(2, 10), torch.zeros(2, 3)).shape
        ('MLPAgent', torch.Size([2, 64]))
    """
    for name, dim in (("obs_dim", obs_dim), ("goal_dim", goal_dim), ("action_dim", action_dim)):
        if dim is not None and (not isinstance(dim, int) or isinstance(dim, bool) or dim < 1):
            raise UsageError(f"{name} must be an integer ≥ 1, got {dim!r}")
    if not isinstance(actor, nn.Module):
        raise UsageError(
            f"from_torch wraps a torch nn.Module, got {type(actor).__name__}: wrap a plain "
            "function in an nn.Module whose forward maps concat(s, g) to actions"
        )
    # (the order of a Sequential's layers is the order they run; another module's
    # declaration order says nothing about its forward: it is called to see)
    layers = _linears(actor) if isinstance(actor, nn.Sequential) else []
    if layers and layers[0].in_features != obs_dim + goal_dim:
        raise UsageError(
            f"the actor's first Linear takes {layers[0].in_features} inputs, concat(s, g) has "
            f"obs_dim + goal_dim = {obs_dim} + {goal_dim} = {obs_dim + goal_dim}: from_torch "
            "wraps an actor on raw concat(s, g) (an SB3 model: robustcheck.agents.from_sb3)"
        )
    if action_dim is None:
        action_dim = (
            layers[-1].out_features if layers else _probed_actions(actor, obs_dim, goal_dim)
        )
    plain_critic = critic is None or isinstance(critic, nn.Sequential)
    if isinstance(actor, nn.Sequential) and encoder is None and plain_critic:
        try:
            agent = MLPAgent(
                obs_dim,
                goal_dim,
                actor,
                critics=[critic] if isinstance(critic, nn.Sequential) else (),
                algo="torch",
                meta={"name": type(actor).__name__},
            )
        except UsageError:
            if isinstance(critic, nn.Sequential):
                raise
        else:
            if agent.action_dim != action_dim:
                raise UsageError(
                    f"the actor gives {agent.action_dim} actions, action_dim is {action_dim}"
                )
            return agent
    return TorchAgent(actor, obs_dim, goal_dim, action_dim, encoder, critic)


def _probed_actions(actor: nn.Module, obs_dim: int, goal_dim: int) -> int:
    """The number of actions the actor gives for one zero input (on its own device, in
    eval mode)."""
    dev = next(iter(actor.parameters()), torch.empty(0)).device
    with torch.no_grad(), evaluating(actor):
        out = actor(torch.zeros(1, obs_dim + goal_dim, device=dev))
    if not isinstance(out, torch.Tensor) or out.dim() != 2:
        raise UsageError(
            f"the actor returned {type(out).__name__} of shape {getattr(out, 'shape', '?')} for "
            "a batch of 1: return a float tensor of shape (batch, action_dim)"
        )
    return int(out.shape[1])


def to_mlp(agent: Any) -> MLPAgent:
    """``agent`` as an :class:`~robustcheck.mlp.MLPAgent` (the same weights), or a
    :class:`~robustcheck.errors.UsageError` saying why it has no MLP checkpoint form."""
    if isinstance(agent, MLPAgent):
        return agent
    if isinstance(agent, TorchAgent):
        if agent.critic_net is not None:
            raise UsageError(
                "this agent's critic is a module critic(concat(s, g), a), which robustcheck "
                "cannot record: pass the critic as an nn.Sequential on concat(s, g, a)"
            )
        actor = agent.actor_net
        if not isinstance(actor, nn.Sequential):
            raise UsageError(
                f"cannot save this agent: its actor is a {type(actor).__name__}, not an "
                "nn.Sequential of Linear layers and activations"
            )
        mods, enc = list(actor), agent.encoder
        if enc is None:  # (an MLP checkpoint's actor starts with its Linear layers)
            raise UsageError(
                "cannot save this agent: its actor does not start with nn.Linear, as an MLP "
                "checkpoint's does"
            )
        enc_mods = list(enc) if isinstance(enc, nn.Sequential) else [enc]
        if enc_mods != mods[: len(enc_mods)]:
            raise UsageError(
                "cannot save this agent: its encoder is not the first layers of its actor, "
                "and an MLP checkpoint takes ψ from the actor"
            )
        try:
            return MLPAgent(
                agent.obs_dim,
                agent.goal_dim,
                actor,
                encoder_layers=len(enc_mods),
                algo="torch",
                meta=dict(agent.meta),
            )
        except UsageError as e:
            raise UsageError(f"cannot save this agent: {e}") from None
    raise UsageError(
        f"cannot save a {type(agent).__name__}: robustcheck saves its own agents (GCAgent), "
        "MLP agents and plain torch nn.Sequential actors (robustcheck.agents.from_torch)"
    )
