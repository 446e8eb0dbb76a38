"""The pacer tells the missed periods the loop's own work skipped from those its wait lost."""

from __future__ import annotations

import time

import pytest

from server.rt.pacer import Pacer

PERIOD_S = 10e-3  # long enough that the µs between two calls never cross a period boundary


def _busy_until(t_ns: int) -> None:
    while time.perf_counter_ns() < t_ns:
        pass


def _compute_for(cpu_ns: int) -> None:
    """Work that takes ``cpu_ns`` of this thread's CPU time (longer on the wall clock when preempted)."""
    end = time.thread_time_ns() + cpu_ns
    while time.thread_time_ns() < end:
        pass


def test_a_period_whose_work_runs_past_the_deadlines_misses_them_as_its_own() -> None:
    pacer = Pacer(PERIOD_S, spin_s=0.0)
    pacer.wait()
    # 3.5 periods of CPU from the wake-up: past the next deadline (one period on) by 2.5 periods
    _compute_for(round(3.5 * pacer.period_ns))
    pacer.wait()
    fig = pacer.run_stats.figures()
    # the wall clock runs at least as far as the CPU time: 2 or more, never more than missed
    assert 2 <= fig.own_missed <= fig.missed
    assert fig.work_max_us >= 3.5 * PERIOD_S * 1e6  # the work ran from the wake-up to the next wait


def test_a_period_stalled_mid_work_misses_its_periods_to_the_machine() -> None:
    pacer = Pacer(PERIOD_S, spin_s=0.0)
    pacer.wait()
    time.sleep(3.5 * PERIOD_S)  # the CPU taken from the loop for 3.5 periods mid-work: no CPU time of its own
    pacer.wait()
    fig = pacer.run_stats.figures()
    assert fig.missed >= 2
    assert fig.own_missed == 0


def test_periods_lost_while_waiting_are_not_the_loops_own(monkeypatch: pytest.MonkeyPatch) -> None:
    pacer = Pacer(PERIOD_S, spin_s=0.0)
    pacer.wait()
    real_sleep = time.sleep

    def stalled_sleep(seconds: float) -> None:  # the machine takes the CPU 2.5 periods past the wake-up
        real_sleep(seconds + 2.5 * PERIOD_S)

    monkeypatch.setattr(time, "sleep", stalled_sleep)
    pacer.wait()  # called at once: no work before it
    fig = pacer.run_stats.figures()
    assert fig.missed >= 2
    assert fig.own_missed == 0


def test_a_reanchored_pacer_measures_no_work_across_the_pause() -> None:
    pacer = Pacer(PERIOD_S, spin_s=0.0)
    tick = pacer.wait()
    _busy_until(tick.deadline_ns + round(3.5 * pacer.period_ns))  # between runs: not a control period
    pacer.reanchor()
    pacer.run_stats.reset()
    pacer.wait()
    fig = pacer.run_stats.figures()
    assert fig.own_missed == 0 and fig.work_max_us == 0.0
