"""MCAP and .mat exports read back with independent readers: from a real server's record over
HTTP, from an offline run, with retunes after pole changes, in bounded memory."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flexarm_core import RunSession, apply_overrides, scenario_config, simulate
from server.records.export_mat import result_to_mat
from server.records.export_mcap import result_to_mcap
from server.records.reader import iter_rows
from tests.server.conftest import wait_for
from tests.server.exportcheck import TOPICS, check_mat_matches, check_signals_match, csv_columns, read_mcap
from tests.server.serverproc import ServerProcess
from tests.server.synthetic_record import write_synthetic_record

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[ServerProcess, str, dict[str, Any]]]:
    """A real ``flexarm serve`` and a finished fast payload-change run (two identifications)."""
    server = ServerProcess(tmp_path_factory.mktemp("data"))
    try:
        response = server.client.post("/api/run/start", json={
            "scenario": "payload-change", "mode": "fast", "duration_s": 5.0, "seed": 2})  # the change at 3.7 s
        assert response.status_code == 200, response.text
        run_id = response.json()["run_id"]
        wait_for(lambda: server.client.get(f"/api/runs/{run_id}").json()["status"] == "finished",
                 timeout_s=120, what="the fast run to finish")
        # no wait for the known-omega0 replay (server/lab/known_ratio.py): it writes its own file and
        # never changes the summary, so the record is complete the moment it says finished
        record = server.client.get(f"/api/runs/{run_id}").json()
        yield server, run_id, record
    finally:
        server.close()


def _download(server: ServerProcess, run_id: str, suffix: str, tmp_path: Path) -> Path:
    response = server.client.get(f"/api/runs/{run_id}/data.{suffix}", timeout=60)
    assert response.status_code == 200, response.text
    assert response.headers["content-disposition"].endswith(f'filename="{run_id}.{suffix}"')
    out = tmp_path / f"run.{suffix}"
    out.write_bytes(response.content)
    return out


def test_mcap_over_http_reads_back_with_the_mcap_reader(recorded: tuple[ServerProcess, str, dict[str, Any]],
                                                        tmp_path: Path) -> None:
    server, run_id, record = recorded
    cols = csv_columns(server.client.get(f"/api/runs/{run_id}/data.csv").text)
    assert cols["t"].size == record["samples"] > 0
    mcap = read_mcap(_download(server, run_id, "mcap", tmp_path))
    assert set(mcap["messages"]) == TOPICS == set(mcap["schemas"])
    check_signals_match(mcap, cols)
    summary = record["summary"]
    events = mcap["messages"]["/flexarm/events"]
    assert [e["t"] for e in events] == sorted(e["t"] for e in events)
    updates = [e for e in events if e["type"] == "omega0_update"]
    assert [u["omega0"] for u in updates] == [u["omega0"] for u in summary["events"] if u["type"] == "omega0_update"]
    assert len(updates) == 2  # the first identification and the one after the payload change
    assert updates[-1]["controller"] == summary["controller_updated"]  # the loop's own coefficients at the end
    assert any(e["type"] == "payload_change" for e in events)
    assert events[-1] == {"t": summary["duration"], "type": "run_end", "status": "finished", "fault_reason": None}
    idents = mcap["messages"]["/flexarm/identifications"]
    assert [i["omega0_estimate"] for i in idents] == [i["omega0_estimate"] for i in summary["identifications"]]
    assert mcap["metadata"]["flexarm.run"]["id"] == run_id
    assert json.loads(mcap["metadata"]["flexarm.params"]["plant.tip_mass"]) == record["params"]["plant"]["tip_mass"]
    assert mcap["attachments"]["summary.json"] == summary


def test_mat_over_http_equals_the_csv_bit_for_bit(recorded: tuple[ServerProcess, str, dict[str, Any]],
                                                  tmp_path: Path) -> None:
    server, run_id, record = recorded
    cols = csv_columns(server.client.get(f"/api/runs/{run_id}/data.csv").text)
    mat = check_mat_matches(_download(server, run_id, "mat", tmp_path), cols)
    summary = record["summary"]
    assert mat["summary"]["omega0_estimate"] == summary["omega0_estimate"]
    assert mat["controller"]["initial"]["outer"]["num"].tolist() == summary["controller_initial"]["outer"]["num"]
    assert mat["controller"]["retunes"]["outer_num"][-1].tolist() == summary["controller_updated"]["outer"]["num"]
    assert mat["params"]["plant"]["tip_mass"] == record["params"]["plant"]["tip_mass"]
    assert mat["metadata"]["id"] == run_id


def test_export_endpoints_refuse_bad_ids_and_leave_no_temp_files(
        recorded: tuple[ServerProcess, str, dict[str, Any]]) -> None:
    server, run_id, _ = recorded
    for suffix in ("mcap", "mat"):
        assert server.client.get(f"/api/runs/20240131T120000-000000/data.{suffix}").status_code == 404
        assert server.client.get(f"/api/runs/..%2F..%2Fetc/data.{suffix}").status_code in (404, 422)
        assert server.client.get(f"/api/runs/not-an-id/data.{suffix}").status_code == 422
    leftovers = wait_for(lambda: not list(Path(tempfile.gettempdir()).glob(f"flexarm-{run_id}-*")) or None,
                         timeout_s=10, what="the temp files to be deleted")
    assert leftovers


def test_offline_run_exports_equal_the_run_result(tmp_path: Path) -> None:
    config = scenario_config("payload-change")
    result = simulate(config, seed=1)
    result_to_mcap(result, tmp_path / "r.mcap", scenario="payload-change", seed=1, start_config=config)
    result_to_mat(result, tmp_path / "r.mat", scenario="payload-change", seed=1, start_config=config)
    mcap = read_mcap(tmp_path / "r.mcap")
    check_signals_match(mcap, result.columns)
    mat = check_mat_matches(tmp_path / "r.mat", result.columns)
    assert mat["params"]["plant"]["tip_mass"] == config.plant.tip_mass  # the start's, not the payload's


def test_retune_coefficients_follow_pole_changes() -> None:
    """Poles moved mid-run, before the payload change's re-identification: the exported
    coefficients of each retune are the controller's own at that moment (read from the live
    controller, not recomputed)."""
    config = apply_overrides(scenario_config("payload-change"), {"run.duration": 5.0})  # the change at 3.7 s
    session = RunSession(config, seed=0)
    seen: list[dict[str, Any]] = []
    while not session.done:
        n_updates = sum(e.type == "omega0_update" for e in session.controller.events)
        if session.steps == 1000:
            session.update_params({"controller.outer_pole": 14.0, "controller.inner_pole": 80.0})
        session.step()
        if sum(e.type == "omega0_update" for e in session.controller.events) > n_updates:
            seen.append(session.controller.transfer_functions())
    result = session.result()
    assert len(seen) == 2 and seen[0] != seen[1]
    from server.records.export_source import from_result, timeline

    events = timeline(from_result(result, start_config=config))
    assert [e["controller"] for e in events if e["type"] == "omega0_update"] == seen
    assert any(e["type"] == "param_change" for e in events)


def test_reader_yields_whole_rows_and_ignores_a_partial_one(tmp_path: Path) -> None:
    data = np.arange(10 * 11, dtype="<f8").reshape(10, 11)
    path = tmp_path / "samples.f64"
    path.write_bytes(data.tobytes() + b"\x01\x02\x03")  # a row cut by a kill
    chunks = list(iter_rows(path, columns=11, chunk_rows=4))
    assert [c.shape for c in chunks] == [(4, 11), (4, 11), (2, 11)]
    assert np.array_equal(np.vstack(chunks), data)
    assert [c.shape for c in iter_rows(path, columns=11, chunk_rows=100)] == [(10, 11)]
    with pytest.raises(ValueError, match="chunk_rows"):
        list(iter_rows(path, columns=11, chunk_rows=0))


_PEAK = """
import sys
from pathlib import Path
import numpy as np
from server.records import export_csv, export_mat, export_mcap
def status(key):
    line = next(l for l in open("/proc/self/status") if l.startswith(key + ":"))
    return int(line.split()[1])
