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

# The install only when it would change something (scripts/installed_current.py says what): when
# this checkout is already installed and every requirement met, pip spent 20-40 s (150 s loaded)
# fetching setuptools into a build environment and rebuilding the editable wheel for nothing.
if ! python3 scripts/installed_current.py; then
    python3 -m pip install --quiet --disable-pip-version-check -e '.[dev]'
fi

# openapi-python-client generates a client from our OpenAPI document in
# tests/server/test_generated_client.py. It pins an older httpx than ours, so it
# lives in its own virtualenv, made once per machine.
OPC_VENV="${XDG_CACHE_HOME:-$HOME/.cache}/flexarm/openapi-python-client-0.29.1"
if [ ! -x "$OPC_VENV/bin/openapi-python-client" ]; then
    python3 -m venv "$OPC_VENV"
    "$OPC_VENV/bin/pip" install --quiet --disable-pip-version-check 'openapi-python-client==0.29.1'
fi
export OPENAPI_PYTHON_CLIENT="$OPC_VENV/bin/openapi-python-client"

# One BLAS thread per process, as the CLI sets it: two workers each spinning a BLAS pool for a 6x6
# matrix exponential oversubscribe two cores (expm took 25-55 ms against 0.16 ms under that load).
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

echo "== ruff"
python3 -m ruff check .
echo "== mypy"
# Its incremental cache outside the checkout, one per checkout path: a fresh clone has no
# .mypy_cache, and a cold check took 23 s of CPU against 1 s warm (mypy re-checks every file
# whose content changed, so a cache never hides an error).
python3 -m mypy --cache-dir "${XDG_CACHE_HOME:-$HOME/.cache}/flexarm/mypy/$(pwd -P | sha256sum | cut -c1-16)"
# Two pytest runs, both always (the script fails if either does):
# 1. every test but the timing-bound ones, on two workers (FLEXARM_TEST_WORKERS; three took as long
#    on two cores: 8:49 for 1,768 tests, and the fuzzers ran 2x slower); tests/conftest.py groups them: the
#    browser tests on one worker at a time, each other file on one worker, so a module's server
#    starts once), and hands the longest groups out first (--no-loadscope-reorder keeps that
#    order). The tests' loops sleep to each deadline instead of spinning its last 1 ms: a
#    spinning loop takes half a core at SCHED_FIFO priority, which two workers and a headless
#    Chromium need; nothing in this run asserts the loop's lateness.
# 2. the tests marked `timing` (they assert lateness, missed periods, a watchdog's trip or the
#    idle loop's CPU), in one process afterwards, with the loop's default spin: they keep the
#    machine to themselves, as they did when the whole suite ran serially.
# Arguments go to both runs (a selection that leaves one of them empty is not a failure).
status=0
echo "== pytest: ${FLEXARM_TEST_WORKERS:-2} workers"
FLEXARM_SPIN_S="${FLEXARM_SPIN_S:-0}" python3 -m pytest -q -n "${FLEXARM_TEST_WORKERS:-2}" --dist loadgroup \
    --no-loadscope-reorder -m "not timing" --durations=10 "$@" || { rc=$?; [ "$rc" = 5 ] || status=$rc; }
echo "== pytest: timing-bound tests, one process"
# Only the files that hold timing tests are collected (collecting the whole suite for them cost ~15 s
# of CPU); with arguments, they select as given.
timing_files=()
if [ "$#" = 0 ]; then
    mapfile -t timing_files < <(grep -rlE "mark\.timing|pytestmark = .*timing" tests --include='*.py' | sort)
fi
python3 -m pytest -q -m timing --durations=10 "$@" "${timing_files[@]}" || { rc=$?; [ "$rc" = 5 ] || status=$rc; }
exit "$status"
