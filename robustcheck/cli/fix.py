"""``robustcheck fix`` on the terminal: progress, the before/after table, exit codes.

``robustcheck fix AGENT --attack SPEC --min-return R --out PATH`` hardens one agent;
``robustcheck fix --from-report robustcheck-report.json`` hardens every agent whose
robustness tests failed in that pytest run and re-runs exactly those evaluations; an
agent it cannot fix is reported with the reason and the others are still hardened.

AGENT is a zoo name, a checkpoint, or a stable-baselines3 zip (with --env; --export sb3
hands the hardened agent back as an SB3 zip too). An agent that records no training data
is fine-tuned on its own noisy rollouts (collected once, cached), or on --dataset.

Each agent's epochs are plotted beside its hardened agent in --out-dir (AGENT.hardened.png).

Exit codes: 0 fixed (or nothing to fix), 1 not fixed within the budget (or, with
--from-report, some agent could not be fixed, or tests failed with no requirement the
fixer hardens: errors before any evaluation, certified bounds), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from robustcheck.agent import is_transferred
from robustcheck.algos.rows import EpochRow
from robustcheck.cli.common import (
    Context,
    add_eval_options,
    add_outputs,
    add_ray_option,
    add_schedule_options,
    add_threads,
    check_output,
    check_outputs,
    config_from_args,
    plain,
    print_wide,
    set_threads,
    zoo_of,
)
from robustcheck.errors import UsageError
from robustcheck.fix import FixConfig, FixOutcome, Requirement, fix_agent
from robustcheck.fix.outcome import FROM_SCRATCH, NOT_FIXED
from robustcheck.fix.selection import margin
from robustcheck.options import ENV_KWARGS_HELP, env_kwargs, int_list, seeds_text
from robustcheck.paths import check_writable

HELP = "harden an agent that fails robustness requirements (SCAA, SAR, SAReg; re-verified)"


def fix_config(args: argparse.Namespace) -> FixConfig:
    """The :class:`FixConfig` the command line asks for."""
    return config_from_args(FixConfig, args, train_attacks="train_attack", seed="fix_seed")


def threat_caption(o: FixOutcome) -> str:
    """What the outcome's evaluations ran with: seeds × episodes, ε's space and the
    statistics behind it, and the critic SA attacks used, before and after (a DDPG agent's
    own, fine-tuned with it; a refitted evaluation critic). Empty for old outcomes."""
    from robustcheck.result import space_note, spread_note

    seeds = {len(c.seeds) for c in o.before + o.after if c.seeds}
    spread = f" ({spread_note(min(seeds))})" if len(seeds) == 1 else ""
    parts = [f"each evaluation: {o.protocol}{spread}"] if o.protocol else []
    spaces = dict.fromkeys((c.space, c.stats_source) for c in o.before + o.after if c.space)
    parts += [space_note(*s) for s in spaces]
    critics = [  # (each one: an SA requirement may also go through the input's critic)
        f"{when}: {' and '.join(dict.fromkeys(c.critic for c in checks if c.critic))}"
        for when, checks in (("before", o.before), ("after", o.after))
        if any(c.critic for c in checks)
    ]
    if critics:
        parts.append(f"SA attacks' critic, {'; '.join(critics)}")
    return "; ".join(parts)


def outcome_table(o: FixOutcome) -> Any:
    """A rich table: each check before and after, with its verdict."""
    from rich.table import Table

    title = f"{o.agent} on {o.env_id}: {o.status}"
    if o.defense:
        scratch = " trained from scratch" if o.stage == FROM_SCRATCH else ""
        title += f" ({o.defense.upper()}{scratch}, {o.epochs} epoch(s)"
        if o.selected_epoch_number is not None:
            n = o.selected_epoch_number
            # (nothing written: its best epoch was no better than the input)
            title += f", best epoch {n}, not kept" if o.why_nothing_written else f", kept epoch {n}"
        if o.select_seeds:
            title += f" chosen on seeds {seeds_text(o.select_seeds)}"
        title += ")"
    table = Table(title=title, caption=threat_caption(o))
    for col in ("evaluation", "threshold", "before", "after", ""):
        table.add_column(col, justify="left" if col == "evaluation" else "right")
    for i, b in enumerate(o.before):
        a = o.after[i] if o.after else None
        if b.min_return is None:
            thr = f"≥ {o.clean_floor:.2f}" if o.clean_floor is not None else ""
            ok = a is None or o.clean_floor is None or a.mean >= o.clean_floor
            label = "clean"
        else:
            thr, ok, label = f"≥ {b.min_return:g}", (a or b).passed, b.attack
            if is_transferred(b.critic):
                label += " (input's critic)"
        verdict = "[green]ok[/]" if ok else "[red]FAIL[/]"
        table.add_row(
            label,
            thr,
            f"{b.mean:.2f} ± {b.std:.2f}",
            f"{a.mean:.2f} ± {a.std:.2f}" if a else "—",
            verdict,
        )
    return table


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Run ``robustcheck fix`` as parsed; returns the exit code."""
    from robustcheck.evaluation import check_device

    check_device(args.device)  # before anything is evaluated
    set_threads(args.threads)
    cfg = fix_config(args)
    if args.ray is not None and not args.from_report:
        raise UsageError("--ray fans out the fixes of a report: give --from-report REPORT")
    if args.from_report:  # its outputs go to --out-dir, made when something fails
        return _from_report(args, cfg, ctx)
    for flag, given in (("--out-dir", args.out_dir), ("--include-xfail", args.include_xfail)):
        if given:
            raise UsageError(f"{flag} applies to --from-report: drop it (one agent: --out PATH)")
    check_outputs((args.json_path, "--json"), (args.plot_path, "--plot"), (args.out, "--out"))
    if not args.agent:
        raise UsageError(
            "give the AGENT to fix (zoo name, checkpoint or SB3 zip), or --from-report"
        )
    if not args.attack:
        raise UsageError("give the attack(s) the agent must resist: --attack SPEC (repeatable)")
    if args.min_return is None:
        raise UsageError("give the threshold: --min-return R (mean discounted return)")
    if not args.out:
        raise UsageError("give where to write the hardened agent: --out PATH.safetensors")
    reqs = [
        Requirement(spec, args.min_return, tuple(args.seeds), args.episodes) for spec in args.attack
    ]
    outcome = _one(args.agent, reqs, Path(args.out), cfg, args, ctx, export=args.export)
    print_wide(outcome_table(outcome), stderr=False)  # the result, as scan's table
    _report_paths(outcome, ctx.console, args.vecnormalize)
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(outcome.to_dict(), indent=1))
        ctx.console.print(f"wrote {args.json_path}")
    if args.plot_path and outcome.log:
        from robustcheck.plots import plot_fix

        plot_fix(args.plot_path, outcome)
        ctx.console.print(f"wrote {args.plot_path}")
    return outcome.exit_code


