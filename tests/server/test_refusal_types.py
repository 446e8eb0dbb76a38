"""A 422 says whether the schema forbade the value (``param_error``) or the value is allowed by its
schema and refused with the others (``param_combination``, ``budget_exceeded``): the types an
operation's 422 lists under x-schema-valid-refusals (server/api/openapi_doc.py)."""

from __future__ import annotations

from typing import Any

from server.api.openapi_doc import REFUSALS
from tests.server.conftest import LiveServer

#: each key in its range, together not runnable: B = v/J = 1e4 1/s makes the inner controller's
#: own pole 4p - B negative at the default inner pole (flexarm_core.run.feasibility, check 2)
INFEASIBLE = {"plant": {"motor_inertia": 1e-4, "viscous_friction": 1.0}}


def _types(response: Any) -> list[str]:
    assert response.status_code == 422, response.text
    return [item["type"] for item in response.json()["detail"]]


def test_a_combination_is_told_from_a_range(live: LiveServer) -> None:
    document = live.client.get("/openapi.json").json()
    assert document["paths"]["/api/run/start"]["post"]["responses"]["422"][REFUSALS] == ["param_combination"]
    assert _types(live.client.post("/api/run/start", json={"params": INFEASIBLE})) == ["param_combination"]
    assert _types(live.client.post("/api/run/start", json={"params": {"plant": {"tip_mass": 2.0}}})) == ["param_error"]
    assert _types(live.client.patch("/api/params", json=INFEASIBLE)) == ["param_combination"]
    assert _types(live.client.post("/api/experiments", json=[{}, {"params": INFEASIBLE}])) == ["param_combination"]
    refused = live.client.post("/api/experiments", json=[{"params": INFEASIBLE}])
    assert refused.json()["detail"][0]["loc"][0] == "body[0]"


def test_a_sweep_outside_the_current_band_is_a_combination_and_beyond_every_band_a_schema_error(
        live: LiveServer) -> None:
    # 100 rad/s: inside the widest band (the schema's), above the defaults' [2.53, 80] rad/s
    assert _types(live.client.post("/api/sweeps", json={"omega0": [100.0]})) == ["param_combination"]
    # 6300 rad/s: above pi / 0.5 ms, the Nyquist frequency of the shortest sample time: no configuration
    assert live.client.post("/api/sweeps", json={"omega0": [6300.0]}).json()["detail"][0]["type"] != "param_combination"
    # 20,000 runs of 3 s at 2 ms: 60e6 samples, over the default work budget of 25e6
    assert live.client.patch("/api/params", json={"run": {"duration": 3.0}}).status_code == 200
    try:
        assert _types(live.client.post("/api/sweeps", json={"omega0": [15.2], "random": 20000})) == ["budget_exceeded"]
    finally:
        live.client.patch("/api/params", json={"run": {"duration": 2.0}})
