"""server.client.Lab against a real ``flexarm serve`` on 127.0.0.1 (and, for the job API that
another branch brings, against a fake of its contract)."""

from __future__ import annotations

import logging
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flexarm_core import COLUMNS, apply_overrides, scenario_config, simulate
from server.client import Lab, LabError
from tests.server.exportcheck import check_mat_matches, check_signals_match, read_mcap, same_bits
from tests.server.fakejobs import FakeJobs
from tests.server.serverproc import ServerProcess

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "client-test-token-0123456789"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    proc = ServerProcess(tmp_path_factory.mktemp("data"))
    yield proc
    proc.close()


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    proc = ServerProcess(tmp_path_factory.mktemp("guarded"), FLEXARM_OPERATOR_TOKEN=TOKEN)
    yield proc
    proc.close()


def test_fast_run_waits_and_reads_back_like_the_offline_simulation(server: ServerProcess, tmp_path: Path) -> None:
    with Lab(server.url) as lab:
        record = lab.run("paper-exp1", mode="fast", duration_s=1.0, seed=3, progress=False, timeout_s=120)
        assert record["status"] == "finished" and record["summary"] is not None
        data = lab.data(record["id"])
        reference = simulate(apply_overrides(scenario_config("paper-exp1"), {"run.duration": 1.0}), seed=3)
        assert list(data) == list(COLUMNS)
        for name in COLUMNS:  # same code, same seed: the same numbers, bit for bit
            assert same_bits(data[name], reference.columns[name]), name
        assert record["id"] in {r["id"] for r in lab.runs()}
        mat = lab.download(record["id"], tmp_path / "run.mat")
        check_mat_matches(mat, data)
        check_signals_match(read_mcap(lab.download(record["id"], tmp_path / "run.mcap")), data)
        assert lab.download(record["id"], tmp_path / "x", fmt="csv").read_text().startswith("t,theta_m,")
        with pytest.raises(ValueError, match="format"):
            lab.download(record["id"], tmp_path / "run.xlsx")
        with pytest.raises(LabError) as missing:
            lab.download("20240131T120000-000000", tmp_path / "none.mat")
        assert missing.value.status == 404 and "no run" in missing.value.message
        assert not (tmp_path / "none.mat").exists() and not list(tmp_path.glob(".*.part"))


def test_dataframe_when_pandas_is_installed(server: ServerProcess) -> None:
    pd = pytest.importorskip("pandas")
    with Lab(server.url) as lab:
        record = lab.run("paper-exp1", mode="fast", duration_s=0.2, progress=False, timeout_s=120)
        frame = lab.dataframe(record["id"])
        assert isinstance(frame, pd.DataFrame) and frame.index.name == "t"
        assert np.array_equal(frame["u"].to_numpy(), lab.data(record["id"])["u"])


def test_params_commands_and_errors_carry_the_servers_message(server: ServerProcess) -> None:
    with Lab(server.url) as lab:
        with pytest.raises(LabError) as bad:
            lab.set_params({"plant.tip_mass": 50.0})
        assert bad.value.status == 422 and "plant.tip_mass" in bad.value.message
        assert lab.set_params({"controller": {"outer_pole": 11.0}})["controller"]["outer_pole"] == 11.0
        assert lab.set_params({"controller.outer_pole": 10.0})["controller"]["outer_pole"] == 10.0
        with pytest.raises(LabError) as idle:
            lab.stop()
        assert idle.value.status == 409
        run_id = lab.start("paper-exp1", duration_s=60.0)
        assert lab.state()["run_id"] == run_id
        lab.payload(0.04)
        lab.reidentify()
        lab.set_params({"controller.outer_pole": 11.0})
        with pytest.raises(LabError) as conflict:
            lab.start()
        assert conflict.value.status == 409 and "already" in conflict.value.message
        lab.stop()
        record = lab.wait(run_id, progress=False, timeout_s=60)
        assert record["status"] == "stopped"
        assert {"plant.tip_mass", "controller.outer_pole"} <= {k for e in record["param_log"] for k in e["changes"]}
        answer = lab.estop()  # accepted in every phase (issue 10); with no run no backend was driven
        assert answer["ok"] and answer["backend_driven"] is False and answer["message"]
        assert lab.state()["phase"] == "fault"  # latched until a reset
        lab.reset()
        assert lab.state()["phase"] == "idle"


