"""Property-based fuzzing of the API from its own OpenAPI schema (schemathesis), through a real
uvicorn on 127.0.0.1 with an operator token configured (the requests carry it, so they get past
the door and reach validation): no 5xx, every 4xx says what is wrong (a 422 names the field),
and a rejected request leaves GET /api/state and GET /api/params as they were."""

from __future__ import annotations

import functools
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, assume, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode

from flexarm_core import Config, ParamError
from server.configs import build_config
from tests.server.conftest import LiveServer, settings_for

TOKEN = "fuzz-operator-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
#: cases per operation and generation mode, drawn for each (operation, mode) on its own: every
#: operation gets EXAMPLES schema-valid and EXAMPLES schema-invalid cases, or all there are (an
#: operation without parameters has one valid case and no invalid one). This replaces one draw
#: of 10 x (operations x 2) examples from all of them at once, which gave each 10 on average but
#: none for certain, and spent draws on the modes that have no case at all.
EXAMPLES = 10
#: a valid experiments batch longer than this (simulated seconds, all runs) is not sent: the
#: fuzzer is after bad input, and a real batch of 200 x 3600 s would run for an hour
MAX_EXPERIMENT_SIM_S = 6.0

COUNTS: dict[str, int] = {"tried": 0, "rejected": 0, "5xx": 0}


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("fuzz"), operator_token=TOKEN)).start()
    yield server
    server.stop()


def _restore(live: LiveServer, params: dict[str, Any]) -> None:
    """Undo what an accepted request did: stop a run, clear a fault, put the params back."""
    phase = live.state()["phase"]
    if phase == "running":
        live.client.post("/api/run/stop", headers=AUTH)
    if live.state()["phase"] in ("fault", "stopped"):
        live.client.post("/api/run/reset", headers=AUTH)
    live.client.patch("/api/params", json=params, headers=AUTH)


def _comparable(state: dict[str, Any]) -> dict[str, Any]:
    """The part of /api/state a rejected request could change (not the live signals)."""
    return {k: state[k] for k in ("phase", "run_id", "mode", "fault_reason", "backend")}


def _too_long(body: Any) -> bool:
    if not isinstance(body, list) or not all(isinstance(spec, dict) for spec in body):
        return False
    total = 0.0
    for spec in body:
        try:
            duration = spec.get("duration_s")
            config = build_config(Config(), scenario=spec.get("scenario"), params=spec.get("params"),
                                  duration_s=duration if isinstance(duration, (int, float)) else None)
        except (ParamError, TypeError, AttributeError):
            return False  # this one is rejected: the whole batch is, before anything runs
        total += config.run.duration
    return total > MAX_EXPERIMENT_SIM_S


#: a valid sweep with more runs than this is not sent (a real 20,000-run sweep takes ~20 s here)
MAX_SWEEP_RUNS = 200


def _too_many_runs(body: Any) -> bool:
    if not isinstance(body, dict):
        return False
    if isinstance(body.get("random"), int) and body["random"] > MAX_SWEEP_RUNS:
        return True
    n = 1
    for axis, default in (("omega0", 1), ("omega0_initial", 1), ("noise_scale", 1), ("methods", 1)):
        value = body.get(axis)
        n *= len(value) if isinstance(value, list) else default
    seeds = body.get("seeds", 10)
    return isinstance(seeds, int) and n * seeds > MAX_SWEEP_RUNS


def _check_4xx(response: Any) -> None:
    body = response.json()
    detail = body.get("detail")
    assert detail, f"{response.status_code} without a message: {response.text}"
    if response.status_code == 422:
        assert isinstance(detail, list), response.text
        for item in detail:
            assert item.get("field") and item["msg"].startswith(item["field"]), item


#: what a path parameter's schema may hold and still constrain nothing but its being a string
_FREE_STRING_KEYS = {"type", "title", "description", "examples"}


def _has_invalid_requests(definition: dict[str, Any]) -> bool:
    """False when no request to the operation is schema-invalid: no body, and each parameter a
    path segment that may be any string (a URL path carries only strings)."""
    if "requestBody" in definition:
        return True
    return not all(param.get("in") == "path" and param.get("schema", {}).get("type") == "string"
                   and set(param["schema"]) <= _FREE_STRING_KEYS for param in definition.get("parameters", []))


def _fuzz_one(strategy: Any, check: Any) -> None:
    """``check(case)`` on EXAMPLES cases drawn from ``strategy`` (one operation in one mode)."""
    @settings(max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(case=strategy)
    def run(case: schemathesis.Case) -> None:
        check(case)

    run()


def test_fuzz_the_api_from_its_openapi_schema(guarded: LiveServer) -> None:
    schema = schemathesis.openapi.from_url(f"{guarded.url}/openapi.json")
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 12, [op.label for op in operations]  # every route is in the schema
    baseline_params = guarded.client.get("/api/params").json()
    cases: dict[tuple[str, str], int] = {}

    def check(case: schemathesis.Case, mode: GenerationMode) -> None:
        assume(not _too_long(case.body) or case.path != "/api/experiments")
        assume(not _too_many_runs(case.body) or case.path != "/api/sweeps")
        cases[case.operation.label, mode.value] = cases.get((case.operation.label, mode.value), 0) + 1
        before_state = _comparable(guarded.state())
        before_params = guarded.client.get("/api/params").json()
        response = case.call(base_url=guarded.url, headers=AUTH, timeout=30)
        COUNTS["tried"] += 1
        if response.status_code >= 500:
            COUNTS["5xx"] += 1
        assert response.status_code < 500, f"{case.method} {case.formatted_path}: {response.text}"
        if 400 <= response.status_code < 500:
            COUNTS["rejected"] += 1
            _check_4xx(response)
            assert _comparable(guarded.state()) == before_state, (case.method, case.formatted_path)
            assert guarded.client.get("/api/params").json() == before_params
        elif case.method != "GET":
            _restore(guarded, baseline_params)

    no_invalid_case = [op.label for op in operations if not _has_invalid_requests(op.definition.raw)]
    for operation in operations:
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            if mode is GenerationMode.NEGATIVE and operation.label in no_invalid_case:
                continue  # hypothesis would spend ~1,000 draws (6-12 s) to say Unsatisfiable
            try:
                _fuzz_one(operation.as_strategy(mode, headers=AUTH), functools.partial(check, mode=mode))
            except Unsatisfiable as exc:  # _has_invalid_requests is wrong about this operation
                raise AssertionError(f"no {mode.value} case for {operation.label}") from exc
    print(f"\nfuzzer: {COUNTS['tried']} requests tried, {COUNTS['rejected']} rejected (4xx), "
          f"{COUNTS['5xx']} 5xx; no schema-invalid case for {no_invalid_case}")
    assert COUNTS["5xx"] == 0
    assert COUNTS["rejected"] > 0  # the negative mode did reach validation
    # every operation was called with a valid case, and all that take input with invalid ones too
    assert {label for label, mode in cases if mode == "positive"} == {op.label for op in operations}
    assert {label for label, mode in cases if mode == "negative"} | set(no_invalid_case) == {
        op.label for op in operations}
