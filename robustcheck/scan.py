"""Scans: an agent × every attack of the paper × ε values → the paper's table."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from robustcheck.agent import Agent, InputStats, LoadedAgent
from robustcheck.attacks import Attack, NoAttack
from robustcheck.attacks.kinds import paper_attack_set
from robustcheck.evaluation import Result, evaluate, with_input_stats

Table = dict[float, list[tuple[str, Result]]]
"""Per ε, ``(column label, result)`` for each attack, in the paper's column order."""


def scan(
    agent: Agent | LoadedAgent,
    env_id: str,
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
) -> tuple[Result, Table]:
    """The clean result and, per ε, the result of each attack: the paper's set (Uniform,
    SA-FGSM/PGD when the agent has a critic, SCR-FGSM/PGD with every negative tuple) at
    that ε, or ``attacks`` as given. ``on_result`` sees each result as it is measured.
    ``stats``: for an agent without a normaliser, the statistics of ``norm``-space ε
    (default: its seeded clean rollouts, :func:`~robustcheck.evaluation.rollout_stats`)."""
    loaded = LoadedAgent.of(agent)
    if space == "norm":  # the statistics behind ε, measured once for every attack
        loaded = with_input_stats(loaded, env_id, stats)
    kw: dict[str, Any] = dict(episodes=episodes, seeds=list(seeds), workers=workers, device=device)
    clean = evaluate(loaded, env_id, NoAttack(), **kw)
    if on_result:
        on_result(clean)
    table: Table = {}
    for eps in eps_values:
        if attacks:
            cols = [(str(a), a) for a in attacks]
        else:
            cols = paper_attack_set(eps, target, space, loaded.agent.q is not None)
        row = []
        for label, atk in cols:
            r = evaluate(loaded, env_id, atk, **kw)
            row.append((label, r))
            if on_result:
                on_result(r)
        table[eps] = row
    return clean, table


def columns(has_critic: bool, attacks: Sequence[Attack] | None = None) -> int:
    """How many attack columns a scan has per ε (for progress totals)."""
    return len(attacks) if attacks else len(paper_attack_set(0.1, "state", "norm", has_critic))


def scan_doc(
    loaded: LoadedAgent, env_id: str, clean: Result, table: Table, *, space: str, target: str
) -> dict[str, Any]:
    """Every number of a scan as a JSON-ready document (what ``scan --json`` writes)."""
    return {
        "agent": loaded.name,
        "agent_sha256": loaded.sha256,
        "env_id": env_id,
        "space": space,
        "stats_source": next((r.stats_source for row in table.values() for _, r in row), None),
        "target": target,
        "clean": clean.to_dict(),
        "attacks": {
            f"{eps:g}": [{"column": label, **r.to_dict()} for label, r in row]
            for eps, row in table.items()
        },
    }
