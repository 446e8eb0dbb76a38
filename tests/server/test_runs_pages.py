"""GET /api/runs: pages, newest first, with the total; bounds on limit and offset."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from server.records.store import RunStore
from tests.server.conftest import LiveServer, settings_for

#: 30 runs, one a day in January 2024 (ids sort by their UTC start time)
IDS = [f"202401{day:02d}T120000-{day:06x}" for day in range(1, 31)]


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    data_dir = Path(tmp_path_factory.mktemp("pages"))
    store = RunStore(data_dir)
    for run_id in IDS:
        store.create(run_id, params={}, metadata={"kind": "live", "status": "finished"}).close()
    server = LiveServer(settings_for(data_dir)).start()
    yield server
    server.stop()


def test_pages_are_newest_first_with_the_total(live: LiveServer) -> None:
    first = live.client.get("/api/runs", params={"limit": 10}).json()
    assert (first["total"], first["limit"], first["offset"]) == (30, 10, 0)
    assert [r["id"] for r in first["runs"]] == IDS[::-1][:10]
    seen = []
    for offset in range(0, 30, 7):
        seen += [r["id"] for r in live.client.get("/api/runs", params={"limit": 7, "offset": offset}).json()["runs"]]
    assert seen == IDS[::-1]  # pages tile the list: nothing twice, nothing left out
    assert live.client.get("/api/runs", params={"offset": 30}).json()["runs"] == []
    default = live.client.get("/api/runs").json()
    assert default["limit"] == 100 and len(default["runs"]) == 30


def test_a_page_reads_only_its_own_records(live: LiveServer) -> None:
    # an unreadable record outside the page costs nothing and breaks nothing
    (live.settings.data_dir / "runs" / IDS[0] / "metadata.json").write_text("{not json")
    page = live.client.get("/api/runs", params={"limit": 5}).json()
    assert [r["id"] for r in page["runs"]] == IDS[::-1][:5] and page["total"] == 30


@pytest.mark.parametrize("query", [{"limit": 0}, {"limit": 1001}, {"offset": -1}, {"limit": "many"}])
def test_out_of_range_paging_is_422_naming_the_field(live: LiveServer, query: dict[str, object]) -> None:
    response = live.client.get("/api/runs", params=query)
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["field"] == next(iter(query))
