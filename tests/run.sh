#!/usr/bin/env bash
# Runs every test of rigsynth, installing the test tools it needs first:
#   1. tests/tools/setup.sh — a Python venv (.venv) with usd-core and pytest, and the npm
#      gltf-validator in tests/tools/node_modules (idempotent; skipped when already there);
#   2. the Rust unit and integration tests, in release mode (faer is ~30x slower in debug);
#   3. the pytest suite (usd-core and glTF-Validator checks of the caches the Rust tests wrote).
# Usage: bash tests/run.sh            (from the repository root or anywhere)
set -euo pipefail
cd "$(dirname "$0")/.."

if [ -f tests/tools/setup.sh ]; then
  echo "== test tools"
  bash tests/tools/setup.sh
fi

export RIGSYNTH_CACHE_TEST_OUT="${RIGSYNTH_CACHE_TEST_OUT:-$(mktemp -d -t rigsynth-caches-XXXXXX)}"
echo "== cargo test --release (caches for the Python checks: $RIGSYNTH_CACHE_TEST_OUT)"
cargo test --release --all-targets 2>&1

if [ -d tests/python ] && [ -x .venv/bin/python ]; then
  echo "== pytest"
  .venv/bin/python -m pytest -q tests/python
fi
echo "== all tests passed"
