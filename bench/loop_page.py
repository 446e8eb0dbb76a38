"""bench_loop_latency.py --page: the served loop of a real ``flexarm serve`` without and with a headless
Chromium drawing the dashboard, each window beside the floor (the bare pacer pinned where the loop is)."""

from __future__ import annotations

import os
import re
import secrets
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
from loop_measure import CpuWindow, cpu_seconds, floor_loop, machine_load, rt_rivals

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
PLOTS_READY_JS = ("() => !!(window.__viserTestpoints && window.__viserTestpoints.uplots"
                  " && Object.keys(window.__viserTestpoints.uplots).length >= 3)")
PAGE_LOAD_S = 120  # the page loads in software WebGL on a shared 2-core machine: ~10 s, often more


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


class ServeProcess:
    """``python -m server.cli serve`` (API + dashboard) on 127.0.0.1 free ports, in its own session."""

    def __init__(self, data_dir: Path, sample_time: float) -> None:
        self.port, token = _free_port(), secrets.token_urlsafe(24)
        env = {**os.environ, "FLEXARM_DASHBOARD_PORT": str(_free_port()), "FLEXARM_BROWSER_TOKEN": token,
               "FLEXARM_SAMPLE_TIME_S": repr(sample_time)}
        env.pop("FLEXARM_OPERATOR_TOKEN", None)
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "server.cli", "serve", "--port", str(self.port), "--data-dir", str(data_dir)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self.lines: list[str] = []
        self.dashboard_url: str | None = None
        self._found = threading.Event()
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=30)
        threading.Thread(target=self._read, daemon=True).start()
        if not self._found.wait(120) or self.dashboard_url is None:
            self.close()
            raise RuntimeError("flexarm serve did not print its dashboard URL:\n" + "\n".join(self.lines[-20:]))
        deadline = time.monotonic() + 60
        while not self._healthy():
            if time.monotonic() > deadline:
                raise RuntimeError("flexarm serve's loop did not come up")
            time.sleep(0.1)  # polling the server's start-up

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            match = re.search(r"flexarm: dashboard\s+(http://127\.0\.0\.1:\d+/\?token=\S+)", line)
            if match:
                self.dashboard_url = match.group(1)
                self._found.set()
        self._found.set()  # the server ended: stop waiting

    def _healthy(self) -> bool:
        try:
            return bool(self.client.get("/api/health").json()["loop_alive"])
        except httpx.TransportError:
            return False

    def close(self) -> None:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def _descendants(root: int) -> set[int]:
    """The pids below ``root`` (from /proc/*/stat's parent field)."""
    parent: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    below: set[int] = set()
    frontier = {root}
    while frontier:
        frontier = {pid for pid, ppid in parent.items() if ppid in frontier} - below
        below |= frontier
    return below


def _browser_cpu() -> dict[int, float]:
    """CPU seconds of each Chromium process below this one (Playwright's driver excluded)."""
    seconds = {}
    for pid in _descendants(os.getpid()):
        try:
            if "chromium" in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace"):
                seconds[pid] = cpu_seconds(pid)
        except OSError:
            continue
    return seconds


def steal_ticks(cpu: int) -> int:
    """Clock ticks the hypervisor took from ``cpu`` (the steal field of /proc/stat's cpuN line)."""
    for line in Path("/proc/stat").read_text().splitlines():
        if line.startswith(f"cpu{cpu} "):
            return int(line.split()[8])
    return 0


def device_irqs(cpu: int) -> int:
    """Device interrupts ``cpu`` has taken (/proc/interrupts' numbered lines: disks, network; not the
    timer or inter-processor ones). On this VM the virtio disk's queue is routed to the last CPU, the
    loop's default, and its affinity cannot be changed from inside."""
    lines = Path("/proc/interrupts").read_text().splitlines()
    column = lines[0].split().index(f"CPU{cpu}")
    total = 0
    for line in lines[1:]:
        name, _, rest = line.partition(":")
        if name.strip().isdigit():
            counts = rest.split()
            total += int(counts[column]) if len(counts) > column and counts[column].isdigit() else 0
    return total


