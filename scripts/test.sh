#!/usr/bin/env bash
# Set up everything the test suite needs on a fresh machine, then run it.
# Used as-is by .ci/run; README.md names this same command.
set -euo pipefail
cd "$(dirname "$0")/.."

# Headless Chromium for the dashboard's browser tests (Debian's package;
# Playwright's own browser download does not work on these machines).
if ! command -v chromium >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
        sudo apt-get update -qq
        sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    fi
fi

python3 -m pip install --quiet --disable-pip-version-check -e '.[dev]'

# openapi-python-client generates a client from our OpenAPI document in
# tests/server/test_generated_client.py. It pins an older httpx than ours, so it
# lives in its own virtualenv, made once per machine.
OPC_VENV="${XDG_CACHE_HOME:-$HOME/.cache}/flexarm/openapi-python-client-0.29.1"
if [ ! -x "$OPC_VENV/bin/openapi-python-client" ]; then
    python3 -m venv "$OPC_VENV"
    "$OPC_VENV/bin/pip" install --quiet --disable-pip-version-check 'openapi-python-client==0.29.1'
fi
export OPENAPI_PYTHON_CLIENT="$OPC_VENV/bin/openapi-python-client"

echo "== ruff"
python3 -m ruff check .
echo "== mypy"
python3 -m mypy
echo "== pytest"
# One process. `bash scripts/test.sh -n 2 --dist loadgroup` runs two workers instead (the browser
# tests on one, the rest beside them; the grouping is in tests/conftest.py): 21 min instead of
# about 28 here, but on two cores the load it adds made two timing-bound tests fail, so CI stays serial.
python3 -m pytest -q "$@"
