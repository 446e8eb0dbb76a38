"""The OpenAPI document is one that third-party clients can trust (issue 12): valid OpenAPI 3.1
(openapi-spec-validator), the parameter object generated from PARAM_SPECS and agreeing with the
validation the server applies, every status code a route answers documented (provoked on a real
uvicorn), and the security that really applies (bearer only when a token is configured)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from openapi_spec_validator import validate

from flexarm_core import PARAM_SPECS, ParamError
from server.api.app import create_app
from tests.server.conftest import LiveServer, settings_for

TOKEN = "openapi-operator-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def document(tmp_path: Path, **overrides: Any) -> dict[str, Any]:
    result: dict[str, Any] = create_app(settings_for(tmp_path, **overrides)).openapi()
    return result


@pytest.mark.parametrize("token", [None, TOKEN])
def test_the_document_is_valid_openapi(tmp_path: Path, token: str | None) -> None:
    validate(document(tmp_path, operator_token=token))  # raises OpenAPIValidationError with the path


def _params_validator(doc: dict[str, Any]) -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(doc["components"]["schemas"]["Params"])


def test_the_parameter_object_lists_every_key_with_its_type_range_and_unit(tmp_path: Path) -> None:
    doc = document(tmp_path)
    params = doc["components"]["schemas"]["Params"]
    assert params["additionalProperties"] is False
    for key, spec in PARAM_SPECS.items():
        group, name = key.split(".", 1)
        assert params["properties"][group]["additionalProperties"] is False, group
        prop = params["properties"][group]["properties"][name]
        shape = prop["anyOf"][0] if spec.optional else prop
        expected = {"float": "number", "int": "integer", "bool": "boolean", "choice": "string"}[spec.kind]
        assert shape["type"] == expected, key
        if spec.kind in ("float", "int"):
            assert (shape["minimum"], shape["maximum"]) == (spec.low, spec.high), key
            assert f"[{spec.unit}]" in prop["description"] or not spec.unit, key
        if spec.kind == "choice":
            assert shape["enum"] == list(spec.choices), key
    # the bodies that carry parameters point at it
    body = doc["paths"]["/api/params"]["patch"]["requestBody"]["content"]["application/json"]["schema"]
    assert body == {"$ref": "#/components/schemas/Params"}
    for model in ("StartRequest", "ExperimentSpec"):
        field = doc["components"]["schemas"][model]["properties"]["params"]
        assert {"$ref": "#/components/schemas/Params"} in field["anyOf"], model


def test_the_parameter_schema_agrees_with_the_validation(tmp_path: Path) -> None:
    # each key's ends and just past them, judged by the schema and by ParamSpec.parse (the server's check)
    validator = _params_validator(document(tmp_path))
    for key, spec in PARAM_SPECS.items():
        if spec.kind not in ("float", "int"):
            continue
        assert spec.low is not None and spec.high is not None
        group, name = key.split(".", 1)
        step = 1 if spec.kind == "int" else max(abs(spec.high), 1.0) * 1e-9  # past the end, not rounded away
        for value, inside in ((spec.low, True), (spec.high, True), (spec.low - step, False),
                              (spec.high + step, False)):
            schema_ok = validator.is_valid({group: {name: value}})
            try:
                spec.parse(value)
                parse_ok = True
            except ParamError:
                parse_ok = False
            assert schema_ok == parse_ok == inside, (key, value)
    assert not validator.is_valid({"plant": {"tip_mas": 0.03}})  # an unknown key: refused by both
    assert not validator.is_valid({"plantt": {}})
    assert validator.is_valid({"payload": {"change_time": None}})  # "none": the feature off
    assert math.isfinite(PARAM_SPECS["run.duration"].high or math.inf)


def test_security_is_what_the_configuration_enforces(tmp_path: Path) -> None:
    open_doc = document(tmp_path)  # loopback, no token: nothing for scripts, the session for browsers
    assert "HTTPBearer" not in open_doc["components"]["securitySchemes"]
    session = open_doc["components"]["securitySchemes"]["browserSession"]
    assert session["type"] == "apiKey" and session["in"] == "cookie" and "Origin" in session["description"]
    stop = open_doc["paths"]["/api/run/stop"]["post"]
    assert stop["security"] == [{}, {"browserSession": []}] and "401" not in stop["responses"]
    guarded = document(tmp_path, operator_token=TOKEN)
    stop = guarded["paths"]["/api/run/stop"]["post"]
    assert stop["security"] == [{"HTTPBearer": []}] and "401" in stop["responses"]
    assert "security" not in guarded["paths"]["/api/state"]["get"]  # reading needs no token


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    # a small work budget (samples per job), so that a sweep can be refused without running one
    server = LiveServer(settings_for(tmp_path_factory.mktemp("openapi"), operator_token=TOKEN,
                                     job_max_samples=10_000)).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def checked_schemas(guarded: LiveServer) -> None:
    """The document's schemas checked against the JSON Schema metaschema, once for the module: the
    tests below validate bodies against them without jsonschema.validate's own check of the whole
    document per call (seconds each on this machine)."""
    doc = guarded.client.get("/openapi.json").json()
    jsonschema.Draft202012Validator.check_schema({"$defs": doc["components"]["schemas"]})


#: (method, path in the document, URL, request kwargs, expected status): each error a route answers
PROVOKED: list[tuple[str, str, str, dict[str, Any], int]] = [
    ("get", "/api/state", "/api/state", {"headers": {"Origin": "http://evil.example"}}, 403),
    ("get", "/api/runs", "/api/runs", {"headers": {"Host": "rebind.attacker.example"}}, 403),
    ("post", "/api/run/stop", "/api/run/stop", {}, 401),
    ("post", "/api/run/stop", "/api/run/stop", {"headers": AUTH}, 409),
    ("post", "/api/run/reidentify", "/api/run/reidentify", {"headers": AUTH}, 409),
    ("patch", "/api/params", "/api/params", {"headers": AUTH, "json": {"plant": {"tip_mass": 5}}}, 422),
    ("patch", "/api/params", "/api/params?scope=run", {"headers": AUTH, "json": {}}, 409),
    ("patch", "/api/params", "/api/params",
     {"headers": {**AUTH, "Content-Type": "application/json"}, "content": b" " * (2 << 20)}, 413),
    ("get", "/api/runs/{run_id}", "/api/runs/20240131T120000-1a2b3c", {}, 404),
    ("get", "/api/runs/{run_id}/data.csv", "/api/runs/20240131T120000-1a2b3c/data.csv", {}, 404),
    ("get", "/api/runs/{run_id}", "/api/runs/not-a-run-id", {}, 422),
    ("get", "/api/jobs/{job_id}", "/api/jobs/nope", {}, 404),
    ("delete", "/api/jobs/{job_id}", "/api/jobs/nope", {"headers": AUTH}, 404),
    ("post", "/api/jobs/{job_id}/cancel", "/api/jobs/nope/cancel", {"headers": AUTH}, 404),
    ("post", "/api/sweeps", "/api/sweeps", {"headers": AUTH, "json": {"random": 100}}, 422),
    # booleans where the schema says integer or boolean (pydantic's lax mode read false as 0, 1 as true)
    ("post", "/api/run/start", "/api/run/start", {"headers": AUTH, "json": {"seed": False}}, 422),
    ("post", "/api/sweeps", "/api/sweeps", {"headers": AUTH, "json": {"rows": 1}}, 422),
    ("post", "/api/sweeps", "/api/sweeps", {"headers": AUTH, "json": {"seeds": True}}, 422),
    ("post", "/api/sweeps", "/api/sweeps", {"headers": AUTH, "json": {"noise_scale": [False]}}, 422),
    ("post", "/api/run/payload", "/api/run/payload", {"headers": AUTH, "json": {"tip_mass_kg": True}}, 422),
    # a body that is not UTF-8: was FastAPI's undocumented 400 "There was an error parsing the body"
    ("post", "/api/sweeps", "/api/sweeps",
     {"headers": {**AUTH, "Content-Type": "application/json"}, "content": b"\xffNo"}, 422),
]


@pytest.mark.parametrize(("method", "path", "url", "kwargs", "status"), PROVOKED,
                         ids=[f"{m}-{u}-{s}" for m, _, u, _, s in PROVOKED])
@pytest.mark.usefixtures("checked_schemas")
def test_every_status_code_a_route_answers_is_documented(guarded: LiveServer, method: str, path: str,
                                                         url: str, kwargs: dict[str, Any], status: int) -> None:
    doc = guarded.client.get("/openapi.json").json()
    response = guarded.client.request(method.upper(), url, **kwargs)
    assert response.status_code == status, response.text
    documented = doc["paths"][path][method]["responses"]
    assert str(status) in documented, (method, path, sorted(documented))
    ref = documented[str(status)]["content"]["application/json"]["schema"]["$ref"]
    schema = {**doc["components"]["schemas"][ref.rsplit("/", 1)[1]], "$defs": doc["components"]["schemas"]}
    jsonschema.Draft202012Validator(schema).validate(response.json())  # the body has the documented shape


def test_request_bounds_are_in_the_schema_exactly(tmp_path: Path) -> None:
    # what the request models check is what the document shows (schemathesis found valid-looking
    # bodies refused: sweep omega0 values without bounds, a seed bound rounded to a float)
    from server.api.models import MAX_SEED, OMEGA0_MAX, OMEGA0_MIN

    schemas = document(tmp_path)["components"]["schemas"]
    seed = schemas["StartRequest"]["properties"]["seed"]
    assert (seed["minimum"], seed["maximum"]) == (0, MAX_SEED) and isinstance(seed["maximum"], int)
    assert float(MAX_SEED) == MAX_SEED  # exact in a float64 (JSON readers, MATLAB)
    omega0 = schemas["SweepRequest"]["properties"]["omega0"]["items"]
    assert (omega0["minimum"], omega0["maximum"]) == (OMEGA0_MIN, OMEGA0_MAX)
    assert schemas["SweepRequest"]["properties"]["seeds"]["maximum"] == 20_000
    duration = schemas["StartRequest"]["properties"]["duration_s"]["anyOf"][0]
    assert (duration["minimum"], duration["maximum"]) == (PARAM_SPECS["run.duration"].low,
                                                          PARAM_SPECS["run.duration"].high)


@pytest.mark.parametrize(("url", "allowed"), [("/api/jobs/some-job", "DELETE, GET"), ("/api/params", "GET, PATCH"),
                                               ("/api/run/stop", "POST")])
def test_a_405_lists_every_method_of_the_path(guarded: LiveServer, url: str, allowed: str) -> None:
    # Starlette's Allow named only the first route's methods (GET for /api/jobs/{id}): ST205
    doc_path = "/api/jobs/{job_id}" if url.startswith("/api/jobs/") else url
    documented = {m.upper() for m in guarded.client.get("/openapi.json").json()["paths"][doc_path]}
    response = guarded.client.request("OPTIONS", url)
    assert response.status_code == 405
    assert response.headers["allow"] == allowed == ", ".join(sorted(documented))
    assert allowed in response.json()["detail"]