def _one(
    agent: str,
    reqs: list[Requirement],
    out: Path,
    cfg: FixConfig,
    args: argparse.Namespace,
    ctx: Context,
    env_id: str | None = None,
    export: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    vecnormalize: str | None = None,
) -> FixOutcome:
    console = ctx.console
    with ctx.progress() as bar:
        task = bar.add_task(f"fix {agent}", total=cfg.budget, info="", visible=False)
        data_task = None

        def tick(done: int, total: int, row: EpochRow) -> None:
            # (a from-scratch run evaluates no epoch before its schedule settles)
            info = "" if row.eval_return is None else f"clean {row.eval_return:.2f}"
            # the margin, not the lowest return: each attack has its own threshold
            margin = ""
            if row.margin is not None:
                verdict = "meets its thresholds" if row.margin >= 0 else "short of a threshold"
                margin = f"  margin {row.margin:+.2f} (this epoch {verdict})"
            bar.update(task, completed=done, total=total, info=info + margin, visible=True)

        def collecting(done: int, total: int) -> None:
            nonlocal data_task
            if data_task is None:
                data_task = bar.add_task("collect fine-tuning data", total=total, info="episodes")
            bar.update(data_task, completed=done)

        return fix_agent(
            agent,
            reqs,
            out,
            cfg,
            **_fix_options(args, ctx, env_id, export, env_kwargs, vecnormalize),
            say=lambda m: console.print(m),
            on_epoch=tick,
            on_collect=collecting,
        )


