"""Realtime runs over the UDP bridge against ``flexarm rig``: idle, then with the loop stopped mid-run.

A ``flexarm rig`` child process and a server (uvicorn on 127.0.0.1 in this process; its control
loop is its own process, as in ``flexarm serve``) on free ports. First ``--runs`` runs of
``--seconds`` s with nothing injected; then, for each of 5, 20 and 100 ms, ``--stall-runs`` runs in
which the loop process is stopped (SIGSTOP, then SIGCONT that long after) 1 s into the run.

For each run it reads the record (status, fault reason, the watchdog's late periods and worst
hold) and the loop's own per-sample lateness from its ring, and prints per group: faults per run,
the worst lateness (all periods, and the first 100 of each run: the start of a run), the worst
held voltage, and what the rule did against what it says (docs/watchdog.md: fault iff the last
voltage was held longer than the safe hold). The named alternative is the old rule (5 consecutive
periods a whole period late, each counting its skipped periods), replayed on the same recorded
lateness of the same runs.

    python bench/bench_rig_runs.py --runs 20 --stall-runs 3
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from flexarm_core.config.params import Config
from server.rt.watchdog import HoldLimit
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.lateness import ring_lateness_us
from tests.server.test_hardware import start_rig

OLD_LIMIT = 5  # the old rule's FLEXARM_WATCHDOG_PERIODS default
STALLS_MS = (5.0, 20.0, 100.0)


def old_rule_trip(lateness_us: np.ndarray, sample_time_s: float, limit: int = OLD_LIMIT) -> int | None:
    """The sample at which the old rule faulted: each sample a whole period late counts itself plus its
    skipped periods, an on-time one clears the count (server/rt/watchdog.py before the held-voltage rule)."""
    bad = 0
    for k, late in enumerate(lateness_us):
        missed = int(late // (sample_time_s * 1e6))
        bad = 0 if missed == 0 else bad + 1 + missed
        if bad >= limit:
            return k
    return None


@dataclass
class Run:
    stall_ms: float | None  # injected (asked); None: idle
    stopped_ms: float | None  # how long the loop was actually stopped (SIGSTOP to SIGCONT)
    status: str
    reason: str | None
    samples: int
    timing: dict[str, Any]
    lateness_us: np.ndarray
    old_trip: int | None


def one_run(live: LiveServer, *, seconds: float, stall_ms: float | None, sample_time_s: float) -> Run:
    run_id = live.client.post("/api/run/start", json={"duration_s": seconds}).json()["run_id"]
    stopped_ms = None
    if stall_ms is not None:
        wait_for(lambda: live.client.get(f"/api/runs/{run_id}").json()["samples"] > 500
                 or live.state()["phase"] != "running", timeout_s=30, what="1 s of the run")
        pid = live.lab.engine.pid
        assert pid is not None
        if live.state()["phase"] == "running":  # else it ended (the host stalled it) before the stop
            t0 = time.perf_counter()
            os.kill(pid, signal.SIGSTOP)
            time.sleep(stall_ms * 1e-3)
            os.kill(pid, signal.SIGCONT)
            stopped_ms = (time.perf_counter() - t0) * 1e3
    record = live.wait_run_status(run_id, {"finished", "fault", "stopped", "failed"}, timeout_s=60)
    lateness = ring_lateness_us(live.lab)
    run = Run(stall_ms, stopped_ms, record["status"], record.get("fault_reason"), record["samples"],
              record.get("timing") or {}, lateness, old_rule_trip(lateness, sample_time_s))
    live.client.post("/api/run/reset")
    return run


def report(groups: dict[str, list[Run]], limit: HoldLimit, sample_time_s: float) -> None:
    print("| runs | n | faults (of them: rig silent, backend rule) | old rule would fault | worst lateness ms |"
          " worst in a run's first 100 periods ms | worst hold ms | late periods (max) | loop stopped ms |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, runs in groups.items():
        backend = [r.status == "fault" and (r.reason or "").startswith("backend fault") for r in runs]
        faults = f"{sum(r.status == 'fault' for r in runs)} ({sum(backend)} backend)"
        # the old rule: its lateness count, or the same backend faults (that rule is unchanged)
        old = sum(r.old_trip is not None or b for r, b in zip(runs, backend, strict=True))
        worst = max(float(r.lateness_us.max()) for r in runs) / 1e3
        hold = max(float(r.timing.get("worst_hold_ms") or 0.0) for r in runs)
        late = max(int(r.timing.get("late_periods") or 0) for r in runs)
        first_each = sorted(float(r.lateness_us[:100].max()) / 1e3 for r in runs)
        first = f"{first_each[-1]:.2f} (median {first_each[len(first_each) // 2]:.2f})"
        stops = [r.stopped_ms for r in runs if r.stopped_ms is not None]
        stopped = f"{min(stops):.1f}-{max(stops):.1f}" if stops else "-"
        print(f"| {name} | {len(runs)} | {faults} | {old} | {worst:.2f} | {first} | {hold:.2f} | {late} |"
              f" {stopped} |")
    print(f"\nThe rule (docs/watchdog.md): fault iff the last voltage was held longer than the arm's safe hold for"
          f" that voltage ({limit.limit_s * 1e3:.2f} ms with the {limit.voltage_limit:g} V limit held,"
          f" {limit.limit_for(0.0) * 1e3:.2f} ms with 0 V) or the rig's watchdog ({limit.rig_s * 1e3:.0f} ms).")
    print("A loop stopped S ms by SIGSTOP holds the voltage S to S + one period; a host stall seen as a wake-up"
          " S ms late (the ring's worst lateness), S to S + two periods: the rule says fault if the least hold is"
          " over the longest limit, survive if the most is under the shortest, either in between (by the"
          " voltage). Runs that went through as it says are left out below.\n")
    print("| run | stopped ms / worst lateness ms (at sample) | worst hold ms | rule says | did | agrees | old rule |"
          " reason |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, runs in groups.items():
        for k, r in enumerate(runs):
            hold = float(r.timing.get("worst_hold_ms") or 0.0)
            did = "fault" if r.status == "fault" else "survive"
            old = f"fault at {r.old_trip}" if r.old_trip is not None else "survive"
            # what the rule says, from the stall alone: a stop of S ms holds the voltage between S and
            # S + one period (where in the period it lands); the host's own worst stall (the ring's
            # largest lateness) counts the same way
            host_ms = float(r.lateness_us.max()) / 1e3
            # the limit depends on the voltage held: from limit_s (the limit held) to limit_for(0 V)
            limit_ms, longest_ms, ts_ms = limit.limit_s * 1e3, limit.limit_for(0.0) * 1e3, sample_time_s * 1e3
            # a stop of S ms holds S to S + 1 period; a host stall seen as a wake-up S ms late holds S to
            # S + 2 periods (inside a step it shows up to a period short: tests/server/lateness.py)
            low, high = max(r.stopped_ms or 0.0, host_ms), max((r.stopped_ms or 0.0) + ts_ms, host_ms + 2 * ts_ms)
            expected = "fault" if low > longest_ms else "survive" if high <= limit_ms else "either"
            backend = bool(r.reason and r.reason.startswith("backend fault"))
            if backend:  # the rig went silent: the backend rule, the same in both (not a stall of the loop)
                expected = "backend fault"
            agrees = expected in ("either", did) or backend
            if r.stall_ms is None and did == "survive" and agrees:
                continue  # idle runs that went through: the summary row has them
            stopped = (f"{r.stopped_ms:.1f}" if r.stopped_ms is not None else
                       "- (ended before the stop)" if r.stall_ms is not None else "-") + f" / {host_ms:.1f}"
            worst_at = int(np.argmax(r.lateness_us))
            print(f"| {name} #{k} | {stopped} (sample {worst_at}) | {hold:.2f} | {expected} | {did} | {agrees} |"
                  f" {old} | {r.reason or ''} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=20, help="idle runs")
    parser.add_argument("--stall-runs", type=int, default=3, help="runs per injected stall")
    parser.add_argument("--seconds", type=float, default=4.0, help="run length, s")
    args = parser.parse_args()
    config = Config()
    ts = config.run.sample_time
    limit = HoldLimit.for_plant(config.plant)
    rig, address = start_rig()
    groups: dict[str, list[Run]] = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            live = LiveServer(settings_for(Path(tmp), backend="udp", rig_address=address,
                                           rig_read_timeout_s=5e-4)).start()
            try:
                print(f"bench_rig_runs: {args.seconds:g} s realtime runs over UDP against `flexarm rig`,"
                      f" loop {live.lab.engine.scheduler}; shared 2-core machine, load {os.getloadavg()[0]:.1f}\n")
                groups["idle"] = [one_run(live, seconds=args.seconds, stall_ms=None, sample_time_s=ts)
                                  for _ in range(args.runs)]
                for stall in STALLS_MS:
                    groups[f"stopped {stall:g} ms"] = [
                        one_run(live, seconds=args.seconds, stall_ms=stall, sample_time_s=ts)
                        for _ in range(args.stall_runs)]
            finally:
                live.stop()
    finally:
        rig.kill()
        rig.wait(10)
    report(groups, limit, ts)


if __name__ == "__main__":
    main()
