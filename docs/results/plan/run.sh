#!/bin/bash
# Timing runs of the executors (issue 13 item 6). Sequential; load recorded before each.
set -u
# usage: MCQR_CLI=… PYTHON=… bash run.sh WORKDIR   (PYTHON: a venv with mcqr-env[ray])
cfg="$(cd "$(dirname "$0")" && pwd)/quick-small.toml"
cli=${MCQR_CLI:-mcqr-cli}
py=${PYTHON:-python3}
mkdir -p "$1" && cd "$1"
log=times.txt
: > $log
t() { local name=$1; shift; echo "== $name load: $(cut -d' ' -f1-3 /proc/loadavg)" >> $log; local s=$(date +%s.%N); "$@" > $name.out 2>&1; local rc=$?; local e=$(date +%s.%N); echo "$name rc=$rc wall=$(echo "$e - $s" | bc) load-after: $(cut -d' ' -f1-3 /proc/loadavg)" >> $log; }
for preset in tiny; do
  t tiny-reproduce-j2 $cli reproduce --preset tiny --jobs 2 --out tiny-rep
  t tiny-ray-w1 $py -m mcqr_env.ray reproduce --quiet --preset tiny --out tiny-w1 --workers 1 --cli $cli --summary tiny-w1.json
  t tiny-ray-w2 $py -m mcqr_env.ray reproduce --quiet --preset tiny --out tiny-w2 --workers 2 --cli $cli --summary tiny-w2.json
done
t qs-reproduce-j2 $cli reproduce --config $cfg --jobs 2 --out qs-rep
t qs-ray-w1 $py -m mcqr_env.ray reproduce --quiet --config $cfg --out qs-w1 --workers 1 --cli $cli --summary qs-w1.json
t qs-ray-w2 $py -m mcqr_env.ray reproduce --quiet --config $cfg --out qs-w2 --workers 2 --cli $cli --summary qs-w2.json
t qs-reproduce-j1 $cli reproduce --config $cfg --jobs 1 --out qs-rep1
echo done >> $log
