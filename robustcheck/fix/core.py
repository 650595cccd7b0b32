"""``fix_agent``: evaluate, choose the defence, fine-tune (or train from scratch) through
the shared training loop with the fix's callbacks, re-verify and write the result (see
:mod:`robustcheck.fix`)."""

from __future__ import annotations

import copy
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any, cast

from robustcheck.agent import Agent, GCAgent, InputStats, LoadedAgent
from robustcheck.agents import export_sb3, to_mlp
from robustcheck.agents import load as agents_load
from robustcheck.agents.export import describe_export
from robustcheck.algos.callbacks import EpochHook
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.names import AlgoName
from robustcheck.algos.registry import BASE_SPECS
from robustcheck.algos.training import WarmStart
from robustcheck.api import AgentRef, resolve_agent
from robustcheck.checkpoint import load_trainer_tensors
from robustcheck.data.dataset import load_dataset
from robustcheck.defenses.registry import fine_tunable
from robustcheck.defenses.sareg import TRAIN_RAMP, SAReg
from robustcheck.envs import EnvLike, bare_id, check_env_id, goal_task
from robustcheck.errors import CheckpointError, UsageError
from robustcheck.evaluation import check_compatible, check_device, rollout_stats
from robustcheck.fix.callbacks import fix_callbacks
from robustcheck.fix.config import FixConfig
from robustcheck.fix.data import (
    ROLLOUT_NOISE,
    FixData,
    check_recorded,
    check_rollout_settings,
    check_source,
    find_recorded,
    fine_tuning_data,
)
from robustcheck.fix.defense import (
    Defense,
    attack_label,
    auto_defense,
    choose_defense,
    defense_name,
    sareg_balls,
)
from robustcheck.fix.evaluator import Evaluator, selection_thresholds
from robustcheck.fix.outcome import (
    CANNOT_FIX,
    FINE_TUNING,
    FROM_SCRATCH,
    Check,
    FixOutcome,
)
from robustcheck.fix.requirements import Requirement, check_requirements, with_transfer
from robustcheck.fix.scratch import from_scratch_command, scratch_recipe
from robustcheck.fix.selection import improved, row_of, score, why_not_improved
from robustcheck.fix.stage import (
    Stage,
    fine_tuning_config,
    hardened_critic,
    hardened_meta,
    train_stage,
)
from robustcheck.fix.workdir import (
    SCRATCH_CHECKPOINT,
    WORK_CHECKPOINT,
    best_attempt_path,
    check_paths,
    finish_work,
    finished_fix,
    fix_plan,
    resumed_before,
    write_hardened,
    write_plan,
)
from robustcheck.mlp import MLPAgent
from robustcheck.options import seeds_text
from robustcheck.zoo import Zoo

__all__ = [  # the defence's names, long importable from here
    "Defense",
    "attack_label",
    "auto_defense",
    "choose_defense",
    "defense_name",
    "fix_agent",
    "fix_callbacks",
    "fix_task",
    "sareg_balls",
]


