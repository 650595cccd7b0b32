#!/usr/bin/env bash
# The background queue of long runs (issues 18 and 20), in order. Every step resumes or
# skips what is done, and writes only tracked outputs (agents/...), so a session that ends
# mid-queue loses at most the step in progress: commit each output as it lands and start
# the queue again in the next session:
#
#   nohup setsid bash agents/pausable.sh .runs/queue.log bash agents/queue.sh > /dev/null 2>&1 &
#   STEPS="reach-ddpg" nohup setsid bash agents/pausable.sh ...   (some steps, in this order)
#
# Steps that need a 40000-episode dataset (push*, pick: ~45 min to collect into .data/,
# which a new checkout does not have) go first in a session, so the data is used before
# it ends. (Edit this file by replacing it, e.g. `git checkout`, never in place: a running
# bash reads its script as it goes.)
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
STEPS=${STEPS:-"push push-fix push-simsr push-scratch push-multiseed push-seeds push-defences reach-recheck pick pick-seeds multiseed reach-ddpg reach-gcsl reach-gofar"}
step() { echo "[queue $(date +%T)] $*"; }
in_zoo() { python -c "import sys, robustcheck.zoo as z; sys.exit(0 if '$1' in z.Zoo.discover().entries() else 1)"; }

# issue 18 item 4: the multi-seed auto fix of FetchReach DDPG (seeds 1 and 2 trained with
# the zoo agent's recorded command into agents/FetchReach-v4/ddpg-seed<k>; done in session 18)
multiseed() { AGENTS="FetchReach-v4/ddpg" SEEDS="1 2" bash agents/make_multiseed_fix.sh auto; }

# issue 18: the Reach fixes that held SA through their own critic only, fixed again with
# the fixer's transfer check (agents/FINDINGS.md: DDPG(SimSR)+SCAA 26.34 own, 7.25 through
# its input's critic; +SAReg 17.21; auto held by 0.19)
reach_recheck() { RECHECK=1 AGENTS="FetchReach-v4/ddpg-simsr" bash agents/make_defended_sareg.sh sareg scaa auto; }

# issue 20 item 1 / issue 18: the FetchPush zoo moves to the exploring-expert recipe
# (agents/FINDINGS.md: GoFAR 19.03 ± 0.36 over 5 seeds, DDPG 21.53 on seed 0), plain agents
# first; each agent replaces its zoo entry as it finishes (make_zoo.sh resumes)
push() {
  OBJ_EPISODES=40000 OBJ_EXPERT=0.3 EXPERT_NOISE=0.2 EXPERT_RANDOM=0.3 SIMSR_SCALE= \
    ALGOS="ddpg gcsl gofar" bash agents/make_zoo.sh FetchPush-v4
}

# issue 20 item 2: the FetchPush SimSR agents on the same data, with train's bounded SimSR
# scale (1 − γ; the zoo's were Thm. 1 as written on the noiseless 10 % expert data:
# 3.4-7.5 against the paper's 12.6-17.4); 60 epochs at least each (make_zoo.sh)
push_simsr() {
  OBJ_EPISODES=40000 OBJ_EXPERT=0.3 EXPERT_NOISE=0.2 EXPERT_RANDOM=0.3 SIMSR_SCALE= \
    ALGOS="ddpg-simsr gcsl-simsr gofar-simsr" bash agents/make_zoo.sh FetchPush-v4
}

# issue 18: the Table 3 analogue's object-task rows on the rebuilt FetchPush agents (the
# attack-matched fix first, the column the README quotes; then SAReg and SCAA alone), and
# item 4's multi-seed verdict on Push DDPG (seeds 1, 2 trained with its recorded command);
# all on the push step's dataset (a new checkout collects it again first, ~45 min)
PUSH_AGENTS="FetchPush-v4/ddpg FetchPush-v4/gcsl FetchPush-v4/gofar"
push_fix() { AGENTS=$PUSH_AGENTS bash agents/make_defended_sareg.sh auto; }
# the fallback where fine-tuning did not fix (auto's defence trained from scratch with the
# agent's recorded recipe; make_defended_sareg.sh runs it only where auto ended not fixed)
push_scratch() { AGENTS=$PUSH_AGENTS bash agents/make_defended_sareg.sh scratch; }
# (--patience 10: a fix with no better epoch in 10, past SAReg's ramp, stops; the Push
# fixes of push-fix ran all 30 epochs after their best came early: agents/FINDINGS.md)
push_multiseed() { AGENTS="FetchPush-v4/ddpg" SEEDS="1 2" FIX_ARGS="--patience 10" bash agents/make_multiseed_fix.sh auto; }
push_defences() { AGENTS=$PUSH_AGENTS FIX_ARGS="--patience 10" bash agents/make_defended_sareg.sh sareg scaa; }

