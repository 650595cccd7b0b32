"""The one offline training loop every algorithm shares.

``epochs × cycles × batches`` minibatch updates (GoFAR's schedule: 100 × 20 × 20, batch
512) and a target-network soft update per cycle. After each epoch the callbacks
(:mod:`robustcheck.algos.callbacks`) evaluate, keep the best epoch and decide when to
stop, and the :class:`~robustcheck.algos.checkpointer.Checkpointer`, if any, writes the
checkpoint, the logs and the resume state. Algorithms only say how one minibatch updates
the networks (:class:`~robustcheck.algos.base.Algorithm`).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from robustcheck import seeding
from robustcheck.agent import GCAgent
from robustcheck.algos.base import Algorithm, load_trainer_state
from robustcheck.algos.callbacks import CallbackList, TrainCallback, default_callbacks
from robustcheck.algos.checkpointer import Checkpointer
from robustcheck.algos.config import TrainConfig
from robustcheck.algos.rows import EpochRow
from robustcheck.algos.run import TrainRun
from robustcheck.algos.spec import AlgorithmSpec
from robustcheck.data.dataset import Transitions
from robustcheck.data.her import HERSampler
from robustcheck.errors import UsageError


@dataclass(frozen=True)
class WarmStart:
    """Fine-tune an existing agent instead of training a fresh one."""

    agent: GCAgent
    """The agent to start from (copied: it is never changed)."""
    trainer: dict[str, torch.Tensor] = field(default_factory=dict)
    """Its checkpoint's trainer-only networks (GoFAR's value and discriminator)."""
    warmup_updates: int = 0
    """Warm-up steps fitting those networks with the policy frozen when ``trainer`` does
    not fit the algorithm (an older checkpoint, or another algorithm's). Each draws a
    minibatch and the warm-up ends with a target update, also for algorithms with nothing
    to warm up (DDPG, GCSL): what fixes have always done, kept so their weights stay
    reproducible."""


@dataclass
class TrainOutcome:
    """What :func:`train` returns: the agent, its per-epoch log and where it was saved."""

    agent: GCAgent
    log: list[EpochRow]
    out: Path | None


def train(
    spec: AlgorithmSpec,
    data: Transitions,
    env_id: str,
    cfg: TrainConfig,
    *,
    callbacks: TrainCallback | Iterable[TrainCallback] | None = None,
    checkpoint: Checkpointer | None = None,
    warm_start: WarmStart | None = None,
) -> TrainOutcome:
    """Train an agent offline on ``data`` with the algorithm ``spec`` describes.

    ``callbacks`` (fresh ones per training: they keep state) default to
    :func:`~robustcheck.algos.callbacks.default_callbacks` (clean evaluation on
    ``env_id``, early stopping, evaluation critic). ``checkpoint`` saves every epoch and,
    with ``resume``, continues a run: the result equals an uninterrupted one.
    ``warm_start`` fine-tunes a trained agent instead of a fresh one.

    Example:
        >>> from robustcheck.algos.callbacks import Progress, default_callbacks
        >>> from robustcheck.defenses.registry import get_algorithm
        >>> cfg = TrainConfig(epochs=2)
        >>> cbs = default_callbacks("FetchReach-v4", cfg, Progress(print))
        >>> out = train(get_algorithm("ddpg"), data, "FetchReach-v4", cfg, callbacks=cbs,
        ...             checkpoint=Checkpointer("ddpg.safetensors"))  # doctest: +SKIP
    """
    torch.manual_seed(seeding.derive(seeding.TRAIN, cfg.seed, 0))
    relabel = spec.default_relabel if cfg.relabel is None else cfg.relabel
    sampler = HERSampler(data, relabel, seed=seeding.derive(seeding.TRAIN, cfg.seed, 2))
    agent = _initial_agent(spec, data, sampler, cfg, warm_start)
    algo = spec.build(agent, cfg)
    warmup = _warmup_updates(algo, warm_start)
    cbs = _as_callbacks(callbacks, env_id, cfg)
    meta = {
        "env_id": env_id,
        "algo": spec.name,
        "train": asdict(cfg),
        "critic": f"{spec.name} critic" if spec.trains_critic else None,
        **(checkpoint.meta if checkpoint else {}),
    }
    run = TrainRun(spec, algo, agent, data, cfg, sampler, meta, checkpoint, warm_start is not None)
    start = 0
    if checkpoint is not None and checkpoint.resume:
        start = checkpoint.restore(run, cbs)
        warmup = 0  # done before the first epoch was saved
    for _ in range(warmup):
        algo.warm_up(sampler.sample(cfg.batch_size))
    if warmup:
        algo.end_cycle()
    cbs.on_train_start(run)
    # a resumed run that had already stopped (plateau, or requirements met) only finishes
    stopped = bool(run.log) and cbs.should_stop(run)
    for epoch in range(start, cfg.epochs):
        if stopped:
            break
        row = _train_epoch(algo, sampler, cfg, epoch)
        run.log.append(row)
        agent.eval()
        cbs.on_epoch_end(run, row)
        agent.train()
        if checkpoint is not None:
            checkpoint.save_epoch(run, row, cbs)
        stopped = cbs.should_stop(run)
    run.final = run.log[-1] if run.log else None
    cbs.on_train_end(run)
    if checkpoint is not None:
        checkpoint.finish(run)
    agent.eval()
    return TrainOutcome(agent, run.log, checkpoint.out if checkpoint else None)


def _train_epoch(algo: Algorithm, sampler: HERSampler, cfg: TrainConfig, epoch: int) -> EpochRow:
    """``cycles × batches`` updates, a target update per cycle; the epoch's mean losses."""
    t0 = time.perf_counter()
    sums: dict[str, float] = {}
    for _ in range(cfg.cycles):
        for _ in range(cfg.batches):
            for k, v in algo.update(sampler.sample(cfg.batch_size)).items():
                sums[k] = sums.get(k, 0.0) + v
        algo.end_cycle()
    n_updates = cfg.cycles * cfg.batches
    losses = {k: v / n_updates for k, v in sums.items()}
    return EpochRow(epoch, losses, train_s=time.perf_counter() - t0)


def _as_callbacks(
    callbacks: TrainCallback | Iterable[TrainCallback] | None, env_id: str, cfg: TrainConfig
) -> TrainCallback:
    if callbacks is None:
        return default_callbacks(env_id, cfg)
    if isinstance(callbacks, TrainCallback):
        return callbacks
    return CallbackList(callbacks)


def _initial_agent(
    spec: AlgorithmSpec,
    data: Transitions,
    sampler: HERSampler,
    cfg: TrainConfig,
    warm_start: WarmStart | None,
) -> GCAgent:
    """A fresh agent with its normaliser fitted to ``data``, or a copy of the warm one."""
    obs_dim, goal_dim, action_dim = data.obs.shape[-1], data.g.shape[-1], data.actions.shape[-1]
    if warm_start is not None:
        return _warm_copy(warm_start.agent, obs_dim, goal_dim, action_dim)
    agent = GCAgent(obs_dim, goal_dim, action_dim, critic=spec.trains_critic)
    # Stats first: algorithms copy the agent into target networks when they are built.
    fit_normalizer(agent, data, sampler, cfg.seed)
    return agent


def _warmup_updates(algo: Algorithm, warm_start: WarmStart | None) -> int:
    """How many warm-up steps a fine-tuning takes: none when the warm agent's checkpoint
    carries the trainer-only networks (they are loaded here)."""
    if warm_start is None:
        return 0
    if warm_start.trainer and load_trainer_state(algo, warm_start.trainer):
        return 0
    return warm_start.warmup_updates


def fit_normalizer(agent: GCAgent, data: Transitions, sampler: HERSampler, seed: int) -> None:
    """Normaliser stats: states from every dataset observation, goals from HER-relabelled
    minibatches (the distribution the agent is trained on, as GoFAR's running stats)."""
    s = torch.as_tensor(data.obs.reshape(-1, data.obs.shape[-1]), dtype=torch.float32)
    probe = HERSampler(data, sampler.relabel, seed=seeding.derive(seeding.TRAIN, seed, 1))
    g = torch.cat([probe.sample(4096).g for _ in range(25)])
    agent.fit_normalizer(s, g)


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
