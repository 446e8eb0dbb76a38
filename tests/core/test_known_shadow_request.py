"""The per-run known-omega0 figure counted from the request (known_shadow.first_move_from_request)."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import Config, apply_overrides, simulate
from flexarm_core.run.from_request import abs_error_integral, band_entry_time, requested_reference
from flexarm_core.run.known_shadow import first_move_from_request, shadow_columns


@pytest.mark.parametrize("seed", [0, 3])
def test_the_defaults_first_move_from_the_request_against_its_own_shadow(seed: int) -> None:
    cfg = Config()
    r = simulate(cfg, seed=seed)
    known = r.summary["simulation_only"]["known_omega0"]
    f = known["first_move_from_request"]
    assert f["t_start"] == 0.0 and f["t_to"] == pytest.approx(2.0)  # on its schedule; its window: to the run end
    # the figure is the run's against the shadow the per-move ratio used, recomputed here from the definitions
    c, dt = r.columns, cfg.run.sample_time
    span = c["t"] < f["t_to"] - 1e-9
    t = c["t"][span]
    requested = requested_reference(cfg.trajectory, t)
    assert f["abs_error_integral"] == abs_error_integral(t, c["theta_t_true"][span], requested, t_request=0.0,
                                                         sample_time=dt, t_end=f["t_to"])  # fmt: skip
    shadow = shadow_columns(cfg, seed, c["omega0_true"], until=f["t_to"])
    k = shadow["theta_t_true"][span]
    assert f["known_abs_error_integral"] == abs_error_integral(t, k, requested, t_request=0.0, sample_time=dt,
                                                               t_end=f["t_to"])  # fmt: skip
    a = cfg.trajectory.amplitude
    assert f["known_band_time"] == band_entry_time(t, k, target=a, amplitude=a, t_request=0.0)
    # the early update with the re-plan and provisional retunes: the defaults' first move arrives with the
    # known loop (seeds 0 and 3: 0.83 s both) and its integral is a few times the known loop's (measured
    # 4.4 and 2.6), far from the 2,000x of the moves held 1.5 s for a probe before
    assert f["band_time"] == pytest.approx(f["known_band_time"], abs=0.05)
    assert 1.0 < f["ratio_to_known"] < 10.0


def test_the_known_loop_itself_is_its_own_yardstick() -> None:
    # the run that knows omega0: the same loop, the same seed, the same bits
    cfg = apply_overrides(Config(), {"controller.omega0_initial": Config().plant.omega0, "controller.adapt": False})
    f = simulate(cfg, seed=1).summary["simulation_only"]["known_omega0"]["first_move_from_request"]
    assert f["t_start"] == 0.0
    assert f["ratio_to_known"] == 1.0 and f["band_time"] == f["known_band_time"]


def test_without_the_shadow_it_runs_one_of_its_own() -> None:
    r = simulate(apply_overrides(Config(), {"run.known_shadow_max": 0.0}), seed=2)
    moves, cols = r.summary["moves"], r.columns
    assert first_move_from_request(cols, moves, Config(), 2) == first_move_from_request(
        cols, moves, Config(), 2, known=shadow_columns(Config(), 2, cols["omega0_true"], until=2.0))
    assert np.isfinite(first_move_from_request(cols, moves, Config(), 2)["ratio_to_known"])
