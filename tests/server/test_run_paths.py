"""Run ids and record files cannot escape the data directory: ``..``, encoded dots, absolute
paths, NUL bytes and symlinks, at the helper and through the API on a real uvicorn."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flexarm_core import COLUMNS
from server.records.paths import PathEscapeError, check_run_id, contained, run_path
from server.records.store import SAMPLES
from tests.server.conftest import LiveServer

GOOD_ID = "20240131T120000-1a2b3c"
BAD_IDS = ["..", "../..", "/etc/passwd", "20240131T120000-1a2b3c\x00", "20240131T120000-1a2b3c\n",
           "20240131T120000-1a2b3c/../../x", ".20240131T120000-1a2b3c.new", "20240131T120000-1A2B3C", ""]


@pytest.mark.parametrize("run_id", BAD_IDS)
def test_bad_ids_are_refused(run_id: str, tmp_path: Path) -> None:
    with pytest.raises(PathEscapeError):
        check_run_id(run_id)
    with pytest.raises(PathEscapeError):
        run_path(tmp_path, run_id)


@pytest.mark.parametrize("parts", [("..",), ("a", "..", ".."), ("/etc",), ("x\x00",), (".",)])
def test_contained_refuses_what_leaves_the_root(parts: tuple[str, ...], tmp_path: Path) -> None:
    with pytest.raises(PathEscapeError):
        contained(tmp_path, *parts)


def test_symlinks_out_of_the_root_are_refused_and_inside_ones_allowed(tmp_path: Path) -> None:
    root, outside = tmp_path / "runs", tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    (root / GOOD_ID).symlink_to(outside, target_is_directory=True)
    with pytest.raises(PathEscapeError):
        run_path(root, GOOD_ID)
    real = root / "20240131T120000-000000"
    real.mkdir()
    (real / SAMPLES).symlink_to(outside / "secret")
    with pytest.raises(PathEscapeError):
        run_path(root, real.name, SAMPLES)
    (real / "metadata.json").write_text("{}")
    assert run_path(root, real.name, "metadata.json") == real.resolve()
    linked_root = tmp_path / "linked"  # a data dir that is itself a symlink is fine
    linked_root.symlink_to(root, target_is_directory=True)
    assert run_path(linked_root, real.name, "metadata.json") == real.resolve()


def _plant_outside_record(data_dir: Path, tmp_path: Path) -> tuple[str, str]:
    """A run-shaped directory outside the data dir, linked in; and a real run whose samples
    file links out. Returns their ids."""
    outside = tmp_path / "outside"
    outside.mkdir()
    for name, obj in (("metadata.json", {"id": GOOD_ID, "status": "finished"}), ("params.json", {}),
                      ("param_log.json", [])):
        (outside / name).write_text(json.dumps(obj))
    (outside / SAMPLES).write_bytes(b"\x00" * 8 * len(COLUMNS))
    (data_dir / "runs" / GOOD_ID).symlink_to(outside, target_is_directory=True)
    leaky = "20240131T120001-abcdef"
    run = data_dir / "runs" / leaky
    run.mkdir()
    for name, obj in (("metadata.json", {"id": leaky, "status": "finished"}), ("params.json", {}),
                      ("param_log.json", [])):
        (run / name).write_text(json.dumps(obj))
    (run / SAMPLES).symlink_to(outside / SAMPLES)
    return GOOD_ID, leaky


def test_api_serves_nothing_outside_the_data_dir(live: LiveServer, tmp_path: Path) -> None:
    linked, leaky = _plant_outside_record(live.settings.data_dir, tmp_path)
    listed = {r["id"] for r in live.client.get("/api/runs", params={"limit": 1000}).json()["runs"]}
    assert linked not in listed and leaky not in listed
    for run_id in (linked, leaky):
        assert live.client.get(f"/api/runs/{run_id}").status_code == 404
        assert live.client.get(f"/api/runs/{run_id}/data.csv").status_code == 404
    # raw paths, sent as they are (httpx would normalise ../ away)
    for raw, allowed in ((b"/api/runs/%2e%2e", {404, 422}), (b"/api/runs/%2e%2e/data.csv", {404, 422}),
                         (b"/api/runs/..%2f..%2fetc%2fpasswd", {404, 422}),
                         (b"/api/runs/%2fetc%2fpasswd/data.csv", {404, 422}),
                         (b"/api/runs/20240131T120000-1a2b3c%00/data.csv", {422}),
                         (b"/api/runs/../../etc/passwd", {404})):
        response = live.client.get(live.url + raw.decode(), extensions={"target": raw})
        assert response.status_code in allowed, (raw, response.status_code, response.text)
        assert "root:" not in response.text
        if response.status_code == 422:
            assert response.json()["detail"][0]["field"] == "run_id"
