"""Batched attacked evaluation: the paper's metric over seeded episodes.

All live episodes advance in lockstep; at each step one batched attack call perturbs
every episode's ``(s, g)`` and one batched forward pass picks the actions. Every episode
has its own reset seed and noise stream, so results are identical whatever the batch
(``wave``) size or thread count.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from robustcheck import observe, seeding
from robustcheck.agent import Agent, InputStats, LoadedAgent, check_finite
from robustcheck.attacks import Attack, NoAttack, WorstOf, parse
from robustcheck.envs import (
    EnvLike,
    Episodes,
    GoalTask,
    goal_task,
    rollout,
)
from robustcheck.errors import UsageError
from robustcheck.options import check_count, check_seeds
from robustcheck.reference import (
    STATS_EPISODES,
    STATS_SEED,
    do_nothing_return,
    rollout_stats,
    with_input_stats,
)
from robustcheck.result import MAX_RETURN, Result

__all__ = [
    "MAX_EPISODES", "MAX_RETURN", "STATS_EPISODES", "STATS_SEED", "Result", "check_compatible",
    "check_device", "do_nothing_return", "evaluate", "evaluate_many", "rollout_stats",
    "with_input_stats",
]  # fmt: skip
"""The public names; :class:`Result` and the reference rollouts are re-exported from
:mod:`robustcheck.result` and :mod:`robustcheck.reference`."""


MAX_EPISODES = 100_000
"""The most episodes one evaluation runs (its per-step arrays take ~0.5 GB on FetchPush):
a typo like ``--episodes 100000000`` is refused before anything runs."""


def check_device(device: str, flag: str = "--device") -> torch.device:
    """``device`` as a torch device this torch can use, or a :class:`UsageError` naming
    ``flag`` (the option it came from)."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise UsageError(
            f"{flag}: unknown torch device {device!r}: use cpu, cuda or cuda:N"
        ) from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(
            f"{flag} {device}: this torch has no usable CUDA device "
            f"(torch {torch.__version__}): use {flag} cpu"
        )
    if dev.type not in ("cpu", "cuda"):
        raise UsageError(f"{flag} {device}: robustcheck runs on cpu or cuda")
    return dev


def check_compatible(
    agent: Agent, env_id: EnvLike, env_kwargs: dict[str, Any] | None = None
) -> GoalTask:
    """The env's :class:`~robustcheck.envs.GoalTask`, or a :class:`UsageError` if the
    agent's dims do not fit the env's."""
    task = goal_task(env_id, env_kwargs)
    want = (task.obs_dim, task.goal_dim, task.action_dim)
    have = (agent.obs_dim, agent.goal_dim, agent.action_dim)
    if want != have:
        raise UsageError(
            f"agent does not fit {task.label}: agent (obs, goal, action) dims are {have}, the "
            f"env's are {want}; evaluate it on the env it was trained for"
        )
    return task


def check_policy(loaded: LoadedAgent, attacks: Attack | Sequence[Attack] = ()) -> None:
    """Call the policy once on a batch of two zero inputs, before any env is stepped (the
    statistics rollouts of ``norm``-space ε included): a :class:`UsageError` names what it
    returned when that is not ``(batch, action_dim)`` finite floats as a torch tensor (a
    user's module returning numpy, the wrong number of actions, NaN), and when one of
    ``attacks`` needs ψ the agent's encoder is called too."""
    agent = loaded.agent
    dev = next(iter(agent.parameters()), torch.empty(0)).device if isinstance(
        agent, torch.nn.Module) else torch.device("cpu")  # fmt: skip
    s = torch.zeros(2, agent.obs_dim, device=dev)
    g = torch.zeros(2, agent.goal_dim, device=dev)
    want = f"a float torch tensor of shape (batch, {agent.action_dim})"
    with torch.no_grad():
        a = agent.act(s, g)
        if not isinstance(a, torch.Tensor):
            raise UsageError(f"{loaded.name}'s policy returned a {type(a).__name__}: return {want}")
        if tuple(a.shape) != (2, agent.action_dim) or not a.is_floating_point():
            raise UsageError(
                f"{loaded.name}'s policy returned a {a.dtype} tensor of shape {tuple(a.shape)} "
                f"for a batch of 2: return {want}"
            )
        check_finite(a, loaded.name, "on zero inputs")
        given = [attacks] if isinstance(attacks, Attack) else list(attacks)
        members = [m for a in given for m in (a.members() if isinstance(a, WorstOf) else [a])]
        if any(getattr(m, "neg", None) for m in members):  # SCR attacks use ψ
            agent.encode(s, g)