def fix_agent(
    agent: AgentRef,
    reqs: Sequence[Requirement],
    out: str | Path,
    cfg: FixConfig | None = None,
    *,
    zoo: Zoo | None = None,
    env_id: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    dataset: str | None = None,
    rollouts: int | None = None,
    rollout_noise: float = ROLLOUT_NOISE,
    export: str | None = None,
    vecnormalize: str | Path | None = None,
    resume: bool = False,
    overwrite: bool = False,
    workers: int | None = None,
    device: str = "cpu",
    command: str | None = None,
    say: Callable[[str], None] = print,
    on_epoch: EpochHook | None = None,
    on_collect: Callable[[int, int], None] | None = None,
) -> FixOutcome:
    """Harden ``agent`` until every requirement holds: a zoo name or checkpoint path
    (found through ``zoo``, default :meth:`Zoo.discover`), a stable-baselines3 zip
    (converted for ``env_id``, with its ``vecnormalize`` file), or an agent object.

    The fine-tuning data (:func:`robustcheck.fix.data.fine_tuning_data`): ``dataset`` (a
    directory or a Minari id), else ``rollouts`` episodes of the agent's own rollouts with
    ``N(0, rollout_noise²)`` action noise, else the data its checkpoint records, else its
    own rollouts. An agent robustcheck did not train is fine-tuned with GCSL on its
    relabelled data, its critics (an SB3 TD3/SAC/TQC's) refitted to the hardened policy for
    the SA evaluations (:func:`fine_tuning_algorithm`; ``cfg.algo`` chooses another).
    Its ``norm``-space ε is measured throughout in one set of statistics, recorded in the
    hardened checkpoint.

    Returns a :class:`FixOutcome`; writes the hardened agent to ``out`` when fixed, the
    best attempt to :func:`best_attempt_path` when the budget ran out, nothing when the
    agent already meets every requirement. ``export="sb3"`` (an SB3 zip input) also
    writes the result as an SB3 zip beside it (``<out stem>.zip``,
    :func:`robustcheck.agents.export_sb3`). Raises :class:`UsageError` on bad input,
    before any evaluation. ``on_epoch(done, total, row)`` reports each training epoch,
    ``on_collect(done, total)`` a data collection. ``device`` runs the evaluations and the
    training (:func:`~robustcheck.algos.training.train`). With ``cfg.from_scratch``, a fix
    that fine-tuning does not make (or, ``only``, every fix) trains the defence from
    scratch with the agent's recorded recipe, judged the same way; ``on_epoch`` reports
    its epochs too, with their own total, and :attr:`FixOutcome.stages` reports each
    stage.
    """
    t_start = time.perf_counter()
    cfg = cfg or FixConfig()
    zoo = zoo or Zoo.discover()
    given = list(reqs)
    # thresholds first, before anything runs (against the env's maximum once it is known)
    check_requirements(given, expand=False, max_return=float("inf"))
    if shared := sorted(set(cfg.select_seeds) & {s for r in given for s in r.seeds}):
        raise UsageError(  # (epochs chosen on the verdict's own episodes: no held-out check)
            f"--select-seeds {seeds_text(shared)} are also verdict seeds (--seeds): give "
            "held-out seeds (e.g. --select-seeds 100-104), or drop --select-seeds"
        )
    check_rollout_settings(rollouts, rollout_noise)
    check_device(device)
    check_source(dataset, rollouts)  # a missing directory or Minari id: before any work
    if export not in (None, "sb3"):
        raise UsageError(f"--export {export!r}: the one export format is sb3")
    out = Path(out)
    parent = resolve_agent(agent, zoo, env_id, vecnormalize=vecnormalize)
    if not parent.env_id and env_id:  # an agent object: the env is the caller's
        parent = LoadedAgent(parent.agent, {**parent.meta, "env_id": env_id})
    work = check_paths(_path_of(parent), out, resume, overwrite)
    env_id = _check_env(parent, env_id)
    # the make kwargs: the caller's, else (on its own env) those the agent was trained with
    kwargs = dict(parent.env_kwargs_on(env_id, env_kwargs) or {})
    # where the fix measures and what it trains on: a resume must name the same
    where: dict[str, dict[str, Any]] = {
        "env": {"id": env_id, "kwargs": kwargs},
        "data": {
            "dataset": dataset and str(dataset),
            "rollouts": rollouts,
            "rollout_noise": rollout_noise,
        },
    }
    if resume and (finished := _finish_stopped(parent, out, work, where, export, say)):
        return FixOutcome.from_checkpoint(finished, time.perf_counter() - t_start)
    env = goal_task(env_id, kwargs) if kwargs else env_id
    task = check_compatible(parent.agent, env)
    reqs = _check_requirements(parent, given, task.max_return, task.horizon)
    input_critic = None
    if cfg.transfer_check and any(r.attack.needs_critic for r in reqs):
        reqs, input_critic = with_transfer(reqs), _frozen_input(parent)
    trainable = _trainable(parent)
    algo, algo_reason = fine_tuning_algorithm(parent, trainable, cfg)
    recipe = _scratch_recipe(parent, trainable, algo, reqs, cfg, rollouts)
    zip_path = _export_source(parent, out, export, overwrite)
    if dataset is None and rollouts is None:  # the recorded data: there, or regenerable
        check_recorded(parent, zoo)
    meta = parent.meta
    stats = _pinned_stats(parent, trainable, env)
    evaluator = Evaluator(env, reqs, workers, device, stats, input_critic)
    plan = fix_plan(reqs, cfg, **where)

    # 1. Evaluate (or take the numbers of the fix being resumed).
    if resume:
        before = resumed_before(work, parent.sha256, plan)
    else:
        say(f"evaluating {parent.name} on {task.label} (clean + {len(reqs)} requirement(s))")
        if stats is not None:
            say(f"ε in norm space: statistics of {stats.source}, kept for every evaluation")
        before = evaluator.checks(parent)
    outcome = FixOutcome(parent.name, env_id, "already robust", before, agent_sha256=parent.sha256)
    outcome.max_return = task.max_return
    if all(c.passed for c in before):
        say(f"{parent.name} already meets every requirement: nothing to fix, nothing written")
        outcome.wall_s = time.perf_counter() - t_start
        return outcome

    if before[0].success == 0:  # (as scan says: an agent that never succeeds has nothing
        # for an attack to take away, and a hardened copy of it is no more use)
        from robustcheck.agents.sb3 import vecnormalize_hint

        hint = vecnormalize_hint(parent.meta)
        say(
            f"no clean episode succeeded: {parent.name} does not solve {task.label}: hardening "
            "it as asked, but train it further first for a hardened agent worth keeping"
            + (f" ({hint})" if hint else "")
        )
    # 2. Choose the defence and its training attacks; find the agent's data.
    clean_floor = (1.0 - cfg.clean_tolerance) * before[0].mean
    failing = [r.attack for r, c in zip(reqs, before[1:]) if not c.passed]
    if algo_reason:
        say(algo_reason)
    defense = choose_defense(meta, failing, cfg, algo=algo)
    if cfg.defense == "auto":
        say(f"defence auto → {defense.name}: {defense.reason}")
    if "sar" in defense.name.split("+") and not algo.simsr:  # (said, not silently done)
        say(
            f"SAR regularises SimSR's representation loss, which {parent.name} was not "
            f"trained with: the fix adds it ({defense.spec.name})"
        )
    fdata = fine_tuning_data(
        parent, env_id, env_kwargs=kwargs, dataset=dataset, rollouts=rollouts, noise=rollout_noise,
        seed=cfg.seed, zoo=zoo, say=say, progress=on_collect, workers=workers,
    )  # fmt: skip
    data_path = fdata.path
    data = load_dataset(data_path, env_id, kwargs or None)
    if not resume:
        write_plan(work, _path_of(parent), parent.sha256, plan, before, command)
    if cfg.from_scratch != "only":
        say(_hardening_line(parent.name, defense, fdata.note, cfg))

    # 3. Harden: fine-tune through the shared training loop, evaluating after each epoch,
    # and (cfg.from_scratch) train the defence from scratch with the recorded recipe.
    refresh_q = trainable.q is not None and not defense.spec.trains_critic
    selector, select_floor, outcome.select_thresholds = _selection(
        evaluator, parent, cfg, clean_floor, before, say
    )
    sa_reqs = any(r.attack.needs_critic for r in reqs)
    stage = partial(
        train_stage, name=parent.name, data=data, env=env, evaluator=evaluator, selector=selector,
        select_floor=select_floor, clean_floor=clean_floor, stop_margin=cfg.stop_margin,
        work=work, resume=resume, device=device, on_epoch=on_epoch, say=say,
        provenance=lambda d: _provenance(parent, fdata, d, plan, command),
    )  # fmt: skip
    stages: list[Stage] = []
    if cfg.from_scratch != "only":
        tcfg = fine_tuning_config(cfg, defense, refresh_q)
        stages.append(
            stage(
                FINE_TUNING,
                defense,
                tcfg,
                WORK_CHECKPOINT,
                refit=cfg.critic_updates if refresh_q and sa_reqs else 0,
                warm_start=WarmStart(trainable, _trainer_of(parent), cfg.warmup_updates, stats),
                critic_note=hardened_critic(meta, refresh_q, cfg),
            )
        )
    if recipe is not None and not (stages and stages[0].fixed):
        # SA-DDPG's from-scratch schedule in the failing attacks' balls; the same
        # selection; the agent's own input statistics, so ε means what it meant before
        scratch = choose_defense(meta, failing, cfg, algo=algo, ramp=TRAIN_RAMP)
        tcfg = replace(recipe, extra={**recipe.extra, "fix": scratch.name})
        first = scratch.spec.settled_epoch(tcfg)
        say(
            f"training {scratch.spec.name} from scratch with {parent.name}'s recorded recipe "
            f"on {fdata.note}: up to {tcfg.epochs} epoch{'s' * (tcfg.epochs != 1)} (its own run's "
            "length) × "
            f"{tcfg.cycles * tcfg.batches} "
            f"updates{f', patience {tcfg.patience}' if tcfg.patience else ''}, in its input "
            "statistics; epochs chosen and stopped as the fine-tuning's"
            + (f", from epoch {first + 1} (SAReg's ε ramp ends there)" if first else "")
        )
        stages.append(
            stage(
                FROM_SCRATCH,
                scratch,
                tcfg,
                SCRATCH_CHECKPOINT,
                refit=cfg.critic_updates if sa_reqs and not scratch.spec.trains_critic else 0,
                normalizer=cast(GCAgent, trainable),
            )
        )

    # 4. Keep the first stage that fixed the agent, else the better attempt; write it.
    kept = next((s for s in stages if s.fixed), None) or max(
        stages, key=lambda s: score(row_of(s.after), reqs, clean_floor)
    )
    after, log, fixed = kept.after, kept.log, kept.fixed
    outcome.status = "fixed" if fixed else "not fixed"
    outcome.after, outcome.log = after, log
    outcome.defense, outcome.algo = defense.name, kept.defense.spec.name
    outcome.fine_tuning_data = fdata.note
    outcome.defense_reason = defense.reason or None
    outcome.epochs, outcome.selected_epoch = len(log), kept.selected
    outcome.clean_floor, outcome.stage = clean_floor, kept.name
    outcome.stages = [s.summary() for s in stages]
    outcome.select_seeds = list(cfg.select_seeds)
    if not fixed and recipe is None:  # the next step: the defence trained from scratch
        outcome.from_scratch = _next_step(parent, zoo, fdata, defense, out)
    if not fixed and not improved(before, after, reqs, clean_floor):
        # A "best attempt" worse than the input would only mislead: keep nothing.
        outcome.why_nothing_written = why_not_improved(before, after, reqs, clean_floor)
        say(
            f"no {' or '.join(s.name for s in stages)} epoch improved on {parent.name}: "
            f"{outcome.why_nothing_written}; no agent written"
        )
        shutil.rmtree(work, ignore_errors=True)
        outcome.wall_s = time.perf_counter() - t_start
        return outcome
    target = out if fixed else best_attempt_path(out)
    provenance = _provenance(parent, fdata, kept.defense, plan, command)
    meta_out = hardened_meta(provenance, outcome, kept, env_id, kwargs)
    write_hardened(target, kept.agent, work, meta_out, checkpoint=kept.checkpoint)
    outcome.out = str(target)
    if zip_path is not None:  # before the work is removed: a kill here still resumes
        hardened_mlp = cast(MLPAgent, kept.agent)  # an SB3 input trains as its MLP form
        exported = export_sb3(zip_path, hardened_mlp, target.with_suffix(".zip"), overwrite=True)
        outcome.exported = exported["out"]
        say(
            f"exported {exported['out']}: a copy of {zip_path.name} with the hardened weights "
            f"({describe_export(exported)})"
        )
    finish_work(target, work, checkpoint=kept.checkpoint)
    outcome.wall_s = time.perf_counter() - t_start
    return outcome


