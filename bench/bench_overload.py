"""The e-stop and the API under overload, against one real ``flexarm serve`` in one run.

A ``flexarm serve`` child (127.0.0.1, FLEXARM_OPERATOR_TOKEN set) drives a realtime run. The
windows, in order: no load (the floor of this run), a flood of streams from separate processes
(300 WS /api/stream connections asking for 500 Hz and 50 Foxglove clients, asyncio websockets
clients split among --flood-procs processes), the same
flood again (memory: RSS after each), and a storm of sweep jobs each cancelled and deleted
through the API. In each window: the e-stop's time to 0 V (the loop's time stamp of the write
against the request's, from the route's answer) and its round trip, GET /api/health p95, the
loop's missed periods (timing.total_missed over the window), and for floods the streams served
(their message rates) and refused (their close code and time to refusal).

    python bench/bench_overload.py            # ~2 minutes
    python bench/bench_overload.py --streams 300 --rate 500 --seconds 12

Goals (the issue's): e-stop within 100 ms and health p95 within 250 ms in every window; every
stream served at its rate or refused within 2 s; missed periods within the no-load window's
plus 10; RSS after the second flood within 10 % of the first.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import re
import secrets
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx

from tests.server.serverproc import ServerProcess, free_port, rss_kib

sys.path.insert(0, str(Path(__file__).resolve().parent))
from loop_measure import rt_rivals
from loop_page import steal_ticks

RUN_S = 3600.0  # a run outlasts the bench; each e-stop ends one and the next trial starts another


# ---- the flood: a separate process ----
_PHASE = re.compile(r'"phase":"(\w+)"')
_RUN_ID = re.compile(r'"run_id":"([^"]*)"')
_T = re.compile(r'"t":(-?[0-9.eE+-]+)')


class SampleCount:
    """A stream's messages of running realtime runs against the loop's samples it was due: each
    run's span of run time holds floor(t * rate) slots, one sample due per slot (the server's rule)."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.received = 0
        self.repeated = 0  # a slot sent twice
        self.spans: dict[str, tuple[int, int]] = {}  # run id: (first slot, last slot)

    def add(self, text: str) -> None:
        phase, run_id, t = _PHASE.search(text), _RUN_ID.search(text), _T.search(text)
        if not (phase and run_id and t) or phase.group(1) != "running":
            return
        slot = math.floor(float(t.group(1)) * self.rate_hz + 1e-6)
        first, last = self.spans.get(run_id.group(1), (slot, slot - 1))
        if slot <= last:
            self.repeated += 1
            return
        self.received += 1
        self.spans[run_id.group(1)] = (first, slot)

    def due(self) -> int:
        return sum(last - first + 1 for first, last in self.spans.values())


async def _one_stream(url: str, rate: float, seconds: float, out: dict[str, Any]) -> None:
    import websockets

    t0 = time.monotonic()
    samples = SampleCount(rate)
    try:
        async with websockets.connect(f"{url}/api/stream?rate_hz={rate:g}", open_timeout=30,
                                      max_queue=4) as ws:
            first: float | None = None
            count = 0
            try:  # one deadline for the whole read, not a wait_for (a task) per message
                async with asyncio.timeout(seconds):
                    async for text in ws:
                        count += 1
                        first = first or time.monotonic()
                        samples.add(str(text))
            except TimeoutError:
                pass
            out.update(served=True, messages=count, span_s=time.monotonic() - (first or t0),
                       samples_received=samples.received, samples_due=samples.due(),
                       samples_repeated=samples.repeated)
    except websockets.ConnectionClosed as exc:
        rcvd = exc.rcvd
        out.update(served=out.get("messages", 0) > 0, refused=rcvd is not None and not out.get("messages"),
                   code=rcvd.code if rcvd else None, reason=rcvd.reason if rcvd else "",
                   refused_after_s=time.monotonic() - t0)
    except websockets.InvalidStatus as exc:  # refused before the upgrade (429 and the cap's name)
        out.update(refused=True, code=exc.response.status_code, reason=exc.response.body.decode().strip(),
                   refused_after_s=time.monotonic() - t0)
    except (OSError, TimeoutError) as exc:
        out.update(error=f"{type(exc).__name__}: {exc}", refused_after_s=time.monotonic() - t0)


