"""How late the telemetry producer wakes at 500 Hz: an event-loop task, a thread, a thread that spins.

Three ways to tick on absolute deadlines every 2 ms for the same seconds, each beside the same
event loop kept busy by short handlers (a stand-in for request handlers and stream sends): an
asyncio task that awaits ``asyncio.sleep`` to each deadline (the producer before), a thread that
``time.sleep``s to it (``stream_hub.sleep_until`` with no spin, the producer now), and a thread
that sleeps to 0.5 ms before it and spins the rest (releasing the GIL). Printed per way: wake-up
lateness p50/p99/max, ticks that woke a whole period late, and the process's CPU per second.

    python bench/bench_stream_producer.py            # 3 x 5 s
    python bench/bench_stream_producer.py --seconds 10 --busy 0.3
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from server.api.stream_hub import sleep_until

PERIOD_S = 2e-3  # 500 Hz: the fastest stream


async def _busy_handlers(stop: asyncio.Event, duty: float) -> None:
    """Keep the event loop busy for ``duty`` of the time in 0.3 ms slices (handlers, sends)."""
    while not stop.is_set():
        end = time.perf_counter() + 3e-4
        while time.perf_counter() < end:
            pass
        await asyncio.sleep(3e-4 * (1 - duty) / duty)


async def _task_ticks(seconds: float, late: list[float]) -> None:
    start = time.monotonic()
    k = 1
    while (deadline := start + k * PERIOD_S) < start + seconds:
        await asyncio.sleep(max(0.0, deadline - time.monotonic()))
        late.append(time.monotonic() - deadline)
        k = max(k + 1, int((time.monotonic() - start) / PERIOD_S) + 1)


def _thread_ticks(seconds: float, late: list[float], spin_s: float) -> None:
    start = time.monotonic()
    k = 1
    while (deadline := start + k * PERIOD_S) < start + seconds:
        sleep_until(deadline, spin_s=spin_s)
        late.append(time.monotonic() - deadline)
        k = max(k + 1, int((time.monotonic() - start) / PERIOD_S) + 1)


async def _trial(seconds: float, duty: float, ticker: Callable[[list[float]], object]) -> tuple[list[float], float]:
    stop = asyncio.Event()
    busy = asyncio.create_task(_busy_handlers(stop, duty))
    late: list[float] = []
    cpu0, t0 = time.process_time(), time.monotonic()
    result = ticker(late)
    if asyncio.iscoroutine(result):
        await result
    else:
        assert isinstance(result, threading.Thread)
        while result.is_alive():
            await asyncio.sleep(0.05)
    cpu = (time.process_time() - cpu0) / (time.monotonic() - t0)
    stop.set()
    await busy
    return late, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=5.0, help="per way")
    ap.add_argument("--busy", type=float, default=0.2, help="share of the time the event loop is busy (0-0.9)")
    args = ap.parse_args()
    if not 0 < args.busy <= 0.9:
        ap.error(f"--busy must be in (0, 0.9], got {args.busy}")

    def thread(spin_s: float) -> Callable[[list[float]], threading.Thread]:
        def start(late: list[float]) -> threading.Thread:
            t = threading.Thread(target=_thread_ticks, args=(args.seconds, late, spin_s), daemon=True)
            t.start()
            return t
        return start

    ways: dict[str, Callable[[list[float]], object]] = {
        "event-loop task (before)": lambda late: _task_ticks(args.seconds, late),
        "thread, sleep (now)": thread(0.0),
        "thread, sleep + 0.5 ms spin": thread(5e-4),
    }
    rows = []
    for name, ticker in ways.items():
        late, cpu = asyncio.run(_trial(args.seconds, args.busy, ticker))
        ms = sorted(x * 1e3 for x in late)
        rows.append((name, statistics.median(ms), ms[int(0.99 * (len(ms) - 1))], ms[-1],
                     sum(1 for x in ms if x >= PERIOD_S * 1e3), len(ms), cpu))
    print(f"\nproducer wake-up at 500 Hz beside an event loop {args.busy:.0%} busy "
          "(shared 2-core machine: figures vary with its load)")
    print(f"{'way':<30} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'late >= 1 period':>17} {'CPU':>6}")
    for name, p50, p99, worst, whole, n, cpu in rows:
        print(f"{name:<30} {p50:>7.3f} {p99:>7.3f} {worst:>7.2f} {f'{whole}/{n}':>17} {cpu:>6.0%}")
    base = rows[0]
    for name, p50, p99, *_ in rows[1:]:
        print(f"  {name}: p99 {p99 / base[2]:.2f} x the task's, p50 {p50 / base[1]:.2f} x")


if __name__ == "__main__":
    main()
