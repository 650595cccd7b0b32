"""Observation attacks on goal-conditioned agents (batched tensors in, tensors out).

Example:
    >>> import robustcheck as rc
    >>> rc.attacks.parse("scr-pgd(eps=0.1, target=state, neg=-s-g)")
    SCRPGD(eps=0.1, target='state', space='norm', eps_goal=None, steps=10, step=None, random_start=False, neg='-s-g')
"""

from robustcheck.attacks.base import DEFAULT_SPACE, SPACES, TARGETS, Attack, GradientAttack
from robustcheck.attacks.kinds import (
    KINDS,
    NEGATIVES,
    SAFGSM,
    SAPGD,
    SCRFGSM,
    SCRPGD,
    NoAttack,
    Uniform,
    WorstOf,
)
from robustcheck.attacks.spec import parse, parse_many

__all__ = [
    "DEFAULT_SPACE",
    "KINDS",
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
    "parse",
    "parse_many",
]