async def _one_foxglove(uri: str, seconds: float, out: dict[str, Any]) -> None:
    """A Foxglove client subscribed to every channel, counting its binary messages."""
    import websockets

    t0 = time.monotonic()
    out["foxglove"] = True
    try:
        async with websockets.connect(uri, subprotocols=["foxglove.websocket.v1"],  # type: ignore[list-item]
                                      open_timeout=30, max_queue=4) as ws:
            await ws.recv()
            adv = json.loads(await ws.recv())
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": c["id"], "channelId": c["id"]} for c in adv["channels"]]}))
            end = time.monotonic() + seconds
            first: float | None = None
            count = 0
            while (left := end - time.monotonic()) > 0:
                try:
                    frame = await asyncio.wait_for(ws.recv(), left)
                except TimeoutError:
                    break
                if isinstance(frame, bytes):
                    count += 1
                    first = first or time.monotonic()
            out.update(served=True, messages=count, span_s=time.monotonic() - (first or t0))
    except websockets.InvalidStatus as exc:
        out.update(refused=True, code=exc.response.status_code, reason=exc.response.body.decode().strip(),
                   refused_after_s=time.monotonic() - t0)
    except (OSError, TimeoutError, websockets.ConnectionClosed) as exc:
        out.update(error=f"{type(exc).__name__}: {exc}", refused_after_s=time.monotonic() - t0)


async def _flood(url: str, n: int, rate: float, seconds: float, fox_uri: str, fox_n: int) -> list[dict[str, Any]]:
    results: list[dict[str, Any]] = [{} for _ in range(n + fox_n)]
    await asyncio.gather(*(_one_stream(url, rate, seconds, r) for r in results[:n]),
                         *(_one_foxglove(fox_uri, seconds, r) for r in results[n:]))
    return results


def flood_main(url: str, n: int, rate: float, seconds: float, fox_uri: str, fox_n: int) -> None:
    print(json.dumps(asyncio.run(_flood(url, n, rate, seconds, fox_uri, fox_n))))


# ---- the measuring side ----
@dataclass
class Window:
    name: str
    health_ms: list[float] = field(default_factory=list)
    estop_zero_ms: list[float] = field(default_factory=list)
    estop_round_ms: list[float] = field(default_factory=list)
    missed: int = 0
    periods: int = 0
    periods_s: float = 0.0  # the wall time the periods were counted over
    streams: list[dict[str, Any]] = field(default_factory=list)
    rss_mib: float | None = None
    worst_stall_ms: float = 0.0  # the longest single wake-up lateness of the loop in the window's runs
    steal_ms: float = 0.0  # time the hypervisor took from the loop's CPU over the window
    rivals: int = 0  # other processes' SCHED_FIFO/RR threads allowed on the loop's CPU (at most, sampled)


