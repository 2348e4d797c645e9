#!/bin/bash
# Timing runs of the executors on the quick preset (issue 13 item 6), one after another on an
# otherwise idle machine; load average recorded before and after each.
# usage: MCQR_CLI=… PYTHON=… [RUNS="…"] [PIN="taskset -c 0"] bash run-quick.sh WORKDIR
#   PYTHON: a venv with mcqr-env[ray]; RUNS: which of the runs below (default all three);
#   PIN: a prefix that pins the run to cores (a 1-worker run beside other work).
set -u
cli=${MCQR_CLI:-mcqr-cli}
py=${PYTHON:-python3}
mkdir -p "$1" && cd "$1"
log=${LOG:-times-quick.txt}
runs=${RUNS:-quick-reproduce-j2 quick-ray-w2 quick-ray-w1 quick-reproduce-j1}
pin=${PIN:-}
t() {
  local name=$1; shift
  case " $runs " in *" $name "*) ;; *) return ;; esac
  echo "== $name ${pin:+($pin) }start $(date -u +%FT%TZ) load: $(cut -d' ' -f1-3 /proc/loadavg)" >> $log
  local s=$(date +%s.%N)
  /usr/bin/time -v "$@" > $name.out 2> $name.time; local rc=$?
  local e=$(date +%s.%N)
  echo "$name rc=$rc wall=$(echo "$e - $s" | bc) load-after: $(cut -d' ' -f1-3 /proc/loadavg)" >> $log
  grep -E "User time|System time|Maximum resident" $name.time | sed 's/^\s*/    /' >> $log
}
t quick-reproduce-j2 $pin $cli reproduce --preset quick --jobs 2 --out quick-rep
t quick-ray-w2 $pin $py -m mcqr_env.ray reproduce --quiet --preset quick --out quick-w2 --workers 2 --cli $cli --summary quick-w2.json
t quick-ray-w1 $pin $py -m mcqr_env.ray reproduce --quiet --preset quick --out quick-w1 --workers 1 --cli $cli --summary quick-w1.json
t quick-reproduce-j1 $pin $cli reproduce --preset quick --jobs 1 --out quick-rep1
echo done >> $log
