#!/usr/bin/env bash
# Rebuild the agent zoo: collect each task's dataset, train every missing agent with the
# paper's schedule (100 epochs × 20 cycles × 20 batches, batch 512), measure it and add it
# to agents/manifest.json. Resumable: finished agents are skipped, an interrupted training
# continues from its .state file. An agent in the manifest that was trained on another
# dataset than this run's (e.g. OBJ_EPISODES changed) is retrained on this run's and its
# entry replaced (the old checkpoint stays in git history). Hours of CPU: run it in the
# background.
#
#   bash agents/make_zoo.sh [ENV_ID ...]        (default: all four tasks)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${ROBUSTCHECK_DATA:-.data}
PATIENCE=${PATIENCE:-10}   # early stopping on the clean eval return, best epoch kept
# Episodes of that per-epoch evaluation: with 10 (the first zoo agents), an object-task
# agent succeeding 20-30 % of the time swings ±3 between epochs, and early stopping chose
# the luckiest epoch; 50 make the choice (and the patience) mean something.
EVAL_EPISODES=${EVAL_EPISODES:-50}
# No early stop before this epoch: offline DDPG on FetchPush (40000 episodes) sat at the
# do-nothing return for its first 11 epochs, and patience 10 alone ended it there.
MIN_EPOCHS=${MIN_EPOCHS:-30}
# SimSR agents on the object tasks learn slower: GoFAR-SimSR on FetchPush was still near
# the do-nothing return (3.6) at epoch 30, DDPG-SimSR left it only at epoch 13.
MIN_EPOCHS_SIMSR=${MIN_EPOCHS_SIMSR:-60}
# Torch threads per training. One training at a time on the 2-core machine: 2 threads give
# DDPG 1.6x and GoFAR 1.2x the updates/s of 1 (batch 512; the zoo before session 4 used 1).
THREADS=${THREADS:-2}
ALGOS=${ALGOS:-"ddpg gcsl gofar ddpg-simsr gcsl-simsr gofar-simsr"}
ENVS=${*:-"FetchReach-v4 FetchPush-v4 FetchPickAndPlace-v4 FetchSlide-v4"}
# Episodes per dataset: 2000 for FetchReach (random, as GoFAR); object tasks OBJ_EPISODES
# (90 % random + 10 % expert; GoFAR's buffers hold up to 2e6 transitions = 40000 episodes).
OBJ_EPISODES=${OBJ_EPISODES:-2000}
for env in $ENVS; do
  frac=0.1; episodes=$OBJ_EPISODES; data="$DATA/$env-mixed0.1-s0"
  [ "$episodes" = 2000 ] || data="$DATA/$env-mixed0.1-$((episodes / 1000))k-s0"
  if [ "$env" = "FetchReach-v4" ]; then frac=0; episodes=2000; data="$DATA/$env-random-s0"; fi
  [ -d "$data" ] || robustcheck collect --env "$env" --episodes "$episodes" \
      --expert-fraction "$frac" --seed 0 --out "$data"
  for algo in $ALGOS; do
    name="$env/$algo"
    out="agents/$env/$algo.safetensors"
    # the dataset the manifest's agent was trained on ("" when not in the zoo)
    trained_on=$(python -c "import shlex, robustcheck.zoo as z; e = z.Zoo.discover().entries().get('$name'); c = shlex.split((e or {}).get('train_command') or ''); print(c[c.index('--dataset') + 1] if '--dataset' in c else ('?' if e else ''))")
    [ "$trained_on" = "$data" ] && continue
    [ "$trained_on" = "?" ] && continue  # no recorded dataset: keep it
    # continue an interrupted training of this run's data; replace anything else there
    on_disk=$(python -c "from robustcheck.checkpoint import load_tensors; print(load_tensors('$out')[1]['dataset']['path'])" 2>/dev/null || true)
    resume=""
    if [ -f "$out.state" ] && [ "$on_disk" = "$data" ]; then resume="--resume"
    elif [ -f "$out" ]; then
      echo "retrain $name on $data (the zoo's was trained on ${trained_on:-?})"
      resume="--overwrite"
    fi
    min_epochs=$MIN_EPOCHS
    [[ "$algo" == *-simsr && "$env" != FetchReach-v4 ]] && min_epochs=$MIN_EPOCHS_SIMSR
    # the zoo's SimSR agents are Thm. 1 as written (scale 1; the default is now 1 − γ)
    simsr=""
    [[ "$algo" == *-simsr ]] && simsr="--simsr-scale 1"
    robustcheck train --env "$env" --algo "$algo" --dataset "$data" --out "$out" --seed 0 \
        --patience "$PATIENCE" --eval-episodes "$EVAL_EPISODES" \
        --min-epochs "$min_epochs" --threads "$THREADS" $simsr $resume
    robustcheck zoo add "$name" "$out"
  done
done
