"""schemathesis in its stateful mode: sequences of calls that follow the schema's OpenAPI links
(start a run, then read its record and data, stop it, e-stop, reset; submit a job, then follow
and cancel it), through a real uvicorn on 127.0.0.1. Over at least MIN_REQUESTS requests: no
5xx, and the loop process never dies (same pid, alive, no restart, after every call)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, settings
from hypothesis.errors import FlakyStrategyDefinition
from schemathesis.checks import (
    content_type_conformance,
    ensure_resource_availability,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
    use_after_free,
)
from schemathesis.core.failures import Failure, FailureGroup

from tests.server.conftest import LiveServer, settings_for

TOKEN = "stateful-operator-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
#: the issue asks for >= 1,000 requests over linked sequences
MIN_REQUESTS = 1000
#: scenarios (hypothesis examples) per round and steps per scenario: a round of 20 x up to 25 steps
#: is ~400 calls; rounds repeat until MIN_REQUESTS were sent (about 100 s for 1,000 on the loaded
#: 2-core machine, each call followed by a GET /api/health)
SCENARIOS = 20
STEPS = 25
MAX_ROUNDS = 10
#: runs the fuzzer starts are cut to this (s of run time): a fast-mode hour at Ts = 0.5 ms would
#: write 7.2 M rows; the state machine is after sequences, not long runs (the stateless fuzzer
#: and the budget tests cover long requests)
MAX_RUN_S = 1.0
#: one job's work budget (samples): a few short runs, so jobs end within a scenario and their
#: results are followed; larger ones are a 422 naming the budget, also a path worth walking
JOB_SAMPLES = 20_000

#: schemathesis' checks of each response against the document: status codes, content types and
#: bodies as documented, a resource a link points at exists, and a deleted job is gone
#: (DELETE /api/jobs/{id} forgets the job; POST /api/jobs/{id}/cancel is the one that keeps it)
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance,
          ensure_resource_availability, use_after_free]

COUNTS: dict[str, int] = {"requests": 0, "5xx": 0, "links_followed": 0, "diverged_rounds": 0}


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("stateful"), operator_token=TOKEN,
                                     job_max_samples=JOB_SAMPLES, job_max_disk_bytes=64 << 20)).start()
    yield server
    server.stop()


def _cap(value: Any) -> Any:
    """A finite run length above MAX_RUN_S becomes MAX_RUN_S; anything else is sent as drawn."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > MAX_RUN_S:
        return MAX_RUN_S
    return value


def bound_run_length(path: str, body: Any) -> None:
    """Cut the run lengths of a start (``duration_s``, ``params.run.duration``) or a PATCH
    (``run.duration``) to MAX_RUN_S, in place. Only lengths the server would accept are cut:
    an invalid one (negative, a string) still goes out and must be refused."""
    if not isinstance(body, dict):
        return
    if path == "/api/run/start":
        if "duration_s" in body:
            body["duration_s"] = _cap(body["duration_s"])
        body = body.get("params")
    if path in ("/api/run/start", "/api/params") and isinstance(body, dict):
        run = body.get("run")
        if isinstance(run, dict) and "duration" in run:
            run["duration"] = _cap(run["duration"])


def test_bound_run_length_cuts_only_valid_long_lengths() -> None:
    body: dict[str, Any] = {"duration_s": 3600.0, "params": {"run": {"duration": 1e3}}}
    bound_run_length("/api/run/start", body)
    assert body == {"duration_s": MAX_RUN_S, "params": {"run": {"duration": MAX_RUN_S}}}
    bad: dict[str, Any] = {"run": {"duration": "long"}, "plant": {"tip_mass": 1e3}}
    bound_run_length("/api/params", bad)
    assert bad == {"run": {"duration": "long"}, "plant": {"tip_mass": 1e3}}


