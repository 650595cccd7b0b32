"""Scans: an agent × every attack of the paper × ε values → the paper's table; and the
certified bound on the action change over the states of its clean test episodes
(:func:`certify`, :func:`certify_scan`)."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from robustcheck import seeding
from robustcheck.agent import Agent, InputStats, LoadedAgent
from robustcheck.attacks import Attack, NoAttack, Uniform
from robustcheck.attacks.kinds import paper_attack_set
from robustcheck.certify import METHODS, action_bounds, empirical_change
from robustcheck.envs import EnvLike, goal_task, rollout
from robustcheck.errors import UsageError
from robustcheck.evaluation import (
    Result,
    check_compatible,
    check_policy,
    evaluate,
    evaluate_many,
    with_input_stats,
)
from robustcheck.options import check_count, check_seeds
from robustcheck.reference import clean_act
from robustcheck.result import space_note

Table = dict[float, list[tuple[str, Result]]]
"""Per ε, ``(column label, result)`` for each attack, in the paper's column order."""


def scan(
    agent: Agent | LoadedAgent,
    env_id: EnvLike,
    eps_values: Sequence[float],
    *,
    target: str = "state",
    space: str = "norm",
    attacks: Sequence[Attack] | None = None,
    episodes: int = 10,
    seeds: Sequence[int] = (0,),
    workers: int | None = None,
    device: str = "cpu",
    stats: InputStats | None = None,
    on_result: Callable[[Result], None] | None = None,
    update: str = "sign",
    columns: str = "stated",
    ray: str | None = None,
    one_pass: bool = False,
) -> tuple[Result, Table]:
    """The clean result and, per ε, the result of each attack: the paper's set (Uniform,
    SA-FGSM/PGD when the agent has a critic, SCR-FGSM/PGD with every negative tuple) at
    that ε, or ``attacks`` as given. ``on_result`` sees each result as it is measured.
    ``stats``: for an agent without a normaliser, the statistics of ``norm``-space ε
    (default: its seeded clean rollouts, :func:`~robustcheck.evaluation.rollout_stats`).
    ``update`` and ``columns`` choose the paper's variant (:func:`paper_attack_set`);
    ``ray``: run the evaluations as Ray tasks; ``one_pass``: step the whole table in one
    lockstep pass (:func:`scan_agents`)."""
    return scan_agents(
        [(agent, env_id)], eps_values, target=target, space=space, attacks=attacks,
        episodes=episodes, seeds=seeds, workers=workers, device=device, stats=stats,
        on_result=on_result, update=update, columns=columns, ray=ray, one_pass=one_pass,
    )[0]  # fmt: skip


def scan_agents(
    agents: Sequence[tuple[Agent | LoadedAgent, EnvLike]],
    eps_values: Sequence[float],
    *,
    target: str = "state",
    space: str = "norm",
    attacks: Sequence[Attack] | None = None,
    episodes: int = 10,
    seeds: Sequence[int] = (0,),
    workers: int | None = None,
    device: str = "cpu",
    stats: InputStats | None = None,
    on_result: Callable[[Result], None] | None = None,
    update: str = "sign",
    columns: str = "stated",
    ray: str | None = None,
    one_pass: bool = False,
) -> list[tuple[Result, Table]]:
    """:func:`scan` of each ``(agent, env)``, in order. With ``ray`` (an address; ``""``:
    a local Ray started here) every evaluation, one per agent × attack column (and one
    clean per agent), is a Ray task; the results equal the serial run's, since every
    episode is seeded on its own (:mod:`robustcheck.seeding`). With ``one_pass`` each
    agent's whole table steps in one lockstep pass here
    (:func:`~robustcheck.evaluation.evaluate_many`: the same numbers; measured no faster
    on 2 cores, it gives more cores more envs per step). ``stats`` (one agent's
    statistics) needs a single agent."""
    check_variant(attacks, target, space, update, columns)
    check_one_pass(one_pass, ray)
    if attacks and len(eps_values) > 1:  # (each row would run the same specs again)
        raise UsageError(
            "several ε values make one row of the paper's attack set each: your own attacks "
            "(--attack) carry their ε in their specs (eps=); give one --eps value or none"
        )
    if stats is not None and len(agents) != 1:
        raise UsageError("stats= are one agent's input statistics: scan one agent with them")
    plans = []
    for agent, env in agents:
        loaded = LoadedAgent.of(agent)
        has_q = loaded.agent.q is not None
        cols = {
            eps: [(str(a), a) for a in attacks]
            if attacks
            else paper_attack_set(eps, target, space, has_q, update=update, columns=columns)
            for eps in eps_values
        }
        check_compatible(loaded.agent, env)  # the agent's faults, before any rollout
        check_policy(loaded, [a for eps in eps_values for _, a in cols[eps]])
        if space == "norm":  # the statistics behind ε, measured once for every attack
            loaded = with_input_stats(loaded, env, stats)
        plans.append((loaded, env, cols))
    calls = [
        (loaded, env, atk)
        for loaded, env, cols in plans
        for atk in [NoAttack(), *(a for eps in eps_values for _, a in cols[eps])]
    ]
    kw: dict[str, Any] = dict(episodes=episodes, seeds=list(seeds), workers=workers, device=device)
    results = iter(_evaluate_all(calls, kw, on_result, ray, one_pass))
    out = []
    for _, _, cols in plans:
        clean = next(results)
        out.append((clean, {eps: [(label, next(results)) for label, _ in cols[eps]]
                            for eps in eps_values}))  # fmt: skip
    return out


