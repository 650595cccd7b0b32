#!/usr/bin/env bash
# The background queue of long runs (issues 18 and 20), in order. Every step resumes or
# skips what is done, and writes only tracked outputs (agents/...), so a session that ends
# mid-queue loses at most the step in progress: commit each output as it lands and start
# the queue again in the next session:
#
#   nohup setsid bash agents/pausable.sh .runs/queue.log bash agents/queue.sh > /dev/null 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
step() { echo "[queue $(date +%T)] $*"; }
# 1. issue 18 item 4: the multi-seed auto fix of FetchReach DDPG (seeds 1 and 2 trained
#    with the zoo agent's recorded command into agents/FetchReach-v4/ddpg-seed<k>)
step "multi-seed fix: FetchReach-v4/ddpg seeds 1 2"
AGENTS="FetchReach-v4/ddpg" SEEDS="1 2" bash agents/make_multiseed_fix.sh auto
step "done"
