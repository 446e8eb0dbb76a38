"""``flexarm sweep`` and flexarm_core.batch.sweep: CSV, bad ranges, process pool and dask paths."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from flexarm_core import apply_overrides, simulate
from flexarm_core.batch.sweep import (
    MAX_CHUNK,
    SWEEP_FIELDS,
    grid_points,
    run_sweep,
    sweep_config,
    sweep_configs,
    task_size,
)
from flexarm_core.config.params import Config
from server.cli import main
from server.commands.sweep import LOOPBACK_ANY_PORT, dask_executor

SHORT = apply_overrides(Config(), {"run.duration": 0.6})  # past Delta = 0.5 s: every figure is defined
POINTS = grid_points([9.0, 20.0], [9.0], [1.0, 2.0], ["algebraic", "svf-ls"], [0, 1])  # 16 runs


def test_cli_writes_one_row_per_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sweep.csv"
    code = main(["sweep", "--omega0", "10,20", "--noise", "1", "--method", "algebraic,svf-ls", "--seeds", "3",
                 "--workers", "1", "--no-progress", "--set", "run.duration=0.6", "--out", str(out),
                 "--plot", str(tmp_path / "sweep.png")])  # fmt: skip
    assert code == 0
    with out.open() as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert tuple(reader.fieldnames or ()) == SWEEP_FIELDS
    assert len(rows) == 2 * 1 * 1 * 2 * 3  # omega0 x initial x noise x methods x seeds
    assert {r["method"] for r in rows} == {"algebraic", "svf-ls"}
    assert (tmp_path / "sweep.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "| algebraic | 1 | 6 |" in printed and "| svf-ls | 1 | 6 |" in printed


def test_cli_random_sample_count(tmp_path: Path) -> None:
    out = tmp_path / "r.csv"
    assert main(["sweep", "--random", "7", "--omega0", "8:30", "--omega0-initial", "9:20", "--noise", "0:3",
                 "--workers", "1", "--no-progress", "--set", "run.duration=0.2", "--out", str(out)]) == 0  # fmt: skip
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 7
    assert all(8.0 <= float(r["omega0_true"]) <= 30.0 for r in rows)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--omega0", "30:8"], "--omega0: range low 30 is above high 8"),
        (["--omega0", "100"], "outside the allowed range"),
        (["--noise", "abc"], "--noise: expected"),
        (["--method", "kalman"], "--method: unknown kalman"),
        (["--set", "estimator.delta=99"], "estimator.delta"),
    ],
)
def test_cli_bad_range_exits_nonzero_with_a_clear_message(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never.csv"
    assert main(["sweep", "--no-progress", "--out", str(out), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_row_is_reproduced_by_a_single_run() -> None:
    result = run_sweep(POINTS[:4], base=SHORT, workers=1)
    for point, row in zip(result.points, result.rows(), strict=True):
        s = simulate(sweep_config(SHORT, point), seed=point.seed).summary
        assert row["omega0_estimate"] == s["omega0_estimate"]  # bit-identical (test_batch)


def test_process_pool_gives_the_same_rows_as_in_process() -> None:
    local = run_sweep(POINTS, base=SHORT, workers=1).rows()
    pooled = run_sweep(POINTS, base=SHORT, workers=2, chunk_size=5).rows()  # 4 chunks on 2 spawned processes
    assert pooled == local  # same code, same seeds: identical, in the order of the points


def test_dask_local_cluster_gives_the_same_rows() -> None:
    distributed = pytest.importorskip("distributed")
    local = run_sweep(POINTS, base=SHORT, workers=1).rows()
    with (
        # Threads in this process, but tcp on 127.0.0.1 (the threaded default is an in-process transport);
        # the scheduler's HTTP server on a free port (dashboard_address=None still binds 8787)
        distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp://",
                                 host="127.0.0.1", dashboard_address=LOOPBACK_ANY_PORT) as cluster,  # fmt: skip
        distributed.Client(cluster) as client,
    ):
        seen: list[int] = []
        rows = run_sweep(POINTS, base=SHORT, executor=client.get_executor(), chunk_size=4,
                         progress=seen.append).rows()  # fmt: skip
    assert rows == local
    assert seen[-1] == len(POINTS)


def test_the_clis_dask_cluster_serves_nothing_beyond_loopback_on_a_free_port() -> None:
    """The scheduler's HTTP server bound 127.0.0.1:8787 with ``dashboard_address=None`` (and warned when that was
    taken); every server of the cluster is on 127.0.0.1 at a port the system picked (Linux picks from
    32768-60999: never 8787)."""
    pytest.importorskip("distributed")
    with dask_executor(None, workers=1, threads=True) as executor:
        cluster = executor._client.cluster  # type: ignore[attr-defined]
        servers = [cluster.scheduler, *cluster.workers.values()]
        http = [(node.http_server.address, node.http_server.port) for node in servers]
        tcp = [node.address for node in servers]
    assert len(http) == 2 and all(host == "127.0.0.1" and port != 8787 for host, port in http), http
    assert all(address.startswith("tcp://127.0.0.1:") for address in tcp), tcp


def test_cli_dask_engine(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "d.csv"
    assert main(["sweep", "--engine", "dask", "--dask-threads", "--workers", "1", "--omega0", "12", "--seeds", "2",
                 "--no-progress", "--set", "run.duration=0.3", "--out", str(out)]) == 0  # fmt: skip
    with out.open() as fh:
        assert len(list(csv.DictReader(fh))) == 2 * 2  # 1 omega0 x 2 methods x 2 seeds


def test_a_points_runs_share_one_config_equal_to_its_own() -> None:
    """One Config per point but its seed (a sweep built 10,000 before its first run), each equal to the point's."""
    points = grid_points([10.0, 20.0], [9.0], [1.0, 2.0], ["algebraic"], range(3))
    configs = sweep_configs(SHORT, points)
    assert configs == [sweep_config(SHORT, p) for p in points]
    assert len({id(c) for c in configs}) == 4  # 2 omega0 x 2 noise, the 3 seeds of each share theirs


@pytest.mark.parametrize(("runs", "workers", "size", "tasks"),
                         [(10008, 2, 2502, 4), (10000, 2, 2500, 4), (1008, 2, 504, 2), (3, 2, 2, 2), (7, 1, 7, 1),
                          (100000, 4, 2500, 40)])  # fmt: skip
def test_a_sweep_is_cut_into_equal_tasks_of_about_max_chunk(runs: int, workers: int, size: int, tasks: int) -> None:
    """No small last task that one worker runs alone at the end (10,008 on 2: 4 x 2,500 and one of 8 before)."""
    got = task_size(runs, workers)
    assert (got, -(-runs // got)) == (size, tasks)
    assert got <= 1.25 * MAX_CHUNK or got == -(-runs // workers)  # rounds to the nearest count of tasks