def check_one_pass(one_pass: bool, ray: str | None) -> None:
    """Refuse one pass with Ray (a :class:`~robustcheck.errors.UsageError`), before any work."""
    if one_pass and ray is not None:
        raise UsageError(
            "one pass steps each agent's table on this machine, Ray runs each evaluation as "
            "a task: choose --one-pass or --ray"
        )


def check_variant(
    attacks: Sequence[Attack] | None, target: str, space: str, update: str, columns: str
) -> None:
    """Refuse a scan's attack-set options that cannot go together (a
    :class:`~robustcheck.errors.UsageError` naming the fix), before any work: ``update``
    and ``columns`` shape the paper's set, so they do not apply to attacks given."""
    if attacks and (update != "sign" or columns != "stated"):
        raise UsageError(
            "--update and --columns (update=, columns=) shape the paper's attack set: with "
            "your own attacks (--attack), write update=grad and the target into their specs"
        )
    paper_attack_set(0.1, target, space, update=update, columns=columns)


def _evaluate_all(
    calls: list[tuple[LoadedAgent, EnvLike, Attack]],
    kw: dict[str, Any],
    on_result: Callable[[Result], None] | None,
    ray: str | None,
    one_pass: bool = False,
) -> list[Result]:
    """``evaluate`` of each call, here one after another, each agent's calls in one pass
    (``one_pass``), or as Ray tasks (each on one env-stepping thread, so tasks do not
    oversubscribe a node's cores)."""
    if one_pass:
        out = []
        for _, same in itertools.groupby(calls, key=lambda c: (id(c[0]), id(c[1]))):
            group = list(same)  # one agent's calls
            loaded, env = group[0][0], group[0][1]
            out += evaluate_many(loaded, env, [atk for _, _, atk in group], **kw)
        if on_result:
            for r in out:
                on_result(r)
        return out
    if ray is None:
        out = []
        for loaded, env, atk in calls:
            out.append(evaluate(loaded, env, atk, **kw))
            if on_result:
                on_result(out[-1])
        return out
    from robustcheck import observe
    from robustcheck.distributed import run_tasks

    task_kw = {**kw, "workers": 1}
    results = run_tasks(
        _evaluate_task, ((lo, env, atk, task_kw) for lo, env, atk in calls), ray, on_result
    )
    for r in results:  # what a serial evaluate tells its observers (the pytest report)
        observe.notify(r)
    return results


def _evaluate_task(loaded: LoadedAgent, env: EnvLike, attack: Attack, kw: dict) -> Result:
    """A Ray task: one evaluation (the agent and env travel with it, pickled by Ray)."""
    return evaluate(loaded, env, attack, **kw)


