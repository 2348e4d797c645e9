#!/usr/bin/env bash
# Same bits on aarch64: builds mcqr-cli and the learner's primitive tests for
# aarch64-unknown-linux-gnu (NEON kernels), runs them under qemu-aarch64 user-mode emulation
# (IEEE-exact, fused multiply-add included), and checks the recorded SHA-256 files
# (tests/data/tiny-outputs.sha256, tests/data/dqn-collection.sha256) and the per-primitive
# digests (crates/cqr-learn/tests/data/primitive-bits.sha256).
#
# Installs what it needs where it can (the Rust target through rustup; qemu-user and the
# aarch64 cross linker from Debian's packages when running as root with apt-get). Where
# something cannot be installed the check is skipped with a message naming what is missing.
# The last line is the summary: `cross-arch: passed ...`, `cross-arch: FAILED ...` or
# `cross-arch: skipped (...)`; the exit status is 0 when passed or skipped, 1 when failed.
# MCQR_CROSS_ARCH=skip skips it on purpose (saying so); MCQR_CROSS_ARCH=require turns a
# skip into a failure.
set -uo pipefail
cd "$(dirname "$0")/.."

target=aarch64-unknown-linux-gnu
sysroot=/usr/aarch64-linux-gnu

skip() {
  echo "cross-arch: skipped ($1)"
  if [ "${MCQR_CROSS_ARCH:-}" = require ]; then exit 1; fi
  exit 0
}

if [ "${MCQR_CROSS_ARCH:-}" = skip ]; then skip "MCQR_CROSS_ARCH=skip"; fi

# What is missing, installed where possible.
if ! rustup target list --installed 2>/dev/null | grep -qx "$target"; then
  timeout 300 rustup target add "$target" >/dev/null 2>&1 || true
fi
need=()
command -v qemu-aarch64 >/dev/null 2>&1 || need+=(qemu-user)
command -v aarch64-linux-gnu-gcc >/dev/null 2>&1 || need+=(gcc-aarch64-linux-gnu)
[ -e "$sysroot/lib/ld-linux-aarch64.so.1" ] || need+=(libc6-dev-arm64-cross)
if [ ${#need[@]} -gt 0 ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing ${need[*]} (Debian packages)"
  (timeout 300 apt-get update -qq && DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -qq "${need[@]}") >/dev/null 2>&1 || true
fi
missing=()
rustup target list --installed 2>/dev/null | grep -qx "$target" || missing+=("the Rust target $target (rustup target add $target)")
command -v qemu-aarch64 >/dev/null 2>&1 || missing+=("qemu-aarch64 (Debian: qemu-user)")
command -v aarch64-linux-gnu-gcc >/dev/null 2>&1 || missing+=("aarch64-linux-gnu-gcc (Debian: gcc-aarch64-linux-gnu)")
[ -e "$sysroot/lib/ld-linux-aarch64.so.1" ] || missing+=("the aarch64 C library in $sysroot (Debian: libc6-dev-arm64-cross)")
if [ ${#missing[@]} -gt 0 ]; then
  skip "missing: $(IFS=';'; echo "${missing[*]}")"
fi

export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L $sysroot"
start=$(date +%s)
echo "== building mcqr-cli and the learner's library tests for $target"
cargo build --release -q -p mcqr-cli --target "$target" || { echo "cross-arch: FAILED (the $target build)"; exit 1; }
target_dir="$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
cli="$target_dir/$target/release/mcqr-cli"
echo "   built in $(( $(date +%s) - start )) s"

failed=()
results=()

echo "== primitives and matrix kernels under qemu-aarch64 (NEON against the portable loops, digests against x86-64's)"
if cargo test --release -q -p cqr-learn --lib --target "$target" -- primitive_bits matmul 2>&1 | tail -n 4; then
  results+=("primitives: as recorded")
else
  failed+=("primitives or matrix kernels (cargo test -p cqr-learn --lib --target $target under qemu)")
fi

# Runs `$cli ARGS…` under qemu into a fresh OUT, then checks the hash file HASHES inside it.
check_hashes() {
  local hashes=$1 name=$2
  shift 2
  local out
  out="$(mktemp -d)/out"
  if ! qemu-aarch64 -L "$sysroot" "$cli" "$@" --out "$out" >"$out.log" 2>&1; then
    failed+=("$name: mcqr-cli $* exited non-zero (see $out.log)")
    return
  fi
  local total ok
  total=$(grep -cv '^#' "$hashes")
  ok=$(cd "$out" && grep -v '^#' "$OLDPWD/$hashes" | sha256sum -c 2>/dev/null | grep -c ': OK$')
  echo "   $name: $ok/$total files as recorded"
  results+=("$name $ok/$total")
  if [ "$ok" != "$total" ]; then
    (cd "$out" && grep -v '^#' "$OLDPWD/$hashes" | sha256sum -c 2>/dev/null | grep -v ': OK$' | head -n 20)
    failed+=("$name: $ok/$total")
  fi
}

echo "== mcqr-cli under qemu-aarch64: the recorded hashes"
check_hashes tests/data/tiny-outputs.sha256 "tiny reproduction" reproduce --preset tiny --jobs 2
check_hashes tests/data/dqn-collection.sha256 "online-DQN collection" \
  collect --behaviour dqn --dqn-episodes 3 --train-tasks 1 --test-tasks 0 --support 100 --query 100 --seed 4

took=$(( $(date +%s) - start ))
if [ ${#failed[@]} -gt 0 ]; then
  echo "cross-arch: FAILED on $target under qemu ($(IFS=';'; echo "${failed[*]}")) in ${took} s"
  exit 1
fi
echo "cross-arch: passed on $target under qemu ($(IFS=';'; echo "${results[*]}")) in ${took} s"
