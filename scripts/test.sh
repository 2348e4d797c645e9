#!/usr/bin/env bash
# The project's test command (README): Rust tests and bench builds in the one release
# profile (burn compiles once), then the Python package installed into a fresh virtual
# environment as a user would, and its pytest suite (warnings are errors).
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo test (release profile)"
cargo test --release --workspace

echo "== cargo bench --no-run (benches compile)"
cargo bench --workspace --no-run

echo "== Python: fresh venv, pip install ./crates/pyenv, pytest"
venv="${MCQR_TEST_VENV:-$(mktemp -d)/venv}"
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet './crates/pyenv[test]' mcap mcap-protobuf-support
# Each suite from its own directory so its pytest config (filterwarnings = error) applies.
(cd crates/pyenv && "$venv/bin/python" -m pytest -q)
"$venv/bin/python" -m pytest -q -W error crates/uav-env/tests/python