def columns(has_critic: bool, attacks: Sequence[Attack] | None = None) -> int:
    """How many attack columns a scan has per ε (for progress totals)."""
    return len(attacks) if attacks else len(paper_attack_set(0.1, "state", "norm", has_critic))


def scan_doc(
    loaded: LoadedAgent,
    env_id: str,
    clean: Result,
    table: Table,
    *,
    space: str,
    target: str,
    update: str = "sign",
    columns: str = "stated",
) -> dict[str, Any]:
    """Every number of a scan as a JSON-ready document (what ``scan --json`` writes)."""
    return {
        "agent": loaded.name,
        "agent_sha256": loaded.sha256,
        "env_id": env_id,
        "env_kwargs": clean.env_kwargs,
        "horizon": clean.horizon,
        "max_return": clean.max_return,
        "seeds": list(clean.seeds),
        "episodes": clean.episodes,
        "eps": list(table),
        "space": space,
        "stats_source": next((r.stats_source for row in table.values() for _, r in row), None),
        "target": target,
        "update": update,
        "columns": columns,
        "clean": clean.to_dict(),
        "attacks": {
            f"{eps:g}": [{"column": label, **r.to_dict()} for label, r in row]
            for eps, row in table.items()
        },
    }


# -- certified bounds on the action change -----------------------------------------------------


@dataclass
class Certification:
    """A certified bound on how far an ε-ball attack can move the agent's action, over the
    states of its clean test episodes, beside the largest change PGD finds there."""

    agent: str
    """The agent's report name."""
    agent_sha256: str | None
    """sha256 of its checkpoint, if any."""
    agent_path: str | None
    """Its checkpoint file, if any."""
    env_id: str
    """The env of the test episodes."""
    eps: float
    """ℓ∞ radius of the ball."""
    target: str
    """Perturbed input: ``state``, ``goal`` or ``both``."""
    space: str
    """Where ε is measured: ``norm`` or ``raw``."""
    eps_goal: float | None
    """Radius on the goal when it differs from ``eps``."""
    stats_source: str | None
    """Where the ``norm`` space's statistics come from."""
    method: str
    """The bound propagation used (``crown`` or ``ibp``)."""
    seeds: list[int]
    """Evaluation seeds of the clean test episodes."""
    episodes: int
    """Episodes per seed."""
    bound: np.ndarray
    """Per state, an upper bound on ``‖π(x̃) − π(x)‖∞`` over the ball."""
    empirical: np.ndarray | None
    """Per state, the largest ``‖π(x̃) − π(x)‖∞`` PGD found (≤ the bound); ``None`` if not
    measured."""
    wall_s: float = 0.0
    """Seconds it took (rollouts, bounds and PGD)."""
    env_kwargs: dict[str, Any] | None = None
    """The make kwargs of the env the episodes ran on (``None``: the registered ones)."""

    @property
    def ball(self) -> str:
        """The ball, as a spec fragment: ``eps=0.1, target=state, space=norm``."""
        goal = "" if self.eps_goal is None else f", eps_goal={self.eps_goal:g}"
        return f"eps={self.eps:g}, target={self.target}, space={self.space}{goal}"

    @property
    def n_states(self) -> int:
        """How many states were bounded."""
        return len(self.bound)

    @property
    def bound_mean(self) -> float:
        """Mean of the bound over the states."""
        return float(self.bound.mean()) if len(self.bound) else 0.0

    @property
    def bound_max(self) -> float:
        """Largest bound over the states (every state's action change is at most this)."""
        return float(self.bound.max()) if len(self.bound) else 0.0

    @property
    def empirical_mean(self) -> float | None:
        """Mean over the states of PGD's largest change."""
        return None if self.empirical is None else float(self.empirical.mean())

    @property
    def empirical_max(self) -> float | None:
        """PGD's largest change over all the states."""
        return None if self.empirical is None else float(self.empirical.max())

    def __repr__(self) -> str:
        # one line, as Result's: the per-state arrays are in .bound / .empirical
        pgd = "" if self.empirical_max is None else f", empirical_max={self.empirical_max:.4f}"
        return (
            f"Certification(agent={self.agent!r}, env_id={self.env_id!r}, {self.ball}, "
            f"method={self.method!r}, states={self.n_states}, bound_max={self.bound_max:.4f}"
            f"{pgd})"
        )

    def statistic(self, which: str) -> float:
        """``max`` or ``mean`` of the bound (what an assertion compares with its threshold)."""
        check_statistic(which)
        return self.bound_max if which == "max" else self.bound_mean

    def to_dict(self) -> dict[str, Any]:
        """Every number, JSON-ready (per-state values included)."""
        return {
            "agent": self.agent,
            "agent_sha256": self.agent_sha256,
            "env_id": self.env_id,
            "eps": self.eps,
            "target": self.target,
            "space": self.space,
            "eps_goal": self.eps_goal,
            "stats_source": self.stats_source,
            "method": self.method,
            "seeds": list(self.seeds),
            "episodes": self.episodes,
            "states": self.n_states,
            "bound_mean": self.bound_mean,
            "bound_max": self.bound_max,
            "pgd_mean": self.empirical_mean,
            "pgd_max": self.empirical_max,
            "bound": self.bound.tolist(),
            "pgd": None if self.empirical is None else self.empirical.tolist(),
            "wall_s": self.wall_s,
        }

    def report_record(self, max_action_change: float, statistic: str) -> dict[str, Any]:
        """The pytest report's record of an assertion on this bound: the keys every record
        has (``mean``/``std`` are the bound's statistic and spread; ``min_return`` is
        ``None``) and ``kind: "certified"``, which ``fix --from-report`` leaves out."""
        return {
            "kind": "certified",
            "agent": self.agent,
            "agent_path": self.agent_path,
            "agent_sha256": self.agent_sha256,
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
            # short: the summary table cuts this column at 52 characters
            "attack": f"certified({self.ball}) {'' if statistic == 'max' else 'mean '}"
            f"≤ {max_action_change:g}",
            "ensemble": None,
            "space": self.space,
            "stats_source": self.stats_source,
            "seeds": list(self.seeds),
            "episodes": self.episodes,
            "returns": [],
            "final_success": [],
            "mean": self.statistic(statistic),
            "std": float(self.bound.std()) if len(self.bound) else 0.0,
            "ci95": [],
            "min_return": None,
            "max_action_change": max_action_change,
            "statistic": statistic,
            "method": self.method,
            "states": self.n_states,
            "bound_mean": self.bound_mean,
            "bound_max": self.bound_max,
            "pgd_max": self.empirical_max,
            "critic": None,
        }


