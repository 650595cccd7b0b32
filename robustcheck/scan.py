"""``robustcheck scan``: an agent × every attack of the paper × ε values → the paper's table."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from robustcheck.attacks import Attack, NoAttack
from robustcheck.attacks.kinds import paper_attack_set as paper_attacks
from robustcheck.errors import UsageError
from robustcheck.evaluation import Result, check_compatible, evaluate


def parse_eps_list(text: str) -> list[float]:
    """``"0.05,0.1"`` → ``[0.05, 0.1]`` (validated: finite, ≥ 0)."""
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


def scan(
    agent: Any,
    env_id: str,
    eps_values: list[float],
    *,
    target: str = "state",
    space: str = "norm",
    attacks: list[Attack] | None = None,
    episodes: int = 10,
    seeds: list[int] | None = None,
    workers: int | None = None,
    device: str = "cpu",
    on_result: Callable[[Result], None] | None = None,
) -> tuple[Result, dict[float, list[tuple[str, Result]]]]:
    """Clean result and, per ε, ``(column, result)`` for each attack."""
    seeds = seeds or [0]
    kw: dict[str, Any] = dict(episodes=episodes, seeds=seeds, workers=workers, device=device)
    clean = evaluate(agent, env_id, NoAttack(), **kw)
    if on_result:
        on_result(clean)
    table: dict[float, list[tuple[str, Result]]] = {}
    for eps in eps_values:
        if attacks:
            cols = [(str(a), a) for a in attacks]
        else:
            cols = paper_attacks(eps, target, space, agent.q is not None)
        row = []
        for label, atk in cols:
            r = evaluate(agent, env_id, atk, **kw)
            row.append((label, r))
            if on_result:
                on_result(r)
        table[eps] = row
    return clean, table


def run_scan(args: argparse.Namespace, console: Any, progress: Callable[[], Any]) -> int:
    """The CLI command: evaluate, print the table, write JSON/PNG if asked."""
    import os

    from rich.table import Table

    from robustcheck.attacks import parse
    from robustcheck.envs import check_env_id
    from robustcheck.zoo import load_agent_with_meta

    if args.zoo:
        os.environ["ROBUSTCHECK_ZOO"] = args.zoo
    eps_values = parse_eps_list(args.eps)
    attacks = [parse(a) for a in args.attack] if args.attack else None
    if args.episodes < 1:
        raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
    for path in (args.json_path, args.plot_path):
        if path and not Path(path).parent.exists():
            raise UsageError(f"cannot write {path}: directory {Path(path).parent} does not exist")
    agent, meta = load_agent_with_meta(args.agent)
    env_id = check_env_id(args.env or meta["env_id"])
    check_compatible(agent, env_id)  # before the progress bar: an error is one clean line
    has_critic = agent.q is not None
    n_cols = len(attacks) if attacks else len(paper_attacks(0.1, "state", "norm", has_critic))
    total = (1 + n_cols * len(eps_values)) * args.episodes * len(args.seeds)
    with progress() as bar:
        task = bar.add_task(f"scan {meta['name']}", total=total, info="")

        def done(r: Result) -> None:
            bar.advance(task, r.returns.size)
            bar.update(task, info=f"{r.attack}: {r.mean:.2f}")

        clean, table = scan(
            agent,
            env_id,
            eps_values,
            target=args.target,
            space=args.space,
            attacks=attacks,
            episodes=args.episodes,
            seeds=args.seeds,
            workers=args.workers or None,
            device=args.device,
            on_result=done,
        )
    space_note = (
        f"ε in the {'normalised input' if args.space == 'norm' else 'raw observation'} space"
    )
    t = Table(
        title=f"{meta['name']} on {env_id}: discounted return (γ=0.98, max 31.8), "
        f"target={args.target}, {space_note}, {len(args.seeds)} seed(s) × {args.episodes} episodes"
    )
    t.add_column("ε")
    t.add_column("Nature")
    first = next(iter(table.values()))
    for label, _ in first:
        t.add_column(label)
    for eps, row in table.items():
        worst = min(r.mean for _, r in row)
        cells = []
        for _, r in row:
            cell = f"{r.mean:.2f} ± {r.std:.2f}"
            cells.append(f"[bold red]{cell}[/]" if r.mean == worst else cell)
        t.add_row(f"{eps:g}", f"{clean.mean:.2f} ± {clean.std:.2f}", *cells)
    from rich.console import Console

    Console(width=max(200, console.width)).print(t)
    if has_critic and meta.get("critic"):
        console.print(f"SA attacks used the {meta['critic']}.")
    if args.json_path:
        doc = {
            "agent": meta["name"],
            "agent_sha256": meta.get("sha256"),
            "env_id": env_id,
            "space": args.space,
            "target": args.target,
            "clean": clean.to_dict(),
            "attacks": {
                f"{eps:g}": [{"column": label, **r.to_dict()} for label, r in row]
                for eps, row in table.items()
            },
        }
        from robustcheck.checkpoint import atomic_write_bytes

        atomic_write_bytes(args.json_path, json.dumps(doc, indent=1).encode())
        console.print(f"wrote {args.json_path}")
    if args.plot_path:
        plot_scan(args.plot_path, clean, table, title=f"{meta['name']} on {env_id} ({space_note})")
        console.print(f"wrote {args.plot_path}")
    return 0


def plot_scan(
    path: str, clean: Result, table: dict[float, list[tuple[str, Result]]], title: str
) -> None:
    """PNG: return against ε for each attack (shaded: ±std), clean return as a dashed line;
    with a single ε, a bar per attack instead."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = sorted(table)
    labels = [label for label, _ in table[eps[0]]]
    fig, ax = plt.subplots(figsize=(8, 5))
    if len(eps) == 1:
        row = table[eps[0]]
        names = ["Nature (clean)", *labels]
        means = [clean.mean, *(r.mean for _, r in row)]
        stds = [clean.std, *(r.std for _, r in row)]
        worst = min(means[1:])
        colors = ["0.6"] + ["tab:red" if m == worst else "tab:blue" for m in means[1:]]
        ax.barh(names[::-1], means[::-1], xerr=stds[::-1], color=colors[::-1], capsize=3)
        for y, (m, sd) in enumerate(zip(means[::-1], stds[::-1])):
            ax.text(m + sd + 0.3, y, f"{m:.2f}", va="center", fontsize=8)
        ax.set_xlabel(f"discounted return at ε = {eps[0]:g} (max 31.8)")
        ax.set_xlim(0, 33)
        ax.set_title(title, fontsize=10)
        fig.tight_layout()
        _save_png(fig, path)
        return
    for i, label in enumerate(labels):
        means = [table[e][i][1].mean for e in eps]
        stds = [table[e][i][1].std for e in eps]
        (line,) = ax.plot(eps, means, marker="o", label=label)
        lo = [m - s for m, s in zip(means, stds)]
        hi = [m + s for m, s in zip(means, stds)]
        ax.fill_between(eps, lo, hi, alpha=0.12, color=line.get_color())
    ax.axhline(clean.mean, ls="--", color="k", label="Nature (clean)")
    ax.set_xlabel("ε")
    ax.set_ylabel("discounted return")
    ax.set_ylim(bottom=0)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    _save_png(fig, path)


def _save_png(fig: Any, path: str) -> None:
    from io import BytesIO

    import matplotlib.pyplot as plt

    from robustcheck.checkpoint import atomic_write_bytes

    buf = BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