def _fix_options(
    args: argparse.Namespace,
    ctx: Context,
    env_id: str | None,
    export: str | None,
    env_kwargs: dict[str, Any] | None = None,
    vecnormalize: str | None = None,
) -> dict[str, Any]:
    """The keyword arguments of :func:`fix_agent` the command line gives (picklable:
    they travel to Ray tasks too); ``env_id``/``env_kwargs``/``vecnormalize``: a
    report's, over the flags."""
    return dict(
        env_id=env_id or args.env,
        env_kwargs=env_kwargs if env_kwargs is not None else args.env_kwargs,
        dataset=args.dataset,
        rollouts=args.rollouts,
        rollout_noise=args.rollout_noise,
        export=export,
        vecnormalize=vecnormalize or args.vecnormalize,
        resume=args.resume,
        overwrite=args.overwrite,
        workers=args.workers or None,
        device=args.device,
        command=ctx.command,
        zoo=zoo_of(args),
    )


def _report_paths(o: FixOutcome, console: Any, vecnormalize: str | None = None) -> None:
    """Where the fix wrote what; ``vecnormalize``: the input zip's VecNormalize file, which
    the exported zip runs with."""
    from robustcheck.agents.export import load_hint

    if len(o.stages) > 1:  # fine-tuning did not fix it; training from scratch ran too
        for st in o.stages:
            worst = margin(st.after, o.clean_floor)
            kept = " (kept)" if st.stage == o.stage and o.out else ""
            console.print(
                f"{st.stage}: {st.status}{kept}, {st.algo}, {st.epochs} epochs, kept epoch "
                f"{st.selected_epoch + 1}: clean {st.after[0].mean:.2f}, smallest margin "
                f"over a threshold (the clean floor's included) {worst:+.2f}"
            )
    if o.status == "fixed":
        console.print(f"wrote {o.out} (log in {Path(o.out or '').name}.log.csv)")
    if o.exported:
        console.print(f"wrote {o.exported} ({load_hint(vecnormalize)})")
    if o.status == "not fixed":  # (a best attempt's export above does not make it fixed)
        saved = (
            f"best attempt saved as {o.out}"
            if o.out
            else f"no epoch beat the input ({o.why_nothing_written})"
        )
        console.print(
            f"[red]not fixed within the budget[/]: {saved} "
            "(a larger --budget, another --defense"
            + (", --from-scratch" if o.from_scratch else "")
            + " or a milder threshold may help)"
        )
        if o.from_scratch:
            console.print(
                "--from-scratch trains the defence from scratch with the agent's recorded "
                "recipe and re-verifies it here (--from-scratch-only: without fine-tuning "
                f"first); by hand, with train's own settings of the defence: {o.from_scratch}",
                soft_wrap=True,
            )


