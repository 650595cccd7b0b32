"""``robustcheck fix``: harden an agent that fails robustness requirements.

1. Evaluate the agent clean and under each requirement's attack. All met: nothing to do.
2. Choose the defence (``auto``: SAR for SimSR agents, SCAA otherwise) and fine-tune the
   agent's own weights on its own dataset (regenerated from its recipe when missing),
   through the shared training loop (:func:`robustcheck.algos.common.train`).
3. After each epoch, evaluate clean and under every requirement (on ``select_seeds`` when
   given, held out from the requirements' seeds); keep the epoch with the largest worst
   slack; stop once every threshold holds and the clean return has not dropped more than
   ``clean_tolerance``, or when the budget ends.
4. Re-verify the kept agent with exactly the requirements' evaluations and write it
   atomically with its provenance (parent sha256, defence, settings, before/after).

The input is only ever read. Work in progress lives in ``<out>.fixing/`` (checkpoint,
resume state, log); ``--out`` appears only when the fix has finished, so a kill leaves no
partial file there and ``--resume`` continues.

Example:
    >>> import robustcheck as rc
    >>> need = rc.Requirement("scr-pgd(eps=0.1, neg=s-g)", min_return=25, seeds=(0, 1, 2))
    >>> need.attack
    'scr-pgd(eps=0.1, neg=s-g)'
    >>> outcome = rc.fix_agent("FetchReach-v4/ddpg", [need], "hard.safetensors")  # doctest: +SKIP
    >>> outcome.status, outcome.exit_code  # doctest: +SKIP
    ('fixed', 0)
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from robustcheck.attacks import Attack, NoAttack, WorstOf, parse
from robustcheck.errors import UsageError

FIXED, NOT_FIXED = 0, 1


@dataclass(frozen=True)
class Requirement:
    """One robustness requirement: the mean return under ``attack`` must reach ``min_return``
    over ``seeds`` × ``episodes`` (what one failing assertion evaluated)."""

    attack: str
    """Attack spec (canonical, as reports print it)."""
    min_return: float
    """Threshold on the mean discounted return."""
    seeds: tuple[int, ...] = (0,)
    """Evaluation seeds."""
    episodes: int = 10
    """Episodes per seed."""

    @property
    def protocol(self) -> tuple[tuple[int, ...], int]:
        """``(seeds, episodes)``: how the requirement is evaluated."""
        return self.seeds, self.episodes


@dataclass(frozen=True)
class FixConfig:
    """Settings of one fix (everything that changes the hardened weights)."""

    defense: str = "auto"
    """``auto`` (SAR for SimSR agents, SCAA otherwise), ``scaa``, ``sar`` or ``scaa+sar``."""
    budget: int = 20
    """Most fine-tuning epochs; the fix stops earlier once every requirement holds."""
    cycles: int = 20
    """Cycles per epoch (as training: a target update after each)."""
    batches: int = 20
    """Minibatch updates per cycle."""
    batch_size: int = 512
    """Rows per update (with ``twins="same"``: half clean rows, half their SCR twins)."""
    clean_tolerance: float = 0.05
    """Largest accepted fractional drop of the clean return from the input agent's."""
    train_attacks: tuple[str, ...] = ()
    """SCAA's augmentation attacks; empty: derived from the failing requirements."""
    twins: str = "same"
    """SCAA batch layout: ``same`` (B/2 clean + B/2 twins) or ``double`` (B + B)."""
    beta: float = 1.0
    """SAR's trade-off between the state and the goal sensitivity terms."""
    lr: float | None = None
    """Learning rate of every optimiser while fine-tuning; ``None``: the algorithm's."""
    warmup_updates: int = 2000
    """Updates fitting the trainer-only networks (GoFAR's discriminator and value) with
    the policy frozen, before fine-tuning, when the checkpoint does not carry them (older
    checkpoints); unused by DDPG and GCSL."""
    critic_updates: int = 1000
    """Agents whose algorithm has no Q critic (GCSL, GoFAR): TD updates refitting their
    evaluation critic to the fine-tuned policy (before each SA evaluation and at the end)."""
    seed: int = 0
    """Seed of minibatch sampling and the attacks' randomness."""
    select_seeds: tuple[int, ...] = ()
    """Evaluation seeds for choosing and stopping at an epoch (each requirement's episodes
    per seed); empty: the requirements' own seeds. Held-out seeds keep the final
    re-verification on the requirements' seeds an honest test, not the selection metric."""

    def __post_init__(self) -> None:
        from robustcheck.algos import DEFENSES

        if self.defense not in ("auto", *DEFENSES):
            raise UsageError(
                f"unknown --defense {self.defense!r}: choose auto, {', '.join(DEFENSES)}"
            )
        if self.lr is not None and not 0.0 < self.lr < 1.0:
            raise UsageError(f"--lr must be in (0, 1), got {self.lr}")
        if int(self.budget) < 1:
            raise UsageError(f"--budget must be at least 1 epoch, got {self.budget}")
        if not 0.0 <= self.clean_tolerance < 1.0:
            raise UsageError(f"--clean-tolerance must be in [0, 1), got {self.clean_tolerance}")
        for spec in self.train_attacks:
            parse(spec)
        if any(int(x) < 0 for x in self.select_seeds):
            raise UsageError(f"--select-seeds must be non-negative, got {list(self.select_seeds)}")


