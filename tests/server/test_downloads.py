"""GET /api/runs/{id}/data.csv: exact values, whole rows, constant server memory on a 1 h record."""

from __future__ import annotations

import csv
import io
import os
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from flexarm_core import COLUMNS
from server.records.reader import iter_rows
from server.records.store import SAMPLES, RunStore, new_run_id
from tests.server.conftest import LiveServer, settings_for
from tests.server.serverproc import ServerProcess, rss_kib

#: awkward float64 values: the text must bring each back bit for bit
AWKWARD = np.array([0.1, 1 / 3, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 1e16,
                    1e-5, 123456789.12345679, np.inf, -np.inf, np.nan, -1.5, 2.0**53 + 2, 0.0])


def _write_record(data_dir: Path, rows: np.ndarray | Iterator[np.ndarray], **meta: object) -> str:
    store = RunStore(data_dir)
    run_id = new_run_id()
    writer = store.create(run_id, params={}, metadata={"kind": "live", "status": "finished",
                                                       "columns": list(COLUMNS), **meta})
    for block in ([rows] if isinstance(rows, np.ndarray) else rows):
        writer.append(block)
    writer.close()
    return run_id


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(Path(tmp_path_factory.mktemp("downloads")))).start()
    yield server
    server.stop()


def test_iter_rows_gives_whole_rows_in_chunks(tmp_path: Path) -> None:
    data = np.arange(50 * 3, dtype="<f8").reshape(50, 3)
    path = tmp_path / SAMPLES
    path.write_bytes(data.tobytes() + b"\x01\x02\x03")  # a row cut by a kill: ignored
    blocks = list(iter_rows(path, columns=3, chunk_rows=7))
    assert [b.shape[0] for b in blocks] == [7] * 7 + [1]
    np.testing.assert_array_equal(np.concatenate(blocks), data)


def test_csv_is_bit_equal_to_the_stored_values(live: LiveServer) -> None:
    rng = np.random.default_rng(7)
    rows = rng.standard_normal((1000, len(COLUMNS))) * 10.0 ** rng.integers(-300, 300, (1000, len(COLUMNS)))
    rows[: len(AWKWARD)] = AWKWARD[:, None]
    run_id = _write_record(live.settings.data_dir, rows)
    with open(live.settings.data_dir / "runs" / run_id / SAMPLES, "ab") as fh:
        fh.write(b"\x00" * 5)  # a partial row at the end (a kill mid-write): not served
    response = live.client.get(f"/api/runs/{run_id}/data.csv")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    table = list(csv.reader(io.StringIO(response.text)))
    assert tuple(table[0]) == COLUMNS
    back = np.array(table[1:], dtype=float)
    stored = RunStore(live.settings.data_dir).columns(run_id)
    expected = np.column_stack([stored[c] for c in COLUMNS])
    assert back.shape == rows.shape
    # bit for bit (NaN included: float("nan") is the canonical NaN the store holds)
    np.testing.assert_array_equal(back.view(np.uint64), expected.view(np.uint64))
    np.testing.assert_array_equal(back.view(np.uint64), rows.view(np.uint64))


def _hour_at_half_ms(rows_total: int) -> Iterator[np.ndarray]:
    """Rows of a run at Ts = 0.5 ms: time plus smooth signals with full-length mantissas."""
    step = 500_000
    for start in range(0, rows_total, step):
        t = np.arange(start, min(start + step, rows_total)) * 5e-4
        block = np.empty((t.size, len(COLUMNS)))
        block[:, 0] = t
        block[:, 1:] = np.sin(t)[:, None] * np.linspace(0.1, 2.0, len(COLUMNS) - 1)
        yield block


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_download_of_a_long_run_at_half_a_ms_keeps_server_memory_flat(tmp_path: Path) -> None:
    # 1M rows (500 s at Ts = 0.5 ms, 122 blocks; the hour of 7.2M rows took ~2 min of the suite):
    # the old code, which built the whole text in memory (~240 B a row) and the rows as Python
    # floats, grows by > 240 MB here, 5x the bound, while a streamed download holds one block
    # whatever the length. FLEXARM_TEST_DOWNLOAD_ROWS=7200000 runs the hour.
    total = int(os.environ.get("FLEXARM_TEST_DOWNLOAD_ROWS", 1_000_000))
    run_id = _write_record(tmp_path, _hour_at_half_ms(total), sample_time=5e-4, duration=total * 5e-4)
    server = ServerProcess(tmp_path)
    try:
        server.client.get("/api/runs").raise_for_status()  # warm the routes up before the baseline
        baseline = rss_kib(server.pid)
        peak = baseline
        done = threading.Event()

        def sample() -> None:
            nonlocal peak
            while not done.wait(0.2):
                peak = max(peak, rss_kib(server.pid))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        lines, tail = 0, b""
        with server.client.stream("GET", f"/api/runs/{run_id}/data.csv", timeout=600) as response:
            assert response.status_code == 200
            for piece in response.iter_raw():
                lines += piece.count(b"\n")
                tail = (tail + piece)[-4096:]
        done.set()
        sampler.join()
        peak = max(peak, rss_kib(server.pid))
        assert lines == total + 1
        last = np.array(tail.rstrip(b"\n").rsplit(b"\n", 1)[-1].split(b","), dtype=float)
        np.testing.assert_array_equal(last, next(iter(_last_block(tmp_path, run_id)))[-1])
        # 50 MB: the bound. A download holds one block (8,192 rows: 0.7 MB of float64,
        # ~3 MB as text) plus Python's transient lists; the old code held the whole text
        # (1.7 GB for the hour, ~240 MB for these 1M rows) and the rows as Python floats.
        growth_mb = (peak - baseline) / 1024
        assert growth_mb < 50, f"server RSS grew {growth_mb:.0f} MB during the download"
    finally:
        server.close()


def _last_block(data_dir: Path, run_id: str) -> Iterator[np.ndarray]:
    path = data_dir / "runs" / run_id / SAMPLES
    rows = path.stat().st_size // (8 * len(COLUMNS))
    with open(path, "rb") as fh:
        fh.seek((rows - 1) * 8 * len(COLUMNS))
        yield np.frombuffer(fh.read(), dtype="<f8").reshape(-1, len(COLUMNS))
