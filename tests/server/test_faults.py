"""Fault injection inside the loop process: NaN and silent backends, an implausible
identification, and a storm of overruns. Each test shows the system survives and says so.

The faults come from :class:`server.rt.faults.FaultyArm` (test-only), selected by setting
the live lab's backend spec; the server itself is a real uvicorn on 127.0.0.1.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from flexarm_core.arm.backend import Measurement
from flexarm_core.config.params import Config
from server.rt import messages as m
from server.rt.faults import FaultPlan
from server.rt.watchdog import HoldLimit, WatchedBackend
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.lateness import host_could_trip, ring_lateness_us

TS = 2e-3  # s, the default sample time
# 10 periods (20 ms): the rule under test, with room for a scheduling hiccup of a shared VM
WATCHDOG_PERIODS = 10


@pytest.fixture(scope="module")
def faulty(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("faults"),
                                     watchdog_periods=WATCHDOG_PERIODS)).start()
    yield server
    server.stop()


def start_with(live: LiveServer, plan: FaultPlan, **body: Any) -> str:
    """Start a realtime run on the faulty arm (after clearing any earlier fault)."""
    assert live.client.post("/api/run/reset").status_code == 200
    live.lab.backend_spec = m.BackendSpec(kind="faults", faults=plan)
    response = live.client.post("/api/run/start", json={"duration_s": 60.0, **body})
    assert response.status_code == 200, response.text
    run_id: str = response.json()["run_id"]
    return run_id


def csv_columns(live: LiveServer, run_id: str) -> dict[str, np.ndarray]:
    lines = live.client.get(f"/api/runs/{run_id}/data.csv").text.splitlines()
    data = np.array([line.split(",") for line in lines[1:]], dtype=float).reshape(-1, len(lines[0].split(",")))
    return {name: data[:, i] for i, name in enumerate(lines[0].split(","))}


@pytest.mark.parametrize(("plan", "reason"), [
    (FaultPlan(nan_from=300), "non-finite measurement"),
    (FaultPlan(silent_from=300), "injected silence"),
], ids=["nan", "silence"])
def test_bad_backend_gets_zero_volts_and_a_fault(faulty: LiveServer, plan: FaultPlan, reason: str) -> None:
    run_id = start_with(faulty, plan)
    state = wait_for(lambda: (s := faulty.state())["phase"] == "fault" and s, what="fault")
    assert reason in state["fault_reason"] and f"for {WATCHDOG_PERIODS} periods" in state["fault_reason"]
    assert state["voltage_written"] == 0.0
    record = faulty.wait_run_status(run_id, {"fault"})
    assert reason in record["fault_reason"] and record["voltage_at_end"] == 0.0
    # the watchdog rule, counted in samples: 300 good ones, then exactly the limit of bad ones
    assert record["samples"] == 300 + WATCHDOG_PERIODS
    assert record["summary"] is not None
    cols = csv_columns(faulty, run_id)
    # FaultyArm raises on a non-finite voltage (the fault reason would then name that): every
    # voltage computed was finite, from held samples, never from a NaN
    assert np.isfinite(cols["u"]).all() and np.isfinite(cols["theta_m"]).all()
    assert faulty.client.post("/api/run/reset").status_code == 200
    assert faulty.state()["phase"] == "idle"


def test_implausible_identification_keeps_the_last_good_omega0(faulty: LiveServer) -> None:
    # from 1.0 s the arm reads frozen theta_m and zero torque: nothing to identify from
    run_id = start_with(faulty, FaultPlan(flat_from=500), duration_s=3.0)
    wait_for(lambda: (s := faulty.state()).get("t", 0.0) > 1.05 and s["run_id"] == run_id,
             what="the run to reach the uninformative data")
    omega0_good = faulty.state()["omega0_used"]
    # paper: 15.2 rad/s from the first identification (tolerance as in test_hardware)
    assert math.isclose(omega0_good, 15.2, rel_tol=0.01)
    assert faulty.client.post("/api/run/reidentify").status_code == 200
    state = wait_for(lambda: (s := faulty.state())["estimator_status"] == "failed" and s,
                     what="/api/state to report the failed identification")
    assert state["omega0_used"] == omega0_good
    record = faulty.wait_run_status(run_id, {"finished"})
    summary = record["summary"]
    failed = [e for e in summary["events"] if e["type"] == "identification_failed"]
    # zero torque: the estimator's excitation guard is what refuses it (flexarm_core.identify.estimator); the last
    # one, as the held first move (due at 1.5 s while it was open) restarts it on its probe
    assert failed and "insufficient excitation" in failed[-1]["reason"]
    assert summary["omega0_final"] == omega0_good
    cols = csv_columns(faulty, run_id)
    assert (cols["omega0_used"][cols["t"] > 0.6] == omega0_good).all()
    commanded = [i for i in summary["identifications"] if i["reason"] == "command"]
    assert commanded and commanded[0]["omega0_estimate"] is None and not commanded[0]["accepted"]


def test_a_new_run_shows_no_signals_of_the_last_one_before_its_first_sample(faulty: LiveServer) -> None:
    # CI caught it: the stream said run B at t = 0.998 s (run A's last sample), then t = 0.36 s.
    # The state paired the new run's id with the ring's newest row, whichever run wrote it.
    first = start_with(faulty, FaultPlan(), duration_s=0.2)
    faulty.wait_run_status(first, {"finished"})
    assert faulty.state()["t"] > 0.19  # the finished run's signals, under its own id
    # the second run's first read sleeps 1 s: for that second it is running and has no sample
    second = start_with(faulty, FaultPlan(stall_at=(0,), stall_s=1.0), duration_s=2.0)
    state = faulty.state()
    assert state["run_id"] == second and state["phase"] == "running"
    assert "t" not in state and "omega0_used" not in state, state  # absent before the first sample
    later = wait_for(lambda: "t" in (s := faulty.state()) and s, what="the second run's first sample")
    assert later["run_id"] == second and later["t"] < 0.5
    assert faulty.client.post("/api/run/stop").status_code == 200


def test_a_late_report_of_the_last_run_does_not_become_the_new_runs_windows(
        faulty: LiveServer, monkeypatch: pytest.MonkeyPatch) -> None:
    # The loop reports run A's windows, then its end; a client that sees A finished may start B before
    # the pump has passed either on. A's record is then still open, and main took A's windows as B's
    # (the live stream then skipped B's first identification_start: it counts the windows it sent).
    lab = faulty.lab
    first = start_with(faulty, FaultPlan(), duration_s=0.2)
    faulty.wait_run_status(first, {"finished"})
    serial_a = int(lab.engine.status()["serial"])
    start_with(faulty, FaultPlan(stall_at=(0,), stall_s=1.0), duration_s=2.0)  # B has no window yet
    monkeypatch.setattr(lab.recorder, "live_serials", lambda: [serial_a, serial_a + 1])  # A not closed yet
    lab._on_info(m.Identifications(serial_a, [{"t_start": 0.0, "reason": "start"}]))
    assert lab.identifications == []
    windows = wait_for(lambda: lab.identifications, what="the second run's own first window")
    assert windows[0]["t_start"] == 0.0 and windows[0]["reason"] == "start"
    assert faulty.client.post("/api/run/stop").status_code == 200


@pytest.mark.timing  # the lateness after the storm, and the missed periods, of the loop
def test_overrun_storm_is_counted_skipped_and_survived(faulty: LiveServer) -> None:
    stall_periods = 3  # each stalled read sleeps 3 periods (6 ms)
    storm = tuple(range(300, 340))
    run_id = start_with(faulty, FaultPlan(stall_at=storm, stall_s=stall_periods * TS), duration_s=1.0)
    record = faulty.wait_run_status(run_id, {"finished", "fault"})
    # the simulated arm advances one sample per step: late periods are counted, not faulted
    assert record["status"] == "finished", record["fault_reason"]
    assert record["samples"] == 500
    timing = record["timing"]
    # skip-ahead: a 3-period stall skips at least 2 deadlines (the sleep can only overshoot)
    assert timing["missed"] >= len(storm) * (stall_periods - 1)
    lateness = ring_lateness_us(faulty.lab)
    after = lateness[storm[-1] + 2: storm[-1] + 52]
    # with skip-ahead the loop is back on the grid one period after the last stall; catching up
    # the ~80 skipped deadlines back to back would leave these 50 periods each > 1 period late.
    # The median tolerates a few noisy wake-ups on a shared machine.
    assert float(np.median(after)) < TS * 1e6
    assert faulty.client.get("/api/health").json()["loop_alive"]


@pytest.mark.timing  # the sample the watchdog trips at, against the held voltage's wall-clock limit
def test_a_stall_on_the_wall_clock_faults_when_the_held_voltage_could_harm_the_arm(faulty: LiveServer) -> None:
    # the limit of the default arm: 9.2 ms of the last voltage held at the 10 V limit, 13.2 ms at 0 V
    # (server.rt.watchdog.HoldLimit)
    limit = HoldLimit.for_plant(Config().plant).limit_s
    # a storm of 5 ms stalls (each holds the voltage ~7 ms: late, counted, under the limit), then one of
    # 20 ms at sample 600 (a hold of ~22 ms: over it at any voltage). The old rule (5 periods a whole period
    # late) faulted in the storm at its 2nd stall.
    storm = tuple(range(300, 340))
    # The rule holds for any stall, the host's own too: a shared VM can stall the loop 20 ms and more.
    # A trip before sample 600 is repeated only if the ring's lateness shows a stall that could have
    # reached the limit (tests/server/lateness.py); a trip without that is a defect and fails at once.
    for _attempt in range(3):
        plan = FaultPlan(stall_at=(*storm, 600), stall_s=5e-3, stall_s_at=((600, 20e-3),), wall_clock=True)
        run_id = start_with(faulty, plan)
        record = faulty.wait_run_status(run_id, {"fault"})
        assert "the last voltage was held" in record["fault_reason"]
        assert record["voltage_at_end"] == 0.0
        if record["samples"] > 600:
            break
        lateness = ring_lateness_us(faulty.lab)
        assert host_could_trip(lateness, sample_time_s=TS, hold_limit_s=limit), (record["samples"], lateness.max())
    # tripped at the long stall: its read is sample 600's, the hold ends at that sample's write
    assert record["samples"] == 601, record["samples"]
    timing = record["timing"]
    assert timing["late_periods"] >= len(storm) and timing["worst_hold_ms"] > 20.0
    assert timing["hold_limit_ms"] == pytest.approx(limit * 1e3)
    assert faulty.client.post("/api/run/reset").status_code == 200


class _Recorder:
    """A backend stub: returns ``meas`` and remembers what was written."""

    name = "stub"

    def __init__(self) -> None:
        self.written: list[float] = []
        self.meas = Measurement(0.002, 0.1, 0.01, True)

    def read(self) -> Measurement:
        return self.meas

    def write(self, voltage: float) -> None:
        self.written.append(voltage)

    def close(self) -> None: ...

    def truth(self) -> None:
        return None

    def set_tip_mass(self, tip_mass: float) -> None: ...


def test_watched_backend_never_passes_nan_either_way() -> None:
    inner = _Recorder()
    watched = WatchedBackend(inner)
    good = watched.read()
    assert watched.last_ok and good == inner.meas
    inner.meas = Measurement(0.004, math.nan, 0.01, True)
    held = watched.read()
    assert not watched.last_ok and "non-finite" in (watched.fault_reason or "")
    assert (held.t, held.theta_m, held.gamma_coup, held.ok) == (good.t, good.theta_m, good.gamma_coup, False)
    watched.write(math.nan)
    assert inner.written == [0.0] and watched.trip is not None and watched.last_voltage == 0.0
