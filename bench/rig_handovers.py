"""Slot-end lateness and handover time of a class's rig: 2 seats, 3 s slots, each seat runs in each slot.

The harness of tests/server/test_rig_class.py (real servers and ``flexarm rig`` on loopback); prints each
handover's own fields from ``GET /api/rig/queue`` and each rig run's record. Run from the repo root:
``PYTHONPATH=$PWD python bench/rig_handovers.py``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, ".")


def main() -> None:
    from tests.server.test_rig_class import A, B, Class

    room = Class(Path(tempfile.mkdtemp()), rig_slot_s=3.0)
    try:
        for s in (A, B):
            room.live.client.post("/api/rig/queue", headers=room.tokens[s])
        runs = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(room.queue()["handovers"]) < 9:
            q = room.poll(A, B)
            for s in (A, B):
                if q[s]["position"] == 0 and q[s].get("run") is None:
                    r = room.live.client.post(
                        "/api/run/start", headers=room.tokens[s], json={"target": "rig", "duration_s": 60}
                    )
                    if r.status_code == 200:
                        runs.append((s, r.json()["run_id"]))
                if q[s]["position"] is None:
                    room.live.client.post("/api/rig/queue", headers=room.tokens[s])
            time.sleep(0.1)
        hs = [h for h in room.queue()["handovers"] if h.get("from")]
        for h in hs:
            print(
                f"{h['from']} -> {h['to']}: {h['why']}; "
                f"run's 0 V {1e3 * h['end_lateness_s']:+.1f} ms from the slot's end, "
                f"next slot {1e3 * h['handover_s']:.0f} ms after it (rest seen after {1e3 * h['rest_after_s']:.0f} ms)"
            )
        for s, rid in runs:
            rec = room.record(s, rid)
            print(
                s,
                rid,
                rec["status"],
                rec["samples"],
                rec["duration"],
                round(rec["slot_left_s"], 3),
                rec.get("fault_reason"),
            )
    finally:
        room.close()


if __name__ == "__main__":
    main()
