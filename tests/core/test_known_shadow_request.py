"""The per-run known-omega0 figure counted from the request (known_shadow.first_move_from_request): it sees the hold
that ``first_move_ratio_to_known`` (the holds replayed in the known loop too) cannot."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import Config, apply_overrides, scenario_config, simulate
from flexarm_core.run.from_request import abs_error_integral, requested_reference

SEEDS = [0, 3]


@pytest.mark.parametrize("seed", SEEDS)
def test_the_defaults_held_first_move_costs_its_hold_from_the_request(seed: int) -> None:
    cfg = Config()
    r = simulate(cfg, seed=seed)
    known = r.summary["simulation_only"]["known_omega0"]
    f = known["first_move_from_request"]
    hold = r.summary["holds"][0]
    assert hold["move"] == 0 and f["hold_s"] == pytest.approx(hold["length"]) and f["hold_s"] > 1.0
    assert f["t_start"] == pytest.approx(hold["length"])  # the move starts after its hold
    # the existing figure (kept) replays the hold in the known loop too, so it cannot see the delay: measured
    # 1.4 and 8.6 on seeds 0 and 3, against more than 1000 counted from the request
    assert known["first_move_ratio_to_known"] is not None
    assert f["ratio_to_known"] > 100.0 * known["first_move_ratio_to_known"]
    # the integral against the move as requested: the move made h late costs A h (the area between a monotone
    # move and its shifted copy, tests/core/test_from_request.py), within what the run adds to a pure shift --
    # the hold's probe (|a| probe_time / 2: two rest-to-rest halves of mean a / 2) and the tracking error
    # against the run's own reference -- and the 2 A dt of the held samples (triangle inequality)
    c = r.columns
    t, dt = c["t"], cfg.run.sample_time
    span = t < f["t_to"] - 1e-9
    tracking = abs_error_integral(t[span], c["theta_t_true"][span], c["theta_t_ref"][span], t_request=0.0,
                                  sample_time=dt)  # fmt: skip
    probe = abs(hold["amplitude"]) * cfg.trajectory.probe_time / 2.0
    a = cfg.trajectory.amplitude
    assert abs(f["abs_error_integral"] - a * f["hold_s"]) <= probe + tracking + 2.0 * abs(a) * dt
    # the known loop moving at once pays none of it: its integral is the tracking error alone (< 1 mrad s)
    assert f["known_abs_error_integral"] < 1e-3 and f["ratio_to_known"] > 1000.0
    # it arrives the hold later: after the hold the loop runs tuned to the identified omega0 (within 1 %) and
    # enters the band within 3 samples of the known loop's entry shifted by the hold (seeds 0-3: 0 or -1 sample)
    assert abs(f["band_time"] - f["known_band_time"] - f["hold_s"]) <= 3 * dt + 1e-9


def test_the_known_loop_itself_is_its_own_yardstick() -> None:
    # the run that knows omega0 and moves at once: the same loop, the same seed, the same bits
    cfg = apply_overrides(Config(), {"controller.omega0_initial": Config().plant.omega0, "controller.adapt": False})
    f = simulate(cfg, seed=1).summary["simulation_only"]["known_omega0"]["first_move_from_request"]
    assert f["hold_s"] == 0.0 and f["t_start"] == 0.0
    assert f["ratio_to_known"] == 1.0 and f["band_time"] == f["known_band_time"]


def test_a_probe_before_the_move_counts_from_the_request_too() -> None:
    # probe-first-move: no hold, but its move starts 1.7 s after the request (listen, probe, rest)
    cfg = scenario_config("probe-first-move")
    r = simulate(cfg, seed=0)
    f = r.summary["simulation_only"]["known_omega0"]["first_move_from_request"]
    assert f["hold_s"] == 0.0 and f["t_start"] == pytest.approx(1.7)
    c = r.columns
    span = c["t"] < f["t_to"] - 1e-9
    t = c["t"][span]
    requested = requested_reference(cfg.trajectory, t)  # the move at t = 0, no probe
    assert requested[np.searchsorted(t, 1.0)] == pytest.approx(cfg.trajectory.amplitude)
    assert f["abs_error_integral"] == pytest.approx(abs_error_integral(
        t, c["theta_t_true"][span], requested, t_request=0.0, sample_time=cfg.run.sample_time, t_end=f["t_to"]))
    assert f["band_time"] > 1.7 + f["known_band_time"] - 0.1  # arrives after the move it starts 1.7 s late
