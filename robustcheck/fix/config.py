"""The settings of one fix (:class:`FixConfig`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from typing import Any

from robustcheck.algos.names import DEFENSES, AlgoName
from robustcheck.attacks import Attack, parse
from robustcheck.defenses.sareg import FIX_RAMP
from robustcheck.defenses.scaa import TWINS
from robustcheck.errors import UsageError
from robustcheck.fix.scratch import SCRATCH_MODES
from robustcheck.options import int_list

_COUNTS = {"budget": 1, "cycles": 1, "batches": 1, "batch_size": 1, "warmup_updates": 0,
           "critic_updates": 0, "seed": 0, "patience": 0}  # fmt: skip
"""The integer settings and their least values."""


def _flag(name: str) -> str:
    """A setting as both faces name it: ``batch_size (--batch-size)``."""
    flag = "fix-seed" if name == "seed" else name.replace("_", "-")
    return f"{name} (--{flag})"


PAPER_DEFENSES = ("scaa", "sar", "scaa+sar")
"""The defences that existed before the smoothness regulariser: their plans do not record
its settings (which cannot change their weights), so their fixes stay resumable."""
SAREG_FIELDS = ("kappa", "sareg_ramp")


@dataclass(frozen=True)
class FixConfig:
    """Settings of one fix (everything that changes the hardened weights). The schedule
    (``budget``, ``cycles``, ``batches``, ``batch_size``, ``lr``, ``seed``) is the
    fine-tuning's; a training from scratch (``from_scratch``) takes the agent's recorded
    recipe's instead."""

    defense: str = "auto"
    """``auto`` (matched to the failing attacks: SCR → SCAA, SA and Uniform → SAReg, SimSR
    agents → SAR, several → their composition; :func:`robustcheck.fix.defense.auto_defense`)
    or one of :data:`~robustcheck.algos.names.DEFENSES` (``scaa``, ``sar``, ``scaa+sar``,
    ``sareg``, ``sareg+scaa``, ``sar+sareg``, ``sar+sareg+scaa``)."""
    budget: int = 20
    """Most fine-tuning epochs; the fix stops earlier once every requirement holds."""
    patience: int = 0
    """Fine-tuning also stops after this many epochs without a better selection score
    (the kept epoch is the best either way), never before SAReg's ε ramp has ended (its
    early epochs train against a smaller ball): a fix going nowhere ends sooner. ``0``:
    run the whole budget (the behaviour before this field; such plans resume with it)."""
    cycles: int = 20
    """Cycles per epoch (as training: a target update after each)."""
    batches: int = 20
    """Minibatch updates per cycle."""
    batch_size: int = 512
    """Rows per update (with ``twins="same"``: half clean rows, half their SCR twins)."""
    clean_tolerance: float = 0.05
    """Largest accepted fractional drop of the clean return from the input agent's."""
    stop_margin: float = 0.05
    """The fix stops before its budget only once every requirement holds on the selection
    seeds with this fractional margin over its threshold (return ≥ (1 + margin) ×
    threshold); the verdict is still the plain threshold on the requirements' seeds. The
    margin covers the gap between two sets of evaluation seeds: stopping at the first bare
    pass on held-out seeds left FetchReach DDPG+SAReg 0.8 under its threshold on the
    verdict seeds (20.97 there, 20.03 here; ``agents/FINDINGS.md``). ``0``: stop at the
    first pass (the behaviour before this field; such plans resume with it)."""
    train_attacks: tuple[Attack, ...] = ()
    """SCAA's augmentation attacks (specs are parsed); empty: derived from the failing
    requirements."""
    twins: str = "same"
    """SCAA batch layout: ``same`` (B/2 clean + B/2 twins) or ``double`` (B + B)."""
    beta: float = 1.0
    """SAR's trade-off between the state and the goal sensitivity terms."""
    kappa: float = 3.0
    """SAReg's weight κ in the actor loss (SA-DDPG's default ``actor_reg``; see
    :mod:`robustcheck.defenses.sareg`)."""
    sareg_ramp: float = FIX_RAMP[1]
    """SAReg's ε ramps from 0 to the failing attacks' ε over this fraction of the budget's
    updates, then holds (SA-DDPG's robust phase: a ramp over its first half)."""
    lr: float | None = None
    """Learning rate of every optimiser while fine-tuning; ``None``: the algorithm's."""
    warmup_updates: int = 2000
    """Updates fitting the trainer-only networks (GoFAR's discriminator and value) with
    the policy frozen, before fine-tuning, when the checkpoint does not carry them (older
    checkpoints)."""
    critic_updates: int = 1000
    """Agents whose algorithm has no Q critic (GCSL, GoFAR): TD updates refitting their
    evaluation critic to the policy being trained (before each SA evaluation; when
    fine-tuning, at the end too: from scratch, the final critic takes the recipe's
    ``eval_critic_updates``, as ``robustcheck train`` fits it)."""
    transfer_check: bool = True
    """Every SA requirement is also checked through the critic of the agent before the fix
    (frozen): hardened agents whose own critic's gradients flattened fail it
    (:func:`~robustcheck.fix.requirements.with_transfer`)."""
    seed: int = 0
    """Seed of minibatch sampling, the attacks' randomness and any rollout collection."""
    algo: str | None = None
    """The fine-tuning algorithm (``ddpg``, ``gcsl``, ``gofar``, with ``-simsr``);
    ``None``: the agent's own when robustcheck trained it, else GCSL on its relabelled
    data, its critics (if any) refitted for the SA evaluations
    (:func:`robustcheck.fix.core.fine_tuning_algorithm` says why not DDPG)."""
    calibrate: bool = True
    """With ``select_seeds``: each threshold on the selection seeds is moved by the input
    agent's own difference between those seeds and the requirements' under its attack
    (:func:`~robustcheck.fix.evaluator.selection_thresholds`), since seed sets differ in
    difficulty, and differently under each attack (FetchReach GCSL under SA-PGD: 16.21
    against 10.85). ``False``: the thresholds as given (the behaviour before this field;
    such plans resume with it)."""
    from_scratch: str = "never"
    """``fallback``: when fine-tuning ends not fixed, train the defended algorithm from
    scratch with the agent's recorded recipe (its ``meta["train"]``: schedule, seed,
    patience, over as many epochs as its own run had) on the fix's data and in the
    agent's input statistics, choosing and stopping at epochs as the fine-tuning does
    (none before SAReg's ε ramp has ended), then re-verify it; the first stage that
    fixes the agent is written, else the better attempt. ``only``: train from scratch
    without fine-tuning first. ``never`` (the default): fine-tune only. SAReg from
    scratch takes SA-DDPG's schedule (ε off for the first half of the updates, ramped to
    3/4), in the failing attacks' balls."""
    select_seeds: tuple[int, ...] = ()
    """Evaluation seeds for choosing and stopping at an epoch (each requirement's episodes
    per seed); empty: the requirements' own seeds. Held-out seeds keep the final
    re-verification on the requirements' seeds an honest test, not the selection metric."""

    def __post_init__(self) -> None:
        for name, least in _COUNTS.items():  # (a library caller gets what the CLI checks)
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise UsageError(f"{_flag(name)} must be an integer ≥ {least}, got {value!r}")
        if self.twins not in TWINS:
            raise UsageError(
                f"{_flag('twins')} must be one of {', '.join(TWINS)}, got {self.twins!r}"
            )
        if not 0.0 <= float(self.beta) < float("inf"):
            raise UsageError(f"{_flag('beta')} must be a finite number ≥ 0, got {self.beta}")
        if isinstance(self.train_attacks, (str, Attack)):  # one spec, not its letters
            object.__setattr__(self, "train_attacks", (self.train_attacks,))
        if isinstance(self.select_seeds, str):  # "100-104", as the command line writes it
            try:
                object.__setattr__(self, "select_seeds", tuple(int_list(self.select_seeds)))
            except ValueError as e:
                raise UsageError(f"{_flag('select_seeds')}: {e}") from None
        if self.defense not in ("auto", *DEFENSES):
            raise UsageError(
                f"unknown --defense {self.defense!r}: choose auto, {', '.join(DEFENSES)}"
            )
        if self.lr is not None and not 0.0 < self.lr < 1.0:
            raise UsageError(f"--lr must be in (0, 1), got {self.lr}")
        if not (0.0 <= self.kappa < float("inf")):
            raise UsageError(f"--kappa must be a finite number ≥ 0, got {self.kappa}")
        if not 0.0 <= self.sareg_ramp <= 1.0:
            raise UsageError(f"--sareg-ramp must be in [0, 1], got {self.sareg_ramp}")
        if not 0.0 <= self.stop_margin < float("inf"):
            raise UsageError(f"--stop-margin must be a finite number ≥ 0, got {self.stop_margin}")
        if not 0.0 <= self.clean_tolerance < 1.0:
            raise UsageError(f"--clean-tolerance must be in [0, 1), got {self.clean_tolerance}")
        # specs (the command line's, a plan's) become attacks here, once
        object.__setattr__(self, "train_attacks", tuple(parse(a) for a in self.train_attacks))
        if self.algo is not None:
            AlgoName.parse(self.algo)  # a one-line error naming the algorithms
            if "+" in self.algo:
                raise UsageError(
                    f"--algo {self.algo}: name the algorithm only; the defence is --defense"
                )
        if self.from_scratch not in SCRATCH_MODES:
            raise UsageError(
                f"from_scratch {self.from_scratch!r}: choose {', '.join(SCRATCH_MODES)} "
                "(the CLI's --from-scratch is fallback, --from-scratch-only only)"
            )
        if any(int(x) < 0 for x in self.select_seeds):
            raise UsageError(f"--select-seeds must be non-negative, got {list(self.select_seeds)}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings (attacks as their canonical specs): what a fix's plan and
        its provenance record."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["train_attacks"] = [str(a) for a in self.train_attacks]
        if self.defense in PAPER_DEFENSES:
            for name in SAREG_FIELDS:
                del d[name]
        if self.algo is None:  # plans from before the field stay resumable
            del d["algo"]
        if self.patience == 0:  # likewise: a plan without it ran its whole budget
            del d["patience"]
        if self.stop_margin == 0.0:  # likewise: a plan without it stopped at the first pass
            del d["stop_margin"]
        if not self.calibrate:  # and one without it used the thresholds as given
            del d["calibrate"]
        if self.from_scratch == "never":  # and one without it only fine-tuned
            del d["from_scratch"]
        if not self.transfer_check:  # and one without it used the hardened critic only
            del d["transfer_check"]
        return dict(json.loads(json.dumps(d)))
