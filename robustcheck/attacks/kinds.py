"""The paper's attacks: Uniform, SA-FGSM/PGD (critic), SCR-FGSM/PGD (encoder only)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import torch

from robustcheck.attacks.base import Attack, GradientAttack
from robustcheck.errors import UsageError
from robustcheck.options import COLUMN_SETS

if TYPE_CHECKING:
    from robustcheck.agent import Agent

NEGATIVES = ("-s+g", "s-g", "-s-g")
"""Negative tuples of Def. 4: ``<−s, g>``, ``<s, −g>``, ``<−s, −g>``."""

NEG_ALIASES = {
    "-s+g": "-s+g", "-s": "-s+g", "-sg": "-s+g", "state": "-s+g",
    "s-g": "s-g", "-g": "s-g", "goal": "s-g",
    "-s-g": "-s-g", "both": "-s-g", "state+goal": "-s-g",
}  # fmt: skip


@dataclass(frozen=True, repr=False)
class NoAttack(Attack):
    """The clean evaluation ("Nature" in the paper's tables)."""

    kind: ClassVar[str] = "none"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "eps", 0.0)

    def __str__(self) -> str:
        return "none"

    def perturb(self, agent, s, g, noise=None):  # type: ignore[no-untyped-def]
        return s, g


@dataclass(frozen=True, repr=False)
class Uniform(Attack):
    """``x + U(−ε, ε)`` on the target dims, from each episode's own noise stream."""

    kind: ClassVar[str] = "uniform"
    needs_noise: ClassVar[bool] = True

    def perturb(self, agent, s, g, noise=None):  # type: ignore[no-untyped-def]
        x = torch.cat([s, g], -1)
        if noise is None:
            noise = torch.rand_like(x) * 2 - 1
        adv = x + noise * self.radius(agent).to(x.device)
        return adv[..., : s.shape[-1]], adv[..., s.shape[-1] :]


def _one_step(a: GradientAttack) -> None:
    """FGSM is one step: more steps is PGD, under its own name (reports say what ran)."""
    if a.steps != 1:
        pgd = a.kind.replace("fgsm", "pgd")
        raise UsageError(
            f"{a.kind} takes one step, got steps={a.steps}: write {pgd}(steps={a.steps})"
        )


@dataclass(frozen=True, repr=False)
class _SA(GradientAttack):
    """Zhang et al. (2020): minimise ``Q(s, g, π(V(s), V(g)))``, Q at the clean input."""

    needs_critic: ClassVar[bool] = True

    def loss(self, agent: Agent, s, g, s_adv, g_adv, ctx=None):  # type: ignore[no-untyped-def]
        q = agent.q
        if q is None:
            raise UsageError(
                f"{self.kind} needs a critic Q(s, g, a) and this agent has none: "
                "use an scr-* or uniform attack, or an agent with a critic"
            )
        return q(s, g, agent.act(s_adv, g_adv)).squeeze(-1)


@dataclass(frozen=True, repr=False)
class SAFGSM(_SA):
    """One sign-gradient step of size ε on the SA loss."""

    kind: ClassVar[str] = "sa-fgsm"
    steps: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        _one_step(self)

    def spec_items(self):  # type: ignore[no-untyped-def]
        return [(k, v) for k, v in super().spec_items() if k != "steps" or v != 1]


@dataclass(frozen=True, repr=False)
class SAPGD(_SA):
    """``steps`` projected sign-gradient steps on the SA loss."""

    kind: ClassVar[str] = "sa-pgd"


@dataclass(frozen=True, repr=False)
class _SCR(GradientAttack):
    """Semi-contrastive representation attack (Def. 3–4): minimise
    ``L_sim = −ψ(V(s), V(g)) · ψ(neg)``, dragging ψ toward the negated input's."""

    neg: str = "-s-g"
    """Negative tuple: ``-s+g`` = <−s, g>, ``s-g`` = <s, −g>, ``-s-g`` = <−s, −g>."""

    def __post_init__(self) -> None:
        super().__post_init__()
        neg = NEG_ALIASES.get(str(self.neg))
        if neg is None:
            raise UsageError(
                f"neg must be one of {', '.join(NEGATIVES)} (<−s,g>, <s,−g>, <−s,−g>), "
                f"got {self.neg!r}"
            )
        object.__setattr__(self, "neg", neg)

    def spec_items(self):  # type: ignore[no-untyped-def]
        items = [(k, v) for k, v in super().spec_items() if k != "neg"]
        return [*items[:2], ("neg", self.neg), *items[2:]]

    def negative(self, agent: Agent, s: torch.Tensor, g: torch.Tensor):  # type: ignore[no-untyped-def]
        """The negated tuple, negated in ε's space (about the normaliser's mean in ``norm``)."""
        s_mean, _, g_mean, _ = (t.to(s.device) for t in agent.input_stats())
        if self.space == "raw":
            s_mean, g_mean = torch.zeros_like(s_mean), torch.zeros_like(g_mean)
        neg_s = 2 * s_mean - s if self.neg in ("-s+g", "-s-g") else s
        neg_g = 2 * g_mean - g if self.neg in ("s-g", "-s-g") else g
        return neg_s, neg_g

    def prepare(self, agent: Agent, s, g):  # type: ignore[no-untyped-def]
        """ψ of the negative tuple (fixed over the iterations)."""
        with torch.no_grad():
            return agent.encode(*self.negative(agent, s, g))

    def loss(self, agent: Agent, s, g, s_adv, g_adv, ctx=None):  # type: ignore[no-untyped-def]
        z_neg = self.prepare(agent, s, g) if ctx is None else ctx
        return -(agent.encode(s_adv, g_adv) * z_neg).sum(-1)