def fix_task(
    agent: AgentRef,
    reqs: Sequence[Requirement],
    out: str,
    cfg: FixConfig,
    options: Mapping[str, Any],
    threads: int | None = None,
) -> FixOutcome:
    """:func:`fix_agent` as one task of a fan-out (``fix --from-report --ray``): its
    messages are dropped, and an agent it cannot fix comes back as a ``cannot fix``
    outcome with the reason instead of an exception, as in a serial run. ``threads``:
    torch's intra-op threads, the caller's (a Ray worker starts with one; the training's
    sums in another thread count differ in the last bits, and so would its weights)."""
    if threads:
        import torch

        torch.set_num_threads(threads)
    try:
        return fix_agent(agent, reqs, out, cfg, say=lambda _: None, **options)
    except (UsageError, CheckpointError) as e:
        name = str(agent) if isinstance(agent, (str, Path)) else LoadedAgent.of(agent).name
        return FixOutcome(name, str(options.get("env_id")), CANNOT_FIX, [], error=str(e))


def _scratch_recipe(
    parent: LoadedAgent,
    trainable: GCAgent | MLPAgent,
    algo: AlgoName,
    reqs: Sequence[Requirement],
    cfg: FixConfig,
    rollouts: int | None,
) -> TrainConfig | None:
    """The recipe ``cfg.from_scratch`` trains with (``None``: never), refused before any
    work where a training from scratch could not run to its verdict."""
    if cfg.from_scratch == "never":
        return None
    recipe = scratch_recipe(parent.meta, parent.name)
    if not isinstance(trainable, GCAgent):
        raise UsageError(f"{parent.name} is no robustcheck agent: --from-scratch cannot train it")
    if rollouts is not None:
        raise UsageError(
            "--from-scratch trains on the recipe's data, not on rollouts: drop --rollouts "
            "(or --from-scratch)"
        )
    # a fresh GCSL/GoFAR agent has no critic until the recipe's evaluation critic is fitted
    if not BASE_SPECS[algo.base].trains_critic:
        needs = [str(a) for a in cfg.train_attacks if a.needs_critic]
        if needs:
            raise UsageError(
                f"--train-attack {needs[0]} needs a critic, which {algo.base} trained from "
                "scratch does not have while it trains: train against scr-* attacks"
            )
        if recipe.eval_critic_updates <= 0 and any(r.attack.needs_critic for r in reqs):
            raise UsageError(
                f"{parent.name}'s recipe fits no evaluation critic (eval_critic_updates 0), "
                "which the SA requirements need: drop --from-scratch or the SA attacks"
            )
    return recipe


