"""``robustcheck scan``: attack an agent with every attack and print the paper's table."""

from __future__ import annotations

import argparse
import json
from typing import Any

from robustcheck.cli.common import (
    Context,
    add_env_options,
    add_eval_options,
    add_one_pass_option,
    add_outputs,
    add_ray_option,
    check_outputs,
    env_task,
    print_wide,
    zoo_of,
)
from robustcheck.errors import UsageError
from robustcheck.options import COLUMN_SETS, SPACES, TARGETS, UPDATES

HELP = "attack an agent with every attack and print the paper's table"


def parse_eps_list(text: str) -> list[float]:
    """``"0.05,0.1"`` → ``[0.05, 0.1]`` (validated: finite, ≥ 0).

    Example:
        >>> parse_eps_list("0.05, 0.1")
        [0.05, 0.1]
    """
    out = []
    for part in str(text).split(","):
        if not part.strip():
            continue
        try:
            v = float(part)
        except ValueError:
            raise UsageError(f"--eps takes numbers separated by commas, got {part!r}") from None
        if v != v or v < 0 or v == float("inf"):
            raise UsageError(f"--eps values must be finite and ≥ 0, got {part.strip()}")
        out.append(v)
    if not out:
        raise UsageError("--eps needs at least one value")
    return out


def add_parser(sub: Any) -> argparse.ArgumentParser:
    from robustcheck.zoo import DEFAULT_AGENT

    sc = sub.add_parser("scan", help=HELP, description=HELP)
    sc.add_argument(
        "agent",
        nargs="*",
        help=f"zoo names, checkpoints or SB3 .zips (with --env), one table each (default "
        f"{DEFAULT_AGENT})",
    )
    add_env_options(sc, help="goal env id (default: the agent's; required for an SB3 zip)")
    sc.add_argument(
        "--vecnormalize",
        default=None,
        metavar="PKL",
        help="(one SB3 zip) the VecNormalize file it was trained behind (read without unpickling)",
    )
    sc.add_argument(
        "--eps",
        default=None,
        help="ε values of the paper's attack set and of --certify, comma-separated (default "
        "0.1; an --attack spec carries its own eps=)",
    )
    sc.add_argument("--space", choices=SPACES, default=None, help="ε space (default norm)")
    sc.add_argument(
        "--target", choices=TARGETS, default=None, help="perturbed input (default state)"
    )
    sc.add_argument(
        "--attack",
        action="append",
        default=None,
        help="attack spec(s) instead of the paper's set (repeatable; `robustcheck attacks`)",
    )
    sc.add_argument(
        "--update",
        choices=UPDATES,
        default="sign",
        help="gradient attacks' step: sign (ℓ∞ sign steps, the default and stronger threat "
        "model) or grad (the plain gradient step of the paper's Def. 4)",
    )
    sc.add_argument(
        "--columns",
        choices=COLUMN_SETS,
        default="stated",
        help="what the SCR columns perturb: stated (the paper's text: --target) or traced "
        "(where its Table 1 numbers trace to in its appendix: SCR-FGSM <-s,g> on state+goal, "
        "SCR-PGD <s,-g> on the goal; docs/attacks.md)",
    )
    sc.add_argument(
        "--certify",
        nargs="?",
        const="crown",
        default=None,
        choices=("crown", "ibp"),
        metavar="METHOD",
        help="also bound ‖π(x̃) − π(x)‖∞ over each ε-ball of the clean test states (crown, "
        "the default, or ibp) and print it beside PGD's largest change",
    )
    sc.add_argument(
        "--critic-from",
        default=None,
        metavar="AGENT",
        help="SA attacks go through this agent's critic (a zoo name or checkpoint of the same "
        "env) instead of each scanned agent's own: a transfer attack, which checks that a "
        "hardened agent's SA robustness is not its own critic's flat gradients",
    )
    sc.add_argument(
        "--critic-vecnormalize",
        default=None,
        metavar="PKL",
        help="(--critic-from an SB3 zip) the VecNormalize file that zip was trained behind",
    )
    add_outputs(
        sc,
        'write every number to this JSON file (several agents: {"scans": [...]})',
        "PNG of return against ε per attack (one agent)",
    )
    add_ray_option(sc, "the evaluations", "one per agent × attack")
    add_one_pass_option(sc)
    add_eval_options(sc)
    return sc


