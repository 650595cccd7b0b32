"""SA attacks on the hardened agents through their input's critic (issue 18: gradient masking).

A fix verifies SA requirements through the hardened agent's own critic, fine-tuned with it
or refitted to it. If hardening only flattened that critic's gradients, the hardened agent
would look robust to its own SA attacks and not be: the SA attacks through the critic of
the agent it was hardened from (a fixed oracle, never trained against) would still break
it. For every fixed outcome in ``agents/results/fix18-*.json`` (``rows``), and every other
defended zoo agent with a critic (``zoo``: the paper's SCAA and SAR agents), this evaluates
SA-FGSM and SA-PGD at ε = 0.1 (state, normalised ε) on the verdict seeds 0-4 × 10
episodes, once through the hardened agent's own critic and once through the input's: what

    robustcheck scan HARDENED --attack "sa-pgd(eps=0.1)" --seeds 0-4 [--critic-from INPUT]

prints, and whether the fix's threshold still holds under the transferred attacks.

    python agents/transfer_sa.py [--out agents/results/transfer-sa.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

import robustcheck as rc
from robustcheck.checkpoint import atomic_write_bytes
from robustcheck.errors import CheckpointError
from robustcheck.results_fix import lowest_sa
from robustcheck.zoo import Zoo

ROOT = Path(__file__).resolve().parent
ATTACKS = ("sa-fgsm(eps=0.1)", "sa-pgd(eps=0.1)")
SEEDS = (0, 1, 2, 3, 4)


def fixed_outcomes() -> list[dict]:
    """Every fix18 outcome that ended fixed and whose agent file is here."""
    out = []
    for f in sorted((ROOT / "results").glob("fix18-*.json")):
        d = json.loads(f.read_text())
        if d.get("status") == "fixed" and d.get("out") and (ROOT.parent / d["out"]).is_file():
            out.append({**d, "outcome": f.name})
    return out


def measure(hardened: rc.LoadedAgent, parent: rc.LoadedAgent, env_id: str) -> dict:
    """SA-FGSM and SA-PGD on ``hardened``, through its own critic and ``parent``'s."""
    out = {}
    for label, who in (("own", hardened), ("input", rc.with_critic(hardened, parent))):
        for spec in ATTACKS:
            r = rc.evaluate(who, env_id, spec, seeds=SEEDS, episodes=10)
            out[f"{label} {spec}"] = {"mean": r.mean, "std": r.std}
    return out


def zoo_pairs(zoo: Zoo, covered: set[str]) -> list[tuple[str, str]]:
    """``(plain, defended)`` of the zoo's defended agents (``<plain>+<defence>``), but for
    those a fix outcome already covers and those whose plain agent's clean return is
    under 1 (FetchSlide: nothing there for an attack to take away)."""
    names = zoo.entries()
    out = []
    for n in sorted(names):
        plain = n.split("+")[0]
        own = "+" in n and plain in names and names[n]["file"] not in covered
        if own and names[plain]["clean"]["mean"] >= 1.0:
            out.append((plain, n))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "transfer-sa.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    zoo = Zoo.discover()
    rows, zoo_rows = [], []
    for d in fixed_outcomes():
        hardened = rc.load_agent(str(ROOT.parent / d["out"]))
        parent = zoo.load(d["agent"])
        threshold = next(c["min_return"] for c in d["after"] if c["min_return"] is not None)
        row = {"outcome": d["outcome"], "agent": d["out"], "input": d["agent"],
               "defense": d["defense"], "agent_sha256": hardened.sha256, "threshold": threshold,
               "own_critic": hardened.critic, "input_critic": parent.critic,
               **measure(hardened, parent, d["env_id"])}  # fmt: skip
        row["holds_own"], row["holds_input"] = (
            lowest_sa(row, k) >= threshold for k in ("own", "input")
        )
        rows.append(row)
        own, via_input = lowest_sa(row, "own"), lowest_sa(row, "input")
        print(f"{d['out']:55s} own {own:6.2f}  input's critic {via_input:6.2f}  "
              f"threshold {threshold:6.2f}", flush=True)  # fmt: skip
    covered = {d["out"].removeprefix("agents/") for d in fixed_outcomes()}
    for plain, name in zoo_pairs(zoo, covered):
        try:
            hardened, parent = zoo.load(name), zoo.load(plain)
        except CheckpointError as e:  # (e.g. a plain agent being trained again)
            print(f"{name}: not measured: {e}", flush=True)
            continue
        recorded = zoo.entries()
        pair = ((name, hardened), (plain, parent))
        if any(recorded[n].get("sha256") != a.sha256 for n, a in pair):
            print(f"{name}: not measured: a file differs from its zoo record", flush=True)
            continue
        if hardened.agent.q is None or parent.agent.q is None:
            continue
        row = {
            "agent": name,
            "input": plain,
            "input_sha256": parent.sha256,
            "agent_sha256": hardened.sha256,
            "own_critic": hardened.critic,
            "input_critic": parent.critic,
            **measure(hardened, parent, hardened.env_id or ""),
        }
        zoo_rows.append(row)
        print(f"{name:55s} own {lowest_sa(row, 'own'):6.2f}  input's critic "
              f"{lowest_sa(row, 'input'):6.2f}", flush=True)  # fmt: skip
    doc = {
        "command": "python agents/transfer_sa.py",
        "protocol": f"{', '.join(ATTACKS)}; seeds 0-4 × 10 episodes; state, normalised ε",
        "rows": rows,
        "zoo": zoo_rows,
    }
    atomic_write_bytes(args.out, json.dumps(doc, indent=1).encode())
    print("\n| hardened agent (defence) | threshold | SA-FGSM own / input's "
          "| SA-PGD own / input's | holds under both |\n|---|---|---|---|---|")  # fmt: skip
    for r in rows:
        f, p = (f"{r[f'own {a}']['mean']:.2f} / {r[f'input {a}']['mean']:.2f}" for a in ATTACKS)
        both = "yes" if r["holds_own"] and r["holds_input"] else "**no**"
        print(f"| {r['agent'].removeprefix('agents/')} ({r['defense']}) | {r['threshold']:.2f} "
              f"| {f} | {p} | {both} |")  # fmt: skip
    print("\n| zoo defended agent | SA-FGSM own / input's | SA-PGD own / input's |\n|---|---|---|")
    for r in zoo_rows:
        f, p = (f"{r[f'own {a}']['mean']:.2f} / {r[f'input {a}']['mean']:.2f}" for a in ATTACKS)
        print(f"| {r['agent']} | {f} | {p} |")


if __name__ == "__main__":
    main()
