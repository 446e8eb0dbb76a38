"""``flexarm export`` on a record a real server made in fast mode, read back independently."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.server.conftest import wait_for
from tests.server.exportcheck import check_mat_matches, check_signals_match, csv_columns, read_mcap
from tests.server.serverproc import ServerProcess

ROOT = Path(__file__).resolve().parents[1]


def flexarm(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, str, str]]:
    """(data dir, run id, the server's data.csv) of a finished fast run; the server is gone after."""
    data_dir = tmp_path_factory.mktemp("data")
    server = ServerProcess(data_dir)
    try:
        run_id = server.client.post("/api/run/start", json={"scenario": "payload-change", "mode": "fast",
                                                            "duration_s": 3.0}).json()["run_id"]
        wait_for(lambda: server.client.get(f"/api/runs/{run_id}").json()["status"] == "finished",
                 timeout_s=120, what="the fast run to finish")
        text = server.client.get(f"/api/runs/{run_id}/data.csv").text
    finally:
        server.close()
    yield data_dir, run_id, text


def test_export_each_format_by_id(record: tuple[Path, str, str], tmp_path: Path) -> None:
    data_dir, run_id, text = record
    for fmt in ("csv", "mat", "mcap"):
        done = flexarm("export", run_id, "--format", fmt, "--data-dir", str(data_dir), cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert (tmp_path / f"{run_id}.{fmt}").is_file()  # default name: <run id>.<format> here
    assert (tmp_path / f"{run_id}.csv").read_text() == text  # the same bytes as the server's CSV
    cols = csv_columns(text)
    check_mat_matches(tmp_path / f"{run_id}.mat", cols)
    check_signals_match(read_mcap(tmp_path / f"{run_id}.mcap"), cols)


def test_export_a_run_directory_to_a_named_file(record: tuple[Path, str, str], tmp_path: Path) -> None:
    data_dir, run_id, text = record
    out = tmp_path / "sub.mat"
    done = flexarm("export", str(data_dir / "runs" / run_id), "--format", "mat", "--out", str(out), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    check_mat_matches(out, csv_columns(text))


@pytest.mark.parametrize(("arg", "message"), [
    ("../../etc", "neither a directory nor a run id"),
    ("20240131T120000-000000", "no run 20240131T120000-000000"),
])
def test_bad_runs_are_refused_and_write_nothing(record: tuple[Path, str, str], tmp_path: Path, arg: str,
                                                message: str) -> None:
    data_dir, _, _ = record
    done = flexarm("export", arg, "--format", "mcap", "--data-dir", str(data_dir), cwd=tmp_path)
    assert done.returncode == 2 and message in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_simulate_writes_mcap_and_mat(tmp_path: Path) -> None:
    done = flexarm("simulate", "--scenario", "payload-change", "--csv", "r.csv", "--mcap", "r.mcap", "--mat", "r.mat",
                   cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    cols = csv_columns((tmp_path / "r.csv").read_text())
    check_mat_matches(tmp_path / "r.mat", cols)
    check_signals_match(read_mcap(tmp_path / "r.mcap"), cols)


@pytest.mark.parametrize(("scenario", "sets"), [
    ("flexarm-exp1", ()),  # its provisional retunes log omega0_provisional
    ("paper-exp1", ("--set", "plant.tip_mass=0.001", "--set", "divergence.enabled=true")),  # a light tip on the
        # 9 rad/s guess: loss_of_control (the paper's preset turns the detector off)
])
def test_every_event_of_a_run_validates_against_the_mcap_schema(tmp_path: Path, scenario: str,
                                                                sets: tuple[str, ...]) -> None:
    """An exported event is valid under the events channel's own JSON schema (its type enum
    came from a hand-kept list that missed loss_of_control and control_recovered)."""
    import jsonschema

    done = flexarm("simulate", "--scenario", scenario, *sets, "--mcap", "r.mcap", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    mcap = read_mcap(tmp_path / "r.mcap")
    schema = mcap["schemas"]["/flexarm/events"]
    events = mcap["messages"]["/flexarm/events"]
    kinds = {e["type"] for e in events}
    assert kinds & {"omega0_provisional", "loss_of_control"}, kinds  # the run under test logged what it is for
    for event in events:
        jsonschema.validate(event, schema)