def run(args: argparse.Namespace, ctx: Context) -> int:
    """Evaluate every agent, print a table each, write JSON/PNG if asked."""
    from robustcheck.attacks import WorstOf, parse
    from robustcheck.checkpoint import atomic_write_bytes
    from robustcheck.result import Result
    from robustcheck.scan import check_one_pass, check_variant, columns, scan_agents, scan_doc
    from robustcheck.zoo import DEFAULT_AGENT

    shaping = [f for f, v in (("--eps", args.eps), ("--space", args.space),
                            ("--target", args.target)) if v is not None]  # fmt: skip
    if args.attack and shaping and not args.certify:
        raise UsageError(
            f"{', '.join(shaping)}: the paper's attack set (and --certify's ball) takes these; "
            "your own attacks (--attack) carry eps=, space= and target= in their specs"
        )
    # (the defaults, once the check above has seen what was given)
    args.eps = "0.1" if args.eps is None else args.eps
    args.space, args.target = args.space or "norm", args.target or "state"
    eps_values = parse_eps_list(args.eps)
    attacks = [parse(a) for a in args.attack] if args.attack else None
    check_variant(attacks, args.target, args.space, args.update, args.columns)
    check_one_pass(args.one_pass, args.ray)
    if args.episodes < 1:
        raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
    from robustcheck.evaluation import check_device

    check_device(args.device)  # (named as the option, before any agent is loaded)
    names = args.agent or [DEFAULT_AGENT]
    if len(names) > 1 and args.vecnormalize:  # (one file's statistics are one agent's)
        raise UsageError(
            f"--vecnormalize belongs to one SB3 zip and {len(names)} agents were given: scan "
            "each zip with its own --vecnormalize"
        )
    if len(names) > 1 and args.plot_path:
        raise UsageError("--plot draws one agent's scan: scan one agent, or drop --plot")
    check_outputs((args.json_path, "--json"), (args.plot_path, "--plot"))
    if args.env_kwargs is not None and not args.env:
        raise UsageError("--env-kwargs needs --env: name the env they are for")
    given = env_task(args.env, args.env_kwargs) if args.env else None
    sa_in = [m for a in attacks or [] for m in (a.members() if isinstance(a, WorstOf) else [a])]
    if args.critic_from and attacks and not any(m.needs_critic for m in sa_in):
        raise UsageError(
            "--critic-from gives SA attacks their critic and none of the --attack specs is "
            "an SA attack: add one (sa-pgd(eps=0.1)) or drop --critic-from"
        )
    if args.critic_vecnormalize and not args.critic_from:
        raise UsageError(
            "--critic-vecnormalize is the VecNormalize file of --critic-from's SB3 zip: give "
            "--critic-from ZIP, or drop --critic-vecnormalize"
        )
    if args.critic_vecnormalize:
        from robustcheck.agents import is_sb3_zip

        if not is_sb3_zip(args.critic_from):
            raise UsageError(
                f"--critic-vecnormalize belongs to an SB3 zip, and --critic-from "
                f"{args.critic_from} is not one: drop --critic-vecnormalize"
            )
    agents = [_resolve(name, args, given) for name in names]  # every error before any work
    for lo, _, env_id, _ in agents:  # (said: the env differs from the one it trained on)
        recorded = lo.env_kwargs_on(env_id)  # (its own env's, when it records any)
        if args.env_kwargs is not None and recorded and dict(args.env_kwargs) != recorded:
            ctx.console.print(
                f"{lo.name} was trained with env kwargs {json.dumps(recorded)}: "
                "--env-kwargs replaces them (give them too to keep them)"
            )
    per_agent = [
        1 + columns(lo.agent.q is not None, attacks) * len(eps_values) for lo, *_ in agents
    ]
    with ctx.progress() as bar:
        label = agents[0][0].name if len(agents) == 1 else f"{len(agents)} agents"
        task = bar.add_task(f"scan {label}", total=sum(per_agent) * args.episodes * len(args.seeds),
                            info="")  # fmt: skip

        def done(r: Result) -> None:
            bar.advance(task, r.returns.size)
            bar.update(task, info=f"{r.agent}, {r.attack}: {r.mean:.2f}")

        scans = scan_agents(
            [(lo, env) for lo, env, *_ in agents], eps_values, target=args.target,
            space=args.space, attacks=attacks, episodes=args.episodes, seeds=args.seeds,
            workers=args.workers or None, device=args.device, on_result=done,
            update=args.update, columns=args.columns, ray=args.ray, one_pass=args.one_pass,
        )  # fmt: skip
    docs = []
    for (loaded, env, env_id, goal), (clean, table) in zip(agents, scans, strict=True):
        doc = scan_doc(
            loaded, env_id, clean, table, space=args.space, target=args.target,
            update=args.update, columns=args.columns,
        )  # fmt: skip
        certs = _show(loaded, env, goal, clean, table, args, ctx)
        if certs is not None:
            doc["certified"] = [c.to_dict() for c in certs]
        docs.append(doc)
    console = ctx.console
    if args.json_path:
        out = docs[0] if len(docs) == 1 else {"scans": docs}
        atomic_write_bytes(args.json_path, json.dumps(out, indent=1).encode())
        console.print(f"wrote {args.json_path}")
    if args.plot_path:
        from robustcheck.plots import plot_scan

        loaded, _, env_id, _ = agents[0]
        clean, table = scans[0]
        note = _space_note(table, args)
        plot_scan(args.plot_path, clean, table, title=f"{loaded.name} on {env_id}: {note}")
        console.print(f"wrote {args.plot_path}")
    return 0