fmt, run_dir, out = sys.argv[1:4]
exporters = {"mcap": export_mcap.export_mcap, "mat": export_mat.export_mat, "csv": export_csv.export_csv,
             # the control: what holding the record costs (RunStore.columns reads it whole)
             "whole": lambda d, o: np.save(o, np.fromfile(d / "samples.f64", dtype="<f8"))}
before = status("VmRSS")
open("/proc/self/clear_refs", "w").write("5")  # restart the peak (VmHWM) from here
exporters[fmt](Path(run_dir), Path(out))
print(status("VmHWM") - before)
"""


def _peak_kib(fmt: str, run_dir: Path, out: Path) -> int:
    """Peak RSS of exporting in a fresh interpreter above its RSS just before, KiB."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", _PEAK, fmt, str(run_dir), str(out)], env=env, check=True,
                          capture_output=True, text=True, timeout=600)
    return int(done.stdout.split()[-1])


SMALL_ROWS, BIG_ROWS = 30_000, 120_000


@pytest.fixture(scope="module")
def records(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("big")
    small, big = root / "20240131T120000-0a0b0c", root / "20240131T120000-0a0b0d"
    write_synthetic_record(small, SMALL_ROWS)
    write_synthetic_record(big, BIG_ROWS)
    return small, big


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["mcap", "mat", "csv"])
def test_export_memory_stays_bounded(fmt: str, records: tuple[Path, Path], tmp_path: Path) -> None:
    """Peak RSS of an export does not grow with the record: 4x the rows (30k -> 120k, +7.6 MB of
    samples) adds less than half the extra file (a whole-file read, the control, adds all of it)."""
    small, big = records
    grown_kib = ((big / "samples.f64").stat().st_size - (small / "samples.f64").stat().st_size) // 1024
    control = _peak_kib("whole", big, tmp_path / "w.npy") - _peak_kib("whole", small, tmp_path / "w.npy")
    assert control >= 0.9 * grown_kib  # the measurement sees the file held (freed pages reused: < 10%)
    growth = _peak_kib(fmt, big, tmp_path / f"big.{fmt}") - _peak_kib(fmt, small, tmp_path / f"small.{fmt}")
    # bounded: a .mat column grows by 0.7 MB here (the one term that scales), MCAP and CSV not at all;
    # half the growth leaves room for allocator noise (~3 MB seen for CSV's many short-lived strings)
    # and still fails any whole-record copy
    assert growth < grown_kib // 2, (fmt, growth, grown_kib)
    if fmt == "mcap":
        assert read_mcap(tmp_path / "big.mcap")["counts"]["/flexarm/signals"] == BIG_ROWS
