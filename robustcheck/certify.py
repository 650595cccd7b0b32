"""How far can an observation attack move an MLP policy's action? Both sides of it.

For a state ``x = (s, g)`` and an attack's ε-ball ``B(x)`` (the very ball the attacks
search: :meth:`Attack.radius <robustcheck.attacks.Attack.radius>`, so target
state/goal/both and ε in ``norm`` or ``raw`` space, through the agent's normaliser and
its ±5 clip):

* :func:`certified_bound` — an upper bound ``β(x) ≥ max_{x̃ ∈ B(x)} ‖π(x̃) − π(x)‖∞`` by
  bound propagation through the actor: interval bounds (IBP), or backward linear
  relaxation of the ReLU layers (CROWN, Zhang et al. 2018) intersected with them;
* :func:`empirical_change` — the largest change a PGD attack finds (:class:`ActionChange`,
  a loss on :class:`~robustcheck.attacks.GradientAttack`'s one sign-gradient loop): a
  lower bound of the same maximum. ``empirical ≤ true max ≤ β``.

The networks: :class:`~robustcheck.agent.GCAgent` (normaliser → Linear/ReLU layers →
tanh) and any agent exposing ``features(s, g)`` (its per-coordinate normalised input),
an ``actor`` ``nn.Sequential`` of ``Linear`` layers and monotone activations, and an
optional ``squash="tanh"`` with action bounds (:class:`robustcheck.agents.MLPAgent`,
duck-typed: the core does not import the adapters). The extracted network is checked
against the agent's own ``act`` before anything is bounded.

Bounds are computed in float64 on the network's weights: they bound the network in exact
arithmetic. The agent itself runs in float32, whose rounding (≈ 1e-6 here) is below every
bound reported, but a comparison with an empirical value at a tiny ε should allow for it.

Example:
    >>> import torch
    >>> from robustcheck.agent import GCAgent
    >>> from robustcheck.attacks import Uniform
    >>> agent = GCAgent(10, 3, 4).eval()
    >>> s, g = torch.randn(5, 10), torch.randn(5, 3)
    >>> ball = Uniform(eps=0.1, target="state")
    >>> beta = certified_bound(agent, s, g, ball)
    >>> bool((beta >= empirical_change(agent, s, g, ball) - 1e-5).all())
    True
    >>> float(certified_bound(agent, s, g, Uniform(eps=0.0)).max())
    0.0
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import torch
from torch import nn

from robustcheck.agent import Agent, AgentWrapper, GCAgent, LoadedAgent
from robustcheck.attacks import Attack, GradientAttack
from robustcheck.errors import UsageError

if TYPE_CHECKING:
    import numpy as np

    Batch = torch.Tensor | np.ndarray
    """A batch of raw states or goals, ``(n, dim)``: a tensor or an array."""

__all__ = [
    "METHODS",
    "ActionChange",
    "PolicyNet",
    "action_bounds",
    "certified_bound",
    "empirical_change",
    "policy_network",
]

METHODS = ("crown", "ibp")
"""Bound propagation methods: ``crown`` (linear relaxation of the ReLU layers, intersected
with IBP; falls back to IBP for other hidden activations) and ``ibp`` (intervals)."""

CHUNK = 64
"""States bounded at once: CROWN holds two ``(chunk, width, width)`` float64 matrices."""

_MONOTONE: tuple[type[nn.Module], ...] = (
    nn.ReLU, nn.Tanh, nn.Sigmoid, nn.ReLU6, nn.Identity, nn.SELU, nn.Softplus, nn.Hardtanh,
)  # fmt: skip
"""Activations that are non-decreasing for every setting: an interval maps to the
interval of its end points."""


# -- the attack maximising the action change ---------------------------------------------------


@dataclass(frozen=True, repr=False)
class ActionChange(GradientAttack):
    """Maximise the action change ``π(V(s), V(g)) − π(s, g)`` in the ε-ball (SA-DDPG's
    "maximal action difference" attack, Zhang et al. 2020), with the shared PGD loop.

    ``coord=None`` descends ``−‖Δa‖²`` (its gradient vanishes at the clean input: use
    ``random_start``, as SA-DDPG's regulariser does); ``coord=i`` descends
    ``−sign·Δa_i``, one action coordinate in one direction (a non-zero gradient from the
    clean input; the ``2·action_dim`` of them together find ``‖Δa‖∞``).
    """

    kind: ClassVar[str] = "action-pgd"
    coord: int | None = None
    """Action coordinate to push (``None``: the squared ℓ2 norm of the whole change)."""
    sign: int = 1
    """Direction of the push on ``coord``: +1 or −1."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sign not in (1, -1):
            raise UsageError(f"sign must be +1 or -1, got {self.sign!r}")
        if self.coord is not None and (not isinstance(self.coord, int) or self.coord < 0):
            raise UsageError(f"coord must be an action index ≥ 0 or None, got {self.coord!r}")

    def prepare(self, agent: Agent, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """The clean action π(s, g) (fixed over the iterations)."""
        with torch.no_grad():
            return agent.act(s, g)

    def loss(
        self,
        agent: Agent,
        s: torch.Tensor,
        g: torch.Tensor,
        s_adv: torch.Tensor,
        g_adv: torch.Tensor,
        ctx: Any = None,
    ) -> torch.Tensor:
        a0 = self.prepare(agent, s, g) if ctx is None else ctx
        d = agent.act(s_adv, g_adv) - a0
        if self.coord is None:
            return -d.pow(2).sum(-1)
        return -self.sign * d[..., self.coord]


def empirical_change(
    agent: Agent | LoadedAgent,
    s: Batch,
    g: Batch,
    threat: Attack,
    *,
    steps: int = 20,
) -> torch.Tensor:
    """The largest ``‖π(x̃) − π(x)‖∞`` (per state, ``(n,)``) that PGD finds in ``threat``'s
    ε-ball: one :class:`ActionChange` per action coordinate and direction from the clean
    input, and one on the squared ℓ2 change from a random start (seeded from the batch,
    so the answer is deterministic); step ``2.5·ε/steps``. A lower bound of the true
    maximum."""
    net = LoadedAgent.of(agent).agent
    s, g = _batch(s), _batch(g)
    common: dict[str, Any] = dict(
        eps=threat.eps,
        target=threat.target,
        space=threat.space,
        eps_goal=threat.eps_goal,
        steps=steps,
        # (ε = 0 with a goal ball: the step is the goal's, which perturb scales from it)
        step=2.5 * (threat.eps or threat.eps_goal or 0.0) / steps,
    )
    attacks: list[ActionChange] = [
        ActionChange(coord=i, sign=sign, **common)
        for i in range(net.action_dim)
        for sign in (1, -1)
    ]
    attacks.append(ActionChange(random_start=True, **common))
    gen = torch.Generator().manual_seed(len(s))
    noise = torch.rand((len(s), s.shape[-1] + g.shape[-1]), generator=gen) * 2 - 1
    with torch.no_grad():
        a0 = net.act(s, g)
    best = torch.zeros(len(s), dtype=torch.float64)
    for atk in attacks:
        s_adv, g_adv = atk.perturb(net, s, g, noise if atk.random_start else None)
        with torch.no_grad():
            change = (net.act(s_adv, g_adv) - a0).abs().amax(-1).double()
        best = torch.maximum(best, change)
    return best


# -- the network behind an agent's act -----------------------------------------------------------


@dataclass(frozen=True)
class PolicyNet:
    """An agent's policy as ``post(layers(features(s, g)))``: what bounds propagate through."""

    features: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    """``(s, g) →`` the first layer's input; each output coordinate a non-decreasing
    function of one input coordinate (slicing, ``(x − mean)/std`` with std > 0, a clip),
    so a box of inputs maps into the box of its corners' features."""
    layers: tuple[nn.Module, ...]
    """``Linear`` layers and monotone activations, in order (the tanh squashing included)."""
    scale: torch.Tensor | None = None
    """Action scaling after the layers, ``a·scale + shift`` (scale > 0); ``None``: none."""
    shift: torch.Tensor | None = None
    """See :attr:`scale`."""

    def forward64(self, z: torch.Tensor) -> torch.Tensor:
        """The layers and the scaling on features ``z``, in float64."""
        x = z.double()
        for m in self.layers:
            x = _linear(m, x) if isinstance(m, nn.Linear) else m(x)
        return self._post(x)

    def _post(self, a: torch.Tensor) -> torch.Tensor:
        if self.scale is None or self.shift is None:
            return a
        return a * self.scale.double() + self.shift.double()


def _batch(x: Batch) -> torch.Tensor:
    """A float32 tensor of ``x`` (tensors and numpy arrays alike), outside any graph."""
    return torch.as_tensor(x).detach().float()


def _unwrap(agent: Agent) -> Agent:
    """The network behind wrappers (statistics and critics: they change ε's units and
    the SA attack's critic, not the policy)."""
    while isinstance(agent, AgentWrapper):
        agent = agent.inner
    return agent


def _flatten(mods: Sequence[nn.Module]) -> list[nn.Module]:
    out: list[nn.Module] = []
    for m in mods:
        out.extend(_flatten(list(m)) if isinstance(m, nn.Sequential) else [m])
    return out


def policy_network(agent: Agent | LoadedAgent) -> PolicyNet:
    """The layers behind ``agent.act`` (see the module docstring for which agents have
    them), or a :class:`UsageError` saying why it cannot be bounded."""
    inner = _unwrap(LoadedAgent.of(agent).agent)
    if isinstance(inner, GCAgent):
        return PolicyNet(inner.normalize, tuple(_flatten([inner.encoder, inner.actor])))
    actor = getattr(inner, "actor", None)
    features = getattr(inner, "features", None)
    if not (isinstance(actor, nn.Sequential) and callable(features)):
        raise UsageError(
            f"cannot bound {type(inner).__name__}: certified bounds need an MLP policy (a "
            "robustcheck agent, or one with features(s, g) and an nn.Sequential actor)"
        )
    layers = _flatten(list(actor))
    squash = getattr(inner, "squash", None)
    if squash not in (None, "tanh"):
        raise UsageError(f"cannot bound an actor squashed by {squash!r} (only tanh)")
    scale = shift = None
    if squash == "tanh":
        layers.append(nn.Tanh())
        low = torch.tensor(getattr(inner, "action_low", [-1.0] * inner.action_dim))
        high = torch.tensor(getattr(inner, "action_high", [1.0] * inner.action_dim))
        if not (bool((low == -1).all()) and bool((high == 1).all())):
            # as MLPAgent.act: low + (a + 1)/2 · (high − low), high > low
            scale = (high - low) / 2
            shift = low + scale
    return PolicyNet(features, tuple(layers), scale, shift)


def _check_layers(net: PolicyNet) -> None:
    for m in net.layers:
        if isinstance(m, nn.Linear) or _is_monotone(m):
            continue
        raise UsageError(
            f"cannot bound through {type(m).__name__}: certified bounds take Linear layers "
            "and monotone activations (ReLU, Tanh, Sigmoid, LeakyReLU, ELU, …)"
        )


def _is_monotone(m: nn.Module) -> bool:
    if isinstance(m, _MONOTONE):
        return not isinstance(m, nn.Hardtanh) or m.min_val <= m.max_val
    if isinstance(m, nn.LeakyReLU):
        return m.negative_slope >= 0
    if isinstance(m, (nn.ELU, nn.CELU)):
        return m.alpha >= 0
    return False


def _linear(m: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    y = x @ m.weight.detach().double().T
    return y if m.bias is None else y + m.bias.detach().double()


def _check_matches(agent: Agent, net: PolicyNet, s: torch.Tensor, g: torch.Tensor) -> None:
    """The extracted network must be the agent's policy (not a look-alike attribute)."""
    with torch.no_grad():
        want = agent.act(s, g).double()
        got = net.forward64(net.features(s, g))
    if got.shape != want.shape or not torch.allclose(got, want, atol=1e-4, rtol=1e-4):
        raise UsageError(
            f"cannot bound {type(_unwrap(agent)).__name__}: its act() is not the composition "
            "of its features and actor layers"
        )


# -- bound propagation ---------------------------------------------------------------------------


def _ibp(layers: Sequence[nn.Module], lo: torch.Tensor, hi: torch.Tensor) -> list[torch.Tensor]:
    """Interval bounds after each layer: ``[lo_1, hi_1, lo_2, hi_2, …]`` flattened pairs."""
    out: list[torch.Tensor] = []
    for m in layers:
        if isinstance(m, nn.Linear):
            # centre/radius form: an empty ball (lo == hi) stays exactly the forward pass
            mid, rad = (hi + lo) / 2, (hi - lo) / 2
            mid = _linear(m, mid)
            rad = rad @ m.weight.detach().double().abs().T
            lo, hi = mid - rad, mid + rad
        else:
            lo, hi = m(lo), m(hi)
        out += [lo, hi]
    return out


def _crown_blocks(layers: Sequence[nn.Module]) -> tuple[list[nn.Linear], list[nn.Module]] | None:
    """``Linear (ReLU Linear)*`` then a tail of monotone activations (``layers`` without
    ``Identity``), or ``None`` (another hidden activation: CROWN's ReLU relaxation does
    not apply, IBP does)."""
    mods = list(layers)
    last = max((i for i, m in enumerate(mods) if isinstance(m, nn.Linear)), default=-1)
    if last < 0:
        return None
    linears: list[nn.Linear] = []
    for i, m in enumerate(mods[: last + 1]):
        want_linear = i % 2 == 0
        if want_linear and isinstance(m, nn.Linear):
            linears.append(m)
        elif not (not want_linear and isinstance(m, nn.ReLU)):
            return None
    return linears, mods[last + 1 :]


def _relu_relaxation(
    lo: torch.Tensor, hi: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """CROWN's linear bounds of ``relu(z)`` for ``z ∈ [lo, hi]``: ``sl·z ≤ relu(z) ≤ su·z + tu``
    (the lower slope 0 or 1, whichever leaves the smaller area)."""
    active, unstable = lo >= 0, (lo < 0) & (hi > 0)
    width = (hi - lo).clamp_min(1e-30)
    su = torch.where(unstable, hi / width, active.double())
    tu = torch.where(unstable, -su * lo, torch.zeros_like(lo))
    sl = torch.where(unstable, (hi > -lo).double(), active.double())
    return sl, su, tu


def _crown_bounds(
    linears: Sequence[nn.Linear],
    pre: Sequence[tuple[torch.Tensor, torch.Tensor]],
    mid: torch.Tensor,
    rad: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Bounds of the pre-activation after ``linears[-1]``, given the bounds ``pre`` of every
    earlier pre-activation, on the input box ``mid ± rad`` (back-substitution)."""
    w = linears[-1].weight.detach().double()
    n = mid.shape[0]
    a_up = w.expand(n, *w.shape)
    a_lo = a_up
    bias = linears[-1].bias
    c_up = (
        torch.zeros(n, w.shape[0], dtype=torch.float64)
        if bias is None
        else bias.detach().double().expand(n, -1)
    )
    c_lo = c_up
    for j in range(len(linears) - 2, -1, -1):
        sl, su, tu = _relu_relaxation(*pre[j])
        sl, su, tu = sl[:, None, :], su[:, None, :], tu[:, None, :]
        # an upper bound takes the upper relaxation where the coefficient is positive
        c_up = c_up + (a_up.clamp(min=0) * tu).sum(-1)
        a_up = a_up.clamp(min=0) * su + a_up.clamp(max=0) * sl
        c_lo = c_lo + (a_lo.clamp(max=0) * tu).sum(-1)
        a_lo = a_lo.clamp(min=0) * sl + a_lo.clamp(max=0) * su
        wj = linears[j].weight.detach().double()
        bj = linears[j].bias
        if bj is not None:
            c_up = c_up + a_up @ bj.detach().double()
            c_lo = c_lo + a_lo @ bj.detach().double()
        a_up, a_lo = a_up @ wj, a_lo @ wj
    up = (a_up @ mid[:, :, None]).squeeze(-1) + (a_up.abs() @ rad[:, :, None]).squeeze(-1) + c_up
    lo = (a_lo @ mid[:, :, None]).squeeze(-1) - (a_lo.abs() @ rad[:, :, None]).squeeze(-1) + c_lo
    return lo, up


def _bound_chunk(
    net: PolicyNet, z_lo: torch.Tensor, z_hi: torch.Tensor, method: str
) -> tuple[torch.Tensor, torch.Tensor, str]:
    """Elementwise bounds of the action over the feature box ``[z_lo, z_hi]``."""
    mods = [m for m in net.layers if not isinstance(m, nn.Identity)]
    ibp = _ibp(mods, z_lo, z_hi)
    lo, hi = ibp[-2], ibp[-1]
    blocks = _crown_blocks(mods) if method == "crown" else None
    used = "ibp"
    if blocks is not None:
        linears, tail = blocks
        mid, rad = (z_hi + z_lo) / 2, (z_hi - z_lo) / 2
        pre: list[tuple[torch.Tensor, torch.Tensor]] = []
        for k in range(len(linears)):
            # IBP's bound of the k-th pre-activation (exact for the first layer): module
            # 2k of Linear, ReLU, Linear, …, two entries per module
            i_lo, i_hi = ibp[4 * k], ibp[4 * k + 1]
            if k == 0:
                pre.append((i_lo, i_hi))
                continue
            c_lo, c_hi = _crown_bounds(linears[: k + 1], pre, mid, rad)
            # both bounds are sound: their intersection is too, and tighter than either
            pre.append((torch.maximum(c_lo, i_lo), torch.minimum(c_hi, i_hi)))
        lo, hi = pre[-1]
        for m in tail:
            lo, hi = m(lo), m(hi)
        lo, hi = net._post(lo), net._post(hi)
        used = "crown"
    elif net.scale is not None:
        lo, hi = net._post(lo), net._post(hi)
    return lo, hi, used


def _feature_box(
    agent: Agent, net: PolicyNet, s: torch.Tensor, g: torch.Tensor, threat: Attack
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The box of features over the ε-ball of each state, and the clean features."""
    r = threat.radius(agent).to(s.dtype)
    x = torch.cat([s, g], -1)
    obs_dim = s.shape[-1]
    lo_x, hi_x = x - r, x + r
    with torch.no_grad():
        f_lo = net.features(lo_x[:, :obs_dim], lo_x[:, obs_dim:]).double()
        f_hi = net.features(hi_x[:, :obs_dim], hi_x[:, obs_dim:]).double()
        f0 = net.features(s, g).double()
    return torch.minimum(f_lo, f_hi), torch.maximum(f_lo, f_hi), f0


def action_bounds(
    agent: Agent | LoadedAgent,
    s: Batch,
    g: Batch,
    threat: Attack,
    *,
    method: str = "crown",
    chunk: int = CHUNK,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, str]:
    """``(clean action, lower, upper, method used)``, float64 ``(n, action_dim)``: every
    action the policy takes on ``threat``'s ε-ball of each state lies in ``[lower,
    upper]``. ``norm``-space ε uses ``agent.input_stats()`` (wrap an agent without a
    normaliser with :func:`robustcheck.evaluation.with_input_stats`, as the scan and
    :func:`robustcheck.assertions.assert_certified` do)."""
    if method not in METHODS:
        raise UsageError(f"unknown bound method {method!r}: choose one of {', '.join(METHODS)}")
    if chunk < 1:
        raise UsageError(f"chunk must be at least 1, got {chunk}")
    inner = LoadedAgent.of(agent).agent
    net = policy_network(inner)
    _check_layers(net)
    s, g = _batch(s), _batch(g)
    if s.ndim != 2 or g.ndim != 2 or len(s) != len(g):
        raise UsageError(f"states and goals must be (n, dim) batches, got {s.shape} and {g.shape}")
    if s.shape[-1] != inner.obs_dim or g.shape[-1] != inner.goal_dim:
        raise UsageError(
            f"the agent takes (obs {inner.obs_dim}, goal {inner.goal_dim}), got "
            f"({s.shape[-1]}, {g.shape[-1]})"
        )
    _check_matches(inner, net, s[:chunk], g[:chunk])
    z_lo, z_hi, z0 = _feature_box(inner, net, s, g, threat)
    centre = net.forward64(z0)
    los, his, used = [], [], "ibp"
    with torch.no_grad():
        for i in range(0, len(s), chunk):
            lo, hi, used = _bound_chunk(net, z_lo[i : i + chunk], z_hi[i : i + chunk], method)
            los.append(lo)
            his.append(hi)
    if not los:
        empty = torch.zeros(0, inner.action_dim, dtype=torch.float64)
        return empty, empty, empty, method
    return centre, torch.cat(los), torch.cat(his), used


def certified_bound(
    agent: Agent | LoadedAgent,
    s: Batch,
    g: Batch,
    threat: Attack,
    *,
    method: str = "crown",
    chunk: int = CHUNK,
) -> torch.Tensor:
    """Per state ``(n,)``, an upper bound on ``‖π(x̃) − π(x)‖∞`` over ``threat``'s ε-ball
    (0 for an empty ball). See :func:`action_bounds`."""
    centre, lo, hi, _ = action_bounds(agent, s, g, threat, method=method, chunk=chunk)
    if not len(centre):
        return torch.zeros(0, dtype=torch.float64)
    return torch.maximum(hi - centre, centre - lo).clamp_min(0).amax(-1)