def _from_report(args: argparse.Namespace, cfg: FixConfig, ctx: Context) -> int:
    from robustcheck import agents
    from robustcheck.errors import CheckpointError
    from robustcheck.fix.outcome import CANNOT_FIX
    from robustcheck.plots import can_plot, plot_fix
    from robustcheck.report import (
        fixed_names,
        group_failures,
        load_report,
        read_report,
        unfixable_failures,
    )

    console = ctx.console
    _check_report_args(args)
    # the JSON may go into --out-dir, which is made (or kept) for it; elsewhere, checked now
    json_in_out = bool(args.json_path) and (
        Path(args.json_path).resolve().parent == Path(args.out_dir).resolve()
    )
    if not json_in_out:
        check_output(args.json_path, "--json")
    report = load_report(args.from_report)
    failing = read_report(report, include_xfail=args.include_xfail)
    plots = can_plot()  # (the plot extra is optional here: a missing one costs the PNGs only)
    # failed tests with nothing to harden (errors before any evaluation, certified bounds):
    # named, and the run ends not fixed (exit 1), so a CI step never reads them as fixed
    unfixable = unfixable_failures(report, include_xfail=args.include_xfail)

    def write_json(outcomes: list[FixOutcome]) -> None:
        if args.json_path:
            doc = {"report": str(args.from_report), "fixes": [o.to_dict() for o in outcomes],
                   "unfixable": unfixable}  # fmt: skip
            if json_in_out:
                Path(args.out_dir).mkdir(parents=True, exist_ok=True)
            Path(args.json_path).write_text(json.dumps(doc, indent=1))
            console.print(f"wrote {args.json_path}")

    if not failing and unfixable:
        console.print(
            f"{args.from_report}: {len(unfixable)} test(s) failed, none on a return requirement "
            "the fixer can harden; fix them first:"
        )
        for line in unfixable:
            console.print(f"  {line}", soft_wrap=True)
        write_json([])
        return NOT_FIXED
    for line in unfixable:
        console.print(f"note: not a requirement the fixer hardens: {line}", soft_wrap=True)
    if not failing:
        known = len(read_report(report, include_xfail=True))
        hint = (
            f" ({known} known failure(s) in xfail tests: add --include-xfail to harden them)"
            if known
            else ""
        )
        console.print(f"{args.from_report}: no robustness test failed; nothing to fix{hint}")
        write_json([])
        return 0
    out_dir = Path(args.out_dir)
    made = not out_dir.exists()
    outcomes = []
    zoo = zoo_of(args)
    groups = group_failures(failing, zoo)
    names = fixed_names(groups)
    if not plots:
        console.print(
            "note: matplotlib is not installed, so no per-agent plots "
            "(pip install 'pytest-robustcheck[plot]' for them)"
        )
    ray_done = _ray_fixes(groups, names, out_dir, cfg, args, ctx) if args.ray is not None else {}
    for i, group in enumerate(groups):
        out = out_dir / names[i]
        for line in group.skipped:
            console.print(f"note: {group.agent}: left as it is: {line}", soft_wrap=True)
        export = args.export if agents.is_sb3_zip(group.ref) else None
        try:
            if group.problem:
                raise UsageError(group.problem)
            if i in ray_done:
                outcome = ray_done[i]
                if outcome.status == CANNOT_FIX:
                    raise UsageError(outcome.error or "cannot fix")
            else:
                out_dir.mkdir(parents=True, exist_ok=True)
                outcome = _one(group.ref, group.reqs, out, cfg, args, ctx, group.env_id, export,
                               group.env_kwargs, group.vecnormalize)  # fmt: skip
        except (UsageError, CheckpointError) as e:  # this agent only: the others still run
            outcome = FixOutcome(group.agent, group.env_id, CANNOT_FIX, [], error=str(e))
            console.print(f"[red]cannot fix {group.agent}[/]: {e}")
            outcomes.append(outcome)
            continue
        outcome.agent = group.agent  # the report's name for it, as a cannot-fix row has
        print_wide(outcome_table(outcome), stderr=False)
        _report_paths(outcome, console, group.vecnormalize)
        if outcome.log and plots:  # its epochs' curve, whether or not an agent was written
            plot_fix(out.with_suffix(".png"), outcome)
            console.print(f"wrote {out.with_suffix('.png')}")
        outcomes.append(outcome)
    if made and out_dir.is_dir() and not any(out_dir.iterdir()) and not json_in_out:
        out_dir.rmdir()  # nothing was written: leave no empty directory behind
    print_wide(_summary_table(outcomes, args.from_report), stderr=False)
    console.print(
        "(worst: the smallest margin over a threshold, the clean floor's included; ≥ 0 passes)"
    )
    write_json(outcomes)
    # requirements left (unfixable tests, success rates) keep the run from reading fixed
    left = NOT_FIXED if unfixable or any(g.skipped for g in groups) else 0
    return max([left, *(o.exit_code for o in outcomes)])


def _check_report_args(args: argparse.Namespace) -> None:
    """Refuse what ``--from-report`` takes from the report itself, or writes elsewhere;
    ``--out-dir`` defaults to ``hardened/``."""
    args.out_dir = args.out_dir or "hardened"
    check_writable(args.out_dir, "--out-dir", directory=True)  # (made only when one fails)
    if args.agent or args.attack:
        raise UsageError("--from-report takes the agents and attacks from the report: drop them")
    if args.out:
        raise UsageError(
            "--from-report writes each hardened agent into --out-dir (default hardened/), "
            "named for its agent: drop --out"
        )
    if args.plot_path:
        raise UsageError(
            "--from-report plots each agent's fix beside its hardened agent in --out-dir: "
            "drop --plot"
        )
    if args.vecnormalize:  # (one file for every agent of the report would be wrong for most)
        raise UsageError(
            "--from-report loads each SB3 zip with the VecNormalize file its tests used, as "
            "the report records it: drop --vecnormalize"
        )


