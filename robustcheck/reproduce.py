"""The paper's protocol for one task and algorithm: train one agent per seed, scan each
(10 test episodes per trained seed), and report mean ± std over the seeds' means per
attack column.

Every step is a command that could be run by hand (collect, train, scan); trainings
resume, so an interrupted reproduction continues where it stopped.
"""

from __future__ import annotations

import json
import math
import shlex
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from robustcheck.algos import TrainConfig
from robustcheck.algos.callbacks import Progress, default_callbacks
from robustcheck.algos.checkpointer import Checkpointer, settings_diff
from robustcheck.algos.rows import EpochRow
from robustcheck.algos.simsr import with_default_scale
from robustcheck.algos.training import train
from robustcheck.checkpoint import load_agent_file
from robustcheck.data.collect import (
    check_expert_exploration,
    check_expert_share,
    collect,
    recipe,
)
from robustcheck.data.dataset import Transitions, dataset_info, load_dataset, save_dataset
from robustcheck.defenses.registry import get_algorithm
from robustcheck.envs import EnvLike, check_env_id, check_env_kwargs, goal_task
from robustcheck.errors import UsageError
from robustcheck.paths import check_writable
from robustcheck.scan import scan
from robustcheck.zoo import Zoo

EpochHook = Callable[[int, int, int, EpochRow], None]
"""``(seed, epochs done, total epochs, log row)``: called after each training epoch."""


@dataclass(frozen=True)
class Protocol:
    """What one reproduction runs (every field changes the numbers it reports)."""

    env_id: str
    """The Fetch task."""
    algo: str
    """The algorithm, as ``robustcheck train --algo`` names it."""
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Training seeds, one agent each (the paper: 5)."""
    eps: float = 0.1
    """Attack ε of the scan (state, normalised)."""
    episodes: int = 10
    """Test episodes per trained seed (evaluation seed 0)."""
    data_episodes: int = 2000
    """Episodes of the shared dataset."""
    data_seed: int = 0
    """Seed of the shared dataset."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """Training settings; its ``seed`` is replaced by each training seed."""
    expert_share: float | None = None
    """Share of scripted-expert episodes in the data; ``None``: the paper's (none on
    FetchReach, 10 % otherwise). Other shares are data recipes to try (issue 20)."""
    expert_noise: float = 0.0
    """Gaussian noise std on the expert's actions (``collect --expert-noise``)."""
    expert_random: float = 0.0
    """Per-step probability of a random action instead of the expert's
    (``collect --expert-random``)."""
    env_kwargs: dict[str, Any] | None = None
    """``gym.make`` kwargs of the env beyond the registered ones (``{"continuing_task":
    false}``): the data, the trainings and the scans all run on the env made with them."""

    def __post_init__(self) -> None:
        check_env_id(self.env_id)
        kwargs = check_env_kwargs(self.env_kwargs) if self.env_kwargs is not None else None
        object.__setattr__(self, "env_kwargs", kwargs or None)
        if not math.isfinite(self.eps) or self.eps < 0:
            raise UsageError(f"--eps must be a finite number ≥ 0, got {self.eps} (ε)")
        if not self.seeds:
            raise UsageError("a reproduction needs at least one training seed")
        if any(s < 0 for s in self.seeds):
            raise UsageError(f"training seeds must be ≥ 0, got {list(self.seeds)}")
        if self.episodes < 1 or self.data_episodes < 1:
            raise UsageError("a reproduction needs at least one test and one data episode")
        share = self.expert_share
        if share is not None and not (math.isfinite(share) and 0.0 <= share <= 1.0):
            raise UsageError(f"--expert-fraction must be in [0, 1], got {share}")
        check_expert_exploration(self.expert_fraction, self.expert_noise, self.expert_random)
        # (refused here, before the out-dir is made)
        check_expert_share(self.env_id, self.expert_fraction, self.data_episodes, "--data-episodes")

    @property
    def env(self) -> EnvLike:
        """The env every step runs on: the id, or its task made with :attr:`env_kwargs`."""
        return goal_task(self.env_id, self.env_kwargs) if self.env_kwargs else self.env_id

    @property
    def expert_fraction(self) -> float:
        """The data's expert share: ``expert_share``, else the paper's (random only on
        FetchReach, 10 % expert episodes otherwise)."""
        if self.expert_share is not None:
            return self.expert_share
        return paper_expert_fraction(self.env_id)


def paper_expert_fraction(env_id: str) -> float:
    """The paper's share of scripted-expert episodes in the data: none on FetchReach
    (random data, as GoFAR's), 10 % on the object tasks; none on an env without a
    scripted expert (any other goal env: random data)."""
    from robustcheck.data.experts import EXPERTS

    return 0.1 if env_id in EXPERTS and env_id != "FetchReach-v4" else 0.0


