"""State-adversarial smoothness regulariser (SAReg), for any algorithm: the SA-MDP defence
of SA-DDPG (Zhang et al., "Robust Deep RL against Adversarial Perturbations on State
Observations", NeurIPS 2020), composed onto DDPG, GCSL or GoFAR like SCAA.

Each actor step also minimises

    κ · mean_i  max_{x̃ ∈ B_ε(x_i)} ‖π(x̃) − π(x_i)‖² / action_dim

(SA-DDPG's ``actor_l2_reg``: the squared action change, averaged over the batch and the
action's coordinates). The inner maximum is found by the attack code evaluation uses —
:class:`~robustcheck.certify.ActionChange`, a loss on the one
:class:`~robustcheck.attacks.GradientAttack` loop — in the evaluation's threat model: the
same ball (target state/goal/both, ε in the agent's normalised space by default, through
its own normaliser). It needs no critic, so it regularises the actor of any algorithm;
DDPG's critic is trained as before (SA-DDPG's SGLD variant regularises the actor only too).

Settings and where they come from (huanzhang12/SA_DDPG, ``defaults.json`` and
``config/*_robust_sgld.json``, the variant that solves the inner maximum by gradient steps
rather than a convex relaxation):

* **inner maximisation** — 5 sign-gradient steps of ε/5 projected on the ball, from a random
  start (their ``sgld_steps = 5``, step ``ε/steps``, a random first move; the Langevin noise
  they add, scaled 1e-5, is left out: it is below float32 resolution of these gradients);
* **κ = 3** — their default ``actor_reg`` and their value for Reacher, the MuJoCo task
  nearest Fetch (a goal-reaching arm; per-step rewards of order 1, where Hopper, Walker and
  Ant, with returns in the thousands, needed 300–1000); ``--kappa`` changes it;
* **ε schedule** — 0 for the first half of training, then linear to the target ε over the
  next quarter, then constant (their ``eps_scheduler``: start step 1M, 500k steps, of 2M).
  A fix fine-tunes an agent that is already trained: the fine-tuning is that schedule's
  robust phase, so ε ramps over its first half (``FixConfig.sareg_ramp``) and holds;
* **rows** — the inner maximum is taken on the first 32 rows of each minibatch. SA-DDPG
  computes it on its whole batch, 64 rows, with the actor loss on the same rows; here the
  actor loss averages 512 rows, and 5 PGD steps on 64 more rows cost GCSL, whose plain
  update is a 5 ms regression, 1.7–2.7× its step time on one thread (noisy runs of
  ``benchmarks/bench_train.py``), at the 2.5× target; 32 rows keep it at ≈ 1.8–2.3×, and
  DDPG and GoFAR at ≈ 1.1–1.3×. The batch is a uniform sample, so the 32 rows give an
  unbiased estimate of the same mean.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import torch
from torch import nn

from robustcheck.agent import GCAgent
from robustcheck.algos.base import Algorithm, Wrapper, device_of
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.attacks import Attack
from robustcheck.certify import ActionChange
from robustcheck.data.her import Batch
from robustcheck.errors import UsageError

KAPPA = 3.0
"""Default weight κ of the regulariser (SA-DDPG's default and Reacher ``actor_reg``)."""
STEPS = 5
"""PGD steps of the inner maximisation (SA-DDPG's ``sgld_steps``)."""
ROWS = 32
"""Rows of each minibatch the inner maximum is taken on (half SA-DDPG's batch: the cost)."""
TRAIN_RAMP = (0.5, 0.75)
"""ε ramp of a training from scratch, as fractions of its updates (SA-DDPG's schedule)."""
FIX_RAMP = (0.0, 0.5)
"""ε ramp of a fine-tuning: SA-DDPG's robust phase (ramp, then hold), on a trained agent
(``FixConfig.sareg_ramp`` defaults to its end)."""


def threat_ball(attack: Attack, steps: int = STEPS) -> ActionChange:
    """The inner maximisation in ``attack``'s threat model: its ε, target, space and goal
    ε; PGD ``steps`` × ε/steps from a random start."""
    return ActionChange(
        eps=attack.eps,
        target=attack.target,
        space=attack.space,
        eps_goal=attack.eps_goal,
        steps=steps,
        random_start=True,
    )


DEFAULT_THREAT = threat_ball(ActionChange(eps=0.1, target="state"))
"""The evaluation's default threat model (ε = 0.1 on the state, normalised space)."""


def inner_max(agent: GCAgent, s: torch.Tensor, g: torch.Tensor, ball: Attack) -> torch.Tensor:
    """The regulariser's per-row value ``max_{x̃∈B} ‖π(x̃) − π(x)‖² / action_dim`` as found
    by ``ball``'s PGD, differentiable in the agent's weights (``(n,)``)."""
    s_adv, g_adv = ball.perturb(agent, s, g)
    return (agent.act(s_adv, g_adv) - agent.act(s, g)).pow(2).mean(-1)


def ramp_fraction(progress: float, ramp: tuple[float, float]) -> float:
    """The share of the target ε at ``progress`` (fraction of the updates done): 0 before
    ``ramp[0]``, linear to 1 at ``ramp[1]``, then 1.

    Example:
        >>> [ramp_fraction(t, (0.5, 0.75)) for t in (0.25, 0.5, 0.625, 0.75, 1.0)]
        [0.0, 0.0, 0.5, 1.0, 1.0]
        >>> ramp_fraction(0.0, (0.0, 0.0))
        1.0
    """
    lo, hi = ramp
    if progress >= hi:
        return 1.0
    if progress <= lo:
        return 0.0
    return (progress - lo) / (hi - lo)


def updates_of(cfg: TrainConfig) -> int:
    """The updates a training under ``cfg`` runs (what the ramp's fractions are of)."""
    return max(1, cfg.epochs * cfg.cycles * cfg.batches)


def ramp_shortfall(spec: AlgorithmSpec, cfg: TrainConfig) -> str | None:
    """Why ``spec`` trained under ``cfg`` would be barely defended, or ``None``: a budget
    too small for its ε ramp to reach full ε by the last update (the agent would carry
    the defended name without its defence)."""
    total = updates_of(cfg)
    for w in spec.wrappers:
        ramp = getattr(w, "ramp", None)
        if ramp is None:
            continue
        reached = ramp_fraction((total - 1) / total, ramp)
        if reached < 1:
            return (
                f"{spec.name}'s ε ramps from {ramp[0]:.0%} to {ramp[1]:.0%} of the updates; "
                f"with {total} updates its last one uses {reached:.0%} of ε, so this agent is "
                "barely defended: train more updates"
            )
    return None


class UpdateCount(nn.Module):
    """The number of updates done, as a buffer: saved in the resume state with the other
    modules, so a resumed training continues the ε schedule where it stopped."""

    count: torch.Tensor

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("count", torch.zeros((), dtype=torch.int64))


class WithSAReg(Wrapper):
    """Any :class:`~robustcheck.algos.base.Algorithm` whose actor loss also carries the
    smoothness regulariser (:meth:`~robustcheck.algos.base.Algorithm.add_actor_term`:
    every base steps its actor on it)."""

    def __init__(self, base: Algorithm, agent: GCAgent, cfg: TrainConfig, settings: SAReg):
        super().__init__(base)
        self.agent, self.settings = agent, settings
        self.total = updates_of(cfg)
        self.updates = UpdateCount().to(device_of(agent))
        self._last = 0.0
        base.add_actor_term(self.term)

    def eps_fraction(self) -> float:
        """The share of the target ε the next update uses."""
        return ramp_fraction(int(self.updates.count) / self.total, self.settings.ramp)

    def term(self, b: Batch) -> torch.Tensor:
        """κ times the regulariser on the first ``rows`` rows of ``b`` (0 while ε is 0)."""
        st = self.settings
        frac = self.eps_fraction()
        if frac <= 0.0 or st.kappa == 0.0:
            self._last = 0.0
            return torch.zeros((), dtype=b.s.dtype, device=b.s.device)
        s, g = b.s[: st.rows], b.g[: st.rows]
        # several threat models (failing attacks of different ε or targets): the rows are
        # split between them, one batched attack call each, as SCAA splits its twins
        n = len(s)
        bounds = [round(i * n / len(st.threats)) for i in range(len(st.threats) + 1)]
        parts = []
        for ball, lo, hi in zip(st.threats, bounds[:-1], bounds[1:]):
            if hi > lo:
                parts.append(inner_max(self.agent, s[lo:hi], g[lo:hi], _scaled(ball, frac)))
        reg = torch.cat(parts).mean()
        self._last = reg.item()
        return st.kappa * reg

    def update(self, b: Batch) -> dict[str, float]:
        # the log's ε is the first ball's (the ramp scales every ball alike)
        eps = self.eps_fraction() * self.settings.threats[0].eps
        out = self.base.update(b)
        self.updates.count += 1
        return {**out, "sareg_loss": self._last, "sareg_eps": eps}

    def modules(self) -> dict[str, nn.Module]:
        return {**self.base.modules(), "sareg_updates": self.updates}


def _scaled(ball: Attack, frac: float) -> Attack:
    """``ball`` with ε (and the goal's ε) at ``frac`` of their targets."""
    if frac >= 1.0:
        return ball
    eps_goal = None if ball.eps_goal is None else ball.eps_goal * frac
    return replace(ball, eps=ball.eps * frac, eps_goal=eps_goal)


@dataclass(frozen=True)
class SAReg:
    """The :class:`WithSAReg` wrapping of an :class:`~robustcheck.algos.spec.AlgorithmSpec`
    (settings: the module docstring)."""

    threats: tuple[Attack, ...] = (DEFAULT_THREAT,)
    """The balls of the inner maximisation (their rows split evenly): attacks whose loss
    is the action change, e.g. :func:`threat_ball` of each failing attack."""
    kappa: float = KAPPA
    """Weight κ of the regulariser in the actor loss."""
    rows: int = ROWS
    """Rows of each minibatch the regulariser is taken on."""
    ramp: tuple[float, float] = TRAIN_RAMP
    """Where ε ramps from 0 to its target, as fractions of the training's updates."""

    def __post_init__(self) -> None:
        if not self.threats:
            raise UsageError("the smoothness regulariser needs at least one threat model")
        if not (self.kappa >= 0 and self.kappa < float("inf")):
            raise UsageError(f"--kappa must be a finite number ≥ 0, got {self.kappa}")
        if int(self.rows) < 1:
            raise UsageError(f"the regulariser needs at least one row, got {self.rows}")
        lo, hi = (float(x) for x in self.ramp)
        if not 0.0 <= lo <= hi <= 1.0:
            raise UsageError(f"the ε ramp must satisfy 0 ≤ start ≤ end ≤ 1, got {self.ramp}")
        object.__setattr__(self, "ramp", (lo, hi))

    def __call__(self, base: Algorithm, agent: GCAgent, cfg: TrainConfig) -> WithSAReg:
        return WithSAReg(base, agent, cfg, self)


def with_sareg(
    spec: AlgorithmSpec,
    threats: Attack | Sequence[Attack] = (DEFAULT_THREAT,),
    *,
    kappa: float = KAPPA,
    ramp: tuple[float, float] = TRAIN_RAMP,
    rows: int = ROWS,
) -> AlgorithmSpec:
    """``spec`` with the smoothness regulariser on its actor, named ``<name>+sareg``;
    ``threats`` are the balls of its inner maximum (any attacks: their ε, target, space and
    goal ε are taken, :func:`threat_ball`)."""
    balls = [threats] if isinstance(threats, Attack) else list(threats)
    converted = tuple(b if _is_ball(b) else threat_ball(b) for b in balls)
    return spec.wrapped(f"{spec.name}+sareg", SAReg(converted, kappa, rows, ramp))


def _is_ball(a: Attack) -> bool:
    return isinstance(a, ActionChange) and a.coord is None and a.random_start
