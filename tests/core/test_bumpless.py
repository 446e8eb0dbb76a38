"""Bumpless retuning (issue 9, finding 3): no step in theta_m_ref, no saturation caused by the update.

Each adaptive run is paired with the same seed's run without adaptation:
the two are identical sample for sample up to the update sample k (same
noise stream, same voltages), so at k the measurement, the error and the
states are the same, and ``theta_m_ref(k) - theta_m_ref_fixed(k)`` is exactly
the step the retune puts into the motor reference.

"Beyond the noise level": the strain-gauge noise reaches theta_m_ref through
the tip estimate (30) ``theta_t = theta_m - (n/c) Gamma`` and the outer loop's
direct gain d, so its standard deviation is ``|d| (n/c) sigma_Gamma`` (7.5e-5
rad with the default pole-placement design at omega0 = 15.2, 3.1e-4 rad x
0.24). The paper's raw swap steps by 0.012-0.016 rad, 150-200 times that.

"A saturated sample caused by the retune": a sample within W = 50 periods
(0.1 s) after the update where |u| reaches the limit while the run without
the update, at the same sample, stays below it. W: the offset the
re-initialisation leaves in the outer state decays with the controller's own
pole, to 5 % in 50 periods (0.94^50 at a = 10 rad/s, Ts = 2 ms), so any
saturation the retune provokes happens inside it.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import Config, RunResult, RunSession, apply_overrides, scenario_config, simulate
from flexarm_core.control.tuning import design
from tests.mechanisms_on import with_mechanisms

SEEDS = range(20)
W = 50  # periods after the update in which a saturation counts as caused by it (module docstring)


def _update_sample(run: RunResult, t: np.ndarray) -> int:
    t_update = next(e["t"] for e in run.events if e["type"] == "omega0_update")
    return int(np.searchsorted(t, t_update - 1e-9))


def _paired(cfg: Config, seed: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], int, float]:
    run = simulate(cfg, seed=seed)
    a = run.columns
    f = simulate(apply_overrides(cfg, {"controller.adapt": False}), seed=seed).columns
    k = _update_sample(run, a["t"])
    assert np.array_equal(a["u"][:k], f["u"][:k]) and np.array_equal(a["theta_m"][: k + 1], f["theta_m"][: k + 1])
    n_over_c = cfg.plant.gear_ratio / cfg.plant.stiffness
    noise = abs(design(cfg, float(a["omega0_used"][k]))[0].d) * n_over_c * cfg.sensors.torque_noise_std
    return a, f, k, noise


def _caused_saturation(a: dict[str, np.ndarray], f: dict[str, np.ndarray], k: int, limit: float) -> int:
    sl = slice(k, k + W)
    return int(np.sum((np.abs(a["u"][sl]) >= limit) & (np.abs(f["u"][sl]) < limit)))


@pytest.mark.parametrize("scenario", ["paper-exp1", "paper-exp2"])
def test_no_step_and_no_saturation_at_the_update(scenario: str) -> None:
    # Signals are causal: up to 0.1 s past the update (0.5 s + W) a 0.65 s run is the 2 s run.
    cfg = apply_overrides(with_mechanisms(scenario), {"run.duration": 0.65})
    for seed in SEEDS:
        a, f, k, noise = _paired(cfg, seed)
        step = abs(a["theta_m_ref"][k] - f["theta_m_ref"][k])
        assert step <= noise, (seed, step, noise)
        assert _caused_saturation(a, f, k, cfg.plant.voltage_limit) == 0, seed


@pytest.mark.parametrize("delta", [0.3, 0.7])
@pytest.mark.parametrize(("method", "mode"), [("emulation", "reinit"), ("pole-placement", "ramp")])
def test_other_update_times_designs_and_modes(delta: float, method: str, mode: str) -> None:
    """Away from mid-move the feedforward 1/omega0^2 theta_t*'' changes too (18.3 V with Delta = 0.3 s raw)."""
    cfg = apply_overrides(
        scenario_config("paper-exp1"),
        {"estimator.delta": delta, "controller.discretisation": method, "controller.retune": mode,
         "run.duration": delta + 0.15},
    )  # fmt: skip
    for seed in range(2):
        a, f, k, noise = _paired(cfg, seed)
        assert abs(a["theta_m_ref"][k] - f["theta_m_ref"][k]) <= noise, seed
        assert _caused_saturation(a, f, k, cfg.plant.voltage_limit) == 0, seed


def test_the_raw_swap_is_what_the_issue_measured() -> None:
    """``retune = none`` keeps the paper's behaviour: the step the issue measured (0.0141 rad, seed 1)."""
    cfg = apply_overrides(
        scenario_config("paper-exp1"),
        {"controller.retune": "none", "controller.discretisation": "emulation", "run.duration": 0.65},
    )
    a, f, k, _ = _paired(cfg, 1)
    assert a["theta_m_ref"][k] - f["theta_m_ref"][k] == pytest.approx(0.0141, abs=5e-4)
    assert abs(a["u"][k]) == cfg.plant.voltage_limit  # clipped


def test_ramp_ends_on_the_new_design() -> None:
    cfg = apply_overrides(scenario_config("paper-exp1"), {"controller.retune": "ramp", "controller.ramp_periods": 10})
    s = RunSession(cfg, seed=0)
    while not any(e.type == "omega0_update" for e in s.controller.events):
        s.step()
    for _ in range(10):  # the ramp's fractions 0, 0.1, ..., 0.9; the update sample had 0
        assert s.controller.outer.coefs != s.controller.design[0]
        s.step()
    assert s.controller.outer.coefs == s.controller.design[0]


@pytest.mark.parametrize("method", ["emulation", "pole-placement"])
def test_pole_change_mid_run_is_bumpless(method: str) -> None:
    """``set_poles`` (PATCH /api/params): theta_m_ref and the voltage are continuous at the change."""
    cfg = apply_overrides(with_mechanisms("paper-exp1"), {"controller.discretisation": method})
    runs = []
    for change in (False, True):
        s = RunSession(cfg, seed=4)
        for _ in range(350):  # t = 0.7 s: after the update, mid-move
            s.step()
        if change:
            s.update_params({"controller.outer_pole": 12.0, "controller.inner_pole": 110.0})
        runs.append(s.step())
    same, changed = runs
    # Equal up to rounding: theta_m_ref ~1 rad (eps 2e-16), u through gains up to ~1e5 V/rad.
    assert abs(changed.theta_m_ref - same.theta_m_ref) <= 1e-12
    assert abs(changed.u - same.u) <= 1e-9