def _ray_fixes(
    groups: Any, names: list[str], out_dir: Path, cfg: FixConfig, args: argparse.Namespace,
    ctx: Context,
) -> dict[int, FixOutcome]:  # fmt: skip
    """The fixes of a report's groups (those without a problem) as Ray tasks, one per
    agent, on a filesystem the workers share; ``{group index: outcome}``."""
    import torch

    from robustcheck import agents
    from robustcheck.distributed import run_tasks
    from robustcheck.fix.core import fix_task

    todo = [i for i, g in enumerate(groups) if not g.problem]
    if todo:
        out_dir.mkdir(parents=True, exist_ok=True)
    # each fix trains in this process's thread count (a worker's differs: so would its
    # weights), reserving as many of the cluster's CPUs
    threads = torch.get_num_threads()
    calls = (
        (groups[i].ref, groups[i].reqs, str(out_dir / names[i]), cfg,
         _fix_options(args, ctx, groups[i].env_id,
                      args.export if agents.is_sb3_zip(groups[i].ref) else None,
                      groups[i].env_kwargs, groups[i].vecnormalize),
         threads)
        for i in todo
    )  # fmt: skip
    done = run_tasks(fix_task, calls, args.ray, num_cpus=threads)
    return dict(zip(todo, done, strict=True))