# issue 20 item 3: trained seeds 1-4 of the rebuilt object-task agents, each with its zoo
# agent's recorded command (seed 0: the zoo agent; FetchPush GoFAR's five are done:
# FetchPush-v4/gofar-e0.3-n0.2-r0.3-seed0..4); ~12-15 min each on 2 threads
push_seeds() { for a in ddpg gcsl; do bash agents/train_seeds.sh "FetchPush-v4/$a" "1 2 3 4" > /dev/null; done; }
pick_seeds() { for a in ddpg gcsl gofar; do bash agents/train_seeds.sh "FetchPickAndPlace-v4/$a" "1 2 3 4" > /dev/null; done; }

# issue 20 item 1: the FetchPickAndPlace zoo on the same exploring-expert recipe
# (agents/FINDINGS.md: DDPG 18.27 on seed 0, the paper 14.82)
pick() {
  OBJ_EPISODES=40000 OBJ_EXPERT=0.3 EXPERT_NOISE=0.2 EXPERT_RANDOM=0.3 SIMSR_SCALE= \
    ALGOS="ddpg gcsl gofar" bash agents/make_zoo.sh FetchPickAndPlace-v4
}

# issue 20 item 3: a plain FetchReach agent over 5 trained seeds with its zoo agent's
# recipe; one seed per reproduce call, kept in agents/FetchReach-v4/ as it finishes (and
# added to the zoo as FetchReach-v4/<algo>-seed<k>), so a session's end loses one seed at
# most; seeds 1 and 2 of DDPG are the multi-seed fix's (the same recipe and settings)
reach_seeds() {  # ALGO [reproduce options]
  local algo=$1; shift
  local out=.runs/reproduce-FetchReach-v4-$algo
  mkdir -p "$out"
  for k in 0 1 2 3 4; do
    local kept=agents/FetchReach-v4/$algo-seed$k.safetensors
    # finished: in the zoo (`train` keeps its .state after the last epoch), or no .state
    if in_zoo "FetchReach-v4/$algo-seed$k" || { [ -f "$kept" ] && [ ! -f "$kept.state" ]; }; then
      rm -f "$out/$(basename "$kept").state"  # (what is kept is final: reproduce reuses it)
      for f in "$kept" "$kept".log.*; do cp -f "$f" "$out/"; done
    else
      step "reproduce FetchReach-v4 $algo seed $k"
      robustcheck reproduce --env FetchReach-v4 --algo "$algo" --seeds "$k" --threads 2 --out-dir "$out" "$@"
      for f in "$out/$algo-seed$k.safetensors" "$out/$algo-seed$k.safetensors".log.*; do cp "$f" agents/FetchReach-v4/; done
    fi
    in_zoo "FetchReach-v4/$algo-seed$k" || robustcheck zoo add "FetchReach-v4/$algo-seed$k" "$kept"
  done
  robustcheck reproduce --env FetchReach-v4 --algo "$algo" --seeds 0-4 --threads 2 --out-dir "$out" "$@"
  cp "$out/reproduce.json" "agents/results/reproduce-FetchReach-v4-$algo.json"
}

for s in $STEPS; do
  step "$s"
  case $s in
    multiseed) multiseed ;;
    push) push ;;
    reach-recheck) reach_recheck ;;
    push-fix) push_fix ;;
    push-multiseed) push_multiseed ;;
    push-defences) push_defences ;;
    push-seeds) push_seeds ;;
    push-scratch) push_scratch ;;
    push-simsr) push_simsr ;;
    pick-seeds) pick_seeds ;;
    pick) pick ;;
    reach-ddpg) reach_seeds ddpg ;;
    reach-gcsl) reach_seeds gcsl --lr-actor 0.001 ;;
    reach-gofar) reach_seeds gofar --patience 10 ;;
    *) echo "unknown step $s" >&2; exit 2 ;;
  esac
  step "$s: done"
done
