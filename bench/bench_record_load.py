"""Time and peak Python memory of the dashboard's record load (server/records/library.py) on a
synthetic 1 h record at Ts = 2 ms: a replay keeps at most web.records.MAX_REPLAY_ROWS rows, and
the samples are read in chunks, so the peak stays a few MB whatever the record's length.

Run: ``PYTHONPATH=$PWD python bench/bench_record_load.py``
"""

from __future__ import annotations

import tempfile
import time
import tracemalloc

import numpy as np

from flexarm_core import config_to_nested, scenario_config
from flexarm_core.run.record import COLUMNS
from server.records.library import StoreRecordLibrary
from server.records.store import RunStore, new_run_id

ROWS = 1_800_000  # 1 h at 2 ms


def main() -> None:
    store = RunStore(tempfile.mkdtemp(prefix="flexarm-bench-records-"))
    run_id = new_run_id()
    writer = store.create(run_id, params=config_to_nested(scenario_config("paper-exp1")), metadata={
        "kind": "live", "status": "finished", "scenario": "paper-exp1", "mode": "realtime", "sample_time": 0.002})
    for start in range(0, ROWS, 100_000):
        rows = np.zeros((min(100_000, ROWS - start), len(COLUMNS)))
        rows[:, 0] = (start + np.arange(rows.shape[0])) * 0.002
        rows[:, COLUMNS.index("omega0_used")] = 15.2
        writer.append(rows)
    writer.close()
    library = StoreRecordLibrary(store)
    tracemalloc.start()
    t0 = time.perf_counter()
    run = library.load(run_id)
    load_s = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    t0 = time.perf_counter()
    library.page(offset=0, limit=8)
    page_ms = 1e3 * (time.perf_counter() - t0)
    print(f"record of {ROWS} rows ({ROWS * 8 * len(COLUMNS) / 1e6:.0f} MB): load kept {len(run.columns['t'])} rows "
          f"(stride {run.stride}) in {load_s:.2f} s, peak traced memory {peak / 1e6:.1f} MB; "
          f"a page of the list {page_ms:.1f} ms")


if __name__ == "__main__":
    main()