def test_stateful_fuzz_follows_links_without_5xx_or_loop_death(guarded: LiveServer) -> None:
    schema = schemathesis.openapi.from_url(f"{guarded.url}/openapi.json")
    live = guarded
    health = live.client.get("/api/health").json()
    assert health["loop_alive"], health
    loop_pid, restarts = health["loop_pid"], health["loop_restarts"]
    baseline_params = live.client.get("/api/params").json()
    seen_links: set[str] = set()
    # findings are collected, not raised inside the machine: a raise would make hypothesis replay
    # the sequence to shrink it, against a server whose state (runs, jobs) has moved on
    server_errors: list[str] = []
    loop_deaths: list[str] = []
    nonconforming: list[str] = []

    class Workflow(schema.as_state_machine()):  # type: ignore[misc]
        def get_call_kwargs(self, case: schemathesis.Case) -> dict[str, Any]:
            return {"headers": AUTH, "timeout": 30}

        def step(self, input: Any) -> Any:
            if input.transition is not None:  # this call follows a link from an earlier response
                COUNTS["links_followed"] += 1
                seen_links.add(str(input.transition.id))
            return super().step(input)

        def before_call(self, case: schemathesis.Case) -> None:
            bound_run_length(case.path, case.body)

        def after_call(self, response: Any, case: schemathesis.Case) -> None:
            COUNTS["requests"] += 1
            if response.status_code >= 500:
                COUNTS["5xx"] += 1
                server_errors.append(f"{case.method} {case.formatted_path} {case.body!r}: "
                                     f"{response.status_code} {response.text[:300]}")
            now = live.client.get("/api/health").json()
            if not (now["loop_alive"] and now["loop_pid"] == loop_pid and now["loop_restarts"] == restarts):
                loop_deaths.append(f"after {case.method} {case.formatted_path} {case.body!r}: {now}")

        def validate_response(self, response: Any, case: schemathesis.Case,
                              additional_checks: Any = None, **kwargs: Any) -> None:
            try:
                case.validate_response(response, checks=CHECKS, transport_kwargs=kwargs or None)
            except (FailureGroup, Failure, AssertionError) as exc:  # the checks that failed: recorded
                nonconforming.append(f"{case.method} {case.formatted_path} -> {response.status_code}: "
                                     f"{str(exc)[:400]}")

        def teardown(self) -> None:
            # each scenario starts from idle with the same defaults (not counted as fuzz requests)
            if live.state()["phase"] == "running":
                live.client.post("/api/run/stop", headers=AUTH)
            if live.state()["phase"] in ("fault", "stopped"):
                live.client.post("/api/run/reset", headers=AUTH)
            live.client.patch("/api/params", json=baseline_params, headers=AUTH,
                              params={"scope": "default"})

    for _ in range(MAX_ROUNDS):
        if COUNTS["requests"] >= MIN_REQUESTS:
            break
        try:
            Workflow.run(settings=settings(max_examples=SCENARIOS, stateful_step_count=STEPS, deadline=None,
                                           database=None, phases=[Phase.generate],
                                           suppress_health_check=list(HealthCheck)))
        except FlakyStrategyDefinition:
            # hypothesis replayed a prefix of choices and the server answered differently (a run
            # still going is a 409 once and a 200 the next time, so a bundle stays empty): the
            # server is not a pure function, which ends the round, not the test; what the round
            # sent is checked and counted above
            COUNTS["diverged_rounds"] += 1
    print(f"\nstateful fuzzer: {COUNTS['requests']} requests, {COUNTS['links_followed']} through links "
          f"({sorted(seen_links)}), {COUNTS['5xx']} 5xx, {len(nonconforming)} nonconforming, "
          f"{COUNTS['diverged_rounds']} rounds ended by a server that answered differently on replay")
    assert not server_errors, server_errors
    assert not loop_deaths, loop_deaths
    assert not nonconforming, nonconforming
    assert COUNTS["requests"] >= MIN_REQUESTS
    assert live.client.get("/api/health").json()["loop_pid"] == loop_pid
