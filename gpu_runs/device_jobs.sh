#!/usr/bin/env bash
# Run several measurement jobs in one device command, within one deadline.
#
#   bash gpu_runs/device_jobs.sh SECONDS [SEED_TGZ] -- 'NAME:COMMAND' ...
#
# Each job runs in the repository root in the environment of
# gpu_runs/device_env.sh (wheels, $OUT, JAX cache); its output goes to
# $OUT/NAME.log. A job starts only if at least 30 s of the deadline are left
# and is killed when the deadline passes, so the command always returns what
# finished. A NAME that starts with '&' runs in the background beside the
# next jobs (e.g. two measurements sharing one GPU; give each a share with
# XLA_PYTHON_CLIENT_MEM_FRACTION); the script waits for them at the end.
# SEED_TGZ (optional): a run directory packed by device_train.sh,
# unpacked into /tmp/runs first.
set -u
SECS=$1; shift
SEED=""
if [ "${1:-}" != "--" ]; then SEED=$1; shift; fi
[ "${1:-}" = "--" ] && shift
END=$(( $(date +%s) + SECS ))
. "$(dirname "$0")/device_env.sh"
[ -n "$SEED" ] && [ -f "$SEED" ] && tar xzf "$SEED" -C /tmp/runs
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null | tee "$OUT/gpu.txt"
for job in "$@"; do
  name=${job%%:*}; cmd=${job#*:}
  bg=""; [ "${name#&}" != "$name" ] && { bg=1; name=${name#&}; }
  left=$(( END - $(date +%s) ))
  if [ "$left" -lt 30 ]; then echo "[$name] skipped: ${left}s left" | tee -a "$OUT/jobs.log"; continue; fi
  run_job() {
    local t0; t0=$(date +%s)
    timeout "$2" bash -c "$3" > "$OUT/$1.log" 2>&1
    echo "[$1] rc=$? $(( $(date +%s) - t0 ))s: $(tail -c 300 "$OUT/$1.log" | tr '\r' '\n' | grep -v '^$' | tail -1)" \
      | tee -a "$OUT/jobs.log"
  }
  if [ -n "$bg" ]; then run_job "$name" "$left" "$cmd" & else run_job "$name" "$left" "$cmd"; fi
done
wait
