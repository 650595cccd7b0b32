#!/usr/bin/env bash
# Issue 18's Table 3 analogue: the smoothness regulariser (SAReg, SA-DDPG's) and the
# attack-matched `--defense auto` on every plain agent whose clean return is at least
# twice the do-nothing floor. Requirement: every attack of the paper at ε = 0.1 on the
# state (worst(eps=0.1)) keeps the return at ≥ 0.7 × the plain agent's clean return
# (manifest, seeds 0-4), clean within 5 %; epochs chosen on held-out seeds 100-104, the
# verdict on seeds 0-4. Outputs: agents/<env>/<algo>+sareg.safetensors,
# agents/<env>/<algo>+auto.safetensors and agents/<env>/<algo>+scaa.worst.safetensors (or
# .best-attempt.safetensors when not fixed), the
# outcome JSON (before/after per attack, the defence auto chose and why) in
# agents/results/fix18-<env>-<algo>-<defense>.json and a PNG per fix. Nothing is added to
# the manifest: `robustcheck zoo add <env>/<algo>+sareg <file>` once a row is accepted.
#
# The commands, one per line (what this script runs; thresholds = 0.7 × manifest clean):
#
#   robustcheck collect --env FetchReach-v4 --episodes 2000 --seed 0 --out .data/FetchReach-v4-random-s0
#   robustcheck collect --env FetchPush-v4 --episodes 40000 --expert-fraction 0.1 --seed 0 --out .data/FetchPush-v4-mixed0.1-40k-s0
#   robustcheck collect --env FetchPickAndPlace-v4 --episodes 40000 --expert-fraction 0.1 --seed 0 --out .data/FetchPickAndPlace-v4-mixed0.1-40k-s0
#   (a fix regenerates a missing dataset itself from the recorded recipe; collecting first
#   keeps that hour out of the fixes: Reach ≈ 2 min, Push and PickAndPlace ≈ 40 min each)
#
#   F='--attack worst(eps=0.1) --seeds 0-4 --select-seeds 100-104 --episodes 10 --budget 30 --threads 1'
#   for D in sareg auto scaa; do
#   robustcheck fix FetchReach-v4/ddpg          $F --min-return 20.87 --defense $D --out agents/FetchReach-v4/ddpg+$D.safetensors
#   robustcheck fix FetchReach-v4/gcsl          $F --min-return 14.45 --defense $D --out agents/FetchReach-v4/gcsl+$D.safetensors
#   robustcheck fix FetchReach-v4/gofar         $F --min-return 18.62 --defense $D --out agents/FetchReach-v4/gofar+$D.safetensors
#   robustcheck fix FetchReach-v4/ddpg-simsr    $F --min-return 20.83 --defense $D --out agents/FetchReach-v4/ddpg-simsr+$D.safetensors
#   robustcheck fix FetchReach-v4/gofar-simsr   $F --min-return 19.25 --defense $D --out agents/FetchReach-v4/gofar-simsr+$D.safetensors
#   robustcheck fix FetchPush-v4/ddpg           $F --min-return 8.16  --defense $D --out agents/FetchPush-v4/ddpg+$D.safetensors
#   robustcheck fix FetchPush-v4/gcsl           $F --min-return 10.31 --defense $D --out agents/FetchPush-v4/gcsl+$D.safetensors
#   robustcheck fix FetchPush-v4/gofar          $F --min-return T     --defense $D --out agents/FetchPush-v4/gofar+$D.safetensors
#   robustcheck fix FetchPickAndPlace-v4/gcsl   $F --min-return 12.19 --defense $D --out agents/FetchPickAndPlace-v4/gcsl+$D.safetensors
#   robustcheck fix FetchPickAndPlace-v4/gofar  $F --min-return 13.35 --defense $D --out agents/FetchPickAndPlace-v4/gofar+$D.safetensors
#   done
#   (each also with --json agents/results/fix18-<env>-<algo>-$D.json --plot ….png)
#
# Wall time, from a 1-epoch trial of `fix FetchPush-v4/ddpg ... --defense auto --budget 1`
# (ddpg+sareg+scaa, SAReg on 64 rows then, 32 now; 2-core dev VM shared with a background
# training, 1 torch thread; a 200-episode --dataset, which changes no timing): 79 s =
# ~42 s of fixed cost (the before-checks and the re-verification: 10 evaluations × 50
# episodes each, twice) + one epoch of ~37 s (400 updates 17 s, the 10 per-epoch evaluations on seeds 100-104 ~20 s).
# Per epoch, by algorithm: DDPG ≈ 37 s, GCSL ≈ 40 s and GoFAR ≈ 60 s (both also refit their
# evaluation critic, 1000 TD updates ≈ 15 s, before each SA evaluation), SimSR +10 %.
# So each fix takes 1.5-2 min if the first epoch fixes it and at most, at --budget 30:
# DDPG ≈ 19 min, GCSL ≈ 21 min, GoFAR ≈ 31 min, DDPG(SimSR) ≈ 21 min, GoFAR(SimSR) ≈ 34 min;
# all 18 fixes ≤ 7.5 h sequentially (plus ≈ 1.5 h of dataset collection), about half on
# two cores with two fixes at a time (each is 1 torch thread + its env threads).
#
# scratch (the table's last column; runs only where the agent's `auto` fine-tuning ended
# not fixed): the defence auto chooses, trained from scratch with the agent's recorded
# recipe and judged the same way, 2 threads (training, not evaluation, dominates):
#
#   robustcheck fix AGENT $F --min-return T --defense auto --from-scratch-only --threads 2 --out agents/<env>/<algo>+auto.scratch.safetensors
#
#   bash agents/make_defended_sareg.sh [DEFENSE ...]        (default: sareg auto scaa; scaa: the paper's defence under the same requirement, the baseline column of RESULTS.md's table by defence; scratch: above)
#   BUDGET=20 FIX_ARGS="--sareg-ramp 0.25" bash agents/make_defended_sareg.sh sareg
#   RERUN=1 bash agents/make_defended_sareg.sh sareg   (also re-run fixes that kept nothing)
#   RECHECK=1 AGENTS=FetchReach-v4/ddpg-simsr bash agents/make_defended_sareg.sh sareg scaa auto
#     (fixed outcomes checked through the agent's own critic only: fixed again under the
#     transfer check, agents/FINDINGS.md)
set -euo pipefail
cd "$(dirname "$0")/.."
BUDGET=${BUDGET:-30}
FIX_ARGS=${FIX_ARGS:-}  # more `robustcheck fix` options (e.g. --kappa 10, --sareg-ramp 0.25)
DEFENSES=${*:-"sareg auto scaa"}
# NAME or NAME:THRESHOLD — every plain agent with a clean return ≥ 2 × the do-nothing
# floor; without a threshold: 0.7 × the agent's clean return in the manifest (seeds 0-4)
AGENTS=${AGENTS:-"FetchReach-v4/ddpg FetchReach-v4/gcsl FetchReach-v4/gofar
FetchReach-v4/ddpg-simsr FetchReach-v4/gofar-simsr FetchPush-v4/ddpg FetchPush-v4/gcsl
FetchPush-v4/gofar FetchPickAndPlace-v4/gcsl FetchPickAndPlace-v4/gofar"}
# the files of the fix written to STEM.safetensors (its logs, work dir, best attempt, SB3
# zip), and no other's: agents/<env>/<algo>+auto.* would also take +auto.scratch's
own_files() { for f in "$1".safetensors "$1".safetensors.* "$1".best-attempt.* "$1".zip; do [ -e "$f" ] && echo "$f"; done; true; }
in_zoo() { python -c "import sys, robustcheck.zoo as z; sys.exit(0 if '$1' in z.Zoo.discover().entries() else 1)"; }
entry() { python -c "import json, robustcheck.zoo as z; print(json.dumps(z.Zoo.discover().entries()['$1']))"; }
threshold() { entry "$1" | python -c "import json, sys; print(round(0.7 * json.load(sys.stdin)['clean']['mean'], 2))"; }
# whether a fix outcome JSON measured the zoo's agent of that name as it is now (not one
# retrained since): robustcheck.results_fix.measured_on, against the manifest's sha256
# and clean return (the fix's own seeds 0-4 × 10 episodes)
current() { entry "$1" | python -c "import json, sys; from robustcheck.results_fix import measured_on; e = json.load(sys.stdin); sys.exit(0 if measured_on(json.load(open('$2')), {'agent_sha256': e['sha256'], 'clean': e['clean']}) else 1)"; }
# each agent's own dataset, collected first with its recorded command when missing (a fix
# would regenerate it itself, into robustcheck's cache; this keeps that hour out of it)
for pair in $AGENTS; do
  cmd=$(entry "${pair%%:*}" | python -c "import json, sys; print(json.load(sys.stdin).get('collect_command') or '')")
  data=$(python -c "import shlex, sys; w = shlex.split(sys.argv[1]); print(w[w.index('--out') + 1] if '--out' in w else '')" "$cmd")
  [ -z "$data" ] || [ -d "$data" ] || [[ "$cmd" != "robustcheck collect "* ]] || $cmd
done
mkdir -p agents/results
for defense in $DEFENSES; do
  for pair in $AGENTS; do
    name=${pair%%:*}; thr=${pair##*:}
    [ "$thr" = "$name" ] && thr=$(threshold "$name")
    env=${name%%/*}; algo=${name##*/}
    stem="agents/$env/$algo+$defense"
    # the zoo's <algo>+scaa are the paper's defence under its SCR requirement: this
    # requirement's SCAA goes beside them, not over them
    [ "$defense" = scaa ] && stem="$stem.worst"
    args=(--defense "$defense" --threads 1)
    if [ "$defense" = scratch ]; then
      stem="agents/$env/$algo+auto.scratch"
      args=(--defense auto --from-scratch-only --threads 2)
      # only where fine-tuning with auto's defence was run and did not fix the agent
      python -c "import json, sys; d = json.load(open(sys.argv[1])); sys.exit(d['status'] == 'fixed')" \
          "agents/results/fix18-$env-$algo-auto.json" 2>/dev/null || continue
    fi
    out="$stem.safetensors"
    json="agents/results/fix18-$env-$algo-$defense.json"
    # an outcome measured on an earlier agent of this name (retrained since): set its
    # files aside (they stay in git history) and fix today's
    if [ -f "$json" ] && ! current "$name" "$json"; then
      echo "re-run $name ($defense): its outcome was measured on an earlier $name"
      mkdir -p ".runs/old/stale/$env"
      # shellcheck disable=SC2046
      mv $(own_files "$stem") "$json" "${json%.json}.png" ".runs/old/stale/$env/" 2>/dev/null || true
    fi
    # RECHECK=1: a fixed outcome whose SA checks went through the agent's own critic only
    # (before the fixer's transfer check, agents/transfer_sa.py) is set aside with its agent
    # (a zoo entry of that agent is removed, its files deleted: they stay in git history;
    # `zoo add` again once the new row is accepted), and fixed again under the check
    if [ -n "${RECHECK:-}" ] && [ -f "$json" ] && python -c "import json, sys; from robustcheck.results_fix import checked_transfer; d = json.load(open(sys.argv[1])); sys.exit(0 if d['status'] == 'fixed' and not checked_transfer(d) else 1)" "$json"; then
      echo "re-run $name ($defense): fixed under its own critic only"
      zname="$env/${stem##*/}"  # (<algo>+scaa.worst, not the paper's <algo>+scaa)
      if in_zoo "$zname"; then robustcheck zoo remove "$zname"; fi
      mkdir -p ".runs/old/own-critic/$env"
      # shellcheck disable=SC2046
      mv $(own_files "$stem") "$json" "${json%.json}.png" ".runs/old/own-critic/$env/" 2>/dev/null || true
    fi
    [ -f "$out" ] || [ -f "$stem.best-attempt.safetensors" ] && continue
    # a fix whose outcome is recorded but that kept no checkpoint (no epoch beat the
    # input) is not run again unless RERUN=1 asks (e.g. after a change to the fixer)
    [ -f "$json" ] && [ ! -d "$out.fixing" ] && [ -z "${RERUN:-}" ] && continue
    resume=""; [ -d "$out.fixing" ] && resume="--resume"
    rm -f "$json"  # (rewritten by the fix: its absence afterwards means it crashed)
    set +e
    # shellcheck disable=SC2086
    robustcheck fix "$name" --attack "worst(eps=0.1)" --min-return "$thr" "${args[@]}" \
        --seeds 0-4 --select-seeds 100-104 --episodes 10 --budget "$BUDGET" \
        --out "$out" --json "$json" \
        --plot "agents/results/fix18-$env-$algo-$defense.png" $FIX_ARGS $resume
    code=$?
    set -e
    # 0 fixed, 1 not fixed (the JSON says how far it got); 1 without a JSON: it crashed
    if [ $code -gt 1 ] || { [ $code = 1 ] && [ ! -f "$json" ]; }; then exit $((code > 1 ? code : 3)); fi
  done
done