def test_token_is_sent_and_never_shown(guarded: ServerProcess, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       caplog: pytest.LogCaptureFixture, capsys: pytest.CaptureFixture[str]) -> None:
    caplog.set_level(logging.DEBUG)
    monkeypatch.delenv("FLEXARM_OPERATOR_TOKEN", raising=False)
    with Lab(guarded.url) as anonymous:
        assert anonymous.state()["phase"]  # reading stays open
        with pytest.raises(LabError) as refused:
            anonymous.set_params({"controller.outer_pole": 11.0})
        assert refused.value.status == 401 and "operator token" in refused.value.message
    token_file = tmp_path / "token"
    token_file.write_text(TOKEN + "\n")
    with Lab(guarded.url, token_file=token_file) as from_file:
        assert from_file.set_params({"controller.outer_pole": 11.0})["controller"]["outer_pole"] == 11.0
        assert TOKEN not in repr(from_file) and TOKEN not in str(vars(from_file).get("url"))
    monkeypatch.setenv("FLEXARM_OPERATOR_TOKEN", TOKEN)
    with Lab(guarded.url) as from_env:
        assert from_env.set_params({"controller.outer_pole": 10.0})["controller"]["outer_pole"] == 10.0
        print(from_env)
    with Lab(guarded.url, token="wrong-token-0123456789") as wrong, pytest.raises(LabError) as bad:
        wrong.reset()
    assert bad.value.status == 401 and TOKEN not in str(bad.value)
    out = capsys.readouterr()
    assert TOKEN not in out.out + out.err
    assert all(TOKEN not in r.getMessage() for r in caplog.records)


def test_unreachable_server_is_a_lab_error() -> None:
    from tests.server.serverproc import free_port

    with Lab(f"http://127.0.0.1:{free_port()}", timeout_s=2) as lab, pytest.raises(LabError) as err:
        lab.state()
    assert err.value.status is None and "ConnectError" in err.value.message


# ---- the job API's contract, on a fake (the real one is on another branch) ----
def test_experiments_job_is_followed_to_its_result() -> None:
    fake = FakeJobs(total=3)
    with Lab("http://lab.test", transport=fake.transport) as lab:
        specs: list[dict[str, Any]] = [{"scenario": "paper-exp1", "seed": s, "params": {"plant.tip_mass": 0.03}}
                                       for s in range(3)]
        assert lab.experiments(specs, progress=False, poll_s=0) == [{"index": i} for i in range(3)]
        assert fake.submitted[0][1][0]["params"] == {"plant": {"tip_mass": 0.03}}
        assert lab.sweep(omega0=[15.2], seeds=2, progress=False) is not None
        assert fake.submitted[1] == ("sweep", {"omega0": [15.2], "seeds": 2})
        with pytest.raises(LabError) as refused:
            lab.submit_experiments([{"seed": -1}])
        assert refused.value.status == 422 and refused.value.message == "seed: must be >= 0"
        with pytest.raises(LabError) as unknown:
            lab.job("job-99")
        assert unknown.value.status == 404 and "job-99" in unknown.value.message


def test_failed_job_raises_with_the_servers_error() -> None:
    fake = FakeJobs(total=2, fail=True)
    with Lab("http://lab.test", transport=fake.transport) as lab, pytest.raises(LabError, match="worker died"):
        lab.experiments([{"scenario": "paper-exp1"}], progress=False, poll_s=0)


def test_ctrl_c_cancels_the_job_and_reraises(monkeypatch: pytest.MonkeyPatch) -> None:
    fake = FakeJobs(total=10)
    with Lab("http://lab.test", transport=fake.transport) as lab:
        job = lab.submit_sweep(omega0=[15.2])
        calls = {"n": 0}
        real_job = lab.job

        def interrupted(job_id: str) -> dict[str, Any]:
            calls["n"] += 1
            if calls["n"] == 2:
                raise KeyboardInterrupt
            return real_job(job_id)

        monkeypatch.setattr(lab, "job", interrupted)
        with pytest.raises(KeyboardInterrupt):
            lab.wait_job(job, progress=False, poll_s=0)
        assert fake.cancelled == [job["id"]] and fake.jobs[job["id"]]["state"] == "cancelled"


def test_paginated_run_lists_are_read_whole() -> None:
    with Lab("http://lab.test", transport=FakeJobs().transport) as lab:
        assert [r["id"] for r in lab.runs()] == [f"r{i}" for i in range(5)]


def test_record_and_export_example_runs_against_a_real_server(server: ServerProcess, tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "record_and_export.py"), "--url", server.url,
                           "--out-dir", str(tmp_path), "--duration", "1.0"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stdout + done.stderr
    written = {p.suffix for p in tmp_path.iterdir()}
    assert {".mat", ".mcap"} <= written
    assert "omega0 estimate" in done.stdout
