"""The one offline training loop every algorithm shares.

``epochs × cycles × batches`` minibatch updates (GoFAR's schedule: 100 × 20 × 20, batch
512), a target-network soft update per cycle, a clean evaluation after each epoch, a
CSV/JSON log, and an atomic checkpoint + resume state after each epoch. Algorithms only
say how one minibatch updates the networks (:class:`Algorithm`).
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from robustcheck import seeding
from robustcheck.agent import GCAgent
from robustcheck.checkpoint import load_tensors, save_agent, save_tensors
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import Batch, HERSampler
from robustcheck.errors import UsageError


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of offline training (defaults: the paper's table and GoFAR's)."""

    epochs: int = 100
    """Training epochs (each ends with a clean evaluation and a checkpoint)."""
    cycles: int = 20
    """Cycles per epoch; each ends with a soft update of the target networks."""
    batches: int = 20
    """Minibatch updates per cycle."""
    batch_size: int = 512
    """Transitions per minibatch."""
    lr_actor: float | None = None
    """Adam learning rate of the actor (and encoder); ``None``: the algorithm's default
    (GoFAR's code: 1e-3 for DDPG and GoFAR, 5e-4 for GCSL)."""
    lr_critic: float | None = None
    """Adam learning rate of the critic or value; ``None``: the algorithm's default."""
    gamma: float = 0.98
    """Discount factor."""
    polyak: float = 0.95
    """Target networks: ``θ' ← polyak·θ' + (1 − polyak)·θ`` once per cycle."""
    relabel: float | None = None
    """HER relabelling probability; ``None`` takes the algorithm's default."""
    action_l2: float = 1.0
    """Weight of the actor's action-magnitude penalty (DDPG)."""
    eval_episodes: int = 10
    """Clean evaluation episodes after each epoch."""
    seed: int = 0
    """Seed of weights, minibatch sampling and evaluation."""
    patience: int = 0
    """Early stopping: stop after this many epochs without a better clean evaluation
    return and keep the best epoch's weights (0: run every epoch, keep the last). The
    evaluation uses its own seed (10000 + seed), disjoint from the test seeds."""
    min_epochs: int = 0
    """Early stopping never stops before this many epochs: offline DDPG on the object
    tasks sits at the do-nothing return for its first 10-20 epochs, a plateau that is
    not convergence."""
    eval_critic_updates: int = 8000
    """For algorithms without a Q critic (GCSL, GoFAR): TD updates of the evaluation
    critic Q^π fitted after training, so SA attacks can be run on the agent."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Algorithm-specific settings (e.g. SimSR weight)."""

    def actor_lr(self, default: float) -> float:
        """``lr_actor``, or the algorithm's ``default`` when unset."""
        return default if self.lr_actor is None else self.lr_actor

    def critic_lr(self, default: float) -> float:
        """``lr_critic``, or the algorithm's ``default`` when unset."""
        return default if self.lr_critic is None else self.lr_critic

    def __post_init__(self) -> None:
        for name in ("epochs", "cycles", "batches", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise UsageError(f"--{name.replace('_', '-')} must be at least 1")
        if self.relabel is not None and not 0.0 <= self.relabel <= 1.0:
            raise UsageError(f"--relabel must be in [0, 1], got {self.relabel}")


class Algorithm(Protocol):
    """One offline GCRL algorithm, as the training loop sees it."""

    name: str
    default_relabel: float

    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step on a minibatch; returns scalar losses for the log."""
        ...

    def end_cycle(self) -> None:
        """Called after each cycle (soft target updates)."""
        ...

    def modules(self) -> dict[str, nn.Module]:
        """Every module with state to save for resuming (agent, targets, …)."""
        ...

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser, for resuming."""
        ...


class Wrapper:
    """Base of algorithms composed onto another (SimSR, SCAA): everything not overridden
    is the base algorithm's."""

    base: Algorithm

    def trainer_modules(self) -> dict[str, nn.Module]:
        """The base algorithm's own networks (saved in checkpoints for fine-tuning)."""
        return getattr(self.base, "trainer_modules", dict)()

    def warm_up(self, b: Batch) -> dict[str, float]:
        """The base algorithm's warm-up (fine-tuning) on clean batches, if it has one."""
        step = getattr(self.base, "warm_up", None)
        return step(b) if step is not None else {}

    def end_cycle(self) -> None:
        self.base.end_cycle()

    def modules(self) -> dict[str, nn.Module]:
        return self.base.modules()

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return self.base.optimizers()


def soft_update(target: nn.Module, source: nn.Module, polyak: float) -> None:
    """``θ' ← polyak·θ' + (1 − polyak)·θ``; buffers (normaliser stats) are copied."""
    with torch.no_grad():
        for tp, p in zip(target.parameters(), source.parameters()):
            tp.mul_(polyak).add_(p, alpha=1 - polyak)
        for tb, b in zip(target.buffers(), source.buffers()):
            tb.copy_(b)


def fit_normalizer(agent: GCAgent, data: Transitions, sampler: HERSampler, seed: int) -> None:
    """Normaliser stats: states from every dataset observation, goals from HER-relabelled
    minibatches (the distribution the agent is trained on, as GoFAR's running stats)."""
    s = torch.as_tensor(data.obs.reshape(-1, data.obs.shape[-1]), dtype=torch.float32)
    probe = HERSampler(data, sampler.relabel, seed=seeding.derive(seeding.TRAIN, seed, 1))
    g = torch.cat([probe.sample(4096).g for _ in range(25)])
    agent.fit_normalizer(s, g)


def _trainer_state(algo: Algorithm) -> dict[str, torch.Tensor]:
    """The algorithm's own networks (``trainer_modules``, e.g. GoFAR's value), flattened."""
    mods: dict[str, nn.Module] = getattr(algo, "trainer_modules", dict)()
    return {f"{n}.{k}": v for n, m in mods.items() for k, v in m.state_dict().items()}


def _load_trainer_state(algo: Algorithm, tensors: dict[str, torch.Tensor]) -> bool:
    """Restore ``trainer_modules`` from checkpoint tensors; False if they do not fit."""
    mods: dict[str, nn.Module] = getattr(algo, "trainer_modules", dict)()
    if not mods:
        return False
    try:
        for name, mod in mods.items():
            prefix = name + "."
            mod.load_state_dict(
                {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
            )
    except RuntimeError:
        return False  # another algorithm's networks: fall back to the warm-up
    return True


def _flatten_state(algo: Algorithm) -> dict[str, torch.Tensor]:
    out: dict[str, torch.Tensor] = {}
    for name, mod in algo.modules().items():
        for k, v in mod.state_dict().items():
            out[f"module.{name}.{k}"] = v
    for name, opt in algo.optimizers().items():
        st = opt.state_dict()
        for pid, pstate in st["state"].items():
            for k, v in pstate.items():
                out[f"optim.{name}.{pid}.{k}"] = torch.as_tensor(v)
    out["rng.torch"] = torch.get_rng_state()
    return out


def _restore_state(algo: Algorithm, tensors: dict[str, torch.Tensor]) -> None:
    for name, mod in algo.modules().items():
        prefix = f"module.{name}."
        mod.load_state_dict(
            {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
        )
    for name, opt in algo.optimizers().items():
        st = opt.state_dict()
        prefix = f"optim.{name}."
        for key, v in tensors.items():
            if key.startswith(prefix):
                pid, k = key[len(prefix) :].split(".", 1)
                st["state"].setdefault(int(pid), {})[k] = v.clone()
        opt.load_state_dict(st)
    torch.set_rng_state(tensors["rng.torch"])


@dataclass
class TrainOutcome:
    """What :func:`train` returns: the agent and its per-epoch log."""

    agent: GCAgent
    log: list[dict[str, float]]
    out: Path | None


def train(
    algo_factory: Callable[[GCAgent, TrainConfig], Algorithm],
    data: Transitions,
    env_id: str,
    cfg: TrainConfig,
    *,
    out: str | Path | None = None,
    meta: dict[str, Any] | None = None,
    resume: bool = False,
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
    evaluate_fn: Callable[[GCAgent], dict[str, float]] | None = None,
    init_agent: GCAgent | None = None,
    select: Callable[[dict[str, float]], float] | None = None,
    done: Callable[[dict[str, float]], bool] | None = None,
    warmup_updates: int = 0,
    init_trainer: dict[str, torch.Tensor] | None = None,
) -> TrainOutcome:
    """Train an agent offline on ``data`` with the algorithm ``algo_factory`` builds.

    After every epoch: a clean evaluation (``evaluate_fn``, default
    :func:`robustcheck.evaluation.evaluate` with ``cfg.eval_episodes`` episodes), a log row
    in ``<out>.log.csv``/``.json``, the checkpoint at ``out`` and the resume state at
    ``<out>.state`` — all written atomically. ``resume`` continues from that state and
    gives the same weights as an uninterrupted run.
    """
    torch.manual_seed(seeding.derive(seeding.TRAIN, cfg.seed, 0))
    obs_dim, goal_dim, action_dim = data.obs.shape[-1], data.g.shape[-1], data.actions.shape[-1]
    trains_critic = bool(getattr(algo_factory, "trains_critic", True))
    default_relabel = getattr(algo_factory, "default_relabel", 0.5)
    relabel = default_relabel if cfg.relabel is None else cfg.relabel
    sampler = HERSampler(data, relabel, seed=seeding.derive(seeding.TRAIN, cfg.seed, 2))
    if init_agent is not None:
        agent = _warm_copy(init_agent, obs_dim, goal_dim, action_dim)
    else:
        agent = GCAgent(obs_dim, goal_dim, action_dim, critic=trains_critic)
        # Stats first: algorithms copy the agent into target networks when they are built.
        fit_normalizer(agent, data, sampler, cfg.seed)
    algo = algo_factory(agent, cfg)
    if init_trainer and _load_trainer_state(algo, init_trainer):
        warmup_updates = 0  # the trainer's own networks come with the agent
    keep_best = bool(cfg.patience) or select is not None
    score = select or (lambda row: row.get("eval_return", -float("inf")))
    out_path = Path(out) if out is not None else None
    state_path = out_path.with_name(out_path.name + ".state") if out_path else None
    log: list[dict[str, float]] = []
    start_epoch = 0
    best: dict[str, Any] = {"epoch": -1, "return": -float("inf"), "weights": None}
    if resume:
        if state_path is None or not state_path.exists():
            raise UsageError(
                f"nothing to resume: {state_path} does not exist (train without --resume)"
            )
        tensors, st = load_tensors(state_path)
        _check_resumable(st, state_path, algo.name, cfg, data)
        _restore_state(algo, tensors)
        sampler.set_state(st["sampler"])
        start_epoch, log = int(st["epoch"]) + 1, st["log"]
        warmup_updates = 0  # done before the first epoch was saved
        if "best_epoch" in st:
            weights = {k[5:]: v for k, v in tensors.items() if k.startswith("best.")}
            best = {"epoch": st["best_epoch"], "return": st["best_return"], "weights": weights}
    if evaluate_fn is None:
        evaluate_fn = _default_eval(env_id, cfg)
    meta = {
        "env_id": env_id,
        "algo": algo.name,
        "train": asdict(cfg),
        "critic": f"{algo.name} critic" if trains_critic else None,
        **(meta or {}),
    }
    warm_up = getattr(algo, "warm_up", None)
    if warmup_updates and warm_up is not None:
        for _ in range(warmup_updates):
            warm_up(sampler.sample(cfg.batch_size))
        algo.end_cycle()
    # a resumed run that had already stopped (plateau, or requirements met) only finishes
    finished = bool(log) and (
        _plateau(cfg, start_epoch - 1, best["epoch"]) or (done is not None and done(log[-1]))
    )
    for epoch in range(start_epoch, cfg.epochs):
        if finished:
            break
        t0 = time.perf_counter()
        sums: dict[str, float] = {}
        for _ in range(cfg.cycles):
            for _ in range(cfg.batches):
                for k, v in algo.update(sampler.sample(cfg.batch_size)).items():
                    sums[k] = sums.get(k, 0.0) + v
            algo.end_cycle()
        n_updates = cfg.cycles * cfg.batches
        row: dict[str, float] = {"epoch": epoch, **{k: v / n_updates for k, v in sums.items()}}
        row["train_s"] = time.perf_counter() - t0
        agent.eval()
        row.update(evaluate_fn(agent))
        agent.train()
        log.append(row)
        if keep_best and score(row) > best["return"]:
            weights = {k: v.detach().clone() for k, v in agent.state_dict().items()}
            best = {"epoch": epoch, "return": score(row), "weights": weights}
        if out_path is not None and state_path is not None:
            _write_log(out_path, log)
            save_agent(
                out_path,
                agent,
                trainer=_trainer_state(algo),
                meta={**meta, "epochs_done": epoch + 1, "final": row},
            )
            extra = {f"best.{k}": v for k, v in (best["weights"] or {}).items()}
            save_tensors(
                state_path,
                {**_flatten_state(algo), **extra},
                {
                    "epoch": epoch,
                    "log": log,
                    "sampler": sampler.state(),
                    "config": asdict(cfg),
                    "algo": algo.name,
                    "data": data_fingerprint(data),
                    **(
                        {"best_epoch": best["epoch"], "best_return": best["return"]}
                        if best["weights"] is not None
                        else {}
                    ),
                },
            )
        if progress is not None:
            progress(epoch + 1, cfg.epochs, row)
        if _plateau(cfg, epoch, best["epoch"]):
            break
        finished = done is not None and done(row)
    final_row = log[-1] if log else {}
    if keep_best and best["weights"] is not None:
        agent.load_state_dict(best["weights"])
        meta["selected_epoch"] = best["epoch"]
        meta["early_stopping"] = (
            f"best {'selection score' if select else 'clean eval return'} "
            f"{best['return']:.2f} at epoch {best['epoch'] + 1} (counted from 1); "
            f"stopped after {len(log)} epochs"
            + (f" (patience {cfg.patience})" if cfg.patience else "")
        )
        final_row = log[best["epoch"]]

    def save_final() -> None:
        if out_path is not None:
            save_agent(
                out_path,
                agent,
                trainer=_trainer_state(algo),
                meta={**meta, "epochs_done": len(log), "final": final_row},
            )

    if keep_best and best["weights"] is not None:
        save_final()
    if not trains_critic and cfg.eval_critic_updates > 0:
        from robustcheck.algos.eval_critic import fit_eval_critic

        meta["critic"] = fit_eval_critic(
            agent, data, cfg, cfg.eval_critic_updates, warm=init_agent is not None
        )
        save_final()
    agent.eval()
    return TrainOutcome(agent, log, out_path)


def data_fingerprint(data: Transitions) -> str:
    """A cheap identity of a dataset (shapes and every episode's first step and goal):
    what a resumed training must be given again."""
    import hashlib

    h = hashlib.sha256(repr((data.obs.shape, data.actions.shape)).encode())
    for part in (data.obs[:, 0], data.g[:, 0], data.actions[:, 0]):
        h.update(np.ascontiguousarray(part).tobytes())
    return h.hexdigest()


def _plateau(cfg: TrainConfig, epoch: int, best_epoch: int) -> bool:
    """Early stopping after ``epoch``: ``patience`` epochs without a better evaluation
    since ``best_epoch``, and at least ``min_epochs`` done."""
    return bool(cfg.patience) and epoch + 1 >= cfg.min_epochs and epoch - best_epoch >= cfg.patience


def _check_resumable(
    st: dict[str, Any], path: Path, algo: str, cfg: TrainConfig, data: Transitions
) -> None:
    """Refuse to continue a training with another algorithm, settings or dataset (states
    written before these were recorded are not checked)."""
    if st.get("algo", algo) != algo:
        raise UsageError(
            f"{path} is a training of {st['algo']}, not {algo}: resume with --algo "
            f"{st['algo']}, or start over with --overwrite"
        )
    saved = st.get("config") or {}
    now = json.loads(json.dumps(asdict(cfg)))  # as the state stored it (tuples → lists)
    free = ("epochs", "patience", "min_epochs")  # a longer or shorter budget: the same run
    changed = [k for k, v in now.items() if k in saved and k not in free and saved[k] != v]
    if changed:
        diff = ", ".join(f"{k} {saved[k]!r} → {now[k]!r}" for k in changed)
        raise UsageError(
            f"{path} was started with other settings ({diff}): resume with the same "
            "options, or start over with --overwrite"
        )
    if st.get("data", data_fingerprint(data)) != data_fingerprint(data):
        raise UsageError(
            f"{path} was started on another dataset: resume with the same --dataset, or "
            "start over with --overwrite"
        )


def _warm_copy(src: GCAgent, obs_dim: int, goal_dim: int, action_dim: int) -> GCAgent:
    """A trainable copy of ``src`` (weights, normaliser and any critic) for fine-tuning."""
    if (src.obs_dim, src.goal_dim, src.action_dim) != (obs_dim, goal_dim, action_dim):
        raise UsageError(
            f"the agent takes (obs {src.obs_dim}, goal {src.goal_dim}, action "
            f"{src.action_dim}) but the dataset has ({obs_dim}, {goal_dim}, {action_dim}): "
            "use the dataset of the agent's env"
        )
    agent = GCAgent(obs_dim, goal_dim, action_dim, critic=src.critic is not None)
    agent.load_state_dict(src.state_dict())
    agent.train()
    return agent


def _default_eval(env_id: str, cfg: TrainConfig) -> Callable[[GCAgent], dict[str, float]]:
    from robustcheck.evaluation import evaluate

    def run(agent: GCAgent) -> dict[str, float]:
        r = evaluate(agent, env_id, None, episodes=cfg.eval_episodes, seeds=[10_000 + cfg.seed])
        return {
            "eval_return": r.mean,
            "eval_success": r.success_rate,
            "eval_distance": float(r.final_distance.mean()),
        }

    return run


def _write_log(out: Path, log: list[dict[str, float]]) -> None:
    from robustcheck.checkpoint import atomic_write_bytes

    atomic_write_bytes(out.with_name(out.name + ".log.json"), json.dumps(log, indent=1).encode())
    keys = list(dict.fromkeys(k for row in log for k in row))
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(log)
    atomic_write_bytes(out.with_name(out.name + ".log.csv"), buf.getvalue().encode())
