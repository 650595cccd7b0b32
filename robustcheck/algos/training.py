"""The one offline training loop every algorithm shares.

``epochs × cycles × batches`` minibatch updates (GoFAR's schedule: 100 × 20 × 20, batch
512) and a target-network soft update per cycle. After each epoch the callbacks
(:mod:`robustcheck.algos.callbacks`) evaluate, keep the best epoch and decide when to
stop, and the :class:`~robustcheck.algos.checkpointer.Checkpointer`, if any, writes the
checkpoint, the logs and the resume state. Algorithms only say how one minibatch updates
the networks (:class:`~robustcheck.algos.base.Algorithm`).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import cast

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
from robustcheck.envs import EnvLike
from robustcheck.errors import UsageError
from robustcheck.evaluation import check_device
from robustcheck.mlp import MLPAgent, ThreatStats


@dataclass(frozen=True)
class WarmStart:
    """Fine-tune an existing agent instead of training a fresh one.

    The agent is robustcheck's own :class:`~robustcheck.agent.GCAgent` or any
    :class:`~robustcheck.mlp.MLPAgent` (an imported SB3 or torch policy): the algorithms
    train an MLPAgent through the same surface (``encoder``, its policy parameters,
    ``critic``, ``normalize``, ``g_norm``). DDPG needs critics (an SB3 TD3/SAC agent has
    two: both are trained); GCSL and GoFAR need none.
    """

    agent: GCAgent | MLPAgent
    """The agent to start from (copied: it is never changed)."""
    trainer: dict[str, torch.Tensor] = field(default_factory=dict)
    """Its checkpoint's trainer-only networks (GoFAR's value and discriminator)."""
    warmup_updates: int = 0
    """Warm-up steps fitting those networks with the policy frozen when ``trainer`` does
    not fit the algorithm (an older checkpoint, or another algorithm's). Each draws a
    minibatch and the warm-up ends with a target update, also for algorithms with nothing
    to warm up (DDPG, GCSL): what fixes have always done, kept so their weights stay
    reproducible."""
    stats: ThreatStats | None = None
    """For an agent without a normaliser of its own: the ``norm``-space statistics the
    fine-tuning's attacks (SCAA's twins, SAReg's balls) measure ε in, so it trains in the
    threat model it is evaluated in (the copy's
    :attr:`~robustcheck.mlp.MLPAgent.threat_stats`). Ignored for an agent that has one."""


@dataclass
class TrainOutcome:
    """What :func:`train` returns: the agent, its per-epoch log and where it was saved."""

    agent: GCAgent
    log: list[EpochRow]
    out: Path | None


def train(
    spec: AlgorithmSpec,
    data: Transitions,
    env_id: EnvLike,
    cfg: TrainConfig,
    *,
    callbacks: TrainCallback | Iterable[TrainCallback] | None = None,
    checkpoint: Checkpointer | None = None,
    warm_start: WarmStart | None = None,
    normalizer: GCAgent | None = None,
    device: str = "cpu",
) -> TrainOutcome:
    """Train an agent offline on ``data`` with the algorithm ``spec`` describes.

    ``callbacks`` (fresh ones per training: they keep state) default to
    :func:`~robustcheck.algos.callbacks.default_callbacks` (clean evaluation on
    ``env_id``, early stopping, evaluation critic). ``checkpoint`` saves every epoch and,
    with ``resume``, continues a run: the result equals an uninterrupted one.
    ``warm_start`` fine-tunes a trained agent instead of a fresh one. ``normalizer``: a
    fresh agent takes this agent's input normaliser instead of fitting one to ``data``
    (``robustcheck fix --from-scratch``: a defence trained from scratch then measures ε
    in the statistics of the agent it replaces). ``device`` (``cpu``,
    ``cuda``, ``cuda:N``; :func:`~robustcheck.evaluation.check_device`) holds the networks,
    the minibatches and the per-epoch evaluations; checkpoints are written from CPU
    copies, so they load anywhere. CPU is the tested path: the same seed gives the same
    weights on one device, not the same bits on another.

    Example:
        >>> from robustcheck.algos.callbacks import Progress, default_callbacks
        >>> from robustcheck.defenses.registry import get_algorithm
        >>> cfg = TrainConfig(epochs=2)
        >>> cbs = default_callbacks("FetchReach-v4", cfg, Progress(print))
        >>> out = train(get_algorithm("ddpg"), data, "FetchReach-v4", cfg, callbacks=cbs,
        ...             checkpoint=Checkpointer("ddpg.safetensors"))  # doctest: +SKIP
    """
    # The device is a keyword, not a TrainConfig field: the config is the recipe a
    # checkpoint records (meta["train"]) and a resume must repeat (check_resumable); the
    # device is where the recipe runs, not part of it, as evaluate(device=) and
    # fix_agent(device=) record none. So a CUDA run's state resumes on the CPU (or back) as
    # the same recipe, and a CPU checkpoint's metadata stays what it was; a CUDA one says
    # "device" (below).
    dev = check_device(device)
    if warm_start is not None and normalizer is not None:
        raise ValueError("a warm start keeps its own normaliser: give warm_start or normalizer")
    torch.manual_seed(seeding.derive(seeding.TRAIN, cfg.seed, 0))  # seeds CUDA's generators too
    relabel = spec.default_relabel if cfg.relabel is None else cfg.relabel
    sampler = HERSampler(data, relabel, seed=seeding.derive(seeding.TRAIN, cfg.seed, 2), device=dev)
    # built (and its normaliser fitted) on the CPU, then moved: the same initial weights
    # on every device, and on the device before any optimiser takes its parameters
    agent = _initial_agent(spec, data, sampler, cfg, warm_start, normalizer).to(dev)
    algo = spec.build(agent, cfg)
    warmup = _warmup_updates(algo, warm_start)
    cbs = _as_callbacks(callbacks, env_id, cfg)
    task_kwargs = getattr(env_id, "env_kwargs", None)  # a GoalTask made with kwargs
    meta = {
        "env_id": getattr(env_id, "env_id", env_id),
        **({"env_kwargs": dict(task_kwargs)} if task_kwargs else {}),
        "algo": spec.name,
        "train": asdict(cfg),
        "critic": f"{spec.name} critic" if spec.trains_critic else None,
        **({"device": str(dev)} if dev.type != "cpu" else {}),  # CPU: as before the option
        **(checkpoint.meta if checkpoint else {}),
    }
    run = TrainRun(spec, algo, agent, data, cfg, sampler, meta, checkpoint,
                   warm_started=warm_start is not None, device=dev)  # fmt: skip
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
    normalizer: GCAgent | None = None,
) -> GCAgent:
    """A fresh agent with its normaliser fitted to ``data`` (or ``normalizer``'s), or a
    copy of the warm one."""
    obs_dim, goal_dim, action_dim = data.obs.shape[-1], data.g.shape[-1], data.actions.shape[-1]
    if warm_start is not None:
        return _warm_copy(warm_start, obs_dim, goal_dim, action_dim)
    agent = GCAgent(obs_dim, goal_dim, action_dim, critic=spec.trains_critic)
    # Stats first: algorithms copy the agent into target networks when they are built.
    if normalizer is None:
        fit_normalizer(agent, data, sampler, cfg.seed)
    else:
        if (normalizer.obs_dim, normalizer.goal_dim) != (obs_dim, goal_dim):
            raise UsageError(
                f"the normaliser's agent takes (obs {normalizer.obs_dim}, goal "
                f"{normalizer.goal_dim}) but the dataset has ({obs_dim}, {goal_dim})"
            )
        agent.s_norm.load_state_dict(normalizer.s_norm.state_dict())
        agent.g_norm.load_state_dict(normalizer.g_norm.state_dict())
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
    s = torch.as_tensor(data.states(), dtype=torch.float32)  # padding of short episodes left out
    probe = HERSampler(data, sampler.relabel, seed=seeding.derive(seeding.TRAIN, seed, 1))
    g = torch.cat([probe.sample(4096).g for _ in range(25)])
    agent.fit_normalizer(s, g)


def _warm_copy(warm: WarmStart, obs_dim: int, goal_dim: int, action_dim: int) -> GCAgent:
    """A trainable copy of the warm agent (weights, normaliser and any critic).

    An :class:`MLPAgent` is deep-copied (its architecture is its own), with the warm
    start's statistics as its :attr:`~robustcheck.mlp.MLPAgent.threat_stats` when it has
    no normaliser. The algorithms and the run are annotated with the
    :class:`GCAgent` they were written for; an MLPAgent has the training surface they use.
    """
    src = warm.agent
    if (src.obs_dim, src.goal_dim, src.action_dim) != (obs_dim, goal_dim, action_dim):
        raise UsageError(
            f"the agent takes (obs {src.obs_dim}, goal {src.goal_dim}, action "
            f"{src.action_dim}) but the dataset has ({obs_dim}, {goal_dim}, {action_dim}): "
            "use the dataset of the agent's env"
        )
    if isinstance(src, MLPAgent):
        mlp_copy = copy.deepcopy(src)
        if warm.stats is not None and not len(mlp_copy.norms):
            source = getattr(warm.stats, "source", "the statistics the fine-tuning was given")
            mlp_copy.set_threat_stats(warm.stats, str(source))
        mlp_copy.train()
        return cast(GCAgent, mlp_copy)
    agent = GCAgent(obs_dim, goal_dim, action_dim, critic=src.critic is not None)
    agent.load_state_dict(src.state_dict())
    agent.train()
    return agent