def recipe_suffix(env_id: str, share: float, noise: float = 0.0, rand: float = 0.0) -> str:
    """How names say a data recipe other than the paper's (seed groups ``<algo><suffix>
    -seed<k>``, reproduce's data directories): ``""`` for the paper's share with a
    noiseless expert, else ``-e<share>`` and ``-n<noise>``/``-r<random>`` where used.

    Example:
        >>> recipe_suffix("FetchPush-v4", 0.1), recipe_suffix("FetchPush-v4", 0.3, 0.2, 0.3)
        ('', '-e0.3-n0.2-r0.3')
    """
    if share == paper_expert_fraction(env_id) and not (noise or rand):
        return ""
    return f"-e{share:g}" + (f"-n{noise:g}" if noise else "") + (f"-r{rand:g}" if rand else "")


@dataclass
class Reproduction:
    """What :func:`reproduce` measured: each trained seed's scan and their summary."""

    protocol: Protocol
    per_seed: dict[int, dict[str, float]]
    """Per training seed: the mean return per column (``Nature`` first)."""
    paper: dict[str, float]
    """The paper's numbers per column, where it has them."""

    @property
    def summary(self) -> dict[str, dict[str, float]]:
        """Per column: mean and std over the trained seeds' means (the paper's ±)."""
        cols = list(next(iter(self.per_seed.values())))
        return {
            c: {
                "mean": float(np.mean([v[c] for v in self.per_seed.values()])),
                "std": float(np.std([v[c] for v in self.per_seed.values()])),
            }
            for c in cols
        }

    def to_dict(self) -> dict[str, Any]:
        """What ``reproduce.json`` holds."""
        p = self.protocol
        return {
            "env_id": p.env_id,
            **({"env_kwargs": p.env_kwargs} if p.env_kwargs else {}),
            "algo": p.algo,
            "seeds": list(p.seeds),
            "eps": p.eps,
            "data": {
                "episodes": p.data_episodes,
                "expert_fraction": p.expert_fraction,
                "expert_noise": p.expert_noise,
                "expert_random": p.expert_random,
                "seed": p.data_seed,
            },
            "train": {
                "epochs": p.train.epochs,
                "cycles": p.train.cycles,
                "batches": p.train.batches,
                "patience": p.train.patience,
            },
            "per_seed": {str(k): v for k, v in self.per_seed.items()},
            "summary": self.summary,
            "paper": self.paper,
        }


def collect_command(p: Protocol, data_dir: Path) -> str:
    """The ``robustcheck collect`` command that makes the protocol's dataset (collection
    is a pure function of its recipe: the same data as the one made inside reproduce)."""
    explore = "".join(
        [f" --expert-noise {p.expert_noise:g}" if p.expert_noise else "",
         f" --expert-random {p.expert_random:g}" if p.expert_random else ""]
    )  # fmt: skip
    kwargs = f" --env-kwargs {shlex.quote(json.dumps(p.env_kwargs))}" if p.env_kwargs else ""
    return (
        f"robustcheck collect --env {p.env_id}{kwargs} --episodes {p.data_episodes} "
        f"--expert-fraction {p.expert_fraction:g}{explore} --seed {p.data_seed} --out {data_dir}"
    )


def _check_finished(ckpt: Path, algo: str, cfg: TrainConfig) -> None:
    """Refuse a finished checkpoint of this seed trained with another algorithm or other
    settings (a changed ``--epochs`` too: a finished run does not continue): reusing it
    would report an agent of another recipe under this one."""
    if not ckpt.exists() or ckpt.with_name(ckpt.name + ".state").exists():
        return  # nothing there, or unfinished (its resume checks the settings itself)
    _, meta = load_agent_file(ckpt)
    diff = settings_diff(meta.get("train") or {}, cfg)
    if meta.get("algo") not in (None, algo):
        diff = ", ".join(filter(None, [f"algo {meta['algo']!r} → {algo!r}", diff]))
    if diff:
        raise UsageError(
            f"{ckpt} was trained with other settings ({diff}): choose another --out-dir, or "
            "delete it to train this seed again"
        )


