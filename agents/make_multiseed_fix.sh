#!/usr/bin/env bash
# Issue 18, item 4: multi-seed verdicts. The same fix as agents/make_defended_sareg.sh
# (worst(eps=0.1), threshold 0.7 × the agent's own clean return, clean within 5 %, epochs
# chosen on seeds 100-104, verdict on 0-4) applied to 3 training seeds of each headline
# plain agent, so "fixed" is not one lucky run. Seed 0 is the zoo's agent (its outcome is
# make_defended_sareg.sh's); seeds 1 and 2 are trained here with the zoo agent's recorded
# train command, --seed k and --out agents/<env>/<algo>-seed<k>.safetensors, and added to
# the manifest as <env>/<algo>-seed<k> (<env>/<algo><recipe>-seed<k> for a recipe other than
# the paper's, e.g. -e0.3-n0.2-r0.3). Outcomes: agents/results/fix18-<env>-<name>-<defense>.json;
# `robustcheck results` puts the mean ± std over the seeds in RESULTS.md.
#
#   bash agents/make_multiseed_fix.sh [DEFENSE ...]      (default: auto)
#   AGENTS="FetchReach-v4/ddpg" SEEDS="1 2" bash agents/make_multiseed_fix.sh sareg auto
#
# Cost per seed (2-core VM): the training as its manifest records it (Reach DDPG, 100
# epochs: ~15 min on 2 threads) plus one fix (make_defended_sareg.sh's estimate: 2-35 min).
set -euo pipefail
cd "$(dirname "$0")/.."
BUDGET=${BUDGET:-30}
FIX_ARGS=${FIX_ARGS:-}
SEEDS=${SEEDS:-"1 2"}
AGENTS=${AGENTS:-"FetchReach-v4/ddpg FetchPush-v4/ddpg FetchPickAndPlace-v4/gofar"}
DEFENSES=${*:-auto}
threshold() { python -c "import robustcheck.zoo as z; print(round(0.7 * z.Zoo.discover().entries()['$1']['clean']['mean'], 2))"; }
pairs=""
for base in $AGENTS; do
  # seeds trained with the zoo agent's recorded command (agents/train_seeds.sh; an
  # assignment, so a failed training stops the script)
  names=$(bash agents/train_seeds.sh "$base" "$SEEDS")
  for name in $names; do pairs="$pairs $name:$(threshold "$name")"; done
done
# the fixes themselves are make_defended_sareg.sh's, with these agents and thresholds
AGENTS="$pairs" BUDGET=$BUDGET FIX_ARGS=$FIX_ARGS bash agents/make_defended_sareg.sh $DEFENSES