STATISTICS = ("max", "mean")


def check_statistic(which: object) -> str:
    """A certified bound's statistic an assertion compares (:data:`STATISTICS`), checked
    before a certification is computed."""
    if which not in STATISTICS:
        raise UsageError(f"statistic must be one of {', '.join(STATISTICS)}, got {which!r}")
    return str(which)


"""What a certified assertion bounds: the largest bound over the states, or their mean."""


def clean_states(
    agent: Agent | LoadedAgent, env_id: EnvLike, *, episodes: int = 10, seeds: Sequence[int] = (0,)
) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``(s, g)`` the agent acts on in its clean test episodes (the reset seeds of
    :func:`~robustcheck.evaluation.evaluate`): every state each episode acted on (its own
    length: 50 on Fetch, up to the horizon on an env that ends episodes)."""
    ep_seeds = np.concatenate([seeding.episode_seeds(int(x), episodes) for x in seeds])
    eps = rollout(env_id, ep_seeds, clean_act(agent, "of its clean test episodes"))
    s, g = eps.acted_states_and_goals()
    return torch.as_tensor(s, dtype=torch.float32), torch.as_tensor(g, dtype=torch.float32)


def certify_scan(
    agent: Agent | LoadedAgent,
    env_id: EnvLike,
    eps_values: Sequence[float],
    *,
    target: str = "state",
    space: str = "norm",
    eps_goal: float | None = None,
    episodes: int = 10,
    seeds: Sequence[int] = (0,),
    method: str = "crown",
    empirical: bool = True,
    stats: InputStats | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> list[Certification]:
    """Per ε, the certified bound on ``‖π(x̃) − π(x)‖∞`` over the ε-ball (the attacks'
    ball: ``target``, ε in ``space``) of every state of the agent's clean test episodes
    (``seeds`` × ``episodes``), and with ``empirical`` PGD's largest change there
    (:mod:`robustcheck.certify`). ``stats``: as :func:`scan`. An env id is made with
    ``env_kwargs``, else (its own env) with the kwargs the agent was trained with."""
    if method not in METHODS:
        raise UsageError(f"unknown bound method {method!r}: choose one of {', '.join(METHODS)}")
    seeds, episodes = check_seeds(seeds), check_count(episodes, "episodes")
    for e in [*eps_values, *([] if eps_goal is None else [eps_goal])]:
        if not (isinstance(e, (int, float)) and math.isfinite(e) and e >= 0):
            raise UsageError(f"eps must be a finite number ≥ 0, got {e!r}")
    loaded = LoadedAgent.of(agent)
    # its own env id: made with the kwargs it was trained with (as evaluate does)
    env = goal_task(env_id, loaded.env_kwargs_on(env_id, env_kwargs))
    task = check_compatible(loaded.agent, env)
    check_policy(loaded)  # (before the statistics rollouts)
    stats_source = None
    if space == "norm":
        loaded = with_input_stats(loaded, env, stats)
        stats_source = loaded.meta["stats_source"]
    t0 = time.perf_counter()
    s, g = clean_states(loaded, env, episodes=episodes, seeds=seeds)
    t_states = time.perf_counter() - t0
    out = []
    for eps in eps_values:
        t1 = time.perf_counter()
        ball = Uniform(eps=eps, target=target, space=space, eps_goal=eps_goal)
        centre, lo, hi, used = action_bounds(loaded.agent, s, g, ball, method=method)
        # (CROWN needs ReLU hidden layers: for others the bound is IBP's, and says so)
        bound = torch.maximum(hi - centre, centre - lo).clamp_min(0).amax(-1).numpy()
        pgd = empirical_change(loaded.agent, s, g, ball).numpy() if empirical else None
        out.append(
            Certification(
                loaded.name,
                loaded.sha256,
                loaded.path,
                task.env_id,
                float(eps),
                target,
                space,
                eps_goal,
                stats_source,
                used,
                [int(x) for x in seeds],
                episodes,
                bound,
                pgd,
                wall_s=t_states + time.perf_counter() - t1,
                env_kwargs=dict(task.env_kwargs) or None,
            )
        )
    return out


def certify(
    agent: Agent | LoadedAgent,
    env_id: str,
    eps: float,
    **options: Any,
) -> Certification:
    """:func:`certify_scan` at one ε (same keyword ``options``).

    Example:
        >>> import robustcheck as rc
        >>> c = certify(rc.load_agent("FetchReach-v4/ddpg"), "FetchReach-v4", 0.1, episodes=1)
        >>> c.n_states, c.bound_max >= c.empirical_max
        (50, True)
    """
    return certify_scan(agent, env_id, [eps], **options)[0]


def certify_table(certs: Sequence[Certification]) -> Any:
    """A rich table of certifications (one row per ε): what ``scan --certify`` prints."""
    from rich.table import Table

    first = certs[0]
    note = space_note(first.space, first.stats_source)
    t = Table(
        title=f"{first.agent} on {first.env_id}: certified bound ({first.method}) on "
        f"‖π(x̃) − π(x)‖∞ over the ε-ball vs PGD's largest change, target={first.target}, "
        f"{note}, {first.n_states} states of {len(first.seeds)} seed(s) × {first.episodes} "
        "clean episodes"
    )
    for col in ("ε", "bound mean", "bound max", "PGD mean", "PGD max"):
        t.add_column(col, justify="right")
    for c in certs:
        pgd_mean = "—" if c.empirical_mean is None else f"{c.empirical_mean:.4f}"
        pgd_max = "—" if c.empirical_max is None else f"{c.empirical_max:.4f}"
        t.add_row(f"{c.eps:g}", f"{c.bound_mean:.4f}", f"{c.bound_max:.4f}", pgd_mean, pgd_max)
    return t