@dataclass
class Check:
    """One evaluation of the agent before or after the fix."""

    attack: str
    min_return: float | None
    mean: float
    std: float
    success: float

    @property
    def passed(self) -> bool:
        """Whether the mean return meets the threshold (always, for the clean check)."""
        return self.min_return is None or self.mean >= self.min_return


@dataclass
class FixOutcome:
    """What :func:`fix_agent` did: before/after checks, the defence, where the agent went."""

    agent: str
    env_id: str
    status: str
    """``already robust``, ``fixed`` or ``not fixed``."""
    before: list[Check]
    after: list[Check] = field(default_factory=list)
    defense: str | None = None
    algo: str | None = None
    out: str | None = None
    epochs: int = 0
    selected_epoch: int | None = None
    """Index into ``log`` of the epoch chosen (0: the first fine-tuning epoch)."""
    wall_s: float = 0.0
    clean_floor: float | None = None
    select_seeds: list[int] = field(default_factory=list)
    """Seeds the epoch was chosen on (empty: the requirements' own)."""
    log: list[dict[str, float]] = field(default_factory=list)
    """Per-epoch evaluations of the fine-tuning (``eval_return``, ``req<i>_return``)."""
    why_nothing_written: str | None = None
    """Set when the fix kept no agent: why its best epoch was not better than the input."""

    @property
    def selected_epoch_number(self) -> int | None:
        """The chosen epoch counted from 1, as the progress bar and the plot count them."""
        return None if self.selected_epoch is None else self.selected_epoch + 1

    @property
    def exit_code(self) -> int:
        """The CLI's exit code: 0 fixed or nothing to fix, 1 not fixed."""
        return NOT_FIXED if self.status == "not fixed" else FIXED

    def to_dict(self) -> dict[str, Any]:
        """Everything, as JSON-ready values (what ``--json`` writes)."""
        return {**asdict(self), "exit_code": self.exit_code}


# -- inputs -----------------------------------------------------------------------------------
def check_requirements(
    reqs: Sequence[Requirement], has_critic: bool = True, expand: bool = True
) -> list[Requirement]:
    """Canonical attack specs and valid thresholds, or a :class:`UsageError` naming the
    problem (an unattainable threshold is refused before anything runs). ``worst(...)``
    expands to one requirement per member attack (SA members only with a critic)."""
    from robustcheck.assertions import check_threshold

    if not reqs:
        raise UsageError("nothing to fix against: give at least one --attack")
    out = []
    for r in reqs:
        attack = parse(r.attack)
        if isinstance(attack, NoAttack):
            raise UsageError(
                "--attack none is the clean evaluation: the fixer keeps the clean return "
                "within --clean-tolerance by itself; give the attacks the agent must resist"
            )
        if not r.seeds or r.episodes < 1:
            raise UsageError("each requirement needs at least one seed and one episode")
        members = attack.members(has_critic) if expand and isinstance(attack, WorstOf) else [attack]
        for a in members:
            req = replace(r, attack=str(a), min_return=check_threshold(r.min_return))
            if req not in out:
                out.append(req)
    return out


