"""POST /api/sweeps through a real uvicorn: the batch engine over REST, reproducible by simulate."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from flexarm_core import Config, simulate
from flexarm_core.batch.sweep import SWEEP_FIELDS, SweepPoint, sweep_config
from tests.server.conftest import LiveServer, settings_for, wait_for


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(Path(tmp_path_factory.mktemp("sweeps")))).start()
    yield server
    server.stop()


def test_grid_sweep_rows_match_single_runs(live: LiveServer) -> None:
    body = {"omega0": [10.0, 20.0], "omega0_initial": [9.0], "noise_scale": [1.0], "methods": ["algebraic"],
            "seeds": 3}  # fmt: skip
    r = live.client.post("/api/sweeps", json=body)
    assert r.status_code == 202, r.text
    job = wait_for(lambda: (b := live.client.get(r.headers["location"]).json())["state"] in {"done", "failed"}
                   and b, timeout_s=600, what="the sweep job")
    assert job["state"] == "done", job
    out = job["result"]
    assert out["fields"] == list(SWEEP_FIELDS)
    assert len(out["rows"]) == 2 * 3
    assert out["summary"]
    row = out["rows"][0]  # rows come in the grid's order: omega0 = 10, seed 0 first
    point = SweepPoint(10.0, 9.0, 1.0, "algebraic", 0)
    assert row["seed"] == 0
    single = simulate(sweep_config(Config(), point), seed=point.seed).summary
    # The batch engine is bit-identical to a single run (tests/test_batch.py); JSON keeps
    # floats exactly (repr round-trips), so equality is exact here too.
    assert row["omega0_estimate"] == single["omega0_estimate"]


@pytest.mark.parametrize(
    ("body", "names"),
    [
        ({"omega0": [100.0]}, ["omega0", "allowed range"]),
        ({"omega0_initial": [-3.0]}, ["omega0_initial", "allowed range"]),
        ({"methods": ["magic"]}, ["methods"]),
        ({"seeds": 0}, ["seeds"]),
        ({"omega0": [10.0] * 200, "seeds": 200}, ["at most"]),
        ({"omega0": [1e308, -1e308], "random": 1}, ["omega0", "allowed range"]),  # was a 500 (OverflowError)
        ({"noise_scale": [0.0, 1e308], "random": 1}, ["torque_noise_std"]),
    ],
)
def test_bad_sweeps_are_422_naming_the_field(live: LiveServer, body: dict[str, object], names: list[str]) -> None:
    r = live.client.post("/api/sweeps", json=body)
    assert r.status_code == 422, r.text
    for name in names:
        assert name in r.text
