"""The loop process keeps its memory locked (mlockall): no page fault of its own pages stalls a period."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from server.rt import messages as m
from server.rt.engine import Engine


def _status_kib(status: str, field: str) -> int:
    match = re.search(rf"^{field}:\s+(\d+) kB", status, re.MULTILINE)
    assert match is not None, f"no {field} in the process's status"
    return int(match.group(1))


def test_a_realtime_loop_process_has_every_page_locked() -> None:
    engine = Engine(m.LoopSpec(), on_rows=lambda serial, rows: None, on_run_ended=lambda ended: None)
    engine.start()
    try:
        if not engine.scheduler.startswith("SCHED_FIFO"):
            pytest.skip(f"no real-time scheduling here ({engine.scheduler}): the loop asks for no lock then")
        assert "memory locked" in engine.scheduler  # what /api/state's timing.scheduler reports
        assert engine.pid is not None
        status = Path(f"/proc/{engine.pid}/status").read_text()
        locked, resident = _status_kib(status, "VmLck"), _status_kib(status, "VmRSS")
        # MCL_CURRENT | MCL_FUTURE locks every mapping whole, so what is locked covers all that is resident
        # (one read of the status file: both figures of the same moment)
        assert locked >= resident, f"{locked} kB locked of {resident} kB resident"
    finally:
        engine.stop()
