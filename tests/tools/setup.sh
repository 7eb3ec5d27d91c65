#!/usr/bin/env bash
# Installs the real clients the cache tests validate against, idempotently:
#   - <repo>/.venv: Python venv with usd-core (26.x, OpenUSD's Python bindings), pytest, and
#     jsonschema (to check manifests and daemon files against schemas/), prometheus-client
#     (to parse the daemon's /metrics);
#   - tests/tools/node_modules: the Khronos glTF validator (npm `gltf-validator`) and
#     playwright-core (drives Debian's chromium in the review-page test, review_browser.mjs;
#     it downloads no browser), pinned by package.json + package-lock.json in this folder.
# Quiet on success; any failing step stops the script with its output and a non-zero exit.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="$root/.venv"
usd_spec='usd-core>=26,<27'
pytest_spec='pytest>=8,<10'
jsonschema_spec='jsonschema>=4.18,<5'
prometheus_spec='prometheus-client>=0.20,<1'

fail() { echo "setup.sh: $*" >&2; exit 1; }
# Runs a command quietly; prints its output only when it fails.
quiet() {
    local log
    log="$(mktemp)"
    if ! "$@" >"$log" 2>&1; then
        cat "$log" >&2
        rm -f "$log"
        fail "failed: $*"
    fi
    rm -f "$log"
}

command -v python3 >/dev/null || fail "python3 not found"
command -v node >/dev/null || fail "node not found"
command -v npm >/dev/null || fail "npm not found"

if [ ! -x "$venv/bin/python" ]; then
    quiet python3 -m venv "$venv"
fi
if ! "$venv/bin/python" - <<'PY' >/dev/null 2>&1
import importlib.metadata as m, sys
usd = m.version("usd-core"); pt = m.version("pytest"); js = m.version("jsonschema"); pc = m.version("prometheus-client")
sys.exit(0 if usd.split(".")[0] == "26" and int(pt.split(".")[0]) >= 8 and js.split(".")[0] == "4" and pc.split(".")[0] == "0" else 1)
PY
then
    quiet "$venv/bin/python" -m pip install --disable-pip-version-check --quiet "$usd_spec" "$pytest_spec" "$jsonschema_spec" "$prometheus_spec"
fi
"$venv/bin/python" -c 'from pxr import Usd, UsdSkel, UsdValidation; import jsonschema, pytest, prometheus_client' >/dev/null 2>&1 \
    || fail "the venv's packages are installed but 'from pxr import Usd, UsdSkel, UsdValidation; import jsonschema, pytest, prometheus_client' fails"

cd "$here"
if [ ! -f node_modules/gltf-validator/package.json ] || [ ! -f node_modules/playwright-core/package.json ]; then
    if [ -f package-lock.json ]; then
        quiet npm ci --no-audit --no-fund --loglevel=error
    else
        quiet npm install --no-audit --no-fund --loglevel=error
    fi
fi
node -e 'require.resolve("gltf-validator")' >/dev/null 2>&1 || fail "gltf-validator not resolvable from $here"
