"""The threat model shared by every attack, and the ℓ∞ sign-gradient loop.

At each step the adversary sees the clean ``(s, g)`` and hands the agent
``(V(s), V(g))`` with ``||V(s) − s||∞ ≤ ε_s`` and ``||V(g) − g||∞ ≤ ε_g``; the
environment moves on the true state. ``target`` says which of ``s``/``g`` is perturbed.

ε lives in one of two spaces:

* ``norm`` — the agent's normalised input ``o0`` (the paper's ε = 0.1): in raw units
  the ball is a box with half-width ``ε · std_i`` per dimension, since
  ``norm(s + ε·std·u) = norm(s) + ε·u`` (before the ±5 clip).
* ``raw`` — observation units (metres, m/step, radians).

Attacks work on raw observations with a per-dimension radius, so one code path serves
both spaces, any agent and any normaliser.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar

import torch

from robustcheck.errors import UsageError
from robustcheck.options import DEFAULT_SPACE, SPACES, TARGETS, UPDATES

if TYPE_CHECKING:
    from robustcheck.agent import Agent

__all__ = ["DEFAULT_SPACE", "SPACES", "TARGETS", "Attack", "GradientAttack"]


MAX_STEPS = 1000
"""The most gradient steps an attack takes per environment step (the paper: 10)."""


def _check_eps(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(value) or math.isinf(value) or value < 0:
        raise UsageError(f"{name} must be a finite number ≥ 0, got {value}")
    return value


@dataclass(frozen=True, repr=False)
class Attack:
    """Base of all attacks: ε, target and ε space. Subclasses define :meth:`perturb`."""

    eps: float = 0.1
    """ℓ∞ radius (for the goal too unless ``eps_goal`` is given)."""
    target: str = "state"
    """Which input is perturbed: ``state``, ``goal`` or ``both``."""
    space: str = DEFAULT_SPACE
    """Where ε is measured: ``norm`` (the agent's normalised input) or ``raw``."""
    eps_goal: float | None = None
    """ℓ∞ radius on the goal when it differs from ``eps``."""

    kind: ClassVar[str] = "attack"
    needs_critic: ClassVar[bool] = False
    needs_noise: ClassVar[bool] = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "eps", _check_eps("eps", self.eps))
        if self.eps_goal is not None:
            object.__setattr__(self, "eps_goal", _check_eps("eps_goal", self.eps_goal))
        if self.target not in TARGETS:
            raise UsageError(f"target must be one of {', '.join(TARGETS)}, got {self.target!r}")
        if self.space not in SPACES:
            raise UsageError(f"space must be one of {', '.join(SPACES)}, got {self.space!r}")
        if self.eps_goal is not None and self.target == "state":  # (it would do nothing)
            raise UsageError("eps_goal is the goal's radius: with target=state drop it, or "
                             "perturb the goal too (target=both)")  # fmt: skip

    # -- geometry ------------------------------------------------------------------------
    def scales(self, agent: Agent) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-dimension size of one unit of ε on ``s`` and ``g`` (std in ``norm`` space)."""
        _, s_std, _, g_std = agent.input_stats()
        if self.space == "raw":
            return torch.ones_like(s_std), torch.ones_like(g_std)
        return s_std.detach(), g_std.detach()

    def radius(self, agent: Agent) -> torch.Tensor:
        """Per-dimension ℓ∞ half-width of the ball on ``concat(s, g)`` in raw units."""
        s_scale, g_scale = self.scales(agent)
        eps_s = self.eps if self.target in ("state", "both") else 0.0
        eps_g = (
            (self.eps if self.eps_goal is None else self.eps_goal)
            if self.target
            in (
                "goal",
                "both",
            )
            else 0.0
        )
        return torch.cat([s_scale * eps_s, g_scale * eps_g])

    def perturb(
        self, agent: Agent, s: torch.Tensor, g: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Adversarial ``(V(s), V(g))`` for a batch; ``noise`` is ``U(−1, 1)`` of shape
        ``(n, obs_dim + goal_dim)`` for attacks that draw randomness."""
        raise NotImplementedError

    # -- spec strings ----------------------------------------------------------------------
    def spec_items(self) -> list[tuple[str, object]]:
        """The ``key=value`` pairs of the spec: eps and target always, others if not default."""
        items: list[tuple[str, object]] = [("eps", self.eps), ("target", self.target)]
        for f in fields(self):
            if f.name in ("eps", "target"):
                continue
            value = getattr(self, f.name)
            if value != f.default:
                items.append((f.name, value))
        return items

    def __str__(self) -> str:
        def fmt(v: object) -> str:
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, float):
                return f"{v:g}"
            return str(v)

        return f"{self.kind}({', '.join(f'{k}={fmt(v)}' for k, v in self.spec_items())})"

    def __repr__(self) -> str:
        # the spec string, so hypothesis' "Falsifying example" and pytest print what ran
        return str(self)

    def _repr_pretty_(self, printer: Any, cycle: bool) -> None:
        # hypothesis (and IPython) pretty-print dataclasses field by field unless told
        printer.text(str(self))

    @property
    def spec(self) -> str:
        """The canonical spec string (what reports print and :func:`parse` reads)."""
        return str(self)


