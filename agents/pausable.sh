#!/usr/bin/env bash
# Run a background job that steps aside for heavy foreground work on this 2-core machine:
# while anyone holds /tmp/heavy.lock (`flock /tmp/heavy.lock <tests/benchmarks>`), the
# job's process group is stopped (SIGSTOP), and continued once the lock is free, so
# timings and test runs are not shared with a training. Logs go to LOG.
#
#   nohup setsid bash agents/pausable.sh LOG COMMAND... > /dev/null 2>&1 &
set -uo pipefail
log=$1; shift
setsid "$@" >> "$log" 2>&1 &
pid=$!
paused=0
while kill -0 "$pid" 2>/dev/null; do
  if flock -n /tmp/heavy.lock true; then
    [ $paused = 1 ] && kill -CONT -- "-$pid" 2>/dev/null && paused=0 && echo "[pausable $(date +%T)] continued" >> "$log"
  else
    [ $paused = 0 ] && kill -STOP -- "-$pid" 2>/dev/null && paused=1 && echo "[pausable $(date +%T)] paused" >> "$log"
  fi
  sleep 5
done
wait "$pid"; rc=$?
echo "[pausable $(date +%T)] exit $rc" >> "$log"
exit $rc