def _summary_table(outcomes: list[FixOutcome], report: Any) -> Any:
    """One row per agent of a report's fixes: status, worst margin before and after, what
    was written."""
    from rich.table import Table

    from robustcheck.fix.outcome import CANNOT_FIX

    summary = Table(title=f"robustcheck fix --from-report {report}")
    for col in ("agent", "env", "status", "worst before", "worst after", "hardened agent"):
        summary.add_column(col)
    for o in outcomes:
        if o.status == CANNOT_FIX:
            summary.add_row(o.agent, o.env_id, f"[red]{o.status}[/]", "—", "—", o.error or "")
            continue
        worst_b = margin(o.before, o.clean_floor)
        worst_a = margin(o.after, o.clean_floor) if o.after else None
        summary.add_row(
            o.agent,
            o.env_id,
            o.status,
            f"{worst_b:+.2f}",
            f"{worst_a:+.2f}" if worst_a is not None else "—",
            ", ".join(p for p in (o.out, o.exported) if p) or "—",
        )
    return summary


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``fix`` subcommand's arguments."""
    from robustcheck.algos import DEFENSES
    from robustcheck.fix.data import ROLLOUT_EPISODES, ROLLOUT_NOISE

    d = FixConfig()
    fx = sub.add_parser(
        "fix",
        help=HELP,
        description=plain(f"{HELP}.\n\n{(__doc__ or '').split(chr(10), 2)[2]}"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    fx.add_argument("agent", nargs="?", help="zoo name, checkpoint or SB3 zip to harden")
    fx.add_argument(
        "--env", default=None, help="env id (default: the agent's; needed for an SB3 zip)"
    )
    fx.add_argument(
        "--env-kwargs", dest="env_kwargs", type=env_kwargs, default=None, help=ENV_KWARGS_HELP
    )
    fx.add_argument(
        "--vecnormalize", default=None, metavar="PKL", help="an SB3 zip's VecNormalize file"
    )
    fx.add_argument(
        "--attack", action="append", default=None, help="attack spec to resist (repeatable)"
    )
    fx.add_argument("--min-return", type=float, default=None, help="threshold for every attack")
    fx.add_argument(
        "--defense",
        default=d.defense,
        choices=["auto", *DEFENSES],
        help="auto (default): matched to the failing attacks — SCR → scaa, SA and Uniform → "
        "sareg (state-adversarial smoothness regulariser), SimSR agents → sar, several → "
        "their composition",
    )
    fx.add_argument(
        "--dataset",
        default=None,
        help="fine-tuning data: a dataset directory or a Minari id (default: the agent's "
        "recorded data, else its own rollouts)",
    )
    fx.add_argument(
        "--rollouts",
        type=int,
        default=None,
        metavar="N",
        help=f"fine-tune on N noisy rollouts of the agent itself, relabelled with HER "
        f"(collected once and cached; the default for an agent without data: {ROLLOUT_EPISODES})",
    )
    fx.add_argument(
        "--rollout-noise",
        type=float,
        default=ROLLOUT_NOISE,
        help="std of the Gaussian noise on the rollouts' actions (default %(default)s)",
    )
    fx.add_argument(
        "--algo",
        default=None,
        help="fine-tuning algorithm: ddpg, gcsl or gofar (±-simsr); default: the agent's own, "
        "or gcsl for an agent another tool trained (its critics, if any, refitted for the SA "
        "evaluations; --algo ddpg fine-tunes actor and critics by DDPG+HER)",
    )
    fx.add_argument(
        "--export",
        choices=["sb3"],
        default=None,
        help="also write the hardened agent as a stable-baselines3 zip beside --out (an SB3 "
        "zip input: a copy of it with the new policy weights)",
    )
    fx.add_argument("--budget", type=int, default=d.budget, help="most epochs (default 20)")
    fx.add_argument(
        "--patience",
        type=int,
        default=d.patience,
        help="also stop fine-tuning after this many epochs without a better selection score, "
        "never before SAReg's ε ramp ends (default 0: the whole budget)",
    )
    scratch = fx.add_mutually_exclusive_group()
    scratch.add_argument(
        "--from-scratch",
        dest="from_scratch",
        action="store_const",
        const="fallback",
        default=d.from_scratch,
        help="when fine-tuning ends not fixed, train the defence from scratch with the "
        "agent's recorded recipe, chosen and re-verified the same way",
    )
    scratch.add_argument(
        "--from-scratch-only",
        dest="from_scratch",
        action="store_const",
        const="only",
        help="train the defence from scratch with the recorded recipe, without fine-tuning",
    )
    add_schedule_options(fx, d, epochs=False)
    fx.add_argument(
        "--clean-tolerance",
        type=float,
        default=d.clean_tolerance,
        help="largest accepted fractional drop of the clean return (default 0.05)",
    )
    fx.add_argument(
        "--stop-margin",
        type=float,
        default=d.stop_margin,
        help="stop before the budget only once every attack's return on the selection "
        "seeds is this fraction above its threshold (default %(default)s; 0: at the first pass)",
    )
    fx.add_argument(
        "--train-attack",
        action="append",
        default=None,
        help="SCAA augmentation attack (default: the SCR-PGD twin of each failing attack)",
    )
    fx.add_argument(
        "--twins",
        choices=["same", "double"],
        default=d.twins,
        help="SCAA batch: B/2 clean + B/2 twins (same) or B + B (double); default %(default)s",
    )
    fx.add_argument("--beta", type=float, default=d.beta, help="SAR trade-off β (default 1)")
    fx.add_argument(
        "--kappa",
        type=float,
        default=d.kappa,
        help="SAReg weight κ of the action-change penalty (default %(default)s, SA-DDPG's)",
    )
    fx.add_argument(
        "--sareg-ramp",
        type=float,
        default=d.sareg_ramp,
        help="SAReg's ε ramps from 0 over this fraction of the budget, then holds "
        "(default %(default)s)",
    )
    fx.add_argument("--lr", type=float, default=None, help="fine-tuning learning rate")
    fx.add_argument(
        "--warmup-updates",
        type=int,
        default=d.warmup_updates,
        help="GoFAR: value/discriminator updates before fine-tuning when the checkpoint "
        "lacks them (default %(default)s)",
    )
    fx.add_argument(
        "--critic-updates",
        type=int,
        default=d.critic_updates,
        help="GCSL/GoFAR: TD updates refitting the evaluation critic (default %(default)s)",
    )
    fx.add_argument("--fix-seed", type=int, default=d.seed, help="seed of the fine-tuning")
    add_threads(fx)
    fx.add_argument(
        "--no-calibrate",
        dest="calibrate",
        action="store_false",
        help="with --select-seeds: use the thresholds as given there, not moved by the "
        "input's own return under each attack there minus on --seeds",
    )
    fx.add_argument(
        "--no-transfer-check",
        dest="transfer_check",
        action="store_false",
        help="check SA requirements through the hardened agent's own critic only, not also "
        "through the input's (frozen) critic, which catches a flattened critic",
    )
    fx.add_argument(
        "--select-seeds",
        type=int_list,
        default=None,
        help="seeds for choosing the epoch, held out from --seeds (default: --seeds)",
    )
    fx.add_argument("--out", default=None, help="hardened checkpoint to write (.safetensors)")
    fx.add_argument(
        "--from-report", default=None, help="a pytest --robustcheck-report JSON: fix its failures"
    )
    fx.add_argument(
        "--out-dir",
        default=None,
        help="(--from-report) where hardened agents go (default hardened/)",
    )
    add_ray_option(fx, "(--from-report) fix the agents, on a filesystem the workers share,")
    fx.add_argument(
        "--include-xfail",
        action="store_true",
        help="(--from-report) also harden known failures of xfail-marked tests",
    )
    fx.add_argument("--resume", action="store_true", help="continue an interrupted fix")
    fx.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    add_outputs(fx, "write the outcome as JSON", "PNG of the returns per fine-tuning epoch")
    add_eval_options(fx)
    return fx