def _provenance(
    parent: LoadedAgent,
    data: FixData,
    defense: Defense,
    plan: dict[str, Any],
    command: str | None,
) -> dict[str, Any]:
    """What the hardened agent records of how it was made (beside its training config)."""
    meta = parent.meta
    # the parent's dataset record (its recipe, collect command) only where the fix
    # fine-tuned on that data; other data records its own recipe, or none
    same = data.origin in ("recorded", "regenerated")
    parents = (meta.get("dataset") or {}) if same else {}
    return {
        "dataset": {**parents, **data.provenance()},
        "parent": {k: meta.get(k) for k in ("name", "sha256", "algo")} | {"path": parent.path},
        "fix": {
            "defense": defense.name,
            **({"defense_reason": defense.reason} if defense.reason else {}),
            **({"sareg": _sareg_record(defense.sareg)} if defense.sareg else {}),
            "config": plan["config"],
            "train_attacks": [str(a) for a in defense.train_attacks],
            "requirements": plan["requirements"],
        },
        "command": command,
    }


def _sareg_record(st: SAReg) -> dict[str, Any]:
    """The regulariser's settings as the hardened agent's provenance records them."""
    return {
        "balls": [str(b) for b in st.threats],
        "kappa": st.kappa,
        "ramp": list(st.ramp),
        "rows": st.rows,
    }