class Bench:
    def __init__(self, data_dir: Path) -> None:
        self.token = secrets.token_urlsafe(24)
        self.foxglove_port = free_port()
        self.server = ServerProcess(data_dir, FLEXARM_OPERATOR_TOKEN=self.token,
                                    FLEXARM_FOXGLOVE_PORT=str(self.foxglove_port))
        self.auth = {"Authorization": f"Bearer {self.token}"}
        self.client = httpx.Client(base_url=self.server.url, timeout=30, headers=self.auth)

    def start_run(self) -> None:
        if self.client.get("/api/state").json()["phase"] == "running":
            self.client.post("/api/run/stop")
        self.client.post("/api/run/reset")
        r = self.client.post("/api/run/start", json={"duration_s": RUN_S})
        r.raise_for_status()
        deadline = time.monotonic() + 10
        while (self.client.get("/api/state").json().get("t") or 0.0) < 0.1:
            if time.monotonic() > deadline:
                raise RuntimeError("the run did not advance")
            time.sleep(0.02)

    def timing(self, w: Window | None = None) -> tuple[int, int, float]:
        """The loop's missed and run periods, and when they were read (the request's midpoint); with ``w``,
        its worst single stall so far (this run's largest lateness) and the FIFO rivals on the loop's CPU."""
        sent = time.monotonic()
        state = self.client.get("/api/state").json()
        t = state["timing"]
        if w is not None:
            w.worst_stall_ms = max(w.worst_stall_ms, (t["max_us"] or 0.0) * 1e-3)
            cpus = state["placement"]["loop"]["cpus"]
            w.rivals = max(w.rivals, rt_rivals(cpus[0], exclude={self.server.loop_pid}) if len(cpus) == 1 else 0)
        return int(t["total_missed"]), int(t["total_periods"]), (sent + time.monotonic()) / 2

    def loop_cpu(self) -> int | None:
        cpus = self.client.get("/api/state").json()["placement"]["loop"]["cpus"]
        return cpus[0] if len(cpus) == 1 else None

    def estop(self, w: Window) -> None:
        t0 = time.monotonic()
        r = self.client.post("/api/run/estop")
        w.estop_round_ms.append((time.monotonic() - t0) * 1e3)
        body = r.json()
        assert r.status_code == 200 and body["state"]["voltage_written"] == 0.0, r.text
        # the loop's time stamp of the 0 V against this process's send: one monotonic clock here
        w.estop_zero_ms.append((body["zero_at"] - t0) * 1e3)

    def window(self, name: str, seconds: float, *, estops: int, flood: list[subprocess.Popen[str]] | None = None,
               storm: bool = False) -> Window:
        w = Window(name)
        stop = threading.Event()

        def poll_health() -> None:
            with httpx.Client(base_url=self.server.url, timeout=60) as c:
                while not stop.wait(0.02):
                    t0 = time.perf_counter()
                    c.get("/api/health")
                    w.health_ms.append((time.perf_counter() - t0) * 1e3)

        def cancel_storm() -> None:
            with httpx.Client(base_url=self.server.url, timeout=60, headers=self.auth) as c:
                while not stop.is_set():
                    ids = []
                    for _ in range(8):
                        r = c.post("/api/sweeps", json={"seeds": 50})
                        if r.status_code == 202:
                            ids.append(r.headers["location"].rsplit("/", 1)[-1])
                    for job in ids:
                        for _ in range(3):
                            c.post(f"/api/jobs/{job}/cancel")
                        c.delete(f"/api/jobs/{job}")

        self.start_run()
        missed0, periods0, since = self.timing()
        cpu = self.loop_cpu()
        steal0 = steal_ticks(cpu) if cpu is not None else 0
        threads = [threading.Thread(target=poll_health, daemon=True)]
        if storm:
            threads.append(threading.Thread(target=cancel_storm, daemon=True))
        for t in threads:
            t.start()
        gap = seconds / (estops + 1)
        for _ in range(estops):
            time.sleep(gap)
            missed1, periods1, until = self.timing(w)
            w.missed += missed1 - missed0
            w.periods += periods1 - periods0
            w.periods_s += until - since
            self.estop(w)
            self.start_run()
            missed0, periods0, since = self.timing()
        time.sleep(gap)
        missed1, periods1, until = self.timing(w)
        w.missed += missed1 - missed0
        w.periods += periods1 - periods0
        w.periods_s += until - since
        if cpu is not None:
            w.steal_ms = (steal_ticks(cpu) - steal0) * 1e3 / os.sysconf("SC_CLK_TCK")
        stop.set()
        for t in threads:
            t.join(60)
        for proc in flood or []:
            out, _ = proc.communicate(timeout=120)
            w.streams += json.loads(out.strip().splitlines()[-1])
        if flood:
            time.sleep(1.0)  # the server releases the last handlers
        w.rss_mib = rss_kib(self.server.pid) / 1024
        return w

    def flood(self, n: int, rate: float, seconds: float, foxglove: int, procs: int) -> list[subprocess.Popen[str]]:
        """The flood from ``procs`` client processes, the streams and Foxglove clients split among them
        (one process reading 8 served streams at 500 Hz fell behind on the loaded machine and its
        lag, not the server's, was counted as samples missing)."""
        started = []
        for i in range(procs):
            mine, fox = n // procs + (i < n % procs), foxglove // procs + (i < foxglove % procs)
            started.append(subprocess.Popen(
                [sys.executable, __file__, "--flood-client", self.server.ws_url, str(mine), str(rate),
                 str(seconds), f"ws://127.0.0.1:{self.foxglove_port}", str(fox)], stdout=subprocess.PIPE, text=True))
        time.sleep(2.0)  # the connections are made (or refused) before the window opens
        return started

    def close(self) -> None:
        self.client.close()
        self.server.close()