def shared_dataset(p: Protocol, out_dir: Path) -> tuple[Path, Transitions]:
    """The one dataset every seed trains on (collected once, then reused)."""
    share = recipe_suffix(p.env_id, p.expert_fraction, p.expert_noise, p.expert_random)
    data_dir = out_dir / f"data-{p.env_id}{share}-s{p.data_seed}"
    how = recipe(p.env_id, p.data_episodes, p.expert_fraction, p.data_seed,
                 collect_command(p, data_dir), env_kwargs=p.env_kwargs,
                 expert_noise=p.expert_noise, expert_random=p.expert_random)  # fmt: skip
    if data_dir.exists():
        had = dataset_info(data_dir).get("robustcheck_recipe") or {}
        keys = ("episodes", "expert_fraction", "seed", "expert_noise", "expert_random",
                "env_kwargs")  # fmt: skip
        if had and any(had.get(k, 0.0) != how.get(k, 0.0) for k in keys):
            raise UsageError(
                f"{data_dir} holds another dataset ({', '.join(f'{k} {had.get(k)}' for k in keys)})"
                ": choose another --out-dir, or the settings it was made with"
            )
        return data_dir, load_dataset(data_dir, p.env)
    eps = collect(p.env, p.data_episodes, expert_fraction=p.expert_fraction, seed=p.data_seed,
                  expert_noise=p.expert_noise, expert_random=p.expert_random)  # fmt: skip
    save_dataset(data_dir, eps, p.env, recipe=how)
    return data_dir, Transitions.from_episodes(eps)


def reproduce(
    p: Protocol,
    out_dir: str | Path,
    *,
    zoo: Zoo | None = None,
    on_epoch: EpochHook | None = None,
    on_seed: Callable[[int, float], None] | None = None,
    command: str | None = None,
) -> Reproduction:
    """Train (or resume, or reuse) one agent per seed in ``out_dir`` and scan each; the
    result is also written to ``<out_dir>/reproduce.json``. ``zoo`` provides the paper's
    numbers (default :meth:`Zoo.discover`). ``command`` (the ``robustcheck reproduce``
    line) is recorded in each checkpoint, and the dataset's recipe in each, so ``zoo add``
    of a trained seed names the commands that made it."""
    out = check_writable(out_dir, "--out-dir", directory=True)
    algo = get_algorithm(p.algo)
    out.mkdir(parents=True, exist_ok=True)
    extra = with_default_scale(p.algo, p.train.extra, p.train.gamma)
    cfgs = {seed: replace(p.train, seed=seed, extra=extra) for seed in p.seeds}
    for seed, cfg in cfgs.items():  # a finished seed is reused only if it is this recipe
        _check_finished(out / f"{p.algo}-seed{seed}.safetensors", p.algo, cfg)
    data_dir, data = shared_dataset(p, out)
    per_seed: dict[int, dict[str, float]] = {}
    for seed in p.seeds:
        ckpt = out / f"{p.algo}-seed{seed}.safetensors"
        state = ckpt.with_name(ckpt.name + ".state")
        if not (ckpt.exists() and not state.exists()):  # not finished yet
            cfg = cfgs[seed]

            def tick(done: int, total: int, row: EpochRow, seed: int = seed) -> None:
                if on_epoch:
                    on_epoch(seed, done, total, row)

            train(
                algo,
                data,
                p.env,
                cfg,
                callbacks=default_callbacks(p.env, cfg, Progress(tick)),
                checkpoint=Checkpointer(
                    ckpt, meta=_seed_meta(data_dir, ckpt, command), resume=state.exists()
                ),
            )
            state.unlink(missing_ok=True)  # finished: the checkpoint is final
        agent, _ = load_agent_file(ckpt)
        clean, table = scan(agent, p.env, [p.eps], episodes=p.episodes, seeds=[0])
        per_seed[seed] = {"Nature": clean.mean, **{c: r.mean for c, r in table[p.eps]}}
        if on_seed:
            on_seed(seed, clean.mean)
    result = Reproduction(p, per_seed, paper_row(zoo or Zoo.discover(), p.env_id, p.algo, p.eps))
    (out / "reproduce.json").write_text(json.dumps(result.to_dict(), indent=1))
    return result


def _seed_meta(data_dir: Path, ckpt: Path, command: str | None) -> dict[str, Any]:
    """What a trained seed's checkpoint records beyond its training: its dataset (path and
    recipe, with the collect command) and the reproduce command that trained it."""
    meta: dict[str, Any] = {
        "dataset": {"path": str(data_dir), "recipe": dataset_info(data_dir)["robustcheck_recipe"]}
    }
    if command:
        meta["command"] = f"{command}  (this agent: {ckpt.name} there)"
    return meta


def paper_row(zoo: Zoo, env_id: str, algo: str, eps: float) -> dict[str, float]:
    """The paper's numbers for this task and algorithm by column (Table 1, or Table 2 for
    SimSR agents), at the paper's ε = 0.1 only; empty when the paper has none."""
    if abs(eps - 0.1) > 1e-12:
        return {}
    doc = zoo.paper_numbers()
    table = "table2" if algo.endswith("-simsr") else "table1"
    values = doc.get(table, {}).get(f"{env_id}/{algo}")
    return dict(zip(doc[f"{table}_columns"], values, strict=True)) if values else {}
