"""The loop's lateness with 0 and with N live Foxglove clients, in the same server.

One real ``flexarm serve`` (child process, 127.0.0.1) with ``--foxglove-port``; realtime runs
of ``--seconds`` s alternate: no Foxglove client (the named alternative, the floor of the same
server at the same moment), then ``--readers`` clients that read every channel plus
``--stalled`` clients that subscribe and read nothing. Each run's loop timing comes from its
run record (periods, missed deadlines, p99 / max lateness in µs); the frames each reader got
show the clients were really served. The runs and clients are tests/server/foxgloveload.py's.

    PYTHONPATH=$PWD python bench/bench_live_foxglove.py --seconds 10 --readers 4 --stalled 4 --repeat 2
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: tests/

from tests.server.foxgloveload import _one_run
from tests.server.serverproc import ServerProcess, free_port


def _row(label: str, runs: list[dict[str, Any]]) -> str:
    timings = [r["record"].get("timing") or {} for r in runs]
    p99 = [t["p99_us"] for t in timings if t.get("p99_us") is not None]
    worst = [t["max_us"] for t in timings if t.get("max_us") is not None]
    missed = sum(int(t.get("missed") or 0) for t in timings)
    periods = sum(int(t.get("periods") or 0) for t in timings)
    frames = sorted(n for r in runs for n in r["counts"])
    return (f"{label:<28} | runs {len(runs)} | periods {periods:>7} | missed {missed:>5} | "
            f"p99 median {statistics.median(p99) if p99 else float('nan'):8.1f} us "
            f"(runs: {', '.join(f'{v:.0f}' for v in p99)}) | max {max(worst) if worst else float('nan'):8.0f} us | "
            f"frames per reader {frames[:1] + frames[-1:] if frames else '-'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--sample-time", type=float, default=5e-4, help="Ts [s]")
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each realtime run [s]")
    parser.add_argument("--rate", type=float, default=50.0, help="the bridge's (the stream's) rate [Hz]")
    parser.add_argument("--readers", type=int, default=4)
    parser.add_argument("--stalled", type=int, default=4)
    parser.add_argument("--repeat", type=int, default=2, help="pairs of runs (no client, N clients), alternating")
    args = parser.parse_args()
    port = free_port()
    results: dict[str, list[dict[str, Any]]] = {"none": [], "clients": []}
    with tempfile.TemporaryDirectory() as tmp:
        server = ServerProcess(Path(tmp), FLEXARM_FOXGLOVE_PORT=str(port), FLEXARM_SAMPLE_TIME_S=str(args.sample_time),
                               FLEXARM_STREAM_RATE_HZ=str(args.rate),
                               # all its clients come from this one address: admit them (the caps' defaults: 8)
                               FLEXARM_STREAM_MAX_PER_CREDENTIAL=str(max(8, args.readers + args.stalled)))
        try:
            uri = f"ws://127.0.0.1:{port}"
            for _ in range(args.repeat):
                for key, readers, stalled in (("none", 0, 0), ("clients", args.readers, args.stalled)):
                    out = asyncio.run(_one_run(server, uri, seconds=args.seconds, readers=readers, stalled=stalled))
                    status = out["record"].get("status")
                    if status != "finished":
                        print(f"warning: a run ended {status}: {out['record'].get('fault_reason')}", flush=True)
                    results[key].append(out)
        finally:
            server.close()
    print(f"Ts = {args.sample_time * 1e3:g} ms, bridge at {args.rate:g} Hz, {args.repeat} x {args.seconds:g} s "
          "realtime runs each, alternating, one server")
    print(_row("no Foxglove client", results["none"]))
    print(_row(f"{args.readers} reading + {args.stalled} stalled", results["clients"]))


if __name__ == "__main__":
    main()
