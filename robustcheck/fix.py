"""``robustcheck fix``: harden an agent that fails robustness requirements.

1. Evaluate the agent clean and under each requirement's attack. All met: nothing to do.
2. Choose the defence (``auto``: SAR for SimSR agents, SCAA otherwise) and fine-tune the
   agent's own weights on its own dataset (regenerated from its recipe when missing),
   through the shared training loop (:func:`robustcheck.algos.common.train`).
3. After each epoch, evaluate clean and under every requirement; keep the epoch with the
   largest worst slack; stop once every threshold holds and the clean return has not
   dropped more than ``clean_tolerance``, or when the budget ends.
4. Re-verify the kept agent with exactly the requirements' evaluations and write it
   atomically with its provenance (parent sha256, defence, settings, before/after).

The input is only ever read. Work in progress lives in ``<out>.fixing/`` (checkpoint,
resume state, log); ``--out`` appears only when the fix has finished, so a kill leaves no
partial file there and ``--resume`` continues.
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
    warmup_updates: int = 2000
    """Updates fitting the trainer-only networks (GoFAR's discriminator and value) with
    the policy frozen, before fine-tuning; unused by DDPG and GCSL."""
    critic_updates: int = 1000
    """Agents whose algorithm has no Q critic (GCSL, GoFAR): TD updates refitting their
    evaluation critic to the fine-tuned policy (before each SA evaluation and at the end)."""
    seed: int = 0
    """Seed of minibatch sampling and the attacks' randomness."""

    def __post_init__(self) -> None:
        from robustcheck.algos import DEFENSES

        if self.defense not in ("auto", *DEFENSES):
            raise UsageError(
                f"unknown --defense {self.defense!r}: choose auto, {', '.join(DEFENSES)}"
            )
        if int(self.budget) < 1:
            raise UsageError(f"--budget must be at least 1 epoch, got {self.budget}")
        if not 0.0 <= self.clean_tolerance < 1.0:
            raise UsageError(f"--clean-tolerance must be in [0, 1), got {self.clean_tolerance}")
        for spec in self.train_attacks:
            parse(spec)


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
    wall_s: float = 0.0
    clean_floor: float | None = None
    log: list[dict[str, float]] = field(default_factory=list)
    """Per-epoch evaluations of the fine-tuning (``eval_return``, ``req<i>_return``)."""

    @property
    def exit_code(self) -> int:
        return NOT_FIXED if self.status == "not fixed" else FIXED

    def to_dict(self) -> dict[str, Any]:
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

    def checks(self, agent: Any) -> list[Check]:
        seeds, episodes = self.clean_protocol
        clean = self._eval(agent, None, seeds, episodes)
        out = [Check("none", None, clean.mean, clean.std, clean.success_rate)]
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
    from robustcheck.algos.common import TrainConfig, train
    from robustcheck.checkpoint import save_agent
    from robustcheck.data.dataset import load_dataset
    from robustcheck.envs import check_env_id
    from robustcheck.evaluation import check_compatible
    from robustcheck.zoo import load_agent_with_meta, resolve

    t_start = time.perf_counter()
    given = list(reqs)
    check_requirements(given, expand=False)  # thresholds first: before anything runs
    src_path, _ = resolve(agent_ref)
    out = Path(out)
    if _same_file(src_path, out):
        raise UsageError(
            f"--out {out} is the input agent: the fixer never overwrites its input; "
            "choose another --out"
        )
    if out.suffix != ".safetensors":
        raise UsageError(f"--out {out} must end in .safetensors")
    if out.exists() and not overwrite:
        raise UsageError(f"{out} already exists: choose another --out or pass --overwrite")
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
    agent, meta = load_agent_with_meta(agent_ref)
    reqs = check_requirements(given, has_critic=agent.q is not None)
    env_id = env_id or meta["env_id"]
    check_env_id(env_id)
    if env_id != meta["env_id"]:
        raise UsageError(
            f"{meta['name']} was trained on {meta['env_id']}, not {env_id}: "
            "drop --env or fix an agent of that env"
        )
    check_compatible(agent, env_id)
    _, simsr = base_of(str(meta["algo"]))
    defense = cfg.defense if cfg.defense != "auto" else ("sar" if simsr else "scaa")
    for r in reqs:
        if parse(r.attack).needs_critic and agent.q is None:
            raise UsageError(
                f"{r.attack} needs a critic and {meta['name']} has none: fix against scr-* "
                "or uniform attacks"
            )
    evaluator = _Evaluator(env_id, reqs, workers, device)

    plan_path = work / "plan.json"
    if resume:
        plan = json.loads(plan_path.read_text())
        if plan["parent_sha256"] != meta["sha256"]:
            raise UsageError(
                f"{work} is a fix of another agent (sha256 {plan['parent_sha256'][:12]}): "
                "delete it to start over"
            )
        if plan["requirements"] != [asdict(r) | {"seeds": list(r.seeds)} for r in reqs] or (
            plan["config"] != _jsonable(asdict(cfg))
        ):
            raise UsageError(
                f"{work} was started with other requirements or settings: rerun its command "
                f"({plan.get('command')}) with --resume, or delete it to start over"
            )
        before = [Check(**c) for c in plan["before"]]
    else:
        say(f"evaluating {meta['name']} on {env_id} (clean + {len(reqs)} requirement(s))")
        before = evaluator.checks(agent)
    outcome = FixOutcome(meta["name"], env_id, "already robust", before)
    if all(c.passed for c in before):
        say(f"{meta['name']} already meets every requirement: nothing to fix, nothing written")
        outcome.wall_s = time.perf_counter() - t_start
        return outcome

    clean_before = before[0].mean
    clean_floor = (1.0 - cfg.clean_tolerance) * clean_before
    failing = [parse(c.attack) for c in before[1:] if not c.passed]
    train_attacks = training_attacks(failing, cfg) if "scaa" in defense else []
    factory, algo_name = defended_algorithm(
        str(meta["algo"]), defense, train_attacks, twins=cfg.twins, beta=cfg.beta
    )
    data_path = resolve_dataset(meta, dataset, say)
    data = load_dataset(data_path, env_id)
    if not resume:
        work.mkdir(parents=True, exist_ok=False)
        plan = {
            "parent": str(src_path),
            "parent_sha256": meta["sha256"],
            "requirements": [asdict(r) | {"seeds": list(r.seeds)} for r in reqs],
            "config": _jsonable(asdict(cfg)),
            "before": [asdict(c) for c in before],
            "command": command,
        }
        from robustcheck.checkpoint import atomic_write_bytes

        atomic_write_bytes(plan_path, json.dumps(plan, indent=1).encode())
    say(
        f"hardening {meta['name']} with {defense.upper()} ({algo_name}) on {data_path}: "
        f"up to {cfg.budget} epochs × {cfg.cycles * cfg.batches} updates"
        + (f"; augmentation {', '.join(map(str, train_attacks))}" if train_attacks else "")
    )

    needs_q_refresh = agent.critic is not None and not getattr(factory, "trains_critic", True)
    sa_reqs = any(parse(r.attack).needs_critic for r in reqs)
    tcfg = TrainConfig(
        epochs=cfg.budget,
        cycles=cfg.cycles,
        batches=cfg.batches,
        batch_size=cfg.batch_size,
        seed=cfg.seed,
        eval_critic_updates=cfg.critic_updates if needs_q_refresh else 0,
        extra={"fix": defense},
    )

    def evaluate_fn(a: Any) -> dict[str, float]:
        if needs_q_refresh and sa_reqs:
            from robustcheck.algos.eval_critic import fit_eval_critic

            fit_eval_critic(a, data, tcfg, cfg.critic_updates, warm=True)
        a.meta = {"name": f"{meta['name']} (fixing)"}
        return _row(evaluator.checks(a))

    train_meta = {
        **{k: v for k, v in meta.items() if k in ("dataset",)},
        "dataset": {**(meta.get("dataset") or {}), "path": str(data_path)},
        "parent": {
            "name": meta["name"],
            "path": str(src_path),
            "sha256": meta["sha256"],
            "algo": meta["algo"],
        },
        "fix": {
            "defense": defense,
            "config": _jsonable(asdict(cfg)),
            "train_attacks": [str(a) for a in train_attacks],
            "requirements": [asdict(r) | {"seeds": list(r.seeds)} for r in reqs],
            "clean_tolerance": cfg.clean_tolerance,
        },
        "command": command,
    }
    trained = train(
        factory,
        data,
        env_id,
        tcfg,
        out=work / "agent.safetensors",
        meta=train_meta,
        resume=resume,
        progress=on_epoch,
        evaluate_fn=evaluate_fn,
        init_agent=agent,
        select=lambda row: slack(row, reqs, clean_floor),
        done=lambda row: slack(row, reqs, clean_floor) >= 0,
        warmup_updates=cfg.warmup_updates,
    )
    hardened: Any = trained.agent
    hardened.meta = {"name": f"{meta['name']} (hardened)"}
    say("re-verifying the hardened agent with the requirements' evaluations")
    after = evaluator.checks(hardened)
    fixed = all(c.passed for c in after) and after[0].mean >= clean_floor
    selected = max(range(len(trained.log)), key=lambda i: slack(trained.log[i], reqs, clean_floor))
    target = out if fixed else best_attempt_path(out)
    final_meta = {
        **train_meta,
        "env_id": env_id,
        "algo": algo_name,
        "train": asdict(tcfg),
        "critic": hardened_critic(meta, needs_q_refresh, cfg),
        "epochs_done": len(trained.log),
        "selected_epoch": selected,
        "fix": {
            **train_meta["fix"],
            "status": "fixed" if fixed else "not fixed",
            "before": [asdict(c) for c in before],
            "after": [asdict(c) for c in after],
            "epochs": len(trained.log),
            "selected_epoch": selected,
        },
    }
    save_agent(target, hardened, final_meta)
    for suffix in (".log.csv", ".log.json"):
        log = work / f"agent.safetensors{suffix}"
        if log.exists():
            shutil.copyfile(log, target.with_name(target.name + suffix))
    shutil.rmtree(work, ignore_errors=True)
    outcome.status = "fixed" if fixed else "not fixed"
    outcome.after = after
    outcome.defense, outcome.algo, outcome.out = defense, algo_name, str(target)
    outcome.epochs, outcome.selected_epoch = len(trained.log), selected
    outcome.clean_floor = clean_floor
    outcome.log = trained.log
    outcome.wall_s = time.perf_counter() - t_start
    return outcome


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


def plot_fix(path: str | Path, o: FixOutcome) -> None:
    """PNG: clean and attacked returns per epoch (epoch 0: before), thresholds dashed, the
    kept epoch marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robustcheck.scan import _save_png

    fig, ax = plt.subplots(figsize=(8, 5))
    x = list(range(len(o.log) + 1))
    series = [("clean", o.before[0].mean, "eval_return", o.clean_floor)]
    series += [
        (c.attack, c.mean, f"req{i}_return", c.min_return) for i, c in enumerate(o.before[1:])
    ]
    for label, start, key, thr in series:
        (line,) = ax.plot(x, [start, *(row[key] for row in o.log)], marker="o", label=label)
        if thr is not None:
            ax.axhline(thr, ls="--", lw=0.8, color=line.get_color())
    if o.selected_epoch is not None:
        ax.axvline(o.selected_epoch + 1, color="0.5", lw=0.8, ls=":", label="kept epoch")
    ax.set_xlabel("fine-tuning epoch (0: the input agent)")
    ax.set_ylabel("discounted return (max 31.8)")
    ax.set_ylim(0, 33)
    ax.set_title(f"robustcheck fix {o.agent}: {o.status} ({o.defense})", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    _save_png(fig, str(path))


# -- reports ----------------------------------------------------------------------------------
def read_report(path: str | Path) -> list[dict[str, Any]]:
    """The failing evaluations of a ``--robustcheck-report`` JSON file (plain JSON; never
    unpickled), validated."""
    p = Path(path)
    if not p.exists():
        raise UsageError(f"--from-report {p} does not exist: run pytest --robustcheck-report {p}")
    try:
        doc = json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UsageError(f"{p} is not a robustcheck report (invalid JSON: {e})") from None
    if (
        not isinstance(doc, dict)
        or doc.get("version") != 1
        or not isinstance(doc.get("evaluations"), list)
    ):
        raise UsageError(
            f"{p} is not a robustcheck report (expected {{'version': 1, 'evaluations': [...]}}"
            ", written by pytest --robustcheck-report)"
        )
    need = ("agent", "env_id", "attack", "seeds", "episodes", "min_return", "passed")
    failing = []
    for i, rec in enumerate(doc["evaluations"]):
        if not isinstance(rec, dict) or any(k not in rec for k in need):
            raise UsageError(f"{p}: evaluation #{i} lacks one of {', '.join(need)}")
        if rec["passed"] is False:
            failing.append(rec)
    return failing


def group_failures(records: list[dict[str, Any]]) -> dict[tuple[str, str], list[Requirement]]:
    """Failing records → ``{(agent ref, env id): requirements}`` (duplicates merged)."""
    from robustcheck.checkpoint import file_sha256

    groups: dict[tuple[str, str], list[Requirement]] = {}
    for rec in records:
        ref = rec["agent"]
        path = rec.get("agent_path")
        if path and Path(path).exists():
            ref = path
            sha = rec.get("agent_sha256")
            if sha and file_sha256(path) != sha:
                raise UsageError(
                    f"{path} has changed since the report was written (sha256 differs): "
                    "re-run the tests to get a fresh report"
                )
        req = Requirement(
            rec["attack"], float(rec["min_return"]), tuple(rec["seeds"]), int(rec["episodes"])
        )
        reqs = groups.setdefault((ref, rec["env_id"]), [])
        if req not in reqs:
            reqs.append(req)
    return groups


def fixed_name(agent_ref: str) -> str:
    """File name of a hardened agent: ``FetchReach-v4/ddpg`` →
    ``FetchReach-v4__ddpg.hardened.safetensors``."""
    stem = Path(agent_ref).stem if agent_ref.endswith(".safetensors") else agent_ref
    return stem.replace("/", "__").replace("\\", "__") + ".hardened.safetensors"
