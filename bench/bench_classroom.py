"""A class of 30 seats on one machine, against the same loop with one seat, in the same bench run.

For each case a real ``flexarm serve --seats N`` (its own process group, dashboard off) runs the
ordinary arm in real time for ``--seconds`` while every seat runs its own arm for the same time,
one headless WebSocket viewer per seat streams that seat (``/api/stream`` with the seat's secret),
and an instructor's overview polls ``GET /api/class`` at ``--overview-hz``. Printed per case:

- the ordinary arm's period lateness p99 and missed periods (its run record's timing);
- the seats in the seat process: mean seat step [µs, wall], passes whose budget ran out, seat periods
  stepped, skipped (only past seat_bank.MAX_LAG_S behind; counted, never hidden) and caught up late,
  the most a seat fell behind the clock [ms], rows lost between the seat process and the records;
- per viewer: bandwidth [kB/s] and frame rate [frames/s] (the worst viewer and the median), and the
  seat samples its stream carried (each one a sample of its seat's ring);
- the overview's refresh rate [Hz] (answers per second) and its median answer time;
- the server's CPU (the API process and every process under it: loop, seats; % of one core);
- every seat's record complete: samples recorded against periods stepped (no lost sample).

Then the goals, each ok or MISSED. Before the two cases it measures, in this process, the CPU one seat
step costs in the seat bank (the session's step, its ring row and its bookkeeping), in the seat
process's passes and in passes of one sample a seat, against the bare ``RunSession.step`` of the same
runs, and a period of the batch engine (``flexarm_core.batch``, the same
runs as lanes of one batch) against the same runs' scalar steps (``--step-periods`` periods of
``--seats`` seats each).

    python bench/bench_classroom.py --seconds 60

The viewers and the overview run in this (the bench's) process, on the same 2 cores as the server.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import re
import secrets
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx
import websockets
from loop_measure import cpu_seconds, machine_load

from server.rt.seat_bank import MAX_LAG_S, PASS_PERIODS

TOKEN = secrets.token_urlsafe(24)
RUN_TIME = re.compile(r'"t": ?([-0-9.e]+)')
OPERATOR = {"Authorization": f"Bearer {TOKEN}"}


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def start_server(seats: int, data_dir: Path) -> tuple[subprocess.Popen[str], str]:
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data-dir", str(data_dir),
         "--dashboard-port", "0", "--seats", str(seats), "--class-seed", "1", "--operator-token", TOKEN],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/api/health", timeout=2).json().get("loop_alive"):
                return proc, url
        except (httpx.TransportError, ValueError):
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("the server did not start within 120 s")


async def viewer(ws_url: str, token: str, until: float, out: dict[str, float]) -> None:
    frames = size = 0
    times: set[str] = set()  # the run times of the seat's samples it carried, as sent
    async with websockets.connect(f"{ws_url}/api/stream", additional_headers={"Authorization": f"Bearer {token}"},
                                  open_timeout=20, max_queue=4) as ws:
        t0 = time.monotonic()
        while (left := until - time.monotonic()) > 0:
            try:
                message = await asyncio.wait_for(ws.recv(), left)
            except TimeoutError:
                break
            frames += 1
            size += len(message)
            found = RUN_TIME.search(message)
            if found is not None:
                times.add(found.group(1))
        span = time.monotonic() - t0
    out.update(frames_per_s=frames / span, kB_per_s=size / span / 1e3, samples_per_s=len(times) / span)


async def overview(url: str, hz: float, until: float, out: dict[str, float]) -> None:
    times: list[float] = []
    async with httpx.AsyncClient(base_url=url, headers=OPERATOR, timeout=10) as client:
        t0 = next_at = time.monotonic()
        while time.monotonic() < until:
            sent = time.monotonic()
            with contextlib.suppress(httpx.TimeoutException):  # no answer in 10 s: no refresh
                if (await client.get("/api/class")).status_code == 200 and time.monotonic() < until:
                    times.append(time.monotonic() - sent)
            next_at += 1 / hz
            await asyncio.sleep(max(0.0, next_at - time.monotonic()))
        span = time.monotonic() - t0
    out.update(refresh_hz=len(times) / span, answer_ms=statistics.median(times) * 1e3 if times else float("nan"))


async def drive(url: str, seats: list[dict[str, Any]], seconds: float, overview_hz: float) -> dict[str, Any]:
    ws_url = url.replace("http://", "ws://")
    until = time.monotonic() + seconds
    views: list[dict[str, float]] = [{} for _ in seats]
    over: dict[str, float] = {}
    await asyncio.gather(*(viewer(ws_url, s["token"], until, v) for s, v in zip(seats, views, strict=True)),
                         overview(url, overview_hz, until, over))
    return {"views": views, "overview": over}


def run_case(seats_n: int, seconds: float, overview_hz: float) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="flexarm-class-bench-") as tmp:
        proc, url = start_server(seats_n, Path(tmp))
        try:
            client = httpx.Client(base_url=url, timeout=30)
            loop_pid = client.get("/api/health").json()["loop_pid"]
            seats = client.get("/api/class", headers=OPERATOR).json()["seats"]
            arm = client.post("/api/run/start", json={"duration_s": seconds}, headers=OPERATOR).json()["run_id"]
            runs = {}
            for seat in seats:
                response = client.post("/api/run/start", json={"duration_s": seconds},
                                       headers={"Authorization": f"Bearer {seat['token']}"})
                response.raise_for_status()
                runs[seat["id"]] = response.json()["run_id"]
            assert loop_pid in descendants(proc.pid)
            cpu0 = tree_cpu_seconds(proc.pid)
            wall0 = time.monotonic()
            measured = asyncio.run(drive(url, seats, seconds, overview_hz))
            cpu = 100 * (tree_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)

            def seat_records() -> list[dict[str, Any]]:
                return [client.get(f"/api/runs/{runs[seat['id']]}",
                                   headers={"Authorization": f"Bearer {seat['token']}"}).json() for seat in seats]

            def closed() -> bool:
                return client.get(f"/api/runs/{arm}").json()["status"] != "running" and all(
                    r["status"] != "running" for r in seat_records())

            wait_until(closed, 10.0)  # the runs end on their own (those the clock kept up with)
            on_time = sum(r["status"] == "finished" for r in seat_records())
            # a seat that skipped periods is behind the clock (counted): it is stopped, and its record must
            # still hold every period it ran
            client.post("/api/class/stop", headers=OPERATOR)
            wait_until(closed, 120.0)
            arm_record = client.get(f"/api/runs/{arm}").json()
            arm_timing = arm_record["timing"]
            if arm_record["status"] != "finished":
                print(f"  the arm's run: {arm_record['status']} ({arm_record.get('fault_reason')})")
            complete = 0
            for seat, record in zip(seats, seat_records(), strict=True):
                whole = record["status"] in ("finished", "stopped") and record["samples"] == record["timing"]["periods"]
                complete += whole
                if not whole:
                    print(f"  {seat['id']}: record {record['status']}, {record.get('samples')} samples, "
                          f"timing {record.get('timing')}")
            loop = client.get("/api/class", headers=OPERATOR).json()["loop"]
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(30)
    views = measured["views"]
    return {"seats": seats_n, "arm_status": arm_record["status"], "arm_p99_us": arm_timing["p99_us"],
            "arm_missed": arm_timing["missed"],
            "arm_periods": arm_timing["periods"], "seat_step_us": loop["seat_step_us"],
            "short_periods": loop["short_periods"], "seat_missed": loop["missed_periods"],
            "seat_steps": loop["seat_steps"], "seat_late": loop["late_steps"], "seat_lag_ms": loop["lag_max_ms"],
            "rows_lost": loop["rows_lost"], "kB_s_max": max(v["kB_per_s"] for v in views),
            "kB_s_median": statistics.median(v["kB_per_s"] for v in views),
            "fps_min": min(v["frames_per_s"] for v in views),
            "fps_median": statistics.median(v["frames_per_s"] for v in views),
            "samples_s_min": min(v["samples_per_s"] for v in views),
            "overview_hz": measured["overview"]["refresh_hz"], "overview_ms": measured["overview"]["answer_ms"],
            "cpu_percent": cpu, "complete": f"{complete}/{seats_n}", "on_time": f"{on_time}/{seats_n}"}


ROWS = (("arm run", "arm_status", "{}"), ("arm lateness p99 [µs]", "arm_p99_us", "{:.0f}"),
        ("arm missed periods", "arm_missed", "{}"),
        ("arm periods", "arm_periods", "{}"), ("mean seat step [µs]", "seat_step_us", "{:.1f}"),
        ("passes out of time", "short_periods", "{}"), ("seat periods stepped", "seat_steps", "{}"),
        ("seat periods skipped", "seat_missed", "{}"), ("seat samples caught up late", "seat_late", "{}"),
        ("seat lag, most [ms]", "seat_lag_ms", "{:.1f}"),
        ("rows lost", "rows_lost", "{}"), ("viewer kB/s, worst", "kB_s_max", "{:.1f}"),
        ("viewer kB/s, median", "kB_s_median", "{:.1f}"), ("viewer frames/s, worst", "fps_min", "{:.1f}"),
        ("viewer frames/s, median", "fps_median", "{:.1f}"),
        ("viewer distinct samples/s, worst", "samples_s_min", "{:.1f}"),
        ("overview refresh [Hz]", "overview_hz", "{:.2f}"),
        ("overview answer, median [ms]", "overview_ms", "{:.1f}"),
        ("server CPU [% of a core]", "cpu_percent", "{:.0f}"),
        ("seat runs ended on time", "on_time", "{}"), ("seat records complete", "complete", "{}"))


def wait_until(condition: Any, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.5)


def descendants(pid: int) -> set[int]:
    """``pid`` and every process under it (its loop and seat processes)."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = {pid}, [pid]
    while frontier:
        parent = frontier.pop()
        children = [p for p, pp in parents.items() if pp == parent and p not in found]
        found.update(children)
        frontier.extend(children)
    return found


