"""examples/parameter_study.py, on server.client.Lab, against a real ``flexarm serve`` on 127.0.0.1."""

from __future__ import annotations

import ast
import csv
import math
import statistics
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from flexarm_core import Config
from server.client import Lab
from tests.server.serverproc import ServerProcess

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "parameter_study.py"
TIP_MASSES = (0.0277, 0.04)
DELTAS = (0.5, 0.8)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    proc = ServerProcess(tmp_path_factory.mktemp("study"))
    yield proc
    proc.close()


def test_the_example_talks_to_the_server_only_through_the_client() -> None:
    imports = set()
    for node in ast.walk(ast.parse(EXAMPLE.read_text())):
        if isinstance(node, ast.Import):
            imports |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imports.add(str(node.module))
    assert "server.client" in imports
    assert not imports & {"httpx", "requests", "urllib"}, imports


def test_the_study_runs_and_its_table_is_the_servers_records(server: ServerProcess, tmp_path: Path) -> None:
    out = tmp_path / "study.csv"
    done = subprocess.run(
        [sys.executable, str(EXAMPLE), "--url", server.url, "--out", str(out),
         "--tip-masses", ",".join(map(str, TIP_MASSES)), "--deltas", ",".join(map(str, DELTAS)), "--seeds", "0,1",
         "--duration", "1.5"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stdout + done.stderr
    # a figure with nothing to average says so ('-' and why), never nan; stderr is a pipe: no progress bars
    assert "nan" not in done.stdout.lower() and "nan" not in out.read_text().lower(), done.stdout
    assert done.stderr == "", done.stderr
    rows = list(csv.DictReader(out.open()))
    assert [(float(r["tip_mass_kg"]), float(r["delta_s"])) for r in rows] == [
        (m, d) for m in TIP_MASSES for d in DELTAS]
    plant = Config().plant
    refused_rows = 0
    with Lab(server.url) as lab:
        for row in rows:
            m = float(row["tip_mass_kg"])
            # eq (5) of the paper, omega0 = sqrt(c / (m L^2)), against the simulated plant's truth
            # the table shows; 5e-4: the table rounds to 3 decimals
            assert float(row["omega0_true"]) == pytest.approx(math.sqrt(plant.stiffness / (m * plant.length**2)),
                                                              abs=5e-4)
            records = [lab.record(run_id) for run_id in row["runs"].split(",")]
            assert len(records) == 2 and all(r["status"] == "finished" for r in records)
            assert all(r["summary"]["seed"] in (0, 1) for r in records)
            estimates = [e for r in records if (e := r["summary"]["omega0_estimate"]) is not None]
            assert row["accepted"] == f"{len(estimates)}/2"
            if estimates:
                assert float(row["omega0_mean"]) == round(statistics.fmean(estimates), 3)
            else:
                assert row["omega0_mean"] == "" and row["error_pct_max"] == ""
            if len(estimates) < 2:  # the refused ones are counted with the verdict their record gives
                refused_rows += 1
                verdicts = [r["summary"]["identifications"][0]["verdict"] for r in records
                            if r["summary"]["omega0_estimate"] is None]
                assert row["refused"] == "; ".join(
                    f"{verdicts.count(v)} {v.replace('_', ' ')}" for v in sorted(set(verdicts)))
            else:
                assert row["refused"] == ""
    # on the paper's schedule (no settle extension) paper-exp1's estimate has not settled by a
    # freeze at 0.8 s for these arms and seeds (verdict not_settled): the study has refused rows
    assert refused_rows >= 1


def test_a_bad_parameter_is_the_servers_message(server: ServerProcess, tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, str(EXAMPLE), "--url", server.url, "--no-progress", "--tip-masses", "-1",
         "--deltas", "0.5", "--seeds", "0", "--duration", "1.0"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 1, done.stdout + done.stderr
    assert "tip_mass" in done.stderr and "Traceback" not in done.stderr
