"""``robustcheck reproduce``: the paper's protocol for one task and algorithm — train one
agent per seed, scan each (10 test episodes per trained seed), report mean ± std over
the seeds' means per attack column.

Every step is a command that could be run by hand (collect, train, scan); trainings
resume, so an interrupted reproduction continues where it stopped.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from robustcheck.errors import UsageError


def reproduce(args: argparse.Namespace, console: Any, progress: Any) -> int:
    """Run the protocol; print the table; write ``<out-dir>/reproduce.json``."""
    from rich.table import Table

    from robustcheck.algos import get_algorithm
    from robustcheck.algos.common import TrainConfig, train
    from robustcheck.checkpoint import load_agent_file
    from robustcheck.data.collect import collect
    from robustcheck.data.dataset import Transitions, load_dataset, save_dataset
    from robustcheck.envs import check_env_id
    from robustcheck.scan import scan

    env_id = check_env_id(args.env)
    algo = get_algorithm(args.algo)
    if not args.seeds:
        raise UsageError("--seeds needs at least one training seed")
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    data_dir = out_dir / f"data-{env_id}-s{args.data_seed}"
    frac = 0.0 if env_id == "FetchReach-v4" else 0.1
    if not data_dir.exists():
        eps = collect(env_id, args.data_episodes, expert_fraction=frac, seed=args.data_seed)
        recipe = {
            "env_id": env_id,
            "episodes": args.data_episodes,
            "expert_fraction": frac,
            "seed": args.data_seed,
            "policy": "random" if frac == 0 else f"mixed{frac:g}",
        }
        save_dataset(data_dir, eps, env_id, recipe=recipe)
        data: Transitions = Transitions.from_episodes(eps)
    else:
        data = load_dataset(data_dir, env_id)
    per_seed: dict[int, dict[str, float]] = {}
    for seed in args.seeds:
        ckpt = out_dir / f"{args.algo}-seed{seed}.safetensors"
        cfg = TrainConfig(
            epochs=args.epochs,
            cycles=args.cycles,
            batches=args.batches,
            batch_size=args.batch_size,
            seed=seed,
            eval_critic_updates=args.eval_critic_updates,
            patience=args.patience,
            min_epochs=args.min_epochs,
            eval_episodes=args.eval_episodes,
        )
        state = ckpt.with_name(ckpt.name + ".state")
        done = ckpt.exists() and not state.exists()
        if not done:
            with progress() as bar:
                task = bar.add_task(f"train {args.algo} seed {seed}", total=cfg.epochs, info="")

                def tick(done: int, total: int, row: dict[str, float], task: Any = task) -> None:
                    bar.update(task, completed=done, info=f"return {row['eval_return']:.2f}")

                train(
                    algo,
                    data,
                    env_id,
                    cfg,
                    out=ckpt,
                    resume=state.exists(),
                    meta={"dataset": {"path": str(data_dir)}},
                    progress=tick,
                )
            state.unlink(missing_ok=True)  # finished: the checkpoint is final
        agent, _ = load_agent_file(ckpt)
        clean, table = scan(agent, env_id, [args.eps], episodes=args.episodes, seeds=[0])
        per_seed[seed] = {"Nature": clean.mean, **{c: r.mean for c, r in table[args.eps]}}
        console.print(f"seed {seed}: clean {clean.mean:.2f}")
    cols = list(next(iter(per_seed.values())))
    summary = {
        c: {
            "mean": float(np.mean([v[c] for v in per_seed.values()])),
            "std": float(np.std([v[c] for v in per_seed.values()])),
        }
        for c in cols
    }
    paper = paper_row(env_id, args.algo, args.eps)
    t = Table(
        title=f"{args.algo} on {env_id}: mean ± std over {len(per_seed)} trained seeds "
        f"(ε = {args.eps:g}, state, normalised; {args.episodes} test episodes per seed)"
    )
    for col in ("attack", "ours", "paper"):
        t.add_column(col, justify="left" if col == "attack" else "right")
    for c in cols:
        ours = f"{summary[c]['mean']:.2f} ± {summary[c]['std']:.2f}"
        t.add_row(c, ours, f"{paper[c]:.2f}" if c in paper else "—")
    console.print(t)
    doc = {
        "env_id": env_id,
        "algo": args.algo,
        "seeds": args.seeds,
        "eps": args.eps,
        "train": {
            "epochs": args.epochs,
            "cycles": args.cycles,
            "batches": args.batches,
            "patience": args.patience,
        },
        "per_seed": {str(k): v for k, v in per_seed.items()},
        "summary": summary,
        "paper": paper,
    }
    (out_dir / "reproduce.json").write_text(json.dumps(doc, indent=1))
    console.print(f"wrote {out_dir / 'reproduce.json'}")
    return 0


def paper_row(env_id: str, algo: str, eps: float) -> dict[str, float]:
    """The paper's numbers for this task and algorithm by column (Table 1, or Table 2 for
    SimSR agents), at the paper's ε = 0.1 only; empty when the paper has none."""
    from robustcheck.results import paper_numbers

    if abs(eps - 0.1) > 1e-12:
        return {}
    doc = paper_numbers()
    table = "table2" if algo.endswith("-simsr") else "table1"
    values = doc.get(table, {}).get(f"{env_id}/{algo}")
    return dict(zip(doc[f"{table}_columns"], values, strict=True)) if values else {}
