#!/usr/bin/env bash
# Runs every test of rigsynth, installing the test tools it needs first:
#   1. tests/tools/setup.sh — a Python venv (.venv) with usd-core and pytest, and the npm
#      gltf-validator in tests/tools/node_modules (idempotent; skipped when already there);
#   2. the conventions: `cargo fmt --check` (rustfmt.toml) and `cargo clippy --all-targets
#      -- -D warnings` (allowed lints in Cargo.toml's [lints.clippy], each with its reason);
#      the module-layering check is the `layering` integration test;
#   3. the Rust unit and integration tests, in release mode (faer is ~30x slower in debug);
#   3b. the Slurm integration test (tests/slurm.rs): a one-node Slurm cluster runs `batch` as an
#      array job; it installs Debian's slurm-wlm and munge with apt when missing (root), and
#      says why it skips where apt is unavailable;
#   3c. the review page in headless Chromium (tests/review.rs with RIGSYNTH_BROWSER_TEST=1):
#      installs Debian's chromium with apt when missing (root); playwright-core from setup.sh;
#   4. the pytest suite (usd-core and glTF-Validator checks of the caches the Rust tests wrote);
#   5. every cargo-fuzz target (tests/fuzz) for RIGSYNTH_FUZZ_SECONDS (default 3) seconds each,
#      installing cargo-fuzz when missing; skipped, saying why, without a nightly toolchain
#      (RIGSYNTH_FUZZ_SECONDS=0 skips it too).
# Usage: bash tests/run.sh            (from the repository root or anywhere)
set -euo pipefail
cd "$(dirname "$0")/.."

if [ -f tests/tools/setup.sh ]; then
  echo "== test tools"
  bash tests/tools/setup.sh
fi

echo "== conventions: rustfmt, clippy"
for component in rustfmt clippy; do
  if ! cargo "${component/rustfmt/fmt}" --version >/dev/null 2>&1; then
    rustup component add "$component"
  fi
done
cargo fmt --check
cargo clippy --all-targets --quiet -- -D warnings

export RIGSYNTH_CACHE_TEST_OUT="${RIGSYNTH_CACHE_TEST_OUT:-$(mktemp -d -t rigsynth-caches-XXXXXX)}"
echo "== cargo test --release (caches for the Python checks: $RIGSYNTH_CACHE_TEST_OUT)"
cargo test --release --all-targets 2>&1

echo "== slurm: batch as an array job on a one-node cluster"
RIGSYNTH_SLURM_TEST=1 cargo test --release --test slurm -- --nocapture 2>&1

echo "== browser: the review page in headless chromium (tests/review.rs, tests/tools/review_browser.mjs)"
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "   installing Debian's chromium with apt"
    apt_log="$(mktemp)"
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } >"$apt_log" 2>&1; then
      cat "$apt_log"; echo "apt-get install chromium failed"; exit 1
    fi
    rm -f "$apt_log"
  else
    echo "   cannot install chromium (needs root and apt-get): the browser half is skipped"
  fi
fi
if command -v chromium >/dev/null 2>&1; then
  RIGSYNTH_BROWSER_TEST=1 CHROMIUM="$(command -v chromium)" \
    RIGSYNTH_REVIEW_SHOTS="$RIGSYNTH_CACHE_TEST_OUT/review-shots" \
    cargo test --release --test review -- --nocapture 2>&1
  echo "   screenshots: $RIGSYNTH_CACHE_TEST_OUT/review-shots"
fi

if [ -d tests/python ] && [ -x .venv/bin/python ]; then
  echo "== pytest"
  .venv/bin/python -m pytest -q tests/python
fi
fuzz_seconds="${RIGSYNTH_FUZZ_SECONDS:-3}"
if [ "$fuzz_seconds" = 0 ]; then
  echo "== cargo-fuzz: skipped (RIGSYNTH_FUZZ_SECONDS=0)"
elif ! cargo +nightly --version >/dev/null 2>&1; then
  echo "== cargo-fuzz: skipped (no nightly toolchain: rustup toolchain install nightly)"
else
  if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "== installing cargo-fuzz"
    cargo install cargo-fuzz --locked --quiet
  fi
  echo "== cargo-fuzz: every target for ${fuzz_seconds} s"
  fuzz_log="$(mktemp -t rigsynth-fuzz-XXXXXX.log)"
  # --dev: an unoptimised build of the targets (a few minutes on 2 cores, where the optimised
  # sanitizer build takes twenty); ample for a few seconds per target.
  if ! cargo +nightly fuzz build --dev --fuzz-dir tests/fuzz >"$fuzz_log" 2>&1; then
    cat "$fuzz_log"; exit 1
  fi
  for target in $(cargo +nightly fuzz list --fuzz-dir tests/fuzz); do
    corpus="$(mktemp -d -t rigsynth-corpus-XXXXXX)"
    # New inputs go to the first (temporary) corpus folder; the seeds stay as committed.
    if ! cargo +nightly fuzz run --dev --fuzz-dir tests/fuzz "$target" "$corpus" "tests/fuzz/seeds/$target" -- \
        -max_total_time="$fuzz_seconds" -rss_limit_mb=2048 -timeout=20 >"$fuzz_log" 2>&1; then
      tail -n 60 "$fuzz_log"
      echo "cargo-fuzz: $target failed (the input is under tests/fuzz/artifacts/$target/)"
      exit 1
    fi
    echo "   $target: $(grep -o 'Done [0-9]* runs' "$fuzz_log" | tail -n 1 || true)"
    rm -rf "$corpus"
  done
  rm -f "$fuzz_log"
fi
echo "== all tests passed"
