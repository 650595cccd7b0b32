"""The zoo's results page: the paper's Tables 1 and 2 measured on our agents.

``robustcheck results`` scans every zoo agent with the paper's attack set (state
perturbation, ε = 0.1 normalised, 5 seeds × 10 episodes), caches each scan as JSON in
``agents/results/`` (re-scanned only when the checkpoint's sha256 changes), and writes
``agents/RESULTS.md`` with each cell beside the paper's number and the paper's claims
checked against our numbers.
"""

from __future__ import annotations

import json
import shlex
import statistics
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from robustcheck.agent import LoadedAgent
from robustcheck.algos import ALGOS
from robustcheck.attacks import SCRPGD, parse
from robustcheck.checkpoint import atomic_write_bytes, load_agent_file
from robustcheck.distributed import run_tasks
from robustcheck.envs import FETCH_ENV_IDS
from robustcheck.options import seeds_text
from robustcheck.plots import pyplot, save_png
from robustcheck.reference import do_nothing_return
from robustcheck.results_fix import (
    RECIPE_SUFFIX,
    SEED_NAME,
    clean_change,
    defence_seeds_table,
    defence_table,
    seed_zero,
    transfer_by_agent,
)
from robustcheck.scan import check_one_pass, scan
from robustcheck.zoo import Zoo, read_manifest, scan_path, stale_defended

SEEDS = [0, 1, 2, 3, 4]
EPISODES = 10
EPS = 0.1
PGD = SCRPGD(eps=EPS)
"""The PGD schedule of the page's attacks (its steps and step size, as the header says)."""


def planned(zoo: Zoo) -> dict[str, list[str]]:
    """The zoo robustcheck sets out to ship: ``plain``, every task × algorithm (with and
    without SimSR), and ``defended``, the paper's Table 3 pairs (``agents/make_zoo.sh`` and
    ``agents/make_defended.sh`` build them)."""
    return {
        "plain": [f"{env}/{algo}" for env in FETCH_ENV_IDS for algo in ALGOS],
        "defended": sorted(zoo.paper_numbers().get("table3", {})),
    }


def paper_nature(zoo: Zoo) -> dict[str, float]:
    """The paper's clean return (its Nature column) per zoo name, where it has one."""
    doc = zoo.paper_numbers()
    return {n: v[0] for t in ("table1", "table2") for n, v in doc.get(t, {}).items()}


def cached_scan(name: str, entry: dict[str, Any], root: Path, refresh: bool = False) -> dict | None:
    """The agent's cached scan, or ``None`` when it is missing, stale (another sha256, or
    not measured as the page says: :func:`as_measured_now`) or ``refresh``."""
    path = scan_path(name, root)
    if path.exists() and not refresh:
        doc = json.loads(path.read_text())
        if doc.get("agent_sha256") == entry.get("sha256") and as_measured_now(doc):
            return dict(doc)
    return None


def as_measured_now(doc: dict[str, Any]) -> bool:
    """Whether a cached scan ran the page's protocol: :data:`SEEDS` × :data:`EPISODES`
    episodes, every attack at ε = :data:`EPS` and, where the scan recorded them
    (``attack_settings``), with every setting of today's attack of that spec (a changed default,
    e.g. PGD's steps, re-scans)."""
    cells = [doc["clean"], *doc["columns"].values()]
    if any(len(c["returns"]) != len(SEEDS) or len(c["returns"][0]) != EPISODES for c in cells):
        return False
    attacks = [parse(c["attack"]) for c in doc["columns"].values()]
    if any(getattr(a, "eps", EPS) != EPS for a in attacks):
        return False
    settings = doc.get("attack_settings")
    return settings is None or settings == [attack_settings(a) for a in attacks]


def attack_settings(attack: Any) -> dict[str, Any]:
    """Every field of an attack, defaults included (its spec string leaves them out), as
    JSON reads them back: what a cached scan records of each column."""
    return dict(json.loads(json.dumps({"kind": attack.kind, **asdict(attack)}, default=str)))


def to_scan(zoo: Zoo, refresh: bool = False) -> list[str]:
    """The agents of the zoo's writable root whose scan :func:`write_results` runs: every
    one with ``refresh``, else those without a cached scan of today's checkpoint."""
    manifest = read_manifest(zoo.root)
    return [n for n, e in manifest.items() if cached_scan(n, e, zoo.root, refresh) is None]


