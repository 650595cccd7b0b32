#!/usr/bin/env bash
# The zoo's defended agents (the paper's Table 3): for each task, harden the plain agents
# with `robustcheck fix` — DDPG+SCAA, GoFAR+SCAA, DDPG(SimSR)+SAR, GoFAR(SimSR)+SAR — and
# add them to agents/manifest.json as <env>/<algo>+scaa or <env>/<algo>-simsr+sar. One
# made from an earlier agent of its plain name (robustcheck.zoo.stale_defended) is re-made.
#
# Requirement: every attack of the paper at ε = 0.1 on the state (worst(eps=0.1)) keeps
# the return at ≥ 85 % of the plain agent's clean return on the results page's seeds 0-4,
# clean within 5 %. The fix chooses its epoch on held-out seeds 100-104 (--select-seeds),
# so the verdict on seeds 0-4 is a test, not the selection metric.
# A fix that runs out of budget keeps its best attempt (reported as "not fixed"). Where
# there is nothing to fine-tune (the agent already meets the requirement) or no fine-tuning
# epoch beat the input, the defended algorithm is trained from scratch with the plain
# agent's recorded recipe instead, as the paper trains its ARTs agents; the manifest then
# holds that train command and no fix command.
#
#   bash agents/make_defended.sh [ENV_ID ...]        (default: all four tasks)
#   PAIRS="gofar-simsr:scaa+sar" FIX_ARGS="--lr 0.0003" bash agents/make_defended.sh FetchReach-v4
set -euo pipefail
cd "$(dirname "$0")/.."
BUDGET=${BUDGET:-30}
PAIRS=${PAIRS:-"ddpg:scaa gofar:scaa ddpg-simsr:sar gofar-simsr:sar"}  # algo:defense
# --threads 1: SCAA/SAR updates gain nothing from a second torch thread (their attack's
# small ops; benchmarks/bench_train.py), and the evaluations run torch on one thread.
FIX_ARGS=${FIX_ARGS:-}  # more `robustcheck fix` options (recorded in the manifest's fix_command)
ENVS=${*:-"FetchReach-v4 FetchPush-v4 FetchPickAndPlace-v4 FetchSlide-v4"}
# The plain agent's recorded `robustcheck train` arguments with the defended algorithm,
# this output and one thread (SCAA/SAR gain nothing from a second).
from_scratch() { python agents/recorded_train.py "$1" --algo "$2" --out "$3" --threads 1; }
in_zoo() { python -c "import sys, robustcheck.zoo as z; sys.exit(0 if '$1' in z.Zoo.discover().entries() else 1)"; }
# why a defended zoo agent was made from an earlier agent of its plain name (empty: it was not)
stale() { python -c "import robustcheck.zoo as z; print(z.stale_defended(z.Zoo.discover().entries()).get('$1', ''))"; }
for env in $ENVS; do
  for pair in $PAIRS; do
    algo=${pair%%:*}; defense=${pair##*:}
    suffix=$defense; [ "$defense" = "scaa+sar" ] && suffix="sar+scaa"  # as the algorithm's name
    name="$env/$algo+$suffix"
    in_zoo "$env/$algo" || { echo "skip $name: $env/$algo is not in the zoo yet"; continue; }
    out="agents/$name.safetensors"
    if in_zoo "$name"; then
      why=$(stale "$name")
      [ -z "$why" ] && continue
      # its plain agent was retrained: harden today's (the old files stay in git history)
      echo "re-make $name: $why"
      mkdir -p ".runs/old/stale/$env"
      mv "$out" "$out".* "agents/$name.best-attempt.safetensors"* ".runs/old/stale/$env/" 2>/dev/null || true
    fi
    thr=$(python -c "import robustcheck.zoo as z; print(round(0.85 * z.Zoo.discover().entries()['$env/$algo']['clean']['mean'], 2))")
    resume=""; [ -d "$out.fixing" ] && resume="--resume"
    code=0
    if [ ! -f "$out.state" ]; then  # (a from-scratch training of it was interrupted: resume that)
      outcome=$(mktemp)
      rm -f "$outcome"  # (written by the fix: its absence afterwards means it crashed)
      set +e
      robustcheck fix "$env/$algo" --attack "worst(eps=0.1)" --min-return "$thr" \
          --defense "$defense" --budget "$BUDGET" --seeds 0-4 --select-seeds 100-104 \
          --episodes 10 --threads 1 --out "$out" --json "$outcome" $FIX_ARGS $resume
      code=$?
      set -e
      # 0 fixed, 1 not fixed; 1 without an outcome is a crash, not a verdict
      if [ $code -gt 1 ] || { [ $code = 1 ] && [ ! -f "$outcome" ]; }; then exit $((code > 1 ? code : 3)); fi
      rm -f "$outcome"
    fi
    file="$out"; [ -f "$file" ] || file="agents/$name.best-attempt.safetensors"
    if [ ! -f "$file" ]; then
      [ $code = 1 ] && echo "$name: no fine-tuning epoch improved on $env/$algo: training it from scratch"
      r=""; [ -f "$out.state" ] && r="--resume"
      eval robustcheck train "$(from_scratch "$env/$algo" "$(basename "$name")" "$out")" $r
      file="$out"
    fi
    robustcheck zoo add "$name" "$file"
  done
done
