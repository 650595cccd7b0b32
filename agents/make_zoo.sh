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
#   OBJ_EPISODES=40000 OBJ_EXPERT=0.3 EXPERT_NOISE=0.2 EXPERT_RANDOM=0.3 SIMSR_SCALE= \
#       bash agents/make_zoo.sh FetchPush-v4     (the exploring-expert recipe, bounded SimSR)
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
# The object tasks' expert share and its exploration (collect --expert-noise/-random): the
# paper's recipe is 0.1 with a noiseless scripted expert; 0.3 with noise 0.2 and random 0.3
# trains FetchPush GoFAR to the paper's level over 5 seeds (agents/FINDINGS.md).
OBJ_EXPERT=${OBJ_EXPERT:-0.1}
EXPERT_NOISE=${EXPERT_NOISE:-0}
EXPERT_RANDOM=${EXPERT_RANDOM:-0}
# SimSR's scale: 1 is Thm. 1 as written, what the zoo's SimSR agents were trained with;
# empty (SIMSR_SCALE=) leaves train's bounded default, 1 − γ.
SIMSR_SCALE=${SIMSR_SCALE-1}
policy="mixed$OBJ_EXPERT"; explore=""
if [ "$EXPERT_NOISE" != 0 ] || [ "$EXPERT_RANDOM" != 0 ]; then
  policy="$policy-n$EXPERT_NOISE-r$EXPERT_RANDOM"  # the name collect gives such data
  explore="--expert-noise $EXPERT_NOISE --expert-random $EXPERT_RANDOM"
fi
for env in $ENVS; do
  frac=$OBJ_EXPERT; episodes=$OBJ_EPISODES; data="$DATA/$env-$policy-s0"; ex=$explore
  [ "$episodes" = 2000 ] || data="$DATA/$env-$policy-$((episodes / 1000))k-s0"
  if [ "$env" = "FetchReach-v4" ]; then frac=0; episodes=2000; ex=""; data="$DATA/$env-random-s0"; fi
  # shellcheck disable=SC2086
  [ -d "$data" ] || robustcheck collect --env "$env" --episodes "$episodes" \
      --expert-fraction "$frac" $ex --seed 0 --out "$data"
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
    simsr=""
    [[ "$algo" == *-simsr && -n "$SIMSR_SCALE" ]] && simsr="--simsr-scale $SIMSR_SCALE"
    robustcheck train --env "$env" --algo "$algo" --dataset "$data" --out "$out" --seed 0 \
        --patience "$PATIENCE" --eval-episodes "$EVAL_EPISODES" \
        --min-epochs "$min_epochs" --threads "$THREADS" $simsr $resume
    robustcheck zoo add "$name" "$out"
  done
done
