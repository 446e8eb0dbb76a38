"""The dashboard's list of recorded runs and a record's rows, from a store written by real runs
of the real server (loop process, recorder): order, paging, the summary fields, bounded loads."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from server.records.library import StoreRecordLibrary
from tests.server.conftest import LiveServer, settings_for
from web.records import MAX_PAGE_SIZE, RecordError, RecordLibrary
from web.source import TELEMETRY_COLUMNS

#: (scenario, estimator params): the comparisons the issue names
RUNS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("paper-exp1", {}),
    ("fixed-omega0", {}),
    ("payload-change", {"estimator": {"method": "svf-ls"}}),
)


def _next_second() -> None:
    """Run ids carry the start time to the second: one run per second keeps name order = time order."""
    time.sleep(1.0 - (time.time() % 1.0) + 0.01)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, list[str]]]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("library"))).start()
    ids = []
    try:
        for scenario, params in RUNS:
            _next_second()
            response = server.client.post("/api/run/start", json={
                "scenario": scenario, "mode": "fast", "duration_s": 2.0, "params": params})
            assert response.status_code == 200, response.text
            run_id = response.json()["run_id"]
            server.wait_run_status(run_id, {"finished"})
            ids.append(run_id)
        yield server, ids
    finally:
        server.stop()


def test_listing_is_newest_first_paged_with_the_records_fields(recorded: tuple[LiveServer, list[str]]) -> None:
    server, ids = recorded
    library = StoreRecordLibrary(server.lab.store)
    assert isinstance(library, RecordLibrary)
    first = library.page(offset=0, limit=2)
    second = library.page(offset=2, limit=2)
    assert first["total"] == second["total"] == 3
    assert [r["run_id"] for r in first["records"] + second["records"]] == ids[::-1]  # newest first
    assert second["offset"] == 2 and len(second["records"]) == 1
    assert library.page(offset=3, limit=2)["records"] == []
    for record in first["records"] + second["records"]:
        rest = server.client.get(f"/api/runs/{record['run_id']}").json()  # the API's view of the same record
        assert record["scenario"] == rest["scenario"]
        assert record["mode"] == "fast" and record["kind"] == "live"
        assert record["method"] == rest["params"]["estimator"]["method"]
        assert record["adapt"] == rest["params"]["controller"]["adapt"]
        assert record["omega0_final"] == pytest.approx(rest["summary"]["omega0_final"])
        assert record["created"] == rest["created"]
        assert record["status"] == "finished" and record["outcome"].startswith("finished")
        assert record["samples"] == rest["samples"] > 0
        assert record["duration_s"] == pytest.approx(rest["summary"]["duration"])
        # what tells runs of one scenario apart (web/records.py run_facts)
        assert record["tip_mass_kg"] == rest["params"]["plant"]["tip_mass"]
        assert record["delta_s"] == rest["params"]["estimator"]["delta"]
        last = [i for i in rest["summary"]["identifications"] if i["omega0_estimate"] is not None][-1]
        assert record["identified"].startswith(f"{last['omega0_estimate']:.2f} rad/s")
        assert record["identified"].endswith("not accepted" if last["accepted"] is False else "accepted")
    by_scenario = {r["scenario"]: r for r in first["records"] + second["records"]}
    assert by_scenario["fixed-omega0"]["adapt"] is False
    assert by_scenario["fixed-omega0"]["omega0_final"] == pytest.approx(
        server.client.get(f"/api/runs/{ids[1]}").json()["params"]["controller"]["omega0_initial"])
    assert by_scenario["payload-change"]["method"] == "svf-ls"
    assert by_scenario["payload-change"]["payload_change"] is not None  # its scheduled change
    assert by_scenario["paper-exp1"]["payload_change"] is None


@pytest.mark.parametrize(("offset", "limit", "words"), [
    (-1, 5, "offset must be an integer >= 0"), (0, 0, f"limit must be an integer in [1, {MAX_PAGE_SIZE}]"),
    (0, MAX_PAGE_SIZE + 1, f"[1, {MAX_PAGE_SIZE}]"),
])
def test_a_bad_page_is_refused_naming_the_range(recorded: tuple[LiveServer, list[str]], offset: int, limit: int,
                                                words: str) -> None:
    library = StoreRecordLibrary(recorded[0].lab.store)
    with pytest.raises(ValueError, match=words.replace("[", r"\[").replace("]", r"\]")):
        library.page(offset=offset, limit=limit)


def test_load_is_decimated_to_max_rows_and_keeps_the_recorded_values(recorded: tuple[LiveServer, list[str]]) -> None:
    server, ids = recorded
    store = server.lab.store
    library = StoreRecordLibrary(store)
    full = store.columns(ids[2])  # the whole record, read independently
    n = len(full["t"])
    run = library.load(ids[2], max_rows=100)
    t = run.columns["t"]
    assert set(run.columns) == set(TELEMETRY_COLUMNS)
    assert 2 <= len(t) <= 100
    # every kept row is a recorded row: index k * stride, and the last row
    expected = np.unique(np.append(np.arange(0, n, run.stride), n - 1))
    np.testing.assert_array_equal(t, full["t"][expected])
    np.testing.assert_array_equal(run.columns["theta_t"], full["theta_t_true"][expected])  # simulation: the true tip
    np.testing.assert_array_equal(run.columns["u"], full["u"][expected])
    rest_params = server.client.get(f"/api/runs/{ids[2]}").json()["params"]
    assert run.labels == {"run_id": ids[2], "scenario": "payload-change", "mode": "fast", "method": "svf-ls",
                          "adapt": True, "omega0_initial": pytest.approx(full["omega0_used"][0]),
                          "residual_threshold": rest_params["estimator"]["residual_threshold"]}
    rest = server.client.get(f"/api/runs/{ids[2]}").json()
    assert [i["t_update"] for i in run.identifications] == [i["t_update"] for i in rest["summary"]["identifications"]]
    everything = library.load(ids[2], max_rows=n + 10)
    assert everything.stride == 1
    np.testing.assert_array_equal(everything.columns["t"], full["t"])


def test_an_unknown_or_malformed_record_is_a_record_error(recorded: tuple[LiveServer, list[str]]) -> None:
    library = StoreRecordLibrary(recorded[0].lab.store)
    for bad in ("20000101T000000-abcdef", "../etc", ""):
        with pytest.raises(RecordError, match="no record"):
            library.load(bad)
    with pytest.raises(ValueError, match="max_rows"):
        library.load(recorded[1][0], max_rows=1)