def p95(values: list[float]) -> float:
    return statistics.quantiles(values, n=20)[-1] if len(values) >= 2 else float("nan")


def stream_summary(streams: list[dict[str, Any]], seconds: float, rate: float) -> str:
    if not streams:
        return "-"
    served = [s for s in streams if s.get("served")]
    refused = [s for s in streams if s.get("refused")]
    other = len(streams) - len(served) - len(refused)
    rates = [s["messages"] / max(s["span_s"], 1e-9) for s in served if s.get("messages")]
    codes = sorted({s.get("code") for s in refused})
    worst_refusal = max((s["refused_after_s"] for s in refused), default=float("nan"))
    asked = f"asked {rate:g}" if rate else "every bridge tick"
    text = (f"{len(served)} served at {min(rates, default=0):.0f}-{max(rates, default=0):.0f} msg/s "
            f"({asked}); {len(refused)} refused (codes {codes}, slowest {worst_refusal:.2f} s)")
    if other:
        text += f"; {other} neither"
    if refused:
        text += f'\n      reason: "{refused[0].get("reason", "")}"'
    return text


def served_table(streams: list[dict[str, Any]], rate: float, loop_hz: float) -> str:
    """Per served stream: its msg/s against the rate it asked and the loop's samples/s in the same
    window, and the loop's samples it received against those it was due (one per slot of its rate)."""
    lines = [f"      {'stream':>6} {'msg/s':>7} {'of asked':>9} {'loop samples/s':>15} "
             f"{'samples received/due':>21} {'missing':>8} {'repeated':>9}"]
    for i, s in enumerate(st for st in streams if st.get("messages")):
        msg_s = s["messages"] / max(s["span_s"], 1e-9)
        lines.append(f"      {i:>6} {msg_s:>7.1f} {msg_s / rate * 100:>8.1f}% {loop_hz:>15.1f} "
                     f"{s['samples_received']:>10}/{s['samples_due']:<10} "
                     f"{s['samples_due'] - s['samples_received']:>8} {s['samples_repeated']:>9}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--streams", type=int, default=300)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--seconds", type=float, default=12.0, help="length of each window")
    ap.add_argument("--foxglove", type=int, default=50, help="Foxglove clients beside the streams")
    ap.add_argument("--estops", type=int, default=4, help="e-stops per window")
    ap.add_argument("--flood-procs", type=int, default=4, help="client processes the flood is split among")
    ap.add_argument("--flood-client", nargs=6, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.flood_procs < 1:
        ap.error(f"--flood-procs must be at least 1, got {args.flood_procs}")
    if args.flood_client:
        url, n, rate, seconds, fox_uri, fox_n = args.flood_client
        flood_main(url, int(n), float(rate), float(seconds), fox_uri, int(fox_n))
        return
    with tempfile.TemporaryDirectory() as tmp:
        bench = Bench(Path(tmp))
        try:
            flood_s = args.seconds + 2.0
            windows = [bench.window("no load", args.seconds, estops=args.estops)]
            for i in (1, 2):
                flood = bench.flood(args.streams, args.rate, flood_s, args.foxglove, args.flood_procs)
                windows.append(bench.window(f"flood {i}: {args.streams}+{args.foxglove} fox", args.seconds,
                                            estops=args.estops, flood=flood))
            windows.append(bench.window("sweep + cancel storm", args.seconds, estops=args.estops, storm=True))
        finally:
            bench.close()
    floor = windows[0]
    print("\nflexarm serve under overload (shared 2-core machine; figures vary with its load)")
    print(f"{'window':<28} {'e-stop to 0 V ms':>18} {'round trip ms':>14} {'health p95 ms':>14} "
          f"{'x idle':>7} {'missed/periods':>15} {'worst stall ms':>15} {'steal ms':>9} {'rivals':>6} {'RSS MiB':>8}")
    for w in windows:
        print(f"{w.name:<28} {max(w.estop_zero_ms):>9.1f} (max) {max(w.estop_round_ms):>8.1f} (max) "
              f"{p95(w.health_ms):>14.1f} {p95(w.health_ms) / p95(floor.health_ms):>7.1f} "
              f"{f'{w.missed}/{w.periods}':>15} {w.worst_stall_ms:>15.1f} {w.steal_ms:>9.0f} {w.rivals:>6} "
              f"{w.rss_mib:>8.1f}")
    for w in windows:
        if w.streams:
            ws_ = [s for s in w.streams if not s.get("foxglove")]
            fox = [s for s in w.streams if s.get("foxglove")]
            print(f"  {w.name}, WS /api/stream: {stream_summary(ws_, args.seconds, args.rate)}")
            print(served_table(ws_, args.rate, w.periods / max(w.periods_s, 1e-9)))
            if fox:
                print(f"  {w.name}, Foxglove (50 Hz x channels): {stream_summary(fox, args.seconds, 0)}")
    floods = [w for w in windows if w.streams]
    worst_zero = max(max(w.estop_zero_ms) for w in windows)
    worst_health = max(p95(w.health_ms) for w in windows)
    worst_missed = max(w.missed for w in windows[1:])
    growth = (floods[1].rss_mib or 0) / (floods[0].rss_mib or 1) - 1
    unserved = sum(1 for w in floods for s in w.streams if not s.get("served") and not s.get("refused"))
    slow_refusal = max((s["refused_after_s"] for w in floods for s in w.streams if s.get("refused")), default=0.0)
    print("\ngoals:")
    print(f"  e-stop to 0 V <= 100 ms in every window: worst {worst_zero:.1f} ms "
          f"{'ok' if worst_zero <= 100 else 'MISSED'}")
    print(f"  health p95 <= 250 ms in every window: worst {worst_health:.1f} ms "
          f"{'ok' if worst_health <= 250 else 'MISSED'}")
    served = [s for w in floods for s in w.streams if s.get("messages") and not s.get("foxglove")]
    slowest_served = min((s["messages"] / max(s["span_s"], 1e-9) for s in served), default=0.0)
    missing = sum(s["samples_due"] - s["samples_received"] for s in served)
    repeated = sum(s["samples_repeated"] for s in served)
    # 97 %: in a run a stream is sent the loop's samples, so the loop's own missed periods (under 1 %
    # in these floods) come off its rate; a stream still lagging at the end of the client's 14 s span
    # counts short by its lag (0.2 s: 1.4 %); a lost sample is caught by the count, not by the rate
    at_rate = slowest_served >= 0.97 * args.rate and missing == repeated == 0
    print(f"  every stream served at its rate (>= 97 %, no loop sample missing) or refused within 2 s: "
          f"{unserved} neither, slowest served {slowest_served:.0f} of {args.rate:g} msg/s, {missing} samples "
          f"missing and {repeated} repeated, slowest refusal {slow_refusal:.2f} s "
          f"{'ok' if unserved == 0 and slow_refusal <= 2 and at_rate else 'MISSED'}")
    print(f"  missed periods <= no-load + 10: worst {worst_missed} vs {floor.missed} "
          f"{'ok' if worst_missed <= floor.missed + 10 else 'MISSED'}")
    verdict = "ok" if abs(growth) <= 0.1 else "MISSED"
    print(f"  RSS after flood 2 within 10 % of flood 1: {growth * 100:+.1f} % {verdict}")


if __name__ == "__main__":
    main()
