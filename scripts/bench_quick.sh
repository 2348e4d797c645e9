#!/usr/bin/env bash
# The default main job's target: `mcqr-cli reproduce` (preset `quick`) from a fresh directory
# with the binary built decides what it can in at most 20 minutes of wall time on the cores it
# is given, and decides at least the offline-RL claims and one paper's-size answer.
#
#     bash scripts/bench_quick.sh [OUT]     (OUT: a new directory; default: a temporary one)
#
# Prints the CPU kind, the wall and CPU time and the claims' answers, and exits non-zero when
# the wall time is over 20 minutes or the run decides less than the target. The binary is
# built first (its build time is not counted). Run it on an otherwise idle machine: a shared
# one measures the sharing.
set -euo pipefail
cd "$(dirname "$0")/.."

limit_s=1200
cargo build --release -p mcqr-cli --quiet
target_dir="$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
cli="$target_dir/release/mcqr-cli"
out="${1:-$(mktemp -d)/quick}"
if [ -e "$out" ] && [ -n "$(ls -A "$out" 2>/dev/null)" ]; then
  echo "bench_quick: $out is not empty; give a new directory" >&2
  exit 2
fi
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//') (family $(grep -m1 'cpu family' /proc/cpuinfo | cut -d: -f2 | tr -d ' '), model $(grep -m1 '^model[[:space:]]*:' /proc/cpuinfo | cut -d: -f2 | tr -d ' ')), $(nproc) cores"
echo "== reproduce (preset quick) into $out on: $cpu"
start=$(date +%s.%N)
times="$(mktemp)"
if command -v /usr/bin/time >/dev/null; then
  /usr/bin/time -v -o "$times" "$cli" reproduce --out "$out" >/dev/null
else
  "$cli" reproduce --out "$out" >/dev/null
fi
end=$(date +%s.%N)
python3 - "$out/claims.json" "$start" "$end" "$limit_s" "$times" <<'EOF'
import json, sys
claims = json.load(open(sys.argv[1]))
wall = float(sys.argv[3]) - float(sys.argv[2])
limit = float(sys.argv[4])
cpu = None
try:
    for line in open(sys.argv[5]):
        if "User time" in line:
            cpu = float(line.split(":")[1])
except OSError:
    pass
decided = [c["id"] for c in claims if c["verdict"] in ("supported", "contradicted")]
supported = {c["id"] for c in claims if c["verdict"] == "supported"}
paper = [c["id"] for c in claims if c["size"] == "excluded"]
equivalent = [c["id"] for c in claims if c["equivalence"] == "no-effect-as-large-as-delta"]
print(f"wall {wall:.1f} s (limit {limit:.0f} s)" + (f", user CPU {cpu:.0f} s" if cpu is not None else ""))
print(f"direction decided ({len(decided)}): {', '.join(decided) or 'none'}")
print(f"paper's size excluded ({len(paper)}): {', '.join(paper) or 'none'}")
print(f"no effect as large as δ ({len(equivalent)}): {', '.join(equivalent) or 'none'}")
offline = {"dqn-fails-offline", "cqr-beats-cql"}
ok = wall <= limit and offline <= supported and len(paper) >= 1
if not ok:
    print("bench_quick: target missed (≤ 20 min, the offline-RL claims decided, ≥ 1 paper's size answered)")
sys.exit(0 if ok else 1)
EOF
