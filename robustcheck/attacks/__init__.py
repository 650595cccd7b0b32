"""Observation attacks on goal-conditioned agents (batched tensors in, tensors out).

Example:
    >>> import robustcheck as rc
    >>> atk = rc.attacks.parse("scr-pgd(eps=0.1, target=state, neg=-s-g)")
    >>> atk.steps, atk.neg, str(atk)
    (10, '-s-g', 'scr-pgd(eps=0.1, target=state, neg=-s-g)')
"""

from robustcheck.attacks.base import DEFAULT_SPACE, SPACES, TARGETS, Attack, GradientAttack
from robustcheck.attacks.kinds import (
    KIND_LABELS,
    KINDS,
    NEGATIVES,
    SAFGSM,
    SAPGD,
    SCRFGSM,
    SCRPGD,
    NoAttack,
    Uniform,
    WorstOf,
    attack_label,
)
from robustcheck.attacks.spec import parse, parse_many

__all__ = [
    "DEFAULT_SPACE",
    "KINDS",
    "KIND_LABELS",
    "NEGATIVES",
    "SAFGSM",
    "SAPGD",
    "SCRFGSM",
    "SCRPGD",
    "SPACES",
    "TARGETS",
    "Attack",
    "GradientAttack",
    "NoAttack",
    "Uniform",
    "WorstOf",
    "attack_label",
    "parse",
    "parse_many",
]