def _selection(
    evaluator: Evaluator,
    parent: LoadedAgent,
    cfg: FixConfig,
    clean_floor: float,
    before: list[Check],
    say: Callable[[str], None],
) -> tuple[Evaluator, float, list[float]]:
    """The evaluations epochs are chosen by, their clean floor and their thresholds (said):
    on ``cfg.select_seeds`` (held out, against the input's clean return there) when given,
    each threshold moved by the input's own difference between those seeds and the
    requirements' (``before``) under its attack when ``cfg.calibrate``
    (:func:`~robustcheck.fix.evaluator.selection_thresholds`)."""
    thresholds = [r.min_return for r in evaluator.reqs]
    if not cfg.select_seeds:
        return evaluator, clean_floor, thresholds
    selector = evaluator.on_seeds(cfg.select_seeds)
    if cfg.calibrate:
        held = selector.checks(parent)  # the input there: clean and under every attack
        thresholds = selection_thresholds(evaluator.reqs, before, held)
        selector = selector.on_seeds((), thresholds)
        moved = ", ".join(f"{attack_label(r.attack)} {r.min_return:.2f} → {t:.2f}"
                          for r, t in zip(evaluator.reqs, thresholds))  # fmt: skip
        note = f"; the thresholds there, moved by the input's own returns on both: {moved}"
    else:
        held = [selector.clean(parent)]
        note = "; the thresholds as given (--no-calibrate)"
    floor = (1.0 - cfg.clean_tolerance) * held[0].mean
    say(f"selecting epochs on seeds {list(cfg.select_seeds)} (clean floor {floor:.2f}{note})")
    return selector, floor, thresholds