def tree_cpu_seconds(pid: int) -> float:
    total = 0.0
    for member in descendants(pid):
        with contextlib.suppress(OSError, IndexError):  # ended meanwhile
            total += cpu_seconds(member)
    return total


def batch_cost(seats: int, periods: int) -> tuple[float, float]:
    """µs per period of ``seats`` runs as one batch (flexarm_core.batch) and as ``seats`` scalar steps."""
    import dataclasses

    from flexarm_core import Config, RunSession
    from flexarm_core.batch import run_batch
    from flexarm_core.control.plan import PlanCache
    from flexarm_core.run.configure import apply_overrides

    config = Config()
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, sample_time=2e-3,
                                                                 duration=periods * 2e-3))
    configs = [apply_overrides(config, {"plant.tip_mass": 0.015 + 0.045 * i / seats}) for i in range(seats)]
    cache = PlanCache()
    plans = [cache.plan(c) for c in configs]
    t0 = time.perf_counter_ns()
    run_batch(configs, list(range(seats)), plans=plans, record=True)
    batch_ns = time.perf_counter_ns() - t0
    sessions = [RunSession(c, seed=i, plan=p) for i, (c, p) in enumerate(zip(configs, plans, strict=True))]
    t0 = time.perf_counter_ns()
    for _ in range(periods):
        for session in sessions:
            session.step()
    return batch_ns / periods * 1e-3, (time.perf_counter_ns() - t0) / periods * 1e-3