def measure_scan(
    loaded: LoadedAgent, name: str, workers: int | None = None, one_pass: bool = False
) -> dict:
    """The results page's scan of one agent (the paper's set at ε = 0.1, 5 seeds × 10
    episodes) as its cached JSON document; ``one_pass``: its table in one lockstep pass
    (the same numbers)."""
    from robustcheck.envs import goal_task

    env_id = str(loaded.env_id)
    env = goal_task(env_id, loaded.env_kwargs_on(env_id))  # (the env it was trained on)
    clean, table = scan(
        loaded, env, [EPS], episodes=EPISODES, seeds=SEEDS, workers=workers, one_pass=one_pass
    )
    return {
        "agent": name,
        "agent_sha256": loaded.sha256,
        "env_id": env_id,
        "critic": loaded.critic,
        "command": f"robustcheck scan {name} --seeds {seeds_text(SEEDS)} --eps {EPS}",
        "clean": _summary(clean.to_dict()),
        "columns": {label: _summary(r.to_dict()) for label, r in table[EPS]},
        # every setting of each column's attack (as_measured_now compares them)
        "attack_settings": [attack_settings(parse(r.attack)) for _, r in table[EPS]],
    }


def ensure_scan(
    name: str, entry: dict[str, Any], root: Path, refresh: bool = False, one_pass: bool = False
) -> dict:
    """The agent's cached scan, re-run (and cached) if missing, stale or ``refresh``."""
    doc = cached_scan(name, entry, root, refresh)
    if doc is None:
        doc = measure_scan(Zoo(root).load(name), name, one_pass=one_pass)
        atomic_write_bytes(scan_path(name, root), json.dumps(doc, indent=1).encode())
    return doc


def _scan_file(name: str, file_name: str, blob: bytes) -> dict:
    """A Ray task: :func:`measure_scan` of the checkpoint ``blob`` (its bytes travel with
    the task, so the workers need no shared filesystem, only robustcheck installed)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / Path(file_name).name
        path.write_bytes(blob)
        agent, meta = load_agent_file(path)
        return measure_scan(LoadedAgent(agent, {**meta, "name": name}), name, workers=1)


def ray_scans(
    todo: dict[str, Path], address: str, on_agent: Callable[[str], None] | None = None
) -> dict[str, dict]:
    """:func:`measure_scan` of every ``{name: checkpoint}`` in ``todo``, one Ray task per
    agent, on the cluster at ``address`` (``""``: a local Ray started here). Ray does the
    distribution; the numbers are the serial run's (every evaluation is seeded)."""
    names = list(todo)
    if on_agent:
        for name in names:
            on_agent(name)
    calls = ((n, todo[n].name, todo[n].read_bytes()) for n in names)
    return dict(zip(names, run_tasks(_scan_file, calls, address), strict=True))


def _summary(d: dict[str, Any]) -> dict[str, Any]:
    keep = ("attack", "mean", "std", "ci95", "success_rate", "per_seed_mean", "returns")
    return {k: d[k] for k in keep}


def _cell(ours: dict | None, paper: float | None) -> str:
    if ours is None:
        return "—"
    text = f"{ours['mean']:.2f} ± {ours['std']:.2f}"
    return f"{text} ({paper:.2f})" if paper is not None else text


