#!/usr/bin/env bash
# Extra training seeds of zoo agents (issue 20 item 3, the paper's protocol; issue 18
# item 4's multi-seed fixes train theirs here too): each seed k is the zoo agent's recorded
# train command with --seed k, --threads 2 and --out agents/<env>/<algo><recipe>-seed<k>,
# added to the manifest as <env>/<algo><recipe>-seed<k> (<recipe>: empty for the paper's
# data recipe, else e.g. -e0.3-n0.2-r0.3: robustcheck.results_fix.recipe_tag). Seed 0 is
# the zoo agent itself (`robustcheck results` counts it in its seed group). Resumes a
# seed cut off mid-training (its .state), skips seeds in the manifest, and collects the
# agent's dataset with its recorded command first when it is missing. Prints the names.
#
#   bash agents/train_seeds.sh FetchPush-v4/ddpg "1 2 3 4"
#
# Cost: one training per seed as the manifest records it (FetchPush DDPG ≈ 12 min on
# 2 threads, agents/FINDINGS.md).
set -euo pipefail
cd "$(dirname "$0")/.."
base=$1; seeds=$2
entry() { python -c "import json, robustcheck.zoo as z; print(json.dumps(z.Zoo.discover().entries()['$1']))"; }
in_zoo() { python -c "import sys, robustcheck.zoo as z; sys.exit(0 if '$1' in z.Zoo.discover().entries() else 1)"; }
dataset() {  # (before the first training: a finished group needs no data)
  local cmd data
  cmd=$(entry "$base" | python -c "import json, sys; print(json.load(sys.stdin).get('collect_command') or '')")
  data=$(python -c "import shlex, sys; w = shlex.split(sys.argv[1]); print(w[w.index('--out') + 1] if '--out' in w else '')" "$cmd")
  [ -z "$data" ] || [ -d "$data" ] || [[ "$cmd" != "robustcheck collect "* ]] || $cmd >&2
}
tag=$(entry "$base" | python -c "import json, sys, robustcheck.results_fix as r; print(r.recipe_tag(json.load(sys.stdin)))")
for k in $seeds; do
  name="$base$tag-seed$k"; file="agents/$name.safetensors"
  if ! in_zoo "$name"; then
    r=""; [ -f "$file.state" ] && r="--resume"
    # (a file without .state is a finished training not yet added)
    [ -f "$file" ] && [ ! -f "$file.state" ] || {
      dataset
      eval robustcheck train "$(python agents/recorded_train.py "$base" --seed "$k" --out "$file" --threads 2)" $r >&2
    }
    robustcheck zoo add "$name" "$file" >&2
  fi
  echo "$name"
done