def _resolve(name: str, args: argparse.Namespace, given: Any) -> tuple[Any, Any, str, Any]:
    """``(loaded agent, env, env id, goal task)`` of one agent to scan: ``--env`` (made
    with ``--env-kwargs``), else the env and kwargs its checkpoint records; checked
    compatible (the goal task is what the check returns)."""
    from robustcheck.api import resolve_agent
    from robustcheck.evaluation import check_compatible

    loaded = resolve_agent(name, zoo_of(args), given, vecnormalize=args.vecnormalize)
    if args.critic_from:  # (resolved per agent: a name's load is cached, a file is small)
        from robustcheck.agent import with_critic

        env_of = given if given is not None else loaded.env_id  # (an SB3 zip needs its env)
        critic = resolve_agent(
            args.critic_from, zoo_of(args), env_of, vecnormalize=args.critic_vecnormalize
        )
        loaded = with_critic(loaded, critic)
    if not (args.env or loaded.env_id):
        raise UsageError(f"{loaded.name} does not record its env: pass --env ENV_ID")
    env_id = args.env or loaded.env_id or ""
    # the kwargs the agent was trained with travel in its metadata: its env, named or not,
    # is made with them unless --env-kwargs says otherwise
    kwargs = loaded.env_kwargs_on(env_id, args.env_kwargs)
    env = env_task(env_id, kwargs) if given is None or kwargs != args.env_kwargs else given
    goal = check_compatible(loaded.agent, env)  # before the progress bar: one line
    return loaded, env, env_id, goal


def _space_note(table: Any, args: argparse.Namespace) -> str:
    """What the title says of ε: the paper set's target and space, or the given specs'."""
    from robustcheck.result import space_note

    stats = next((r.stats_source for row in table.values() for _, r in row if r.stats_source), None)
    of_stats = f" (statistics: {stats})" if stats else ""
    if args.attack:
        return f"each attack's own ε, target and space{of_stats}"
    return f"target={args.target}, {space_note(args.space, stats)}"


def _show(loaded: Any, env: Any, goal: Any, clean: Any, table: Any, args: argparse.Namespace,
          ctx: Context) -> Any:  # fmt: skip
    """Print one agent's table (and its certified bounds with ``--certify``, returned)."""
    from rich.table import Table

    from robustcheck.result import spread_note

    variant = "".join(
        [f", update={args.update}" if args.update != "sign" else "",
         ", columns traced to the paper's appendix" if args.columns == "traced" else ""]
    )  # fmt: skip
    t = Table(
        title=f"{loaded.name} on {goal.label}: discounted return (γ=0.98, {goal.horizon} "
        f"steps, max {goal.max_return:.1f}){variant}, "
        f"{_space_note(table, args)}, {len(args.seeds)} seed(s) × {args.episodes} "
        f"episodes ({spread_note(len(args.seeds))})"
    )
    t.add_column("ε")
    t.add_column("Nature")
    for label, _ in next(iter(table.values())):
        t.add_column(label)
    for eps, row in table.items():
        worst = min(r.mean for _, r in row)
        cells = []
        for _, r in row:
            cell = f"{r.mean:.2f} ± {r.std:.2f}"
            if r.ensemble:  # worst(...): which member it was
                from robustcheck.attacks import attack_label, parse

                cell += f" ({attack_label(parse(r.attack))})"
            cells.append(f"[bold red]{cell}[/]" if r.mean == worst else cell)
        label = "as given" if args.attack else f"{eps:g}"
        t.add_row(label, f"{clean.mean:.2f} ± {clean.std:.2f}", *cells)
    print_wide(t, width=200, stderr=False)
    certs = None
    if args.certify:
        from robustcheck.scan import certify_scan, certify_table

        certs = certify_scan(  # (on the task the scan ran: the very env, kwargs and all)
            loaded, goal, parse_eps_list(args.eps), target=args.target, space=args.space,
            episodes=args.episodes, seeds=args.seeds, method=args.certify,
        )  # fmt: skip
        print_wide(certify_table(certs), width=200, stderr=False)
    console = ctx.console
    if clean.success_rate == 0:  # (an untrained agent: a table of zeros says nothing)
        from robustcheck.agents.sb3 import vecnormalize_hint

        # (a zip trained behind VecNormalize, given raw observations, fails the same way)
        hint = vecnormalize_hint(loaded.meta)
        console.print(
            f"No clean episode succeeded: {loaded.name} does not solve {goal.label}, so the "
            "attacks have nothing to take away; train it further before testing robustness"
            + (f" ({hint})." if hint else ".")
        )
    critic = next((r.critic for row in table.values() for _, r in row if r.critic), None)
    if critic:  # (only when an SA attack ran)
        console.print(f"SA attacks used the {critic}.")
    if goal.dense or not goal.uses_threshold:
        console.print(f"The metric's reward: {goal.reward_note}.", markup=False, highlight=False)
    return certs