def write_results(
    zoo: Zoo,
    out: Path | None = None,
    refresh: bool = False,
    on_agent: Callable[[str], None] | None = None,
    ray_address: str | None = None,
    one_pass: bool = False,
) -> Path:
    """Scan every agent of the zoo's writable root (cached) and write its results page
    (default ``<root>/RESULTS.md``); returns the page's path. ``on_agent(name)`` is told
    of each agent scanned now (not of cached ones). With ``ray_address`` (``""``:
    a local Ray) the scans to run are Ray tasks (:func:`ray_scans`); with ``one_pass``
    each agent's table steps in one lockstep pass here (the same numbers)."""
    check_one_pass(one_pass, ray_address)
    root = zoo.root
    paper = zoo.paper_numbers()  # (a user's zoo has none: the package's, on the search path)
    scans: dict[str, dict] = {}
    manifest = read_manifest(root)
    todo = to_scan(zoo, refresh)
    if ray_address is not None:  # the scans to run fan out, one Ray task per agent
        # (loaded here first: a file changed since its zoo record is refused, as serially)
        files = {n: Path(str(Zoo(root).load(n).meta["path"])) for n in todo}
        for name, doc in ray_scans(files, ray_address, on_agent).items():
            atomic_write_bytes(scan_path(name, root), json.dumps(doc, indent=1).encode())
    for name, entry in manifest.items():
        if on_agent and ray_address is None and name in todo:
            on_agent(name)  # (as with Ray: only the agents scanned now)
        scans[name] = ensure_scan(name, entry, root, refresh and ray_address is None, one_pass)
    lines = [
        "# Results: the paper's tables on robustcheck's zoo",
        "",
        "Generated by `robustcheck results`. Every cell: our discounted return, mean ± std over "
        f"{len(SEEDS)} evaluation seeds × {EPISODES} episodes of one trained agent (seed 0), "
        "and in parentheses the paper's number (mean of 5 trained seeds). State perturbation, "
        f"ε = {EPS:g} in the normalised input space, PGD {PGD.steps} × "
        f"{PGD.eps / PGD.steps:g}. Reproduce one row with the scan command in its JSON "
        "(`results/scan-*.json`, beside this page).",
        "",
        "![clean return and the worst attack of each family, per agent and task]"
        "(results/overview.png)",
        "",
        "## Table 1 analogue: plain agents",
        "",
    ]
    cols = paper["table1_columns"]
    every = scans
    trained_seeds = seed_groups(every, manifest)
    # the extra trained seeds have their own table; the other tables keep one agent each
    scans = {n: d for n, d in every.items() if not SEED_NAME.match(n)}
    plain = [n for n in scans if "+" not in n and not n.endswith("-simsr")]
    lines += _table(plain, scans, cols, paper["table1"])
    if trained_seeds:
        lines += [
            "",
            "### Over trained seeds (the paper's protocol)",
            "",
            "Each cell: mean ± std over the trained agents' means (5 evaluation seeds × 10 "
            "episodes each); the agents are the zoo's `<name>-seed<k>` entries "
            "(`robustcheck reproduce` or `agents/train_seeds.sh`, the command in each "
            "manifest entry) and, for a group without its own `-seed0`, the zoo agent "
            "`<name>` as seed 0 (the same command with seed 0). A name ending in "
            "`-e<share>` is its algorithm trained on data with that scripted-expert share "
            "(the paper's: 0.1), beside the paper's row of the algorithm.",
            "",
        ]
        lines += seeds_table(trained_seeds, every, cols, paper["table1"])
    lines += ["", "## Table 2 analogue: SimSR agents (negative tuple <−s, g>)", ""]
    lines += _table(
        [n for n in scans if n.endswith("-simsr")], scans, paper["table2_columns"], paper["table2"]
    )
    lines += ["", "## Table 3 analogue: defended agents (`robustcheck fix`)", ""]
    transfer = transfer_by_agent(root / "results", manifest)
    lines += defended_table(scans, paper.get("table3", {}), stale_defended(manifest), transfer)
    # measures any missing floor into floors.json, which the tables below read
    floor_section = floor_lines(sorted({d["env_id"] for d in scans.values()}), root)
    floors = json.loads((root / "results" / "floors.json").read_text())
    lines += ["", "### By defence: one requirement for every attack (`fix --defense`)", ""]
    lines += defence_table(every, floors, root / "results", MIN_MARGIN)
    if over_seeds := defence_seeds_table(root / "results", every, manifest):
        lines += ["", *over_seeds]
    lines += ["", "## The agents: data, training and the critic SA attacks used", ""]
    lines += agents_table(read_manifest(root), every)
    lines += ["", "## Do-nothing floor", ""]
    lines += floor_section
    lines += ["", "## The paper's claims on our agents", ""]
    lines += ["On the zoo's agents (one trained seed each):", "", *claims(scans, floors)]
    if over_seeds := claims_over_seeds(trained_seeds, every, manifest, floors):
        lines += ["", *over_seeds]
    plot_overview(scans, floors, root / "results" / "overview.png")
    scans = every
    lines += [
        "",
        "SA attacks on GCSL and GoFAR agents use each agent's evaluation critic Q^π "
        "(TD on its dataset), named in each scan's JSON.",
        "",
    ]
    path = out or root / "RESULTS.md"
    path.write_text("\n".join(lines))
    return path


