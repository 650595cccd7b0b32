"""PNG plots of scans, trainings and fixes (matplotlib, the ``plot`` extra).

Every plot is written atomically: a killed run never leaves half a PNG.
"""

from __future__ import annotations

import textwrap
from io import BytesIO
from pathlib import Path
from typing import TYPE_CHECKING, Any

from robustcheck.checkpoint import atomic_write_bytes
from robustcheck.errors import UsageError

if TYPE_CHECKING:
    from robustcheck.algos.rows import EpochRow
    from robustcheck.fix import FixOutcome
    from robustcheck.result import Result


def can_plot() -> bool:
    """Whether matplotlib is installed (the ``plot`` extra; its pyplot is not imported)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def pyplot() -> Any:
    """matplotlib's pyplot on the file-only Agg backend, or a clear error without it."""
    try:
        import matplotlib
    except ImportError:
        raise UsageError(
            "plots need matplotlib: pip install 'pytest-robustcheck[plot]' (or drop --plot)"
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig: Any, path: str | Path) -> None:
    """Write ``fig`` as a PNG at ``path`` (atomically) and close it."""
    plt = pyplot()
    buf = BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def plot_scan(
    path: str | Path, clean: Result, table: dict[float, list[tuple[str, Result]]], title: str
) -> None:
    """Return against ε for each attack (shaded: ±std), clean return as a dashed line;
    with a single ε, a bar per attack instead."""
    plt = pyplot()
    eps = sorted(table)
    labels = [label for label, _ in table[eps[0]]]
    fig, ax = plt.subplots(figsize=(8, 5))
    top = clean.max_return  # (the env's largest attainable return, not Fetch's 31.8)
    if len(eps) == 1:
        row = table[eps[0]]
        names = ["Nature (clean)", *labels]
        means = [clean.mean, *(r.mean for _, r in row)]
        stds = [clean.std, *(r.std for _, r in row)]
        worst = min(means[1:])
        colors = ["0.6"] + ["tab:red" if m == worst else "tab:blue" for m in means[1:]]
        ax.barh(names[::-1], means[::-1], xerr=stds[::-1], color=colors[::-1], capsize=3)
        for y, (m, sd) in enumerate(zip(means[::-1], stds[::-1])):
            ax.text(m + sd + top / 100, y, f"{m:.2f}", va="center", fontsize=8)
        ax.set_xlabel(f"discounted return at ε = {eps[0]:g} (max {top:.1f})")
        ax.set_xlim(0, top * 1.04)
    else:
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
        ax.legend(fontsize=8, ncol=2)
    ax.set_title(textwrap.fill(title, 85), fontsize=10)  # (names and notes run long)
    fig.tight_layout()
    save_png(fig, path)


def plot_training(
    path: str | Path,
    log: list[EpochRow],
    selected: int | None,
    algo: str,
    env_id: str,
    max_return: float,
) -> None:
    """The clean evaluation return after each epoch, the kept epoch marked (epochs counted
    from 1, as the progress bar counts them); ``max_return``: the env's attainable return."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot([r.epoch + 1 for r in log], [r.eval_return for r in log], marker=".")
    if selected is not None:
        ax.axvline(selected + 1, color="0.5", ls=":", label=f"kept epoch {selected + 1}")
        ax.legend(fontsize=8)
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"clean evaluation return (max {max_return:.1f})")
    ax.set_ylim(0, max_return * 1.04)
    ax.set_title(f"robustcheck train {algo} on {env_id}", fontsize=10)
    fig.tight_layout()
    save_png(fig, path)


def plot_fix(path: str | Path, o: FixOutcome) -> None:
    """Clean and attacked returns per epoch, one panel per stage the fix ran (fine-tuning,
    and training from scratch when that ran too; epoch 0: the input), thresholds dashed,
    each stage's best epoch marked. Where epochs were chosen on held-out seeds, the input's
    point (measured on the verdict's seeds) stands apart from the epochs' lines."""
    from robustcheck.fix.outcome import FROM_SCRATCH  # (the fix's modules: only when plotting one)
    from robustcheck.options import seeds_text

    plt = pyplot()
    # (outcomes written before stages kept their logs: the kept stage's log alone)
    panels: list[tuple[str | None, list[EpochRow], int | None]]
    panels = [(s.stage, s.log, s.selected_epoch) for s in o.stages if s.log] or [
        (o.stage, o.log, o.selected_epoch)
    ]
    top = o.max_return
    fig, axes = plt.subplots(
        1, len(panels), figsize=(6.5 * len(panels) + 1.5, 5), sharey=True, squeeze=False
    )
    for ax, (stage, log, selected) in zip(axes[0], panels, strict=True):
        # a from-scratch run has no evaluations before its schedule settles (left out)
        rows = [(i + 1, row) for i, row in enumerate(log) if row.eval_return is not None]
        x = [0] + [i for i, _ in rows]
        series = [("clean", o.before[0].mean, [r.eval_return for _, r in rows], o.clean_floor)]
        series += [
            (str(c.attack), c.mean, [r.req_returns[i] for _, r in rows], c.min_return)
            for i, c in enumerate(o.before[1:])
        ]
        for label, start, returns, thr in series:
            if o.select_seeds:
                # epochs were measured on the selection seeds, the input (epoch 0) on the
                # verdict's: a hollow point, not joined to them, so no line mixes the two
                (line,) = ax.plot(x[1:], returns, marker="o", label=label)
                ax.plot([0], [start], marker="o", mfc="none", ls="", color=line.get_color())
            else:
                (line,) = ax.plot(x, [start, *returns], marker="o", label=label)
            if thr is not None:
                ax.axhline(thr, ls="--", lw=0.8, color=line.get_color())
        ax.plot([], [], ls="--", lw=0.8, color="0.4", label="threshold (clean: its floor)")
        if o.select_seeds:
            ax.plot(
                [],
                [],
                marker="o",
                mfc="none",
                ls="",
                color="0.4",
                label="the input, on the verdict's seeds",
            )
        if selected is not None:
            kept = stage == o.stage and o.out is not None
            mark = "kept epoch" if kept else "its best epoch (not kept)"
            ax.axvline(selected + 1, color="0.5", lw=0.8, ls=":", label=mark)
        trained = "training epoch, from scratch" if stage == FROM_SCRATCH else "fine-tuning epoch"
        ax.set_xlabel(f"{trained} (0: the input agent)")
        ax.set_ylim(0, top * 1.04)
        ax.xaxis.get_major_locator().set_params(integer=True)  # (epochs)
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel(f"discounted return (max {top:.1f})")
    chosen = f"; epochs chosen on seeds {seeds_text(o.select_seeds)}" if o.select_seeds else ""
    how = f"\nverdict on {o.protocol}{chosen}" if o.protocol else ""
    fig.suptitle(f"robustcheck fix {o.agent}: {o.status} ({o.defense}){how}", fontsize=10)
    fig.tight_layout()
    save_png(fig, path)
