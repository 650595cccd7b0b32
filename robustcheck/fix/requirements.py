"""What a fix must achieve: :class:`Requirement` (an attack and a threshold), validated
by :func:`check_requirements`, and the attacks SCAA trains against
(:func:`training_attacks`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from robustcheck.assertions import check_threshold
from robustcheck.attacks import SCRFGSM, SCRPGD, Attack, NoAttack, WorstOf, parse
from robustcheck.attacks.kinds import NEGATIVES
from robustcheck.envs import EPISODE_STEPS
from robustcheck.errors import UsageError
from robustcheck.fix.config import FixConfig
from robustcheck.options import check_count, check_seeds
from robustcheck.result import MAX_RETURN


@dataclass(frozen=True, init=False)
class Requirement:
    """One robustness requirement: the mean return under ``attack`` must reach ``min_return``
    over ``seeds`` × ``episodes`` (what one failing assertion evaluated).

    Example:
        >>> need = Requirement("scr-pgd(eps=0.1, neg=s-g)", 25)
        >>> str(need.attack), need.seeds
        ('scr-pgd(eps=0.1, target=state, neg=s-g)', (0,))
    """

    attack: Attack
    """The attack (given as an :class:`~robustcheck.attacks.Attack` or a spec string)."""
    min_return: float
    """Threshold on the mean discounted return."""
    seeds: tuple[int, ...]
    """Evaluation seeds."""
    episodes: int
    """Episodes per seed."""
    via_input_critic: bool
    """An SA attack crafted through the critic of the agent as it was before the fix
    (frozen), not the hardened agent's own (:func:`with_transfer`)."""

    def __init__(
        self,
        attack: Attack | str,
        min_return: float,
        seeds: Sequence[int] = (0,),
        episodes: int = 10,
        via_input_critic: bool = False,
    ):
        object.__setattr__(self, "attack", parse(attack))
        # (checked here, as rc.evaluate checks them; the env's maximum once it is known)
        thr = check_threshold(min_return, float("inf"), EPISODE_STEPS)
        object.__setattr__(self, "min_return", thr)
        object.__setattr__(self, "seeds", tuple(check_seeds(seeds)))
        object.__setattr__(self, "episodes", check_count(episodes, "episodes"))
        object.__setattr__(self, "via_input_critic", via_input_critic)
        if via_input_critic and not self.attack.needs_critic:
            raise UsageError(f"{self.attack} uses no critic: only an SA attack goes through one")

    @property
    def protocol(self) -> tuple[tuple[int, ...], int]:
        """``(seeds, episodes)``: how the requirement is evaluated."""
        return self.seeds, self.episodes

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, the attack as its canonical spec (what a fix's plan records)."""
        return {
            "attack": str(self.attack),
            "min_return": self.min_return,
            "seeds": list(self.seeds),
            "episodes": self.episodes,
            **({"via_input_critic": True} if self.via_input_critic else {}),
        }


def check_requirements(
    reqs: Sequence[Requirement],
    has_critic: bool = True,
    expand: bool = True,
    *,
    max_return: float = MAX_RETURN,
    horizon: int = EPISODE_STEPS,
) -> list[Requirement]:
    """Valid thresholds, or a :class:`UsageError` naming the problem (a threshold above
    ``max_return``, the env's largest attainable return over its ``horizon``, is refused
    before anything runs). ``worst(...)`` expands to one requirement per member attack (SA
    members only with a critic)."""
    if not reqs:
        raise UsageError("nothing to fix against: give at least one --attack")
    out: list[Requirement] = []
    for r in reqs:
        if isinstance(r.attack, NoAttack):
            raise UsageError(
                "--attack none is the clean evaluation: the fixer keeps the clean return "
                "within --clean-tolerance by itself; give the attacks the agent must resist"
            )
        if not r.seeds or r.episodes < 1:
            raise UsageError("each requirement needs at least one seed and one episode")
        worst = r.attack if expand and isinstance(r.attack, WorstOf) else None
        for a in worst.members(has_critic) if worst is not None else [r.attack]:
            thr = check_threshold(r.min_return, max_return, horizon)
            req = replace(r, attack=a, min_return=thr)
            if req not in out:
                out.append(req)
    return out


def with_transfer(reqs: Sequence[Requirement]) -> list[Requirement]:
    """``reqs`` and, after them, each SA requirement again through the input's critic.

    A fix checks SA attacks through the hardened agent's own critic, which trains with it
    (or is refitted to it): a defence that only flattened that critic's gradients would pass
    its own SA attacks and not be robust (gradient masking). The same attacks through the
    critic of the agent before the fix, never trained against, catch that. Measured on the
    fixed FetchReach agents (``agents/transfer_sa.py``): DDPG(SimSR)+SCAA held SA-PGD at
    26.34 through its own critic and fell to 7.25 through its input's (threshold 20.83).

    Example:
        >>> out = with_transfer([Requirement("sa-pgd(eps=0.1)", 20), Requirement("uniform", 20)])
        >>> [(str(r.attack), r.via_input_critic) for r in out][2]
        ('sa-pgd(eps=0.1, target=state)', True)
    """
    out = list(reqs)
    for r in reqs:
        if r.attack.needs_critic and not r.via_input_critic:
            twin = replace(r, via_input_critic=True)
            if twin not in out:
                out.append(twin)
    return out


def training_attacks(failing: Sequence[Attack], cfg: FixConfig) -> list[Attack]:
    """SCAA's augmentation: the SCR-PGD counterpart of each failing attack (its ε, target,
    space and negative tuple; every tuple for a non-SCR attack), unless ``cfg`` gives them."""
    if cfg.train_attacks:
        return list(cfg.train_attacks)
    out: list[Attack] = []
    for a in failing:
        negs = [a.neg] if isinstance(a, (SCRFGSM, SCRPGD)) else list(NEGATIVES)
        for neg in negs:
            atk = SCRPGD(eps=a.eps, target=a.target, space=a.space, eps_goal=a.eps_goal, neg=neg)
            if atk not in out:
                out.append(atk)
    return out