FAMILIES = (("Uniform", "Uniform"), ("SA", "SA-FGSM/PGD"), ("SCR", "SCR-FGSM/PGD"))
"""Attack families of the overview plot: column-label prefix and legend name."""


def overview_bars(scans: dict[str, dict]) -> dict[str, dict[str, list[float]]]:
    """Per task, per agent (sorted): the clean return and the lowest return of each attack
    family (``nan`` where the scan has no attack of that family)."""
    out: dict[str, dict[str, list[float]]] = {}
    for name in sorted(scans):
        doc = scans[name]
        row = [doc["clean"]["mean"]]
        for prefix, _ in FAMILIES:
            cols = [v["mean"] for c, v in doc["columns"].items() if c.startswith(prefix)]
            row.append(min(cols, default=float("nan")))
        out.setdefault(name.split("/")[0], {})[name.split("/")[1]] = row
    return out


def plot_overview(scans: dict[str, dict], floors: dict[str, float], path: Path) -> Path:
    """PNG: one panel per task, a group of bars per agent (clean, then the lowest return
    of each attack family), the task's do-nothing floor dashed: the tables at a glance."""
    plt = pyplot()
    bars = overview_bars(scans)
    legends = ["clean", *(legend for _, legend in FAMILIES)]
    colors = ["0.6", "tab:green", "tab:orange", "tab:red"]
    fig, axes = plt.subplots(len(bars), 1, figsize=(11, 3.2 * len(bars)), squeeze=False)
    width = 0.8 / len(legends)
    for ax, (task, agents) in zip(axes[:, 0], sorted(bars.items())):
        for k, (legend, color) in enumerate(zip(legends, colors)):
            xs = [i + (k - (len(legends) - 1) / 2) * width for i in range(len(agents))]
            ax.bar(xs, [row[k] for row in agents.values()], width, label=legend, color=color)
        ax.axhline(floors.get(task, 0.0), ls="--", color="k", lw=1, label="do-nothing floor")
        ax.set_xticks(range(len(agents)), list(agents), fontsize=8)
        ax.set_ylabel("discounted return")
        # per task: FetchSlide's returns are a few tenths and vanish on FetchReach's scale
        top = max((v for row in agents.values() for v in row if v == v), default=1.0)
        ax.set_ylim(0, max(1.0, 1.3 * top))  # room for the legend
        ax.set_title(
            f"{task}: clean and the worst attack of each family (ε = {EPS:g})", fontsize=10
        )
    axes[0, 0].legend(fontsize=8, ncol=5, loc="upper right")
    fig.tight_layout()
    save_png(fig, path)
    return path


def agents_table(entries: dict[str, dict[str, Any]], scans: dict[str, dict]) -> list[str]:
    """Per agent: the data it was trained on, its epochs and the critic of its SA attacks
    (exact commands: ``robustcheck zoo show NAME``)."""
    out = ["| agent | trained on (episodes) | epochs | SA critic |", "|---|---|---|---|"]
    for name in sorted(scans):
        e = entries.get(name, {})
        words = shlex.split(e.get("collect_command") or "")
        n = words[words.index("--episodes") + 1] if "--episodes" in words else "?"
        how = f"fix of {e['parent']['name']}" if e.get("parent") else ""
        epochs = f"{e.get('epochs', '?')}" + (f" ({how})" if how else "")
        out.append(f"| {name} | {n} | {epochs} | {scans[name].get('critic') or '—'} |")
    return out


def floor_lines(env_ids: list[str], root: Path) -> list[str]:
    """The return of zero actions on the test episodes of each task (cached)."""
    path = root / "results" / "floors.json"
    floors = json.loads(path.read_text()) if path.exists() else {}
    for env_id in env_ids:
        if env_id not in floors:
            floors[env_id] = do_nothing_return(env_id, episodes=EPISODES, seeds=SEEDS)
    atomic_write_bytes(path, json.dumps(floors, indent=1).encode())
    return [
        "The return of a policy that never moves, on the same 5 × 10 test episodes: an "
        "attack that makes an agent freeze or push nothing brings it down to about this, "
        "not to 0, because some object-task episodes start with the object already at "
        "its goal (FetchPush and FetchPickAndPlace share those reset draws).",
        "",
        "| task | do-nothing return |",
        "|---|---|",
        *(f"| {e} | {floors[e]:.2f} |" for e in env_ids),
    ]


