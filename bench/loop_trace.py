"""Where each period of the loop's time goes: a realtime run in the loop process, traced period by period.

The loop process of :class:`server.rt.engine.Engine` runs a realtime run of ``--seconds`` with a traced
copy of the loop's realtime path (the e-stop/heartbeat check, the command poll, the step, the publish,
each timed; the thread's minor faults and run delay, the time it waited on the run queue, from
``/proc/thread-self/schedstat``). It prints the work per part (p50, p99.9, max in µs) and every period
woken more than ``--late-us`` late or worked more than ``--work-us``, with the period before it: a miss
after a long work is the loop's own; one after a short work with a run delay is another task holding
the CPU; one with neither is the host pausing the vCPU.

    python bench/loop_trace.py --seconds 20
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from server.rt import loop as rt_loop

COLUMNS = ("deadline_s", "late_us", "control_us", "poll_us", "step_us", "publish_us", "faults", "run_delay_us")
MAX_PERIODS = 200_000


class TracedLoop(rt_loop.ControlLoop):
    """The loop's realtime path (no seats, no fast mode), each part timed into ``trace``."""

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.trace = np.memmap(os.environ["FLEXARM_TRACE"], dtype=np.float64, mode="w+",
                               shape=(MAX_PERIODS, len(COLUMNS)))

    def run(self, commands: Any) -> None:
        try:
            self._traced_run(commands)
        finally:
            self.trace.flush()

    def _traced_run(self, commands: Any) -> None:
        clock, steps, k = time.perf_counter_ns, 0, 0
        with open("/proc/thread-self/schedstat", "rb", buffering=0) as schedstat:
            while self.running:
                if self.session is None:
                    self._idle_tick(commands)
                    continue
                tick = self.pacer.wait()
                t0 = clock()
                self._check_control()
                t1 = clock()
                if self.session is None:
                    continue
                self._poll(commands)
                self._check_exit(steps)
                t2 = clock()
                if self.session is not None:
                    self._step(tick)
                t3 = clock()
                steps += 1
                self._publish(with_stats=steps % rt_loop.STATS_EVERY == 0)
                t4 = clock()
                schedstat.seek(0)
                run_delay_ns = int(schedstat.read().split()[1])
                if k < MAX_PERIODS:
                    self.trace[k] = (tick.deadline_ns * 1e-9, tick.lateness_us, (t1 - t0) * 1e-3, (t2 - t1) * 1e-3,
                                     (t3 - t2) * 1e-3, (t4 - t3) * 1e-3,
                                     resource.getrusage(resource.RUSAGE_THREAD).ru_minflt, run_delay_ns * 1e-3)
                    k += 1


def traced_loop_main(spec: Any, blocks: Any, commands: Any, events: Any) -> None:
    """:func:`server.rt.loop.loop_main` with the traced loop, its trace in the file ``FLEXARM_TRACE``."""
    rt_loop.loop_main(spec, blocks, commands, events, loop_class=TracedLoop)


def main() -> int:
    from flexarm_core import Config, apply_overrides
    from server.rt import engine as rt_engine
    from server.rt import messages as m

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="the traced run's length in s (default 20)")
    parser.add_argument("--late-us", type=float, default=1000.0, help="print periods woken later than this (µs)")
    parser.add_argument("--work-us", type=float, default=700.0, help="print periods that worked longer (µs)")
    args = parser.parse_args()
    path = Path(tempfile.mkdtemp(prefix="flexarm-trace-")) / "trace.f64"
    os.environ["FLEXARM_TRACE"] = str(path)  # the spawned loop process inherits it
    rt_engine.loop_main = traced_loop_main  # type: ignore[assignment]  # the engine spawns the traced loop
    ended: list[m.RunEnded] = []
    engine = rt_engine.Engine(m.LoopSpec(), on_rows=lambda serial, rows: None, on_run_ended=ended.append)
    engine.start()
    load_before = os.getloadavg()[0]
    try:
        config = apply_overrides(Config(), {"run.duration": args.seconds + 30})
        engine.request(lambda req: m.Start(req, 1, config, "realtime", 0, m.BackendSpec()), timeout_s=10)
        time.sleep(args.seconds)  # the traced window
        engine.request(lambda req: m.Stop(req))
        while not ended:
            time.sleep(0.05)  # the run's record closes
    finally:
        engine.stop()
    trace = np.fromfile(path, dtype=np.float64).reshape(-1, len(COLUMNS))
    trace = trace[trace[:, 0] > 0]
    t = trace[:, 0] - trace[0, 0]
    work = trace[:, 2:6].sum(axis=1)
    timing = ended[0].timing or {}
    print(f"loop process: {engine.scheduler}; load average {load_before:.1f} -> {os.getloadavg()[0]:.1f}")
    print(f"{len(trace)} periods, missed {timing.get('missed')} ({timing.get('own_missed')} to the loop's own work), "
          f"max lateness {timing.get('max_us', 0):.0f} µs, longest work {timing.get('work_max_us', 0):.0f} µs")
    print(f"\n{'part':10} {'p50 µs':>8} {'p99.9 µs':>9} {'max µs':>8}")
    for i, name in enumerate(("control", "poll", "step", "publish", "all"), start=2):
        values = work if name == "all" else trace[:, i]
        print(f"{name:10} {np.percentile(values, 50):8.1f} {np.percentile(values, 99.9):9.1f} {values.max():8.1f}")
    faults, delay = np.diff(trace[:, 6], prepend=trace[0, 6]), np.diff(trace[:, 7], prepend=trace[0, 7])
    print(f"\n{'t s':>8} {'late µs':>8} {'step µs':>8} {'publish µs':>10} {'faults':>6} {'run delay µs':>12}"
          f"  {'work before µs':>14}")
    for i in np.nonzero((trace[:, 1] > args.late_us) | (work > args.work_us))[0]:
        before = work[i - 1] if i else 0.0
        print(f"{t[i]:8.3f} {trace[i, 1]:8.0f} {trace[i, 4]:8.0f} {trace[i, 5]:10.0f} {faults[i]:6.0f} "
              f"{delay[i]:12.0f}  {before:14.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
