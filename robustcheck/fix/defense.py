"""The defence a fix applies: ``--defense auto``'s rule (:func:`auto_defense`: matched to
the failing attacks), and :func:`choose_defense`, which builds the defended algorithm and
its training attacks or balls."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from robustcheck.algos.names import DEFENSE_ORDER, DEFENSES, AlgoName
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.attacks import SCRFGSM, SCRPGD, Attack, attack_label
from robustcheck.defenses.registry import defended_algorithm, fine_tunable
from robustcheck.defenses.sareg import FIX_RAMP, ROWS, STEPS, SAReg, threat_ball
from robustcheck.fix.config import FixConfig
from robustcheck.fix.requirements import training_attacks


@dataclass(frozen=True)
class Defense:
    """The defence a fix applies and the algorithm it trains (fine-tuning, or from
    scratch)."""

    name: str
    """One of :data:`~robustcheck.algos.names.DEFENSES` (``scaa``, ``sar``, ``sareg``, …)."""
    spec: AlgorithmSpec
    """The algorithm trained (the parent's, defended)."""
    train_attacks: tuple[Attack, ...]
    """SCAA's augmentation attacks (empty without SCAA)."""
    simsr_extra: Mapping[str, Any]
    """The parent's SimSR settings (``simsr_weight``, ``simsr_scale``, …), kept."""
    reason: str = ""
    """Why ``auto`` chose it (``""`` when ``--defense`` named it)."""
    sareg: SAReg | None = None
    """The smoothness regulariser's settings (``None`` without SAReg)."""


STATE_ADVERSARIAL = "sareg"
SCR_DEFENSE = "scaa"


def _listed(labels: Sequence[str]) -> str:
    unique = list(dict.fromkeys(labels))
    return unique[0] if len(unique) == 1 else ", ".join(unique[:-1]) + " and " + unique[-1]


def auto_defense(parent_algo: AlgoName, failing: Sequence[Attack]) -> tuple[str, str]:
    """``--defense auto``: the defence matched to the failing attacks, and why.

    SCR failures → SCAA (trained against their SCR-PGD twins); SA and Uniform failures
    (state-adversarial: the action moves) → SAReg; a SimSR agent → SAR (the paper's
    defence of its representation); several → their composition.

    Example:
        >>> from robustcheck.attacks import parse
        >>> failing = [parse("uniform"), parse("sa-pgd"), parse("scr-pgd(neg=s-g)")]
        >>> auto_defense(AlgoName("ddpg"), failing)
        ('sareg+scaa', 'Uniform and SA-PGD failed (sareg), SCR-PGD <s,−g> failed (scaa)')
        >>> auto_defense(AlgoName("gofar", simsr=True), [parse("scr-fgsm(neg=-s+g)")])
        ('scaa+sar', 'SimSR agent (sar), SCR-FGSM <−s,g> failed (scaa)')
    """
    scr = [a for a in failing if isinstance(a, (SCRFGSM, SCRPGD))]
    # everything else moves the action through the state (SA through a critic, uniform
    # noise; any future kind): the smoothness regulariser is the matched defence
    state_adv = [a for a in failing if not isinstance(a, (SCRFGSM, SCRPGD))]
    parts: set[str] = set()
    why: list[str] = []
    if parent_algo.simsr:
        parts.add("sar")
        why.append("SimSR agent (sar)")
    if state_adv:
        parts.add(STATE_ADVERSARIAL)
        why.append(f"{_listed([attack_label(a) for a in state_adv])} failed (sareg)")
    if scr:
        parts.add(SCR_DEFENSE)
        why.append(f"{_listed([attack_label(a) for a in scr])} failed (scaa)")
    if not parts:  # nothing failed: the fix would have stopped before choosing
        parts.add(SCR_DEFENSE)
        why.append("no failing attack (scaa, the paper's default)")
    return defense_name(parts), ", ".join(why)


def defense_name(parts: set[str] | Sequence[str]) -> str:
    """The spelling in :data:`~robustcheck.algos.names.DEFENSES` of a set of defences
    (``{"scaa", "sar"}`` → ``scaa+sar``, the name that defence has always had)."""
    want = set(parts)
    for name in DEFENSES:
        if set(name.split("+")) == want:
            return name
    return "+".join(d for d in DEFENSE_ORDER if d in want)  # refused by AlgoName.defended


def sareg_balls(failing: Sequence[Attack]) -> tuple[Attack, ...]:
    """SAReg's inner-maximisation balls: the threat model (ε, target, space, goal ε) of
    every failing attack, once each."""
    balls: list[Attack] = []
    for a in failing:
        b = threat_ball(a, STEPS)
        if b not in balls:
            balls.append(b)
    return tuple(balls)


def choose_defense(
    meta: Mapping[str, Any],
    failing: Sequence[Attack],
    cfg: FixConfig,
    algo: AlgoName | None = None,
    ramp: tuple[float, float] | None = None,
) -> Defense:
    """``cfg.defense`` (``auto``: :func:`auto_defense`) on the parent's algorithm (or
    ``algo``, the one :func:`fine_tuning_algorithm` chose): SCAA trained against the
    failing attacks' SCR-PGD twins, SAReg in their balls with ε ramped over
    ``cfg.sareg_ramp`` of the budget (or over ``ramp``, fractions of the updates: a
    training from scratch takes SA-DDPG's :data:`~robustcheck.defenses.sareg.TRAIN_RAMP`)."""
    parent_algo = algo if algo is not None else fine_tunable(str(meta.get("algo")))
    reason = ""
    if cfg.defense == "auto":
        name, reason = auto_defense(parent_algo, failing)
    else:
        name = cfg.defense
    parts = set(name.split("+"))
    attacks = tuple(training_attacks(failing, cfg)) if "scaa" in parts else ()
    sareg = (
        SAReg(sareg_balls(failing), cfg.kappa, ROWS, ramp or (FIX_RAMP[0], cfg.sareg_ramp))
        if STATE_ADVERSARIAL in parts
        else None
    )
    # a SimSR agent keeps the SimSR settings it was trained with
    parent_extra = (meta.get("train") or {}).get("extra") or {}
    simsr_extra = {k: v for k, v in parent_extra.items() if k.startswith("simsr_")}
    spec = defended_algorithm(
        parent_algo,
        name,
        attacks,
        twins=cfg.twins,
        beta=cfg.beta,
        simsr_weight=float(simsr_extra.get("simsr_weight", 1.0)),
        sareg=sareg,
    )
    return Defense(name, spec, attacks, simsr_extra, reason, sareg)