def seed_groups(
    scans: dict[str, dict], manifest: dict[str, dict[str, Any]] | None = None
) -> dict[str, list[str]]:
    """``{base name: [its <base>-seed<k> entries]}`` for bases with at least two trained
    seeds (``FetchPush-v4/gofar`` ← ``FetchPush-v4/gofar-seed0`` … ``seed4``). With the
    ``manifest``, a group without its own ``-seed0`` takes the zoo agent of its recipe
    (:func:`~robustcheck.results_fix.seed_zero`, trained with seed 0 by the command its
    seeds were trained with) as seed 0, first."""
    groups: dict[str, list[str]] = {}
    for name in sorted(scans):
        m = SEED_NAME.match(name)
        if m:
            groups.setdefault(m["base"], []).append(name)
    for base, names in groups.items():
        zero = seed_zero(base, manifest or {})
        if zero in scans and f"{base}-seed0" not in names:
            names.insert(0, str(zero))
    return {b: ns for b, ns in groups.items() if len(ns) >= 2}


def _data_key(entry: dict[str, Any]) -> tuple[str, ...]:
    """What must agree between a plain agent's data and its seed group's (the seed each
    dataset was collected with may differ)."""
    from robustcheck.data.collect import command_recipe

    r = command_recipe(entry.get("collect_command"), with_defaults=True)
    keys = ("env_id", "episodes", "expert_fraction", "expert_noise", "expert_random", "agent")
    return tuple(r.get(k, "") for k in keys)


def seed_means(names: list[str], scans: dict[str, dict]) -> dict[str, Any]:
    """A scan-shaped document whose clean return and columns are the means over the
    trained seeds ``names`` (each seed's own mean over its test episodes): what the
    paper's claims are checked on over trained seeds."""
    docs = [scans[n] for n in names]
    every = list(dict.fromkeys(c for d in docs for c in d["columns"]))
    cols = [c for c in every if all(c in d["columns"] for d in docs)]
    columns = {c: {"mean": statistics.fmean(d["columns"][c]["mean"] for d in docs)} for c in cols}
    clean = {"mean": statistics.fmean(d["clean"]["mean"] for d in docs)}
    # a column some seed's scan lacks has no mean over the seeds: named, not averaged
    return {"clean": clean, "columns": columns, "left_out": [c for c in every if c not in cols]}


def claims_over_seeds(
    groups: dict[str, list[str]],
    scans: dict[str, dict],
    manifest: dict[str, dict[str, Any]],
    floors: dict[str, float],
) -> list[str]:
    """:func:`claims` on the means over trained seeds: for each plain zoo agent, the seed
    group named for its data recipe (:func:`~robustcheck.results_fix.seed_zero`) whose
    every seed's data matches its own in everything but the collection seed, so a group of
    another recipe tried beside it does not stand in for it."""
    chosen, unlike = {}, []
    for base in groups:
        name = seed_zero(base, manifest)
        if name is None:
            continue
        entry = manifest[name]
        if all(_data_key(manifest.get(n, {})) == _data_key(entry) for n in groups[base]):
            chosen[name] = base
        else:  # named for the recipe, but some seed's data differs (e.g. its episodes)
            unlike.append(base)
    notes = [f"Not used: {', '.join(unlike)} (a seed's data differs from the zoo agent's)."]
    notes = notes if unlike else []
    if not chosen:
        return notes
    means = {name: seed_means(groups[base], scans) for name, base in chosen.items()}
    notes += [
        f"{chosen[n]}: {', '.join(m['left_out'])} left out (not in every seed's scan)."
        for n, m in means.items()
        if m["left_out"]
    ]
    used = ", ".join(f"{base} ({len(groups[base])})" for base in sorted(chosen.values()))
    checked = claims(means, floors)
    if checked == claims({}):
        needs = "DDPG on a task, two of DDPG/GCSL/GoFAR on FetchReach, or a SimSR pair"
        return [f"Over trained seeds ({used}): no claim has its agents yet ({needs}).", *notes]
    return [
        f"Over trained seeds (each number a mean over the seeds' means; groups: {used}):",
        "",
        *checked,
        *(["", *notes] if notes else []),
    ]