def preemptions(pid: int) -> int:
    """Times ``pid``'s threads were taken off the CPU against their will (nonvoluntary_ctxt_switches)."""
    total = 0
    for status in Path(f"/proc/{pid}/task").glob("*/status"):
        for line in status.read_text().splitlines():
            if line.startswith("nonvoluntary_ctxt_switches:"):
                total += int(line.split()[1])
    return total


def _page_window(serve: ServeProcess, seconds: float, page: Any) -> dict[str, Any]:
    """A realtime run of ``seconds`` s in the served loop; ``page`` (or None) draws the dashboard meanwhile."""
    client = serve.client
    frames0 = page.evaluate("() => window.__benchFrames") if page is not None else 0
    run_id = client.post("/api/run/start", json={"duration_s": seconds + 30}).json()["run_id"]
    placement = client.get("/api/state").json()["placement"]["loop"]
    loop_pid = placement["pid"]
    loop_cpu = placement["cpus"][0] if len(placement["cpus"]) == 1 else None
    steal0 = steal_ticks(loop_cpu) if loop_cpu is not None else 0
    preempt0 = preemptions(loop_pid)
    irqs0 = device_irqs(loop_cpu) if loop_cpu is not None else 0
    browser0, wall0 = _browser_cpu(), time.monotonic()
    rivals = rt_rivals(loop_cpu, exclude={loop_pid}) if loop_cpu is not None else None
    with CpuWindow(loop_pid) as cpu:
        time.sleep(seconds)  # measuring for a fixed window, not waiting for a condition
    browser1, wall = _browser_cpu(), time.monotonic() - wall0
    if loop_cpu is not None:
        rivals = max(rivals or 0, rt_rivals(loop_cpu, exclude={loop_pid}))
    steal = (steal_ticks(loop_cpu) - steal0) / os.sysconf("SC_CLK_TCK") if loop_cpu is not None else None
    preempted = preemptions(loop_pid) - preempt0
    irq_rate = (device_irqs(loop_cpu) - irqs0) / wall if loop_cpu is not None else None
    client.post("/api/run/stop")
    frames = (page.evaluate("() => window.__benchFrames") - frames0) if page is not None else 0
    time.sleep(1.0)  # the run's record closes after its stop
    timing: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()["timing"]
    client.post("/api/run/reset")
    browser = sum(browser1[pid] - browser0.get(pid, 0.0) for pid in browser1)
    return {**timing, "cpu_percent": cpu.percent, "policy": placement["policy"], "cpus": placement["cpus"],
            "browser_percent": 100 * browser / wall if page is not None else None,
            "fps": frames / wall if page is not None else None, "loop_cpu": loop_cpu,
            "steal_percent": None if steal is None else 100 * steal / wall, "preempted": preempted,
            "irq_per_s": irq_rate, "rivals": rivals}


def _conditions(serve: ServeProcess, seconds: float, sample_time: float, page: Any,
                name: str, rows: list[tuple[str, dict[str, Any]]]) -> None:
    """The served loop's window, then the floor's (the bare pacer, pinned where the loop is) under ``page``."""
    served = _page_window(serve, seconds, page)
    rows.append((f"{name}: served loop", served))
    print(f"  done: {name}, served loop", file=sys.stderr, flush=True)
    cpu, loop_pid = served["loop_cpu"], serve.client.get("/api/health").json()["loop_pid"]
    rivals = rt_rivals(cpu, exclude={loop_pid}) if cpu is not None else None
    floor = floor_loop(seconds, sample_time, spin_s=1e-3, cpu=cpu)
    if cpu is not None:
        rivals = max(rivals or 0, rt_rivals(cpu, exclude={loop_pid}))
    rows.append((f"{name}: floor", {**floor, "policy": "SCHED_FIFO priority 50 (bare pacer)",
                                    "cpus": [cpu], "browser_percent": None, "fps": None, "rivals": rivals,
                                    "steal_percent": None, "preempted": None, "irq_per_s": None}))
    print(f"  done: {name}, floor", file=sys.stderr, flush=True)


