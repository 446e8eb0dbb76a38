"""The tests' own count of the watchdog's rule (tests/server/lateness.py) against the watchdog itself."""

from __future__ import annotations

import numpy as np
import pytest

from server.rt.watchdog import Watchdog
from tests.server.lateness import host_tripped

TS = 2e-3  # s


def watchdog_trips(lateness_us: np.ndarray, limit: int) -> bool:
    dog = Watchdog(limit)
    return any(dog.check(sample_ok=True, missed=int(late // (TS * 1e6)), backend_reason=None) is not None
               for late in lateness_us)


@pytest.mark.parametrize("lateness_ms", [
    [0, 0, 25.0, 0],  # one 25 ms stall: 12 periods skipped, 13 bad
    [0, 6.0, 0, 6.0],  # two 3-period stalls, an on-time sample between: never more than 4
    [4.1, 4.1, 4.1, 0],  # 3 bad each, consecutive: 9, one short of 10
    [4.1, 4.1, 4.1, 2.0],  # ... and one more late sample: 11
    [1.9] * 50,  # late, but never a whole period: nothing counts
])
def test_the_count_agrees_with_the_watchdog(lateness_ms: list[float]) -> None:
    lateness = np.array(lateness_ms) * 1e3
    assert host_tripped(lateness, sample_time_s=TS, limit=10) == watchdog_trips(lateness, 10)


def test_a_stall_of_20_ms_trips_and_one_of_6_ms_does_not() -> None:
    assert host_tripped(np.array([0.0, 24e3, 0.0]), sample_time_s=TS, limit=10)
    assert not host_tripped(np.array([0.0, 6e3, 0.0]), sample_time_s=TS, limit=10)
