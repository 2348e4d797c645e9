#!/usr/bin/env bash
# The project's test command (README): Rust tests and bench builds in the one release
# profile (burn compiles once), then the Python package installed into a fresh virtual
# environment as a user would (with the `ray` extra), and its pytest suite (warnings are
# errors), which runs the reproduction's plan on a local Ray with the mcqr-cli built here;
# then the learners' package (./crates/pylearn) and its suite, which compares its runs with
# that mcqr-cli's byte for byte;
# last, the same bits on aarch64 (scripts/cross_arch.sh: an aarch64 build under qemu checks
# the recorded hashes, or is skipped naming what is missing), and a summary.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== module structure: no import cycle of any length, no glob over a crate's own modules"
python3 scripts/test_mutual_imports.py
python3 scripts/mutual_imports.py
echo "== sizes: production files over 800 lines and functions over 100 fail the run; the CLI is counted against 1,500"
python3 scripts/test_sizes.py
python3 scripts/sizes.py --check-files

echo "== cargo test (release profile)"
cargo test --release --workspace
# The hostile-input suite again, its counts per class shown.
cargo test --release --workspace --test hostile -- --nocapture

echo "== cargo bench --no-run (benches compile)"
cargo bench --workspace --no-run

echo "== Python: fresh venv, pip install ./crates/pyenv and ./crates/pylearn, pytest"
venv="${MCQR_TEST_VENV:-$(mktemp -d)/venv}"
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
if ! "$venv/bin/python" -m pip install --quiet './crates/pyenv[test,ray]' mcap mcap-protobuf-support; then
  # Only the Ray executor's test needs the extra; it skips itself, saying so, without ray.
  echo "warning: the [ray] extra could not be installed; installing without it (test_ray_plan.py will be skipped)"
  "$venv/bin/python" -m pip install --quiet './crates/pyenv[test]' mcap mcap-protobuf-support
fi
# The Ray executor's tests run the mcqr-cli that `cargo test` built (CARGO_TARGET_DIR honoured).
target_dir="$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
export MCQR_CLI="$target_dir/release/mcqr-cli"
# One pytest run per suite: pytest takes its config (filterwarnings = error) from the
# suite's own pyproject.toml; the MCAP decode suite has none, so -W error is explicit.
"$venv/bin/python" -m pytest -q crates/pyenv/tests
# The learners' package (it compiles burn; the env package does not), in the same venv: its
# same-bits tests run the mcqr-cli built above, and its worked-example test runs
# examples/mpe2_spread.py at the tiny size (mpe2 comes with both packages' test extras).
"$venv/bin/python" -m pip install --quiet './crates/pylearn[test]'
"$venv/bin/python" -m pytest -q crates/pylearn/tests
"$venv/bin/python" -m pytest -q -W error crates/uav-env/tests/python

echo "== same bits on aarch64 (NEON, under qemu-aarch64)"
# Its output goes to a file first (a `tee /dev/stderr` would reopen, and so truncate, a log
# file this script's stderr is redirected to), then here; its last line is the summary's.
cross_log="$(mktemp)"
cross_rc=0
bash scripts/cross_arch.sh >"$cross_log" 2>&1 || cross_rc=$?
cat "$cross_log"
cross="$(tail -n 1 "$cross_log")"
if [ "$cross_rc" != 0 ]; then echo "$cross"; exit 1; fi

echo "== summary"
echo "Rust, Python and hostile-input suites: passed"
echo "$cross"