def page_bench(seconds: float, sample_time: float) -> int:
    """The served loop's lateness without and with a Chromium drawing the dashboard, same run."""
    from playwright.sync_api import sync_playwright

    load_before = machine_load()
    serve = ServeProcess(Path(tempfile.mkdtemp(prefix="flexarm-bench-page-")), sample_time)
    rows: list[tuple[str, dict[str, Any]]] = []
    try:
        assert serve.dashboard_url is not None
        _page_window(serve, min(seconds, 3.0), None)  # a warm-up run: the first run's one-off costs are not the page's
        _conditions(serve, seconds, sample_time, None, "no browser", rows)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=CHROMIUM_ARGS)
            try:
                page = browser.new_context(viewport={"width": 1600, "height": 900}).new_page()
                page.goto(serve.dashboard_url)
                page.wait_for_function(PLOTS_READY_JS, timeout=PAGE_LOAD_S * 1000)
                # frames the page draws: counted by requestAnimationFrame in the page itself
                page.evaluate("() => { window.__benchFrames = 0; const tick = () => { window.__benchFrames++;"
                              " requestAnimationFrame(tick); }; requestAnimationFrame(tick); }")
                _conditions(serve, seconds, sample_time, page, "page open", rows)
            finally:
                browser.close()
    finally:
        serve.close()
    load_after = machine_load()

    print(f"\nloop of flexarm serve (its own process), {seconds:g} s realtime run per window at "
          f"Ts = {sample_time * 1e3:g} ms")
    print(f"machine: {load_before} before, {load_after} after (shared machines inflate the tails)\n")
    header = (f"{'window':28} {'periods':>8} {'missed':>6} {'own':>4} {'p50 µs':>7} {'p99 µs':>7} {'max µs':>8} "
              f"{'work µs':>8} {'CPU %':>6} {'steal %':>7} {'preempt':>7} {'irq/s':>6} {'rivals':>6} "
              f"{'browser %':>9} {'fps':>5}  scheduling, CPU set")
    print(header)
    print("-" * len(header))

    def cell(value: float | None, fmt: str) -> str:
        return "-" if value is None else format(value, fmt)

    for name, fig in rows:
        print(f"{name:28} {fig['periods']:8d} {fig['missed']:6d} {fig['own_missed']:4d} {fig['p50_us']:7.0f} "
              f"{fig['p99_us']:7.0f} {fig['max_us']:8.0f} {fig['work_max_us']:8.0f} {fig['cpu_percent']:6.1f} "
              f"{cell(fig['steal_percent'], '.1f'):>7} {cell(fig['preempted'], 'd'):>7} "
              f"{cell(fig['irq_per_s'], '.0f'):>6} {cell(fig['rivals'], 'd'):>6} "
              f"{cell(fig['browser_percent'], '.0f'):>9} "
              f"{cell(fig['fps'], '.1f'):>5}  {fig['policy']}, cpus {fig['cpus']}")
    print("\nserved loop = a realtime run in flexarm serve's loop process; its scheduling and CPU set are what"
          "\nGET /api/state reports (read from the kernel). floor = the bare pacer (no control work) in a"
          "\nSCHED_FIFO process pinned to the same CPU, right after: what this machine gives any such process."
          "\nown = missed periods the loop's own work skipped (the CPU time of a period's work ran a whole period"
          "\npast the next deadline); the rest were lost to the machine, waiting or paused mid-work, as the"
          "\nfloor's are; work µs = the longest period of work, wall clock (wake-up to the next wait)."
          "\nrivals = other processes' SCHED_FIFO/RR threads at priority 50 or above pinned to that CPU (other"
          "\nsessions' loops): none waits for the loop, so their work is part of the machine's floor here."
          "\nCPU % = the loop's own CPU over the window, % of one core; steal % = time the hypervisor took from"
          "\nthe loop's CPU; preempt = the loop's involuntary context switches; irq/s = device interrupts"
          "\non the loop's CPU (disk, network; not the timer); browser % = CPU of all Chromium"
          "\nprocesses, % of one core; fps = requestAnimationFrame callbacks in the page per s.")
    by_name = dict(rows)
    for name in ("no browser", "page open"):
        served, floor = by_name[f"{name}: served loop"], by_name[f"{name}: floor"]
        print(f"{name}: served loop missed {served['missed']} periods ({served['own_missed']} to its own work), "
              f"the floor {floor['missed']}")
    extra = by_name["page open: served loop"]["missed"] - by_name["no browser: served loop"]["missed"]
    print(f"missed periods with the page beyond those without: {max(extra, 0)}")
    return 0
