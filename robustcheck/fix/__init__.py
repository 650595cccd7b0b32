"""``robustcheck fix``: harden an agent that fails robustness requirements.

1. Evaluate the agent clean and under each requirement's attack. All met: nothing to do.
2. Choose the defence (``auto`` matches it to the failing attacks: SCR → SCAA, SA and
   Uniform → the smoothness regulariser SAReg, a SimSR agent → SAR, several → their
   composition; it says which and why) and fine-tune the agent's own weights, through the
   shared training loop
   (:func:`robustcheck.algos.training.train`) with the fix's callbacks
   (:func:`robustcheck.fix.callbacks.fix_callbacks`), on the data
   :func:`~robustcheck.fix.data.fine_tuning_data` finds: a dataset the user names, the
   agent's recorded one (regenerated into the cache when missing), or its own noisy
   rollouts. Any agent: robustcheck's own, an SB3 zip (its actor and critics, and
   ``export="sb3"`` hands the result back as an SB3 zip), a torch MLP actor.
3. After each epoch, evaluate clean and under every requirement (on ``select_seeds`` when
   given, held out from the requirements' seeds); keep the epoch with the largest worst
   slack; stop once every threshold holds with ``stop_margin`` to spare and the clean
   return has not dropped more than ``clean_tolerance``, or when the budget ends.
4. Re-verify the kept agent with exactly the requirements' evaluations and write it
   atomically with its provenance (parent sha256, defence, settings, before/after).
5. With ``FixConfig.from_scratch`` (``--from-scratch``): when fine-tuning ends not fixed
   (``only``: instead of it), train the defended algorithm from scratch with the agent's
   recorded recipe, in its input statistics, chosen, stopped and re-verified the same way
   (no epoch before SAReg's ε ramp ends); the first stage that fixes the agent is
   written, else the better attempt (:attr:`FixOutcome.stages` reports each).

The input is only ever read. Work in progress lives in ``<out>.fixing/`` (checkpoint,
resume state, log); ``--out`` appears only when the fix has finished, so a kill leaves no
partial file there and ``--resume`` continues.

Modules: :mod:`~robustcheck.fix.requirements` (what must hold),
:mod:`~robustcheck.fix.config` (settings), :mod:`~robustcheck.fix.defense` (which
defence), :mod:`~robustcheck.fix.callbacks` and :mod:`~robustcheck.fix.selection`
(judging and ranking epochs), :mod:`~robustcheck.fix.workdir` (files and resume),
:mod:`~robustcheck.fix.data` (the fine-tuning data), :mod:`~robustcheck.fix.scratch` (the
recorded recipe), :mod:`~robustcheck.fix.evaluator` (the checks),
:mod:`~robustcheck.fix.stage` (one training, re-verified, and what it writes),
:mod:`~robustcheck.fix.core` (:func:`fix_agent`).

Example:
    >>> import robustcheck as rc
    >>> need = rc.Requirement("scr-pgd(eps=0.1, neg=s-g)", min_return=25, seeds=(0, 1, 2))
    >>> str(need.attack)
    'scr-pgd(eps=0.1, target=state, neg=s-g)'
    >>> outcome = rc.fix_agent("FetchReach-v4/ddpg", [need], "hard.safetensors")  # doctest: +SKIP
    >>> outcome.status, outcome.exit_code  # doctest: +SKIP
    ('fixed', 0)
"""

from __future__ import annotations

from robustcheck.fix.config import FixConfig
from robustcheck.fix.core import fix_agent
from robustcheck.fix.data import FixData, fine_tuning_data
from robustcheck.fix.defense import attack_label, auto_defense, choose_defense
from robustcheck.fix.outcome import FIXED, NOT_FIXED, Check, FixOutcome, StageSummary
from robustcheck.fix.requirements import Requirement, check_requirements, training_attacks
from robustcheck.fix.selection import CLEAN_FIRST, improved, score, slack, why_not_improved
from robustcheck.fix.stage import hardened_critic
from robustcheck.fix.workdir import best_attempt_path, work_dir

__all__ = [
    "CLEAN_FIRST",
    "FIXED",
    "NOT_FIXED",
    "Check",
    "FixConfig",
    "FixData",
    "FixOutcome",
    "Requirement",
    "StageSummary",
    "attack_label",
    "auto_defense",
    "best_attempt_path",
    "check_requirements",
    "choose_defense",
    "fine_tuning_data",
    "fix_agent",
    "hardened_critic",
    "improved",
    "score",
    "slack",
    "training_attacks",
    "why_not_improved",
    "work_dir",
]
