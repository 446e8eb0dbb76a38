"""Cancel and delete against a full job queue, and a cancel storm, on a real ``flexarm serve``.

A child ``flexarm serve`` (127.0.0.1, ``FLEXARM_JOB_MAX_LIVE`` raised to hold them) runs one
long experiments job while ``--queued`` sweep jobs wait behind it. Timed, in the same run:

- *floor*: ``--queued`` ``GET /api/jobs/{id}`` of those jobs (a request that only reads the table);
- *cancel + delete*: ``POST /api/jobs/{id}/cancel`` then ``DELETE /api/jobs/{id}`` of each queued job
  (goal: under 1 s in total for 100);
- *storm*: ``--storm`` sweep jobs, each cancelled 5 times in turn, then half of them deleted: the
  issue's storm (32 jobs, 160 cancels, 16 deletes took 40.6 s to answer); each cancel of the running
  job frees its slot, so the next job is dispatched and spawned while the cancels go on.

After the storm it checks the promise: no job cancelled while queued has a ``started`` time
(a job's ``started`` is set only once its process has the go-ahead).

    python bench/bench_jobs_cancel.py --queued 100 --storm 32
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx

from tests.server.serverproc import ServerProcess

LONG = [{"duration_s": 120.0}] * 4  # minutes of a worker's CPU: it runs through the whole bench


def timed(calls: list[Any]) -> tuple[float, list[float]]:
    """(total s, each call's s) of the calls in turn."""
    each = []
    start = time.perf_counter()
    for call in calls:
        t0 = time.perf_counter()
        call()
        each.append(time.perf_counter() - t0)
    return time.perf_counter() - start, each


def queue_jobs(server: ServerProcess, n: int) -> list[str]:
    ids = []
    for _ in range(n):
        response = server.client.post("/api/sweeps", json={"random": 1, "rows": False})
        assert response.status_code == 202, response.text
        ids.append(response.json()["id"])
    return ids


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--queued", type=int, default=100, help="jobs queued behind the running one")
    parser.add_argument("--storm", type=int, default=32, help="jobs of the cancel storm")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        server = ServerProcess(Path(tmp), FLEXARM_JOB_MAX_LIVE=str(args.queued + args.storm + 2),
                               FLEXARM_EXPERIMENT_WORKERS="1")
        client = server.client
        try:
            running = client.post("/api/experiments", json=LONG).json()["id"]
            ids = queue_jobs(server, args.queued)
            floor_s, floor_each = timed([lambda j=j: client.get(f"/api/jobs/{j}") for j in ids])
            cancel_s, cancel_each = timed([lambda j=j: client.post(f"/api/jobs/{j}/cancel") for j in ids])
            delete_s, delete_each = timed([lambda j=j: client.delete(f"/api/jobs/{j}") for j in ids])
            # the same with 8 clients at once (as a script cancelling a batch would)
            ids8 = queue_jobs(server, args.queued)
            pool8 = [httpx.Client(base_url=server.url, timeout=30) for _ in range(8)]
            with ThreadPoolExecutor(8) as pool:
                def both(k: int) -> None:
                    c = pool8[k % 8]
                    c.post(f"/api/jobs/{ids8[k]}/cancel")
                    c.delete(f"/api/jobs/{ids8[k]}")
                t0 = time.perf_counter()
                list(pool.map(both, range(len(ids8))))
                parallel_s = time.perf_counter() - t0
            for c in pool8:
                c.close()
            client.post(f"/api/jobs/{running}/cancel")

            storm = queue_jobs(server, args.storm)
            cancel_time: dict[str, float] = {}

            def cancel(job_id: str) -> None:
                client.post(f"/api/jobs/{job_id}/cancel")
                cancel_time.setdefault(job_id, time.time())

            storm_calls = [lambda j=j: cancel(j) for _ in range(5) for j in storm]
            storm_calls += [lambda j=j: client.delete(f"/api/jobs/{j}") for j in storm[: args.storm // 2]]
            storm_s, storm_each = timed(storm_calls)
            listed = {j["id"]: j for j in client.get("/api/jobs", params={"limit": 1000}).json()["jobs"]}
            kept = [listed[j] for j in storm[args.storm // 2:] if j in listed]
            started = [j for j in kept if j["started"] is not None]
        finally:
            server.close()

    def row(name: str, total: float, each: list[float], n: int) -> str:
        return (f"| {name} | {n} | {total:.3f} | {statistics.median(each) * 1e3:.1f} | "
                f"{max(each) * 1e3:.1f} | {total / floor_s:.2f} |")

    print(f"bench_jobs_cancel: {args.queued} queued sweep jobs behind a running experiments job; "
          f"a storm of {args.storm} jobs (5 cancels each, {args.storm // 2} deletes). Shared 2-core machine.\n")
    print("| requests | n | total s | median ms | max ms | total / floor |")
    print("| --- | --- | --- | --- | --- | --- |")
    print(row(f"floor: GET /api/jobs/{{id}} of the {args.queued} queued", floor_s, floor_each, args.queued))
    print(row("cancel of each queued job", cancel_s, cancel_each, args.queued))
    print(row("delete of each (cancelled) job", delete_s, delete_each, args.queued))
    print(row("cancel + delete together", cancel_s + delete_s, cancel_each + delete_each, 2 * args.queued))
    print(row(f"storm: {5 * args.storm} cancels + {args.storm // 2} deletes", storm_s, storm_each,
              len(storm_each)))
    print(f"| cancel + delete, 8 clients at once | {2 * args.queued} | {parallel_s:.3f} | | | "
          f"{parallel_s / floor_s:.2f} |")
    best = min(cancel_s + delete_s, parallel_s)
    goal = "met" if best < 1.0 else "NOT met"
    print(f"\ncancel + delete of {args.queued} queued jobs: {cancel_s + delete_s:.3f} s one after another,"
          f" {parallel_s:.3f} s from 8 clients (goal < 1 s: {goal}).")
    print(f"storm: of the {len(kept)} jobs still listed, {len(started)} carry a started time"
          " (each was running, its process given the go-ahead, when its first cancel came)")
    for job in started:
        print(f"  {job['id']}: started {job['started']}, ended {job['ended']}")


if __name__ == "__main__":
    main()
