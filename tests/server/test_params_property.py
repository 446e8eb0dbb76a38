"""Random in-range configurations through the REST API (hypothesis), on a real uvicorn on
127.0.0.1: values for a few parameters, each drawn from the range GET /api/params/specs gives,
are PATCHed, then a short fast run starts. Whatever the combination:

- the PATCH answers 2xx, or a 422 whose message names a parameter and its allowed range;
- a 422 changes nothing (GET /api/params before == after);
- an accepted configuration runs: the start is 2xx (or a 422 as above), the run ends
  finished, stopped or fault (a fault with its reason), never ``failed`` (the loop died);
- the loop process never dies (GET /api/health: alive, same pid, no restart).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.server.conftest import LiveServer, settings_for, wait_for

#: examples: each is a PATCH, a start, a run of RUN_S in fast mode, its record, a reset and a
#: restore, ~0.3-0.5 s on the loaded 2-core machine: 120 keep the test near a minute
EXAMPLES = 120
#: parameters changed per example: enough for combinations to interact (a sample time with a pole)
MAX_KEYS = 6
#: simulated seconds per run (start's duration_s): long enough for the identification window
#: (estimator.delta defaults to 0.5 s, but its range starts at 0.01 s) to open in some runs
RUN_S = 0.6
ENDED = {"finished", "stopped", "fault"}


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("params-property"))).start()
    yield server
    server.stop()


def value_strategy(spec: dict[str, Any]) -> st.SearchStrategy[Any]:
    """Values inside ``spec``'s range (a spec as GET /api/params/specs gives it): its ends, and
    for numbers both plain draws and, over a positive range, log-uniform ones (the ranges span
    up to six decades, e.g. plant.motor_inertia in [1e-7, 0.1] kg m^2)."""
    kind = spec["kind"]
    if kind == "bool":
        values: st.SearchStrategy[Any] = st.booleans()
    elif kind == "choice":
        values = st.sampled_from(spec["choices"])
    else:
        low, high = float(spec["low"]), float(spec["high"])
        if kind == "int":
            values = st.integers(math.ceil(low), math.floor(high))
        else:
            plain = st.floats(low, high, allow_nan=False, allow_infinity=False)
            values = plain | st.sampled_from([low, high])
            if low > 0:
                values = values | st.floats(math.log(low), math.log(high)).map(
                    lambda x: min(max(math.exp(x), low), high))
    return values | st.none() if spec["optional"] else values


def nested(flat: dict[str, Any]) -> dict[str, dict[str, Any]]:
    body: dict[str, dict[str, Any]] = {}
    for key, value in flat.items():
        group, name = key.split(".", 1)
        body.setdefault(group, {})[name] = value
    return body


def check_refusal(response: Any, keys: set[str]) -> None:
    """A 422 names a known parameter, says what is allowed, and says it in terms of the range."""
    detail = response.json()["detail"]
    assert isinstance(detail, list) and detail, response.text
    for item in detail:
        assert item["field"] in keys, item  # a parameter, by its dotted key
        assert item["msg"].startswith(item["field"]), item
        assert "allowed" in item["msg"], item  # and what it may be


def test_random_in_range_configurations_never_kill_the_loop(lab: LiveServer) -> None:
    specs: dict[str, dict[str, Any]] = lab.client.get("/api/params/specs").json()
    keys = sorted(specs)
    health = lab.client.get("/api/health").json()
    loop_pid, restarts = health["loop_pid"], health["loop_restarts"]
    baseline = lab.client.get("/api/params").json()
    counts = {"examples": 0, "patch_refused": 0, "start_refused": 0, "ran": 0, "fault": 0}

    configurations = st.lists(st.sampled_from(keys), min_size=1, max_size=MAX_KEYS, unique=True).flatmap(
        lambda chosen: st.fixed_dictionaries({k: value_strategy(specs[k]) for k in chosen}))

    @settings(max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(flat=configurations)
    def check(flat: dict[str, Any]) -> None:
        counts["examples"] += 1
        try:
            before = lab.client.get("/api/params").json()
            patched = lab.client.patch("/api/params", json=nested(flat), params={"scope": "default"})
            assert patched.status_code in (200, 422), (flat, patched.status_code, patched.text)
            if patched.status_code == 422:
                counts["patch_refused"] += 1
                check_refusal(patched, set(specs))
                assert lab.client.get("/api/params").json() == before, flat
                return
            started = lab.client.post("/api/run/start", json={"mode": "fast", "duration_s": RUN_S})
            assert started.status_code in (200, 422), (flat, started.status_code, started.text)
            if started.status_code == 422:
                counts["start_refused"] += 1
                check_refusal(started, set(specs))
                return
            run_id = started.json()["run_id"]
            record = lab.wait_run_status(run_id, ENDED | {"failed", "interrupted"}, timeout_s=60)
            meta = record
            assert meta["status"] in ENDED, (flat, meta)
            if meta["status"] == "fault":
                counts["fault"] += 1
                assert meta.get("fault_reason"), (flat, meta)
            counts["ran"] += 1
        finally:
            now = lab.client.get("/api/health").json()
            assert now["loop_alive"] and now["loop_pid"] == loop_pid and now["loop_restarts"] == restarts, (
                flat, now)
            wait_for(lambda: lab.state()["phase"] != "running", timeout_s=30, what="the run to end")
            if lab.state()["phase"] in ("fault", "stopped"):
                assert lab.client.post("/api/run/reset").status_code == 200
            restored = lab.client.patch("/api/params", json=baseline, params={"scope": "default"})
            assert restored.status_code == 200, restored.text

    check()
    print(f"\nin-range configurations: {counts}")
    assert counts["ran"] > 0 and counts["patch_refused"] > 0  # both paths were walked


# ---- what the property found (each failed on main: the 422 did not say what is allowed) ----

def test_inner_pole_not_faster_than_outer_says_what_is_allowed(lab: LiveServer) -> None:
    before = lab.client.get("/api/params").json()
    response = lab.client.patch("/api/params", json={"controller": {"inner_pole": 5.0}})
    assert response.status_code == 422
    check_refusal(response, {"controller.inner_pole"})
    # the outer pole is 10 rad/s by default (Sec. IV): the bound is that, not the key's own range
    assert "allowed above 10 rad/s" in response.json()["detail"][0]["msg"]
    assert lab.client.get("/api/params").json() == before


def test_friction_no_inner_pole_can_handle_says_what_is_allowed(lab: LiveServer) -> None:
    # B = v/J = 1 / 1e-7 = 1e7 1/s: B/4 is beyond every inner pole (p <= 1/Ts = 500 rad/s at 2 ms)
    body = {"plant": {"viscous_friction": 1.0, "motor_inertia": 1e-7}}
    response = lab.client.patch("/api/params", json=body)
    assert response.status_code == 422
    check_refusal(response, {"controller.inner_pole"})
    msg = response.json()["detail"][0]["msg"]
    # 4 p_max J = 4 * 500 * 1e-7 = 2e-4 N m s; v / (4 p_max) = 1 / 2000 = 5e-4 kg m^2
    assert "plant.viscous_friction below 0.0002 N m s" in msg and "plant.motor_inertia above 0.0005" in msg, msg
