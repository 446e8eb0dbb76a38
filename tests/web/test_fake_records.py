"""The fake source's records (web/fake_records.py): each ended run is listed newest first with its
own labels, paged, and loads decimated; the same RecordLibrary protocol as the server's."""

from __future__ import annotations

import numpy as np
import pytest

from web.browser import wait_for
from web.fake_source import FakeSource
from web.records import RecordError, RecordLibrary


def test_the_fake_sources_runs_are_listed_newest_first_and_load_bounded() -> None:
    source = FakeSource()
    try:
        assert isinstance(source.records, RecordLibrary)
        for scenario in ("paper-exp1", "fixed-omega0"):
            source.send({"type": "start", "scenario": scenario, "params": {}, "mode": "fast"})
            wait_for(lambda: source.snapshot()["phase"] == "stopped", timeout_s=60, what=f"{scenario} to end")
            source.send({"type": "reset"})
            wait_for(lambda: source.snapshot()["phase"] == "idle", timeout_s=30, what="idle")
        page = source.records.page(offset=0, limit=1)
        assert page["total"] == 2 and page["records"][0]["scenario"] == "fixed-omega0"
        older = source.records.page(offset=1, limit=1)["records"][0]
        assert older["scenario"] == "paper-exp1" and older["adapt"] is True and older["status"] == "finished"
        assert page["records"][0]["adapt"] is False
        assert page["records"][0]["omega0_final"] == pytest.approx(9.0)  # fixed at the initial guess
        run = source.records.load(older["run_id"], max_rows=50)
        assert 2 <= len(run.columns["t"]) <= 50 and run.labels["scenario"] == "paper-exp1"
        full = source.records.load(older["run_id"])
        np.testing.assert_array_equal(run.columns["t"][[0, -1]], full.columns["t"][[0, -1]])
        with pytest.raises(RecordError):
            source.records.load("20000101T000000-000000")
        with pytest.raises(ValueError, match="offset"):
            source.records.page(offset=-1)
    finally:
        source.close()