def training_attacks(failing: Sequence[Attack], cfg: FixConfig) -> list[Attack]:
    """SCAA's augmentation: the SCR-PGD counterpart of each failing attack (its ε, target,
    space and negative tuple; every tuple for a non-SCR attack), unless given."""
    from robustcheck.attacks import SCRPGD
    from robustcheck.attacks.kinds import NEGATIVES

    if cfg.train_attacks:
        return [parse(s) for s in cfg.train_attacks]
    out: list[Attack] = []
    for a in failing:
        negs = [a.neg] if hasattr(a, "neg") else list(NEGATIVES)
        for neg in negs:
            atk = SCRPGD(eps=a.eps, target=a.target, space=a.space, eps_goal=a.eps_goal, neg=neg)
            if atk not in out:
                out.append(atk)
    return out


def _same_file(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and a.samefile(b)
    except OSError:
        return False


def work_dir(out: Path) -> Path:
    """Where an unfinished fix keeps its state (removed when the fix finishes)."""
    return out.with_name(out.name + ".fixing")


def best_attempt_path(out: Path) -> Path:
    """Where a fix that ran out of budget saves its best attempt (never at ``out``)."""
    return out.with_name(out.stem + ".best-attempt" + out.suffix)


def resolve_dataset(meta: dict[str, Any], override: str | None, say: Callable[[str], None]) -> Path:
    """The agent's training data: ``override``, else the path in its metadata, else
    regenerated there from the recorded ``robustcheck collect`` recipe."""
    if override:
        path = Path(override)
        if not path.exists():
            raise UsageError(f"--dataset {override} does not exist")
        return path
    info = meta.get("dataset") or {}
    recipe = info.get("recipe") or {}
    if not info.get("path") and not recipe:
        raise UsageError(
            f"{meta.get('name', 'the agent')} records no dataset: pass --dataset (a Minari "
            "dataset of its env)"
        )
    path = Path(info.get("path") or f".data/{meta['env_id']}-regenerated")
    if path.exists():
        return path
    from robustcheck.zoo import zoo_dir

    beside_zoo = zoo_dir().parent / path  # zoo recipes name paths from the repository root
    if not path.is_absolute() and beside_zoo.exists():
        return beside_zoo
    needed = ("env_id", "episodes", "expert_fraction", "seed")
    if any(k not in recipe for k in needed):
        raise UsageError(
            f"the agent's dataset {path} is missing and its metadata has no complete recipe "
            "to regenerate it: pass --dataset"
        )
    from robustcheck.data.collect import collect
    from robustcheck.data.dataset import save_dataset

    say(f"the agent's dataset {path} is missing: regenerating it ({recipe.get('command')})")
    eps = collect(
        recipe["env_id"],
        int(recipe["episodes"]),
        expert_fraction=float(recipe["expert_fraction"]),
        seed=int(recipe["seed"]),
    )
    save_dataset(path, eps, recipe["env_id"], recipe=recipe)
    return path


# -- the fix ----------------------------------------------------------------------------------
class _Evaluator:
    """Clean + requirement evaluations of an agent, as one log row."""

    def __init__(self, env_id: str, reqs: list[Requirement], workers: int | None, device: str):
        self.env_id, self.reqs, self.workers, self.device = env_id, reqs, workers, device
        self.clean_protocol = max((r.protocol for r in reqs), key=lambda p: len(p[0]) * p[1])

    def _eval(self, agent: Any, attack: str | None, seeds: Sequence[int], episodes: int) -> Any:
        from robustcheck.evaluation import evaluate

        return evaluate(
            agent,
            self.env_id,
            attack,
            episodes=episodes,
            seeds=list(seeds),
            workers=self.workers,
            device=self.device,
        )

    def on_seeds(self, seeds: Sequence[int]) -> _Evaluator:
        """The same evaluations on other seeds (``self`` when ``seeds`` is empty)."""
        if not seeds:
            return self
        reqs = [replace(r, seeds=tuple(int(s) for s in seeds)) for r in self.reqs]
        return _Evaluator(self.env_id, reqs, self.workers, self.device)

    def clean(self, agent: Any) -> Check:
        """The clean evaluation, on the largest protocol among the requirements'."""
        seeds, episodes = self.clean_protocol
        res = self._eval(agent, None, seeds, episodes)
        return Check("none", None, res.mean, res.std, res.success_rate)

    def checks(self, agent: Any) -> list[Check]:
        out = [self.clean(agent)]
        for r in self.reqs:
            res = self._eval(agent, r.attack, r.seeds, r.episodes)
            out.append(Check(r.attack, r.min_return, res.mean, res.std, res.success_rate))
        return out


def _row(checks: list[Check]) -> dict[str, float]:
    row = {"eval_return": checks[0].mean, "eval_success": checks[0].success}
    for i, c in enumerate(checks[1:]):
        row[f"req{i}_return"] = c.mean
    return row


def slack(row: dict[str, float], reqs: list[Requirement], clean_floor: float) -> float:
    """The smallest margin of a log row over the thresholds (clean floor included);
    ``≥ 0`` means fixed. Margins are in return units."""
    margins = [row["eval_return"] - clean_floor]
    margins += [row[f"req{i}_return"] - r.min_return for i, r in enumerate(reqs)]
    return min(margins)


CLEAN_FIRST = -1e6
"""Offset that ranks every epoch below the clean floor under every epoch above it."""


def score(row: dict[str, float], reqs: list[Requirement], clean_floor: float) -> float:
    """How an epoch ranks: epochs that keep the clean return above ``clean_floor`` first,
    by their :func:`slack`; the others after all of them, by how far the clean return
    fell. A hardened agent that gave up its clean return for a better margin under attack
    (a maximin of the two would allow it) is not one to keep."""
    clean_margin = row["eval_return"] - clean_floor
    return slack(row, reqs, clean_floor) if clean_margin >= 0 else CLEAN_FIRST + clean_margin


def improved(
    before: list[Check], after: list[Check], reqs: list[Requirement], clean_floor: float
) -> bool:
    """Whether ``after`` ranks above ``before`` by :func:`score`."""
    return score(_row(after), reqs, clean_floor) > score(_row(before), reqs, clean_floor)


def why_not_improved(
    before: list[Check], after: list[Check], reqs: list[Requirement], clean_floor: float
) -> str:
    """Why ``after`` does not rank above ``before`` (see :func:`improved`), in one clause:
    a table where most attacks rose can still be worse, when the clean return fell.

    Example:
        >>> reqs = [Requirement("scr-pgd(eps=0.1)", 9.9)]
        >>> before = [Check("none", None, 11.65, 0, 1), Check(reqs[0].attack, 9.9, 5.4, 0, 0)]
        >>> after = [Check("none", None, 10.03, 0, 1), Check(reqs[0].attack, 9.9, 6.6, 0, 0)]
        >>> why_not_improved(before, after, reqs, clean_floor=11.07)
        'its clean return 10.03 fell below the floor 11.07'
    """
    clean = after[0].mean
    if clean < clean_floor:
        return f"its clean return {clean:.2f} fell below the floor {clean_floor:.2f}"
    was, now = (slack(_row(c), reqs, clean_floor) for c in (before, after))
    return f"its smallest margin over the thresholds, {now:.2f}, is not above the input's {was:.2f}"


def _check_paths(src: Path, out: Path, dataset: str | None, resume: bool, overwrite: bool) -> Path:
    """Refuse outputs that would overwrite the input or other work; returns the work dir."""
    if _same_file(src, out):
        raise UsageError(
            f"--out {out} is the input agent: the fixer never overwrites its input; "
            "choose another --out"
        )
    if out.suffix != ".safetensors":
        raise UsageError(f"--out {out} must end in .safetensors")
    for path in (out, best_attempt_path(out)):
        if path.exists() and not overwrite:
            raise UsageError(f"{path} already exists: choose another --out or pass --overwrite")
    if dataset and not Path(dataset).exists():
        raise UsageError(f"--dataset {dataset} does not exist")
    work = work_dir(out)
    if resume and not (work / "plan.json").exists():
        raise UsageError(
            f"nothing to resume: {work} holds no unfinished fix (run without --resume)"
        )
    if not resume and work.exists():
        raise UsageError(
            f"{work} holds an unfinished fix of {out}: pass --resume to continue it, or "
            "delete that directory to start over"
        )
    return work


def _load_parent(
    agent_ref: str, env_id: str | None, given: list[Requirement]
) -> tuple[Any, dict[str, Any], str, list[Requirement]]:
    """The agent to fix, its metadata, its env and the expanded requirements (validated)."""
    from robustcheck.envs import check_env_id
    from robustcheck.evaluation import check_compatible
    from robustcheck.zoo import load_agent_with_meta

    agent, meta = load_agent_with_meta(agent_ref)
    reqs = check_requirements(given, has_critic=agent.q is not None)
    env_id = check_env_id(env_id or meta["env_id"])
    if env_id != meta["env_id"]:
        raise UsageError(
            f"{meta['name']} was trained on {meta['env_id']}, not {env_id}: "
            "drop --env or fix an agent of that env"
        )
    check_compatible(agent, env_id)
    for r in reqs:
        if parse(r.attack).needs_critic and agent.q is None:
            raise UsageError(
                f"{r.attack} needs a critic and {meta['name']} has none: fix against scr-* "
                "or uniform attacks"
            )
    return agent, meta, env_id, reqs


def _plan(reqs: list[Requirement], cfg: FixConfig) -> dict[str, Any]:
    """What a resumed fix must match: the requirements and the settings."""
    return {
        "requirements": [asdict(r) | {"seeds": list(r.seeds)} for r in reqs],
        "config": _jsonable(asdict(cfg)),
    }


def _resumed_before(work: Path, meta: dict[str, Any], plan: dict[str, Any]) -> list[Check]:
    """The before-checks of the unfinished fix in ``work``, if it is this same fix."""
    saved = json.loads((work / "plan.json").read_text())
    if saved["parent_sha256"] != meta["sha256"]:
        raise UsageError(
            f"{work} is a fix of another agent (sha256 {saved['parent_sha256'][:12]}): "
            "delete it to start over"
        )
    if any(saved[k] != v for k, v in plan.items()):
        raise UsageError(
            f"{work} was started with other requirements or settings: rerun its command "
            f"({saved.get('command')}) with --resume, or delete it to start over"
        )
    return [Check(**c) for c in saved["before"]]


def fix_agent(
    agent_ref: str,
    reqs: Sequence[Requirement],
    out: str | Path,
    cfg: FixConfig = FixConfig(),
    *,
    env_id: str | None = None,
    dataset: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    workers: int | None = None,
    device: str = "cpu",
    command: str | None = None,
    say: Callable[[str], None] = print,
    on_epoch: Callable[[int, int, dict[str, float]], None] | None = None,
) -> FixOutcome:
    """Harden ``agent_ref`` (zoo name or checkpoint) until every requirement holds.

    Returns a :class:`FixOutcome`; writes the hardened agent to ``out`` when fixed, the
    best attempt to :func:`best_attempt_path` when the budget ran out, nothing when the
    agent already meets every requirement. Raises :class:`UsageError` on bad input, before
    any training.
    """
    import time

    from robustcheck.algos import base_of, defended_algorithm
    from robustcheck.checkpoint import atomic_write_bytes
    from robustcheck.data.dataset import load_dataset
    from robustcheck.zoo import resolve

    t_start = time.perf_counter()
    given = list(reqs)
    check_requirements(given, expand=False)  # thresholds first: before anything runs
    src_path, out = resolve(agent_ref)[0], Path(out)
    work = _check_paths(src_path, out, dataset, resume, overwrite)
    agent, meta, env_id, reqs = _load_parent(agent_ref, env_id, given)
    evaluator = _Evaluator(env_id, reqs, workers, device)
    plan = _plan(reqs, cfg)

    # 1. Evaluate (or take the numbers of the fix being resumed).
    if resume:
        before = _resumed_before(work, meta, plan)
    else:
        say(f"evaluating {meta['name']} on {env_id} (clean + {len(reqs)} requirement(s))")
        before = evaluator.checks(agent)
    outcome = FixOutcome(meta["name"], env_id, "already robust", before)
    if all(c.passed for c in before):
        say(f"{meta['name']} already meets every requirement: nothing to fix, nothing written")
        outcome.wall_s = time.perf_counter() - t_start
        return outcome

    # 2. Choose the defence and its training attacks; find the agent's data.
    _, simsr = base_of(str(meta["algo"]))
    defense = cfg.defense if cfg.defense != "auto" else ("sar" if simsr else "scaa")
    clean_floor = (1.0 - cfg.clean_tolerance) * before[0].mean
    failing = [parse(c.attack) for c in before[1:] if not c.passed]
    train_attacks = training_attacks(failing, cfg) if "scaa" in defense else []
    # a SimSR agent keeps the SimSR settings it was trained with
    parent_extra = (meta.get("train") or {}).get("extra") or {}
    simsr_extra = {k: v for k, v in parent_extra.items() if k.startswith("simsr_")}
    simsr_weight = float(simsr_extra.get("simsr_weight", 1.0))
    factory, algo_name = defended_algorithm(
        str(meta["algo"]),
        defense,
        train_attacks,
        twins=cfg.twins,
        beta=cfg.beta,
        simsr_weight=simsr_weight,
    )
    data_path = resolve_dataset(meta, dataset, say)
    data = load_dataset(data_path, env_id)
    if not resume:
        work.mkdir(parents=True, exist_ok=False)
        saved = {"parent": str(src_path), "parent_sha256": meta["sha256"], **plan,
                 "before": [asdict(c) for c in before], "command": command}  # fmt: skip
        atomic_write_bytes(work / "plan.json", json.dumps(saved, indent=1).encode())
    say(
        f"hardening {meta['name']} with {defense.upper()} ({algo_name}) on {data_path}: "
        f"up to {cfg.budget} epochs × {cfg.cycles * cfg.batches} updates"
        + (f"; augmentation {', '.join(map(str, train_attacks))}" if train_attacks else "")
    )

    # 3. Fine-tune through the shared training loop, evaluating after each epoch.
    provenance: dict[str, Any] = {
        "dataset": {**(meta.get("dataset") or {}), "path": str(data_path)},
        "parent": {k: meta[k] for k in ("name", "sha256", "algo")} | {"path": str(src_path)},
        "fix": {
            "defense": defense,
            "config": plan["config"],
            "train_attacks": [str(a) for a in train_attacks],
            "requirements": plan["requirements"],
        },
        "command": command,
    }
    refresh_q = agent.critic is not None and not getattr(factory, "trains_critic", True)
    selector, select_floor = evaluator, clean_floor
    if cfg.select_seeds:  # choose epochs on held-out seeds, against the input's clean there
        selector = evaluator.on_seeds(cfg.select_seeds)
        select_floor = (1.0 - cfg.clean_tolerance) * selector.clean(agent).mean
        say(f"selecting epochs on seeds {list(cfg.select_seeds)} (clean floor {select_floor:.2f})")
    trained, tcfg = _fine_tune(
        factory, agent, data, env_id, cfg, selector, work, provenance, refresh_q, select_floor,
        resume=resume, on_epoch=on_epoch, extra=simsr_extra,
    )  # fmt: skip

    # 4. Re-verify with the requirements' own evaluations; write the result.
    hardened: Any = trained.agent
    hardened.meta = {"name": f"{meta['name']} (hardened)"}
    say("re-verifying the hardened agent with the requirements' evaluations")
    after = evaluator.checks(hardened)
    fixed = all(c.passed for c in after) and after[0].mean >= clean_floor
    log = trained.log
    selected = max(range(len(log)), key=lambda i: score(log[i], reqs, select_floor))
    outcome.status = "fixed" if fixed else "not fixed"
    outcome.after, outcome.log = after, log
    outcome.defense, outcome.algo = defense, algo_name
    outcome.epochs, outcome.selected_epoch, outcome.clean_floor = len(log), selected, clean_floor
    outcome.select_seeds = list(cfg.select_seeds)
    if not fixed and not improved(before, after, reqs, clean_floor):
        # A "best attempt" worse than the input would only mislead: keep nothing.
        outcome.why_nothing_written = why_not_improved(before, after, reqs, clean_floor)
        say(
            f"no fine-tuning epoch improved on {meta['name']}: "
            f"{outcome.why_nothing_written}; nothing written"
        )
        shutil.rmtree(work, ignore_errors=True)
        outcome.wall_s = time.perf_counter() - t_start
        return outcome
    target = out if fixed else best_attempt_path(out)
    _write_hardened(
        target, hardened, work,
        {
            **provenance,
            "env_id": env_id,
            "algo": algo_name,
            "train": asdict(tcfg),
            "critic": hardened_critic(meta, refresh_q, cfg),
            "epochs_done": len(log),
            "selected_epoch": selected,
            "fix": {
                **provenance["fix"],
                "status": "fixed" if fixed else "not fixed",
                "before": [asdict(c) for c in before],
                "after": [asdict(c) for c in after],
                "epochs": len(log),
                "selected_epoch": selected,
            },
        },
    )  # fmt: skip
    outcome.out = str(target)
    outcome.wall_s = time.perf_counter() - t_start
    return outcome


def _fine_tune(
    factory: Any,
    agent: Any,
    data: Any,
    env_id: str,
    cfg: FixConfig,
    evaluator: _Evaluator,
    work: Path,
    provenance: dict[str, Any],
    refresh_q: bool,
    clean_floor: float,
    *,
    resume: bool,
    on_epoch: Callable[[int, int, dict[str, float]], None] | None,
    extra: dict[str, Any] | None = None,
) -> tuple[Any, Any]:
    """Warm-started training with per-epoch requirement checks; returns (outcome, config).
    ``extra``: the parent's algorithm settings to keep (its SimSR weight and scale)."""
    from robustcheck.algos.common import TrainConfig, train
    from robustcheck.algos.eval_critic import fit_eval_critic
    from robustcheck.checkpoint import load_trainer_tensors

    reqs = evaluator.reqs
    sa_reqs = any(parse(r.attack).needs_critic for r in reqs)
    tcfg = TrainConfig(
        epochs=cfg.budget,
        cycles=cfg.cycles,
        batches=cfg.batches,
        batch_size=cfg.batch_size,
        seed=cfg.seed,
        lr_actor=cfg.lr,
        lr_critic=cfg.lr,
        eval_critic_updates=cfg.critic_updates if refresh_q else 0,
        extra={**(extra or {}), "fix": provenance["fix"]["defense"]},
    )

    def evaluate_fn(a: Any) -> dict[str, float]:
        if refresh_q and sa_reqs:  # SA attacks need Q of the policy being fine-tuned
            fit_eval_critic(a, data, tcfg, cfg.critic_updates, warm=True)
        a.meta = {"name": f"{provenance['parent']['name']} (fixing)"}
        return _row(evaluator.checks(a))

    trained = train(
        factory,
        data,
        env_id,
        tcfg,
        out=work / "agent.safetensors",
        meta=provenance,
        resume=resume,
        progress=on_epoch,
        evaluate_fn=evaluate_fn,
        init_agent=agent,
        init_trainer=load_trainer_tensors(provenance["parent"]["path"]),
        select=lambda row: score(row, reqs, clean_floor),
        done=lambda row: slack(row, reqs, clean_floor) >= 0,
        warmup_updates=cfg.warmup_updates,
    )
    return trained, tcfg


def _write_hardened(target: Path, agent: Any, work: Path, meta: dict[str, Any]) -> None:
    """The result at ``target`` (atomically), its training log beside it; work removed.
    The trainer's own networks travel along, so the result can be fixed again."""
    from robustcheck.checkpoint import load_trainer_tensors, save_agent

    save_agent(target, agent, meta, trainer=load_trainer_tensors(work / "agent.safetensors"))
    for suffix in (".log.csv", ".log.json"):
        log = work / f"agent.safetensors{suffix}"
        if log.exists():
            shutil.copyfile(log, target.with_name(target.name + suffix))
    shutil.rmtree(work, ignore_errors=True)


def hardened_critic(meta: dict[str, Any], refreshed: bool, cfg: FixConfig) -> str | None:
    """What the hardened agent's critic is, for reports naming the critic an SA attack used."""
    if not meta.get("critic"):
        return None
    if refreshed:
        return (
            f"{meta['critic']}; refitted to the hardened policy ({cfg.critic_updates} TD updates)"
        )
    return str(meta["critic"]) + " (fine-tuned with the agent)"


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps(d))