def step_cost(seats: int, periods: int) -> tuple[float, float, float]:
    """CPU µs per seat step through the seat bank in the seat process's passes (seat_bank.PASS_PERIODS
    samples of each seat due at each), in passes of one sample a seat (as the seat process stepped before),
    and per bare RunSession.step of as many runs stepped in turn; interleaved in blocks. CPU time
    (thread_time), not wall: on the shared machine the wall clock also counts other processes' turns."""
    import dataclasses

    from flexarm_core import Config, RunSession
    from flexarm_core.control.plan import prepare_run
    from server.rt import messages as m
    from server.rt.seat_bank import SeatBank
    from server.rt.seat_shared import BankSlot, SeatBlocks

    class Events:
        def put(self, item: object) -> None:
            pass

    config = Config()
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, sample_time=2e-3, duration=3600.0))
    plan = prepare_run(config)

    def bank_of_seats() -> SeatBank:
        bank = SeatBank(SeatBlocks.create(seats), Events(), sample_time_s=2e-3)
        for i in range(seats):
            time.sleep(2e-3)  # the bank builds one seat's run a period (seat_bank.START_BUSY)
            assert bank.handle(m.SeatCommand(i, i, m.Start(0, 1, config, "realtime", i, m.BackendSpec(), plan))).ok
        return bank

    def passes(bank: SeatBank, due: int, count: int) -> tuple[int, int]:
        """CPU ns and steps of ``count`` passes with ``due`` samples due for every seat (more if one is slow)."""
        before, t0 = int(bank.blocks.bank[BankSlot.SEAT_STEPS]), time.thread_time_ns()
        for _ in range(count):
            for seat in bank.seats:
                seat.t0_ns = time.perf_counter_ns() - (seat.steps + due - 1) * bank.period_ns - bank.period_ns // 2
            bank.step_due(until_ns=time.perf_counter_ns() + 10**9)
        return time.thread_time_ns() - t0, int(bank.blocks.bank[BankSlot.SEAT_STEPS]) - before

    in_passes, one_a_pass = bank_of_seats(), bank_of_seats()
    bare = [RunSession(config, seed=i, plan=plan) for i in range(seats)]
    totals = [0, 0, 0, 0, 0, 0]  # ns and steps: passes, one a pass, bare
    for _ in range(max(periods // 200, 1)):
        for k, (bank, due) in enumerate(((in_passes, PASS_PERIODS), (one_a_pass, 1))):
            ns, steps = passes(bank, due, 200 // due)
            totals[2 * k] += ns
            totals[2 * k + 1] += steps
        rounds, t0 = -(-totals[1] // seats) - totals[5] // seats, time.thread_time_ns()  # as many steps, in turn
        for _ in range(rounds):
            for session in bare:
                session.step()
        totals[4] += time.thread_time_ns() - t0
        totals[5] += rounds * seats
    pass_us, single_us, bare_us = (totals[2 * k] / totals[2 * k + 1] * 1e-3 for k in range(3))
    return pass_us, single_us, bare_us


#: the arm with the class may be this much later than with one seat [µs of p99] and miss this many more
#: periods [fraction of its periods]. The loop process does the same work in both cases (the seats are
#: in their own process), so the margin is for the machine's load between the two cases, run one after
#: the other: over eight runs on the shared machine the one-seat p99 was 1 to 17 µs, and its missed
#: periods (bursts when the host held the VM back) 0.8 to 6.6 %, more than the class has ever added
ARM_P99_MARGIN_US = 100.0
ARM_MISSED_MARGIN = 0.002


def goals(one: dict[str, Any], many: dict[str, Any]) -> list[str]:
    """Each goal of the class with its figure: ok or MISSED."""
    periods = many["arm_periods"] or 1
    # the arm's figures compare only over whole runs: a run that faulted early has fewer periods to be late in
    whole = all(case["arm_status"] == "finished" for case in (one, many))
    span = "" if whole else f" (runs {one['arm_status']} and {many['arm_status']}: not comparable)"
    checks = [
        (f"the arm's run finished with {many['seats']} seats", many["arm_status"], many["arm_status"] == "finished"),
        (f"arm lateness p99 with {many['seats']} seats <= with 1 + {ARM_P99_MARGIN_US:g} µs",
         f"{many['arm_p99_us']:.0f} against {one['arm_p99_us']:.0f} µs{span}",
         whole and many["arm_p99_us"] <= one["arm_p99_us"] + ARM_P99_MARGIN_US),
        (f"arm missed periods with {many['seats']} seats <= with 1 + {ARM_MISSED_MARGIN:.1%} of its periods",
         f"{many['arm_missed']} against {one['arm_missed']}{span}",
         whole and many["arm_missed"] <= one["arm_missed"] + ARM_MISSED_MARGIN * periods),
        ("every viewer at most 250 kB/s", f"worst {many['kB_s_max']:.1f} kB/s", many["kB_s_max"] <= 250.0),
        ("every viewer at least 10 frames/s", f"worst {many['fps_min']:.1f}", many["fps_min"] >= 10.0),
        ("the overview refreshed at least 2 Hz", f"{many['overview_hz']:.2f} Hz", many["overview_hz"] >= 2.0),
        ("every seat's record complete", many["complete"], many["complete"] == f"{many['seats']}/{many['seats']}"),
        (f"no seat period skipped with {many['seats']} seats (caught up while less than {MAX_LAG_S:g} s behind)",
         f"{many['seat_missed']} of {many['seat_steps'] + many['seat_missed']} (1 seat: {one['seat_missed']}), most "
         f"lag {many['seat_lag_ms']:.0f} ms (1 seat: {one['seat_lag_ms']:.0f} ms)", many["seat_missed"] == 0),
    ]
    return [f"{'ok' if passed else 'MISSED':6} {goal}: {figure}" for goal, figure, passed in checks]


def table(cases: list[dict[str, Any]]) -> list[str]:
    head = f"| {'':30} |" + "".join(f" {c['seats']:>3} seat{'s' if c['seats'] > 1 else ''} |" for c in cases)
    lines = [head, "|" + "-" * 32 + "|" + "----------:|" * len(cases)]
    for label, key, fmt in ROWS:
        cells = "".join(f" {fmt.format(c[key]) if c[key] is not None else '-':>10} |" for c in cases)
        lines.append(f"| {label:30} |{cells}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each case, s (default 60)")
    parser.add_argument("--seats", type=int, default=30, help="seats of the class case (default 30)")
    parser.add_argument("--overview-hz", type=float, default=4.0,
                        help="instructor overview polls per s (default 4: twice the 2 Hz it must reach)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument("--step-periods", type=int, default=1000, help="periods of the step-cost measure")
    args = parser.parse_args()
    print(machine_load())
    pass_us, single_us, bare_us = step_cost(args.seats, args.step_periods)
    print(f"one seat step: {pass_us:.1f} µs of CPU in the seat bank's passes of {PASS_PERIODS} samples a seat, "
          f"{single_us:.1f} µs in passes of one ({pass_us / single_us:.2f}x), {bare_us:.1f} µs as a bare "
          f"RunSession.step ({pass_us / bare_us:.2f}x), {args.seats} seats x {args.step_periods} periods")
    batch_us, scalar_us = batch_cost(args.seats, args.step_periods)
    print(f"a period of {args.seats} runs: {batch_us:.0f} µs as one batch (flexarm_core.batch), {scalar_us:.0f} µs "
          f"as {args.seats} RunSession.step ({batch_us / scalar_us:.2f}x), {args.step_periods} periods")
    cases = [run_case(1, args.seconds, args.overview_hz), run_case(args.seats, args.seconds, args.overview_hz)]
    for line in table(cases):
        print(line)
    one, many = cases
    if one["arm_p99_us"]:
        print(f"arm p99 with {many['seats']} seats over with 1: {many['arm_p99_us'] / one['arm_p99_us']:.2f}x")
    for line in goals(one, many):
        print(line)
    print(machine_load())
    if args.json is not None:
        args.json.write_text(json.dumps(cases, indent=1))


if __name__ == "__main__":
    main()