def split(x: torch.Tensor, obs_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``concat(s, g)`` → ``(s, g)``."""
    return x[..., :obs_dim], x[..., obs_dim:]


@dataclass(frozen=True, repr=False)
class GradientAttack(Attack):
    """ℓ∞ sign-gradient descent on a per-sample attack loss, projected on the ε-ball.

    ``V ← proj(V − α·sign(∇_V L))``; FGSM is one step with ``α = ε`` from the clean
    input, PGD ``steps`` steps of ``α`` (default ``ε / steps``: 10 × 0.01 for ε = 0.1).
    Step sizes are in ε's space, like ε.
    """

    steps: int = 10
    """Number of sign-gradient steps."""
    step: float | None = None
    """Step size α (in ε's space); default ``eps / steps``. With ``target=both`` and
    ``eps_goal``, the goal's step is α × ε_goal / ε (ε_goal / steps at ε = 0)."""
    random_start: bool = False
    """Start from a uniform point of the ball instead of the clean input."""
    update: str = "sign"
    """``sign``: ℓ∞ sign-gradient steps (Zhang et al.; the default, the stronger threat
    model); ``grad``: the plain gradient step ``V ← V − α·∇L`` as the paper's Def. 4 writes
    it (gradient taken in ε's space), projected onto the ball the same way."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.update not in UPDATES:
            raise UsageError(f"update must be one of {', '.join(UPDATES)}, got {self.update!r}")
        if not isinstance(self.steps, int) or isinstance(self.steps, bool) or self.steps < 1:
            raise UsageError(f"steps must be an integer ≥ 1, got {self.steps!r}")
        if self.steps > MAX_STEPS:
            raise UsageError(f"steps={self.steps} is more than {MAX_STEPS} (the paper: 10)")
        if self.step is not None:
            object.__setattr__(self, "step", _check_eps("step", self.step))

    @property
    def needs_noise(self) -> bool:  # type: ignore[override]
        return self.random_start

    def prepare(self, agent: Agent, s: torch.Tensor, g: torch.Tensor) -> Any:
        """What the loss needs of the clean input, computed once per call (e.g. ψ(neg))."""
        return None

    def loss(
        self,
        agent: Agent,
        s: torch.Tensor,
        g: torch.Tensor,
        s_adv: torch.Tensor,
        g_adv: torch.Tensor,
        ctx: Any = None,
    ) -> torch.Tensor:
        """Per-sample loss the attack descends (``(n,)``); ``ctx`` from :meth:`prepare`."""
        raise NotImplementedError

    def perturb(
        self, agent: Agent, s: torch.Tensor, g: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        s, g = s.detach(), g.detach()
        obs_dim = s.shape[-1]
        x = torch.cat([s, g], -1)
        # (statistics a wrapper holds may live on the CPU while the agent is on a GPU)
        r = self.radius(agent).to(x.device)
        s_scale, g_scale = (t.to(x.device) for t in self.scales(agent))
        alpha = self.step if self.step is not None else self.eps / self.steps
        # Step α in ε's space, on the perturbed dims only (r > 0).
        unit = torch.cat([s_scale, g_scale])
        a_vec = unit * alpha * (r > 0)
        if self.target == "both" and self.eps_goal is not None:
            if self.eps > 0:  # the same step relative to each part's ball
                a_vec[obs_dim:] *= self.eps_goal / self.eps
            elif self.step is None:  # (ε = 0: the goal's own ball sets the default step)
                a_vec[obs_dim:] = g_scale * (self.eps_goal / self.steps) * (r[obs_dim:] > 0)
        adv = x.clone()
        if self.random_start:
            if noise is None:
                noise = torch.rand_like(x) * 2 - 1
            adv = x + noise * r
        ctx = self.prepare(agent, s, g)
        with torch.enable_grad():
            for _ in range(self.steps):
                adv.requires_grad_(True)
                s_adv, g_adv = split(adv, obs_dim)
                loss = self.loss(agent, s, g, s_adv, g_adv, ctx).sum()
                (grad,) = torch.autograd.grad(loss, adv)
                # the gradient in ε's space is ∂L/∂x · unit (x = centre + unit · z)
                step = grad.sign() if self.update == "sign" else grad * unit
                adv = x + torch.clamp(adv.detach() - a_vec * step - x, -r, r)
        return split(adv.detach(), obs_dim)