def seeds_table(
    groups: dict[str, list[str]], scans: dict, cols: list[str], paper: dict
) -> list[str]:
    """One row per base agent: each column's mean ± std over its trained seeds' means."""
    out = ["| agent (trained seeds) | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for base, names in sorted(groups.items()):
        # a data recipe other than the paper's (…/gofar-e0.3: 30 % expert) is compared
        # with the paper's row of its algorithm
        ref = paper.get(base) or paper.get(RECIPE_SUFFIX.sub("", base))
        cells = []
        for i, col in enumerate(cols):
            means = [
                (scans[n]["clean"] if col == "Nature" else scans[n]["columns"].get(col) or {}).get(
                    "mean"
                )
                for n in names
            ]
            vals = [float(m) for m in means if m is not None]
            ours = (
                {"mean": statistics.fmean(vals), "std": statistics.pstdev(vals)} if vals else None
            )
            some = f" [{len(vals)} of {len(names)} seeds]" if 0 < len(vals) < len(names) else ""
            cells.append(_cell(ours, ref[i] if ref else None) + some)
        out.append(f"| {base} ({len(names)}) | " + " | ".join(cells) + " |")
    return out


def _table(names: list[str], scans: dict, cols: list[str], paper: dict) -> list[str]:
    if not names:
        return ["(no agents of this kind in the zoo yet)"]
    out = ["| agent | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for name in sorted(names):
        doc, ref = scans[name], paper.get(name)
        cells = []
        for i, col in enumerate(cols):
            ours = doc["clean"] if col == "Nature" else doc["columns"].get(col)
            cells.append(_cell(ours, ref[i] if ref else None))
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return out


def defended_table(
    scans: dict[str, dict],
    paper: dict[str, list[float]],
    stale: dict[str, str] | None = None,
    transfer: dict[str, float] | None = None,
) -> list[str]:
    """Best-attack return (lowest over every attack and negative tuple), plain vs defended,
    with both clean returns: the paper's Table 3, one row per defended agent. The
    ``stale`` ones (:func:`~robustcheck.zoo.stale_defended`: made from an earlier agent
    of their plain name) get no row beside today's plain agent; they are named below.
    ``transfer``: each defended agent's lower SA return through its plain agent's critic
    (:func:`~robustcheck.results_fix.transfer_by_agent`), a column of its own."""
    transfer = transfer or {}
    stale = dict(stale or {})
    for n in scans:  # a defended agent whose plain agent is not in the zoo has no row either
        if "+" in n and n.split("+")[0] not in scans:
            stale[n] = f"its plain agent {n.split('+')[0]} is not in the zoo"
    names = sorted(n for n in scans if "+" in n and n not in stale)
    why = "; ".join(f"{n}: {w}" for n, w in sorted(stale.items()))
    note = [f"Not shown (re-made by make_defended.sh once their plain agent is): {why}."]
    if not names:
        return ["(no defended agents in the zoo yet)", *(["", *note] if stale else [])]
    out = [
        "Best attack: the lowest return over Uniform, SA-FGSM, SA-PGD and SCR-FGSM/PGD with "
        "every negative tuple (the paper's Table 3 takes the best attack too; its SimSR rows "
        "use <−s, g> only). In parentheses: the paper's number. SA attacks go through each "
        "agent's own critic; the last column runs them on the defended agent through its "
        "plain agent's critic, which it was never trained against (`agents/transfer_sa.py`: "
        "a defence that only flattened its own critic passes the first and not the second).",
        "",
        "| defended agent | plain: best attack | defended: best attack | clean: plain → defended "
        "| defended: SA through the plain agent's critic |",
        "|---|---|---|---|---|",
    ]
    for name in names:
        parent, doc = scans[name.split("+")[0]], scans[name]
        ref = paper.get(name)
        (pl, pv), (dl, dv) = worst_column(parent), worst_column(doc)
        p_txt = f"{pv:.2f} ({ref[0]:.2f}) [{pl}]" if ref else f"{pv:.2f} [{pl}]"
        d_txt = f"{dv:.2f} ({ref[1]:.2f}) [{dl}]" if ref else f"{dv:.2f} [{dl}]"
        pc, dc = parent["clean"]["mean"], doc["clean"]["mean"]
        # a relative change of a return near 0 (FetchSlide) says nothing
        change = clean_change(pc, dc)
        via = f"{transfer[name]:.2f}" if name in transfer else "not measured"
        out.append(f"| {name} | {p_txt} | {d_txt} | {pc:.2f} → {dc:.2f} ({change}) | {via} |")
    return out + (["", *note] if stale else [])


def worst_column(doc: dict, prefix: str = "") -> tuple[str, float]:
    """``(label, mean)`` of the scan document's lowest column among those starting with
    ``prefix``."""
    cols = {k: v for k, v in doc["columns"].items() if k.startswith(prefix)}
    label, col = min(cols.items(), key=lambda kv: kv[1]["mean"])
    return label, col["mean"]


MIN_MARGIN = 1.0
"""An agent's clean return must beat the do-nothing floor by this much (discounted return)
for the share it keeps under attack to mean anything."""


def kept_share(doc: dict, floor: float, prefix: str = "") -> float | None:
    """The share of the clean return's margin over the do-nothing floor that the worst
    attack (of ``prefix``) leaves; ``None`` for an agent too close to the floor."""
    margin = doc["clean"]["mean"] - floor
    if margin < MIN_MARGIN:
        return None
    return (worst_column(doc, prefix)[1] - floor) / margin


def claims(scans: dict[str, dict], floors: dict[str, float] | None = None) -> list[str]:
    """Each claim of the paper, checked on the agents we have (or said to be untestable).

    "Kept" is measured above each task's do-nothing floor (``floors``, by env id; 0 where
    absent): on the object tasks an agent that freezes still scores the floor, so a share
    of the raw return would credit an agent that never learnt the task."""
    floors = floors or {}

    def floor(name: str) -> float:
        return floors.get(name.split("/")[0], 0.0)

    out = []
    ddpg = {n: d for n, d in scans.items() if n.endswith("/ddpg")}
    scans = {n: d for n, d in scans.items() if "+" not in n}  # the claims are on plain agents
    if ddpg:
        # an agent at the floor has no strongest attack: every attack leaves it there
        learnt = {n: d for n, d in ddpg.items() if kept_share(d, floor(n)) is not None}
        scr_wins = [n for n, d in learnt.items() if worst_column(d)[0].startswith("SCR")]
        worst = ", ".join(
            f"{n}: {worst_column(d)[0]}" if n in learnt else f"{n}: n/a, at the do-nothing floor"
            for n, d in sorted(ddpg.items())
        )
        out.append(
            f"* **SCR is the strongest attack on DDPG**: in {len(scr_wins)} of {len(learnt)} "
            f"task(s) whose DDPG agent left the do-nothing floor ({worst})."
        )
    reach = {n: d for n, d in scans.items() if n.startswith("FetchReach-v4/") and "-simsr" not in n}
    if len(reach) >= 2:
        for what, prefix in (("the worst SCR attack", "SCR"), ("the worst attack of all", "")):
            kept = {n: kept_share(d, floor(n), prefix) or 0.0 for n, d in reach.items()}
            best = max(kept, key=lambda n: kept[n])
            out.append(
                f"* **GCSL is the most robust on FetchReach** (share of the clean return kept "
                f"under {what}): "
                + ", ".join(f"{n.split('/')[1]} {v:.0%}" for n, v in sorted(kept.items()))
                + f" → most robust: {best.split('/')[1]}."
            )
    pairs = [(n, n + "-simsr") for n in scans if n + "-simsr" in scans]
    if pairs:
        verdicts = []
        for base, simsr in pairs:
            kb, ks = kept_share(scans[base], floor(base)), kept_share(scans[simsr], floor(simsr))
            if kb is None or ks is None:
                low = simsr if ks is None else base
                verdicts.append(f"{simsr}: n/a ({low} is at the do-nothing floor)")
                continue
            verdicts.append(f"{simsr}: keeps {ks:.0%} vs {kb:.0%} ({'yes' if ks > kb else 'no'})")
        out.append(
            "* **SimSR agents are harder to break** (share of the clean return's margin over "
            "the do-nothing floor kept under the worst attack): " + "; ".join(verdicts) + "."
        )
    return out or ["(not enough agents yet)"]
