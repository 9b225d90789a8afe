#!/usr/bin/env bash
# Jobs that outlive one device command: a run longer than the 10 minutes a
# command may take (the whole clone curriculum, ~17 min) goes on while the
# machine stays warm, and successive commands wait for it and bring back
# what it wrote. The device tool kills what a command leaves running unless
# it started a new process session, so each job here runs under setsid.
#
#   bash gpu_runs/device_bg.sh start NAME 'COMMAND'     # returns at once
#   bash gpu_runs/device_bg.sh wait SECONDS NAME...     # until they end or SECONDS pass
#
# A job runs in the repository root in the environment of
# gpu_runs/device_env.sh, with its own OUT=/tmp/bg/NAME (a command's $OUT is
# emptied before the next command); its output goes to /tmp/bg/NAME.log and
# its exit status to /tmp/bg/NAME.rc once it ends. `wait` prints each job's
# state and the tail of its log, and copies the logs into $OUT. What a job
# wrote elsewhere (a run directory under /tmp/runs) stays on the machine for
# the next command; copy what should come back into $OUT yourself.
# The next command must follow within the machine's 30 s idle window, or
# the machine goes back with the jobs.
set -u
ACTION=${1:-}; shift || true
BG=${DEVICE_BG_DIR:-/tmp/bg}; mkdir -p "$BG"  # DEVICE_BG_DIR: elsewhere (the tests)
case "$ACTION" in
  start)
    NAME=$1; CMD=$2
    [ -e "$BG/$NAME.log" ] && { echo "device_bg.sh: job $NAME exists already ($BG/$NAME.log)"; exit 2; }
    mkdir -p "$BG/$NAME"
    . gpu_runs/device_env.sh || exit 1  # here, not in the job: the wheels are installed before it starts
    OUT=$BG/$NAME setsid bash -c 'bash -c "$1"; echo $? > "$2"' _ "$CMD" "$BG/$NAME.rc" \
      > "$BG/$NAME.log" 2>&1 < /dev/null &
    echo "started $NAME (pid $!): $BG/$NAME.log"
    ;;
  wait)
    SECS=$1; shift
    END=$(( $(date +%s) + SECS ))
    while :; do
      left=0; for n in "$@"; do [ -e "$BG/$n.rc" ] || left=1; done
      [ "$left" = 0 ] || [ "$(date +%s)" -ge "$END" ] && break
      sleep 5
    done
    for n in "$@"; do
      if [ -e "$BG/$n.rc" ]; then s="ended, rc=$(cat "$BG/$n.rc")"; elif [ -e "$BG/$n.log" ]; then s="running"; else s="unknown"; fi
      echo "== $n: $s"
      [ -e "$BG/$n.log" ] && tr '\r' '\n' < "$BG/$n.log" | grep -v '^$' | grep -v -i warn | tail -8
      [ -n "${OUT:-}" ] && [ -e "$BG/$n.log" ] && cp "$BG/$n.log" "$OUT/"
    done
    ;;
  *)
    echo "usage: device_bg.sh start NAME 'COMMAND' | wait SECONDS NAME..."; exit 2 ;;
esac
