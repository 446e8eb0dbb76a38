"""schemathesis with every check and every phase against a real `flexarm serve` on 127.0.0.1: 0 failures.

The run is the issue's: ``st run <url>/openapi.json -c all`` with the examples, coverage,
fuzzing and stateful phases, through tests/server/schemathesis.toml, whose one exception
(a 422 to a schema-valid body on the five operations that document such refusals) is narrowed
back by the hook check of tests/server/st_hooks.py to exactly the documented refusal types.
The run is a fixed amount of work, not a time: the examples and the coverage phase's cases (they
follow from the document), EXAMPLES fuzzed cases per operation and one stateful pass, from a
fixed seed. It replaces ``--max-time 100``, under which fuzzing and stateful testing repeat until
the time is spent: 100 s on any machine, and less of the document covered on a loaded one.
The server's work budget is small so that the jobs the fuzzer gets accepted finish at once.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import httpx
import pytest

from server.api.openapi_doc import REFUSALS
from tests.server import st_hooks
from tests.server.serverproc import ServerProcess

ROOT = Path(__file__).resolve().parents[2]
CONFIG = Path(__file__).with_name("schemathesis.toml")
#: examples per operation in the fuzzing phase (the coverage phase's cases follow from the schema)
EXAMPLES = 10
#: cases the run must have sent: ~4,300 with this document and seed (3,700 of them the coverage
#: phase's); far fewer means a phase was cut short or found nothing to send
MIN_CASES = 3000
#: a bound for a hung run only: the run took 5 min with the 2-core machine at load average 21
HUNG_S = 840
PHASES = ("Examples", "Coverage", "Fuzzing", "Stateful")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    proc = ServerProcess(
        tmp_path_factory.mktemp("st"),
        # jobs the fuzzer gets accepted stay small: 20,000 samples per job (the refusals over it
        # are the documented budget_exceeded); a realtime run it starts neither spins nor runs FIFO
        FLEXARM_JOB_MAX_SAMPLES="20000", FLEXARM_SPIN_S="0", FLEXARM_RT_PRIORITY="0",
    )
    yield proc
    proc.close()


def test_the_config_excepts_exactly_the_operations_the_document_marks(server: ServerProcess) -> None:
    document = httpx.get(f"{server.url}/openapi.json").json()
    marked = {f"{method.upper()} {path}" for path, ops in document["paths"].items() for method, op in ops.items()
              if REFUSALS in op["responses"].get("422", {})}
    config = tomllib.loads(CONFIG.read_text())
    excepted = {entry["include-name"] for entry in config["operations"]
                if "422" in entry["checks"]["positive_data_acceptance"]["expected-statuses"]}
    assert excepted == marked
    assert marked == {"PATCH /api/params", "POST /api/run/start", "POST /api/run/payload", "POST /api/experiments",
                      "POST /api/sweeps"}
    assert st_hooks.REFUSALS == REFUSALS


@pytest.mark.timeout(HUNG_S + 60)
def test_schemathesis_all_checks_all_phases_finds_nothing(server: ServerProcess, tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "schemathesis.cli", "--config-file", str(CONFIG), "run",
           f"{server.url}/openapi.json", "-c", "all", "--phases", "examples,coverage,fuzzing,stateful",
           "-n", str(EXAMPLES), "--seed", "12", "--no-color"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # the hooks module, tests.server.st_hooks
    # run in a temporary directory: schemathesis keeps its example database in .schemathesis/ there
    result = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=HUNG_S)
    out = result.stdout + result.stderr
    assert "tests/server/schemathesis.toml" in out, out[-3000:]  # the config (and its hooks) was read
    for phase in PHASES:  # each phase ran and passed
        assert re.search(rf"✅\s+{phase} \(in ", out), f"{phase} did not run and pass:\n{out[-6000:]}"
    counts = re.search(r"(\d+) generated, (\d+) passed", out)
    assert counts and counts[1] == counts[2] and int(counts[1]) >= MIN_CASES, out[-6000:]  # every case passed
    assert result.returncode == 0, out[-6000:]


def _case(*, positive: bool, operation_422: dict[str, Any]) -> Any:
    mode = SimpleNamespace(is_positive=positive)
    meta = SimpleNamespace(generation=SimpleNamespace(mode=mode), phase=SimpleNamespace(data=None))
    return SimpleNamespace(
        meta=meta, _meta=meta,  # schemathesis reads _meta to tell a request-shape probe
        operation=SimpleNamespace(label="POST /x",
                                  definition=SimpleNamespace(raw={"responses": {"422": operation_422}})),
    )


def _response(status: int, *types: str) -> Any:
    text = '{"detail": [' + ", ".join(f'{{"type": "{t}"}}' for t in types) + "]}"
    return SimpleNamespace(status_code=status, content=text.encode(), text=text)


def test_the_hook_check_fails_every_undocumented_refusal_of_a_valid_body() -> None:
    check = st_hooks.schema_valid_refusal_is_documented
    documented = {REFUSALS: ["param_combination", "budget_exceeded"]}
    assert check(None, _response(422, "param_combination"), _case(positive=True, operation_422=documented)) is None
    assert check(None, _response(422, "param_error"), _case(positive=False, operation_422=documented)) is None
    assert check(None, _response(200), _case(positive=True, operation_422={})) is None
    with pytest.raises(AssertionError, match="param_error"):  # a range the schema should have stated
        check(None, _response(422, "param_combination", "param_error"), _case(positive=True, operation_422=documented))
    with pytest.raises(AssertionError, match="documents only no"):  # an operation that declares none
        check(None, _response(422, "param_combination"), _case(positive=True, operation_422={}))