@dataclass(frozen=True, repr=False)
class SCRFGSM(_SCR):
    """One sign-gradient step of size ε on ``L_sim``."""

    kind: ClassVar[str] = "scr-fgsm"
    steps: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        _one_step(self)

    def spec_items(self):  # type: ignore[no-untyped-def]
        return [(k, v) for k, v in super().spec_items() if k != "steps" or v != 1]


@dataclass(frozen=True, repr=False)
class SCRPGD(_SCR):
    """``steps`` projected sign-gradient steps on ``L_sim`` (the paper: 10 × 0.01)."""

    kind: ClassVar[str] = "scr-pgd"


@dataclass(frozen=True, repr=False)
class WorstOf(Attack):
    """The paper's "worst of": every attack at this setting, the lowest return wins.

    Evaluating it evaluates each member and reports the member with the lowest mean
    return (SA members are left out for agents without a critic).
    """

    kind: ClassVar[str] = "worst"

    def members(self, has_critic: bool = True) -> list[Attack]:
        """The member attacks at this ε, target and space."""
        return [
            a
            for _, a in paper_attack_set(
                self.eps, self.target, self.space, has_critic, self.eps_goal
            )
        ]

    def perturb(self, agent, s, g, noise=None):  # type: ignore[no-untyped-def]
        raise UsageError("worst(...) is an ensemble: evaluate it with robustcheck.evaluate")


TRACED: dict[tuple[str, str], str] = {("SCR-FGSM", "-s+g"): "both", ("SCR-PGD", "s-g"): "goal"}
"""Table 1 columns whose numbers equal (mean and ±) another input's in the paper's appendix
table: SCR-FGSM ``<−s,g>`` = its state-and-goal attack in 7 of the 12 agents, SCR-PGD
``<s,−g>`` = its goal-only attack in 11 of 12 (the 12th, 18.38 vs 18.83, reads like a
transposition); all-zero cells not counted. No other column matches there more than
once: they perturb the state, as the text says (``python agents/paper_claims.py
--trace``; the claims each variant makes hold are in agents/FINDINGS.md)."""


KIND_LABELS: dict[str, str] = {"uniform": "Uniform", "sa-fgsm": "SA-FGSM", "sa-pgd": "SA-PGD",
           "scr-fgsm": "SCR-FGSM", "scr-pgd": "SCR-PGD"}  # fmt: skip
"""How the paper's tables name each attack kind."""
_NEG_LABELS = {"-s+g": "<−s,g>", "s-g": "<s,−g>", "-s-g": "<−s,−g>"}


def attack_label(a: Attack) -> str:
    """How the paper's tables name an attack: ``SA-PGD``, ``SCR-PGD <s,−g>``, ``Uniform``.

    Example:
        >>> from robustcheck.attacks import parse
        >>> attack_label(parse("scr-pgd(eps=0.1, neg=s-g)")), attack_label(parse("sa-fgsm"))
        ('SCR-PGD <s,−g>', 'SA-FGSM')
    """
    label = KIND_LABELS.get(a.kind, a.kind)
    neg = getattr(a, "neg", None)
    return f"{label} {_NEG_LABELS.get(neg, neg)}" if neg else label


def paper_attack_set(
    eps: float,
    target: str = "state",
    space: str = "norm",
    has_critic: bool = True,
    eps_goal: float | None = None,
    *,
    update: str = "sign",
    columns: str = "stated",
) -> list[tuple[str, Attack]]:
    """The paper's Table 1 columns at one setting: ``(label, attack)`` — Uniform, SA-FGSM,
    SA-PGD (with a critic), SCR-FGSM and SCR-PGD for each negative tuple.

    ``update``: the gradient attacks' step (``sign``, or the paper's plain ``grad`` step).
    ``columns="traced"`` runs the :data:`TRACED` columns on the inputs their Table 1
    numbers trace to (their labels say which), the rest on the state; it is Table 1's
    setting, so it needs ``target="state"``.
    """
    if columns not in COLUMN_SETS:
        raise UsageError(f"columns must be one of {', '.join(COLUMN_SETS)}, got {columns!r}")
    if columns == "traced" and target != "state":
        raise UsageError(
            f"--columns traced runs Table 1's state attacks: drop --target {target} "
            "or use --columns stated"
        )
    common: dict = dict(eps=eps, target=target, space=space, eps_goal=eps_goal)
    cols: list[tuple[str, Attack]] = [(KIND_LABELS["uniform"], Uniform(**common))]
    if has_critic:
        cols += [(KIND_LABELS[c.kind], c(update=update, **common)) for c in (SAFGSM, SAPGD)]
    for cls in (SCRFGSM, SCRPGD):
        label = KIND_LABELS[cls.kind]
        for n in NEGATIVES:
            on = TRACED.get((label, n), target) if columns == "traced" else target
            name = f"{label} {n}" if on == target else f"{label} {n} ({on})"
            cols.append((name, cls(neg=n, update=update, **{**common, "target": on})))
    return cols


KINDS: dict[str, type[Attack]] = {
    c.kind: c for c in (NoAttack, Uniform, SAFGSM, SAPGD, SCRFGSM, SCRPGD, WorstOf)
}
"""Attack classes by spec name."""