_depth = 0  # evaluate() calls in progress: only the outermost one is reported to observers


def evaluate(
    agent: Agent | LoadedAgent,
    env_id: EnvLike,
    attack: Attack | str | None = None,
    *,
    episodes: int = 10,
    seeds: Sequence[int] = (0,),
    wave: int = 64,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    torch_threads: int = 1,
    device: str = "cpu",
    stats: InputStats | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> Result:
    """Evaluate ``agent`` on ``env_id`` under ``attack`` (``None``: clean).

    ``env_id``: any Gymnasium goal env (:func:`robustcheck.envs.goal_task`): a registered
    id made with ``env_kwargs``, a :class:`~robustcheck.envs.GoalTask`, a factory or an
    env object. Episodes last the env's ``max_episode_steps``; the metric's reward is
    1 where the env's sparse ``compute_reward`` says the goal is reached
    (``Result.reward`` says which reward that was).

    ε in the ``norm`` space is measured in the agent's own normaliser's units; for an
    agent without one, in ``stats`` if given, else in statistics of its own seeded clean
    rollouts (:func:`rollout_stats`). ``Result.stats_source`` says which, never silently
    raw.

    ``agent`` is an agent object, or a :class:`~robustcheck.agent.LoadedAgent` whose
    metadata names it in the result (``rc.evaluate`` also takes zoo names and paths).
    ``seeds`` are evaluation seeds; each gives ``episodes`` episodes with derived reset
    seeds (:func:`robustcheck.seeding.episode_seeds`). Returns a :class:`Result` with
    every per-episode number. A ``worst(...)`` attack evaluates each member attack and
    returns the member result with the lowest mean return (all members in ``.members``).

    Example:
        >>> import robustcheck as rc
        >>> r = rc.evaluate("FetchReach-v4/ddpg", "FetchReach-v4", "scr-pgd(eps=0.1)",
        ...                 episodes=2)
        >>> r.returns.shape, r.space
        ((1, 2), 'norm')
    """
    global _depth
    seeds, episodes = check_seeds(seeds), check_count(episodes, "episodes")
    if progress is not None and not callable(progress):
        raise UsageError(
            f"progress must be a callable (told each finished episode), got {progress!r}"
        )
    if stats is not None and not isinstance(stats, InputStats):
        raise UsageError(
            f"stats must be InputStats (e.g. rollout_stats(...)), got {type(stats).__name__}"
        )
    _depth += 1
    try:
        result = _evaluate(
            agent, env_id, attack, episodes=episodes, seeds=seeds, wave=wave, workers=workers,
            progress=progress, torch_threads=torch_threads, device=device, stats=stats,
            env_kwargs=env_kwargs,
        )  # fmt: skip
    finally:
        _depth -= 1
    if _depth == 0:
        observe.notify(result)
    return result


def _evaluate(
    agent: Agent | LoadedAgent,
    env_id: EnvLike,
    attack: Attack | str | None,
    *,
    episodes: int,
    seeds: Sequence[int],
    wave: int,
    workers: int | None,
    progress: Callable[[int], None] | None,
    torch_threads: int,
    device: str,
    stats: InputStats | None,
    env_kwargs: dict[str, Any] | None = None,
) -> Result:
    task = goal_task(env_id, env_kwargs)
    _check_run(device, wave, workers, torch_threads)
    attack = NoAttack() if attack is None else parse(attack)
    if isinstance(attack, WorstOf):
        loaded = _checked(agent, task, attack, episodes, seeds, stats)
        members = [
            evaluate(
                loaded,
                task,
                a,
                episodes=episodes,
                seeds=seeds,
                wave=wave,
                workers=workers,
                progress=progress,
                device=device,
            )
            for a in attack.members(loaded.agent.q is not None)
        ]
        worst = min(members, key=lambda r: r.mean)
        return Result(**{**worst.__dict__, "members": members, "ensemble": str(attack)})
    run = _Run.plan(agent, task, attack, episodes, seeds, stats, device)
    t0 = time.perf_counter()
    with _on_device(run.loaded.agent, run.dev):
        eps = _rollout(task, run.ep_seeds, run.act, wave, workers, progress, torch_threads)
    return run.result(eps, time.perf_counter() - t0)


def evaluate_many(
    agent: Agent | LoadedAgent,
    env_id: EnvLike,
    attacks: Sequence[Attack | str | None],
    *,
    episodes: int = 10,
    seeds: Sequence[int] = (0,),
    wave: int = 64,
    workers: int | None = None,
    torch_threads: int = 1,
    device: str = "cpu",
    stats: InputStats | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> list[Result]:
    """:func:`evaluate` under each of ``attacks`` (``None``: clean) with their episodes
    stepped in **one** lockstep pass: a scan's whole table at once (``scan --one-pass``).
    Each step calls each attack once on exactly its own episodes' rows, as its own
    evaluation does, so every result is bit-identical to its own :func:`evaluate`
    (tested); only the stepping is shared.

    A pass holds whole attacks, as many as fit in ``4 × wave`` episodes. Attacks whose
    episodes do not fit one ``wave`` by themselves, ``worst(...)`` ensembles and tasks of
    one env object are evaluated one by one, which gives the same numbers. Each result's
    ``wall_s`` is its pass's. On this 2-core machine a pass is not faster than the
    attacks one after another (``benchmarks/README.md``: both are bound by the same
    GIL-held Python per step); it gives the env threads more envs per step, which is
    what more cores need.

    Example:
        >>> import robustcheck as rc
        >>> from robustcheck.evaluation import evaluate_many
        >>> clean, scr = evaluate_many(
        ...     rc.load_agent("FetchReach-v4/ddpg"), "FetchReach-v4", [None, "scr-pgd"],
        ...     episodes=2)
        >>> clean.attack, scr.attack
        ('none', 'scr-pgd(eps=0.1, target=state, neg=-s-g)')
    """
    global _depth
    seeds, episodes = check_seeds(seeds), check_count(episodes, "episodes")
    task = goal_task(env_id, env_kwargs)
    _check_run(device, wave, workers, torch_threads)
    loaded = LoadedAgent.of(agent)
    parsed = [NoAttack() if a is None else parse(a) for a in attacks]
    check_compatible(loaded.agent, task)
    check_policy(loaded, parsed)  # (before the statistics rollouts below)
    if any(a.space == "norm" and not isinstance(a, NoAttack) for a in parsed):
        # the statistics behind norm-space ε, measured once for every attack (as scan does;
        # each run's with_input_stats then finds them its own, with the same source)
        check_compatible(loaded.agent, task)
        loaded = with_input_stats(loaded, task, stats)
    n_ep = episodes * len(seeds)
    kw: dict[str, Any] = dict(episodes=episodes, seeds=seeds, wave=wave, workers=workers,
                              progress=None, torch_threads=torch_threads, device=device,
                              stats=stats)  # fmt: skip
    out: dict[int, Result] = {}
    _depth += 1
    try:
        runs = {i: _Run.plan(loaded, task, a, episodes, seeds, stats, device)
                for i, a in enumerate(parsed)
                if not isinstance(a, WorstOf) and n_ep <= wave and not task.single}  # fmt: skip
        order = list(runs)
        per_pass = max(1, (4 * wave) // max(n_ep, 1))
        for start in range(0, len(order), per_pass):
            group = [runs[i] for i in order[start : start + per_pass]]
            ep_seeds = np.concatenate([r.ep_seeds for r in group])
            t0 = time.perf_counter()
            with _on_device(loaded.agent, group[0].dev):
                eps = _rollout(task, ep_seeds, _shared_act(group, n_ep), n_ep * len(group),
                               workers, None, torch_threads)  # fmt: skip
            wall = time.perf_counter() - t0
            for k, i in enumerate(order[start : start + per_pass]):
                out[i] = runs[i].result(eps.part(k * n_ep, (k + 1) * n_ep), wall)
        for i, a in enumerate(parsed):
            if i not in out:
                out[i] = _evaluate(loaded, task, a, **kw)
    finally:
        _depth -= 1
    results = [out[i] for i in range(len(parsed))]
    if _depth == 0:
        for r in results:
            observe.notify(r)
    return results


def _shared_act(group: Sequence[_Run], n_ep: int) -> Callable[..., np.ndarray]:
    """The act of a pass stepping ``group``'s episodes together (``n_ep`` each, in
    order): each attack called on exactly its own rows, as in its own evaluation."""

    def act(t: int, s: np.ndarray, g: np.ndarray, slots: np.ndarray) -> np.ndarray:
        parts = [run.act(t, s[k * n_ep : (k + 1) * n_ep], g[k * n_ep : (k + 1) * n_ep],
                         slots[k * n_ep : (k + 1) * n_ep] - k * n_ep)
                 for k, run in enumerate(group)]  # fmt: skip
        return np.concatenate(parts)

    return act


def _check_run(device: str, wave: Any, workers: Any, torch_threads: Any) -> None:
    check_device(device, "device")  # (the CLI checks its --device itself, first)
    check_count(wave, "wave (episodes stepped at once)")
    if workers is not None:
        check_count(workers, "workers (0 or None: one per core)", low=0)
    check_count(torch_threads, "torch_threads")


def _checked(
    agent: Agent | LoadedAgent,
    task: GoalTask,
    attack: Attack,
    episodes: int,
    seeds: Sequence[int],
    stats: InputStats | None,
) -> LoadedAgent:
    """The agent, its episodes and seeds checked, with its ``norm``-space statistics when
    ``attack`` needs them."""
    loaded = LoadedAgent.of(agent)
    seeds, episodes = check_seeds(seeds), check_count(episodes, "episodes")
    if episodes * len(seeds) > MAX_EPISODES:
        raise UsageError(
            f"{episodes} episodes × {len(seeds)} seeds is more than {MAX_EPISODES} episodes in "
            "one evaluation: ask for fewer (the paper's protocol is 5 × 10)"
        )
    check_compatible(loaded.agent, task)
    check_policy(loaded, attack)
    if attack.space == "norm" and not isinstance(attack, NoAttack):
        loaded = with_input_stats(loaded, task, stats)
    return loaded


@contextmanager
def _on_device(agent_obj: Agent, dev: torch.device) -> Iterator[None]:
    """The agent on ``dev`` for the block, then back where the caller had it."""
    if dev.type == "cpu" or not isinstance(agent_obj, torch.nn.Module):
        yield
        return
    home = next(agent_obj.parameters(), torch.empty(0)).device
    agent_obj.to(dev)
    try:
        yield
    finally:
        agent_obj.to(home)


def _rollout(
    task: GoalTask,
    ep_seeds: np.ndarray,
    act: Callable[..., np.ndarray],
    wave: int,
    workers: int | None,
    progress: Callable[[int], None] | None,
    torch_threads: int,
) -> Episodes:
    threads = torch.get_num_threads()
    # One torch thread: intra-op worker threads spin-wait after each small op and steal
    # the cores the env-stepping threads need (measured: 2 torch threads made a clean
    # evaluation 3.8x slower on 2 cores).
    torch.set_num_threads(torch_threads)
    try:
        return rollout(task, ep_seeds, act, wave=wave, workers=workers, progress=progress)
    finally:
        torch.set_num_threads(threads)


@dataclass
class _Run:
    """One evaluation, checked and ready to step: its episodes' reset seeds, its noise
    table, the agent it acts through and what its result names."""

    task: GoalTask
    loaded: LoadedAgent
    attack: Attack
    seeds: list[int]
    episodes: int
    ep_seeds: np.ndarray
    noise: np.ndarray | None
    dev: torch.device
    stats_source: str | None
    critic_note: str | None
    name: str
    sha: str | None
    path: str | None
    vecnormalize: dict[str, str] | None

    @classmethod
    def plan(
        cls,
        agent: Agent | LoadedAgent,
        task: GoalTask,
        attack: Attack,
        episodes: int,
        seeds: Sequence[int],
        stats: InputStats | None,
        device: str,
    ) -> _Run:
        given = LoadedAgent.of(agent)
        loaded = _checked(given, task, attack, episodes, seeds, stats)
        name = given.name
        if attack.needs_critic and loaded.agent.q is None:
            raise UsageError(
                f"{attack} needs a critic Q(s, g, a) and agent {name} has none: use an scr-* or "
                "uniform attack, or an agent with a critic"
            )
        in_norm = attack.space == "norm" and not isinstance(attack, NoAttack)
        stats_source = loaded.meta.get("stats_source") if in_norm else None
        ep_seeds = np.concatenate([seeding.episode_seeds(int(s), episodes) for s in seeds])
        in_dim = loaded.agent.obs_dim + loaded.agent.goal_dim
        noise = (
            seeding.uniform_table(ep_seeds, seeding.NOISE, (task.horizon, in_dim))
            if attack.needs_noise
            else None
        )
        return cls(task, loaded, attack, [int(s) for s in seeds], episodes, ep_seeds, noise,
                   torch.device(device), stats_source, given.critic, name, given.sha256,
                   given.path, given.meta.get("vecnormalize"))  # fmt: skip

    def act(self, t: int, s: np.ndarray, g: np.ndarray, slots: np.ndarray) -> np.ndarray:
        """The actions at step ``t`` of the episodes ``slots`` (indices into ``ep_seeds``)."""
        agent_obj, dev = self.loaded.agent, self.dev
        st = torch.as_tensor(s, dtype=torch.float32, device=dev)
        gt = torch.as_tensor(g, dtype=torch.float32, device=dev)
        u = None if self.noise is None else torch.from_numpy(self.noise[slots, t]).to(dev)
        sa, ga = self.attack.perturb(agent_obj, st, gt, u)
        with torch.no_grad():
            a = agent_obj.act(sa, ga).cpu().numpy()
        check_finite(a, self.name, f"at step {t}")
        return a

    def result(self, eps: Episodes, wall: float) -> Result:
        """The :class:`Result` of this evaluation's episodes ``eps``."""
        task, shape = self.task, (len(self.seeds), self.episodes)
        return Result(
            env_id=task.env_id,
            attack=str(self.attack),
            agent=self.name,
            seeds=self.seeds,
            episodes=self.episodes,
            returns=eps.returns.reshape(shape),
            final_success=eps.final_success.reshape(shape),
            final_distance=eps.final_distance.reshape(shape),
            wall_s=wall,
            space=self.attack.space,
            agent_sha256=self.sha,
            critic=self.critic_note if self.attack.needs_critic else None,
            stats_source=self.stats_source,
            agent_path=self.path,
            vecnormalize=self.vecnormalize,
            horizon=task.horizon,
            env_kwargs=dict(task.env_kwargs) if task.env_kwargs else None,
            reward=task.reward_note,
        )