def _check_env(parent: LoadedAgent, env_id: str | None) -> str:
    """The env id to fix on: the caller's, which must be the agent's own, else the agent's."""
    meta = parent.meta
    if not (env_id or meta.get("env_id")):
        raise UsageError(f"{parent.name} records no env: give the env it acts in (--env ENV_ID)")
    own = meta.get("env_id")
    env_id = check_env_id(str(env_id or own))
    if own and bare_id(env_id) != bare_id(own):  # ("my_envs:MyGoal-v0" is MyGoal-v0)
        raise UsageError(
            f"{parent.name} was trained on {own}, not {env_id}: "
            "drop --env or fix an agent of that env"
        )
    return env_id if ":" in env_id or not own else own  # (the form that imports its module)


def _check_requirements(
    parent: LoadedAgent, given: list[Requirement], max_return: float, horizon: int
) -> list[Requirement]:
    """The expanded requirements, validated against the agent and its env's maximum."""
    has_critic = parent.agent.q is not None
    reqs = check_requirements(given, has_critic, max_return=max_return, horizon=horizon)
    for r in reqs:
        if r.attack.needs_critic and not has_critic:
            raise UsageError(
                f"{r.attack} needs a critic and {parent.name} has none: fix against scr-* "
                "or uniform attacks"
            )
    return reqs


def fine_tuning_algorithm(
    parent: LoadedAgent, trainable: GCAgent | MLPAgent, cfg: FixConfig
) -> tuple[AlgoName, str]:
    """The algorithm a fix fine-tunes with, and why (``""`` for a robustcheck agent's
    own): ``cfg.algo`` when set; else the algorithm robustcheck trained the agent with;
    else, for an agent another tool made, GCSL on its relabelled data, with its critics
    (if any) refitted to the hardened policy for the SA evaluations.

    Why not DDPG for an SB3 actor-critic: measured on the SB3 SAC FetchReach agent and
    its own noisy rollouts, ten DDPG updates (lr 1e-4, critics refitted first) took its
    clean return from 29.72 to 2.23: a critic fitted on near-expert data gives action
    gradients that lead the actor off it. A hundred GCSL updates kept 29.43
    (``agents/sb3/probe_finetune.py``). ``--algo
    ddpg`` still fine-tunes the actor and every critic with DDPG+HER."""
    own = str(parent.meta.get("algo"))
    if cfg.algo is not None:
        return AlgoName.parse(cfg.algo), f"fine-tuning algorithm: {cfg.algo} (--algo)"
    if isinstance(trainable, GCAgent):
        return fine_tunable(own), ""
    try:  # an MLP agent robustcheck fine-tuned before (``gcsl+sareg``), or SB3's DDPG
        name = AlgoName.parse(own)
        if own != "ddpg":
            return name, ""
    except UsageError:
        pass
    critics = (
        f"; its {len(trainable.critics)} critic(s) refitted to the hardened policy"
        if len(trainable.critics)
        else ""
    )
    known = own not in ("None", "unknown") and getattr(trainable, "algo", None) != "torch"
    trained = f"trained by {own}" if known else "trained outside robustcheck (a plain torch actor)"
    why = (
        f"{parent.name} was {trained}: fine-tuning it with GCSL, supervised on its "
        f"relabelled data{critics} (--algo ddpg fine-tunes actor and critics by DDPG+HER)"
    )
    return AlgoName("gcsl"), why


def _finish_stopped(
    parent: LoadedAgent,
    out: Path,
    work: Path,
    where: Mapping[str, Any],
    export: str | None,
    say: Callable[[str], None],
) -> Path | None:
    """The output this fix wrote before it was stopped, finished (exported, its work
    removed); ``None`` when it wrote none (:func:`finished_fix`)."""
    for target in (out, best_attempt_path(out)):
        if target.exists() and finished_fix(work, target, where):
            say(f"{target} was written by this fix, stopped before it tidied up: finishing")
            zip_path = _export_source(parent, target, export, overwrite=True)
            if zip_path is not None and not target.with_suffix(".zip").exists():
                export_sb3(zip_path, agents_load(target), target.with_suffix(".zip"))
            finish_work(target, work)
            return target
    return None


def _next_step(
    parent: LoadedAgent, zoo: Zoo, fdata: FixData, defense: Defense, out: Path
) -> str | None:
    """The command that trains ``defense`` from scratch with the agent's recorded recipe
    (``None`` when it records none), on the recorded data (its own rollouts are
    fine-tuning data, not the recipe), by an absolute path: the recorded one may be
    relative to the checkout it trained in."""
    meta = parent.meta
    at = find_recorded(parent, zoo) if fdata.origin == "rollouts" else Path(fdata.path)
    line = from_scratch_command(
        meta.get("command"), defense.spec.name, str(out),
        str(at.resolve()) if at is not None else None,
    )  # fmt: skip
    collect_first = ((meta.get("dataset") or {}).get("recipe") or {}).get("command")
    if line and at is None and collect_first:
        # the recorded path is on no path here: the line remakes it first, so it runs
        line = f"{collect_first} && {line}"
    return line


def _hardening_line(name: str, defense: Defense, data_note: str, cfg: FixConfig) -> str:
    """What the fine-tuning is about to do, in one line."""
    attacks, sareg = defense.train_attacks, defense.sareg
    return (
        f"hardening {name} with {defense.name.upper()} ({defense.spec.name}) on "
        f"{data_note}: up to {cfg.budget} epoch{'s' * (cfg.budget != 1)} × "
        f"{cfg.cycles * cfg.batches} updates, "
        f"stopping early once every attack is {cfg.stop_margin:.0%} above its threshold"
        + (f" or after {cfg.patience} epochs without a better one" if cfg.patience else "")
        + (f"; augmentation {', '.join(map(str, attacks))}" if attacks else "")
        + (
            f"; smoothness regulariser κ = {sareg.kappa:g}, ε ramped over the first "
            f"{sareg.ramp[1]:.0%} of the updates"
            if sareg
            else ""
        )
    )


def _pinned_stats(parent: LoadedAgent, trainable: Agent, env: EnvLike) -> InputStats | None:
    """For an agent without a normaliser of its own: the ``norm``-space statistics of its
    clean rollouts before the fix, kept for the before-checks, every epoch and the
    after-checks (one threat model); ``None`` for an agent with its own."""
    if InputStats.own(trainable) is not None:
        return None
    found = rollout_stats(trainable, env)
    what = found.source.removeprefix("clean rollouts of the agent")
    return replace(found, source=f"clean rollouts of {parent.name} before the fix{what}")


def _frozen_input(parent: LoadedAgent) -> LoadedAgent:
    """A copy of the agent before the fix, whose critic the transferred SA requirements go
    through (the training works on copies of its networks; this one is held apart from
    anything the fix hands on, so its critic stays the input's whatever runs after)."""
    note = {"critic": parent.critic} if parent.critic else {}
    return LoadedAgent(
        copy.deepcopy(parent.agent), {"name": f"{parent.name} before the fix", **note}
    )


def _trainable(parent: LoadedAgent) -> GCAgent | MLPAgent:
    """The parent as a network the training loop fine-tunes: robustcheck's own agent, an
    MLP agent, or a torch actor converted to one (:func:`robustcheck.agents.to_mlp` says
    why another kind of agent cannot be)."""
    raw = parent.agent
    if isinstance(raw, (GCAgent, MLPAgent)):
        return raw
    try:
        return to_mlp(raw)
    except UsageError as e:
        raise UsageError(f"cannot fine-tune {parent.name}: {e}") from None


def _export_source(
    parent: LoadedAgent, out: Path, export: str | None, overwrite: bool
) -> Path | None:
    """The SB3 zip ``--export sb3`` copies (the input itself), with its outputs checked
    before any work; ``None`` without ``--export``."""
    if export is None:
        return None
    src = _path_of(parent)
    if (
        src is None
        or src.suffix.lower() != ".zip"
        or (parent.meta.get("source") or {}).get("kind") != "stable-baselines3"
    ):
        raise UsageError(
            f"--export sb3 writes a copy of the SB3 zip the agent came from: fix the zip itself "
            f"(robustcheck fix model.zip --env ENV_ID --export sb3), not {src or parent.name}"
        )
    for path in (out.with_suffix(".zip"), best_attempt_path(out).with_suffix(".zip")):
        if path.exists() and not overwrite:
            raise UsageError(
                f"{path} already exists (where --export sb3 writes): choose another --out or "
                "pass --overwrite"
            )
    return src


def _path_of(parent: LoadedAgent) -> Path | None:
    return None if parent.path is None else Path(parent.path)


def _trainer_of(parent: LoadedAgent) -> dict[str, Any]:
    """The parent checkpoint's trainer-only networks (none without a checkpoint file)."""
    path = _path_of(parent)
    if path is None or path.suffix != ".safetensors":
        return {}
    return load_trainer_tensors(path)
