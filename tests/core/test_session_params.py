"""Mid-run parameter changes on a hardware backend (DESIGN-NOTES defect 2).

A PATCH of ``plant.tip_mass`` used to be queued and then call ``backend.set_tip_mass``
at the next sample; the UDP bridge raises NotImplementedError there (the backend
contract, tests/server/test_backends.py), so the run faulted. It must be refused up
front, with a ParamError that says why, and change nothing.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import Config, ParamError, apply_overrides, scenario_config
from flexarm_core.arm.backend import SimulatedArm
from flexarm_core.run.session import RunSession


class BridgeLike(SimulatedArm):
    """Hardware as the loop sees it: no truth, and a payload change raises like ``UdpBridge.set_tip_mass``."""

    name = "udp-bridge"

    def truth(self) -> None:  # type: ignore[override]
        return None

    def set_tip_mass(self, tip_mass: float) -> None:
        raise NotImplementedError("a real arm's payload changes by hand")


def _hardware_session(config: Config | None = None) -> RunSession:
    cfg = config or scenario_config("paper-exp1")
    return RunSession(cfg, backend=BridgeLike(cfg, np.random.default_rng(0)))


def _steps(s: RunSession, n: int) -> None:
    for _ in range(n):
        s.step()


def test_tip_mass_patch_on_hardware_is_refused_and_the_run_goes_on() -> None:
    s = _hardware_session()
    _steps(s, 10)
    before = s.config
    with pytest.raises(ParamError) as info:
        s.update_params({"plant.tip_mass": 0.04})
    assert info.value.key == "plant.tip_mass"
    assert "udp-bridge" in info.value.message and "by hand" in info.value.message
    assert s.config is before  # nothing changed, nothing queued
    _steps(s, 10)  # on today's main this step raised NotImplementedError (the run faulted)
    assert s.param_log == []


def test_other_mid_run_changes_still_work_on_hardware() -> None:
    s = _hardware_session()
    _steps(s, 5)
    new = s.update_params({"controller.outer_pole": 11.0, "plant.tip_mass": s.config.plant.tip_mass})
    _steps(s, 5)
    assert s.config is new and s.config.controller.outer_pole == 11.0
    assert s.param_log and s.param_log[0]["changes"]["controller.outer_pole"] == 11.0


def test_payload_commands_on_hardware_are_refused_up_front() -> None:
    s = _hardware_session()
    with pytest.raises(ParamError, match="by hand"):
        s.change_payload(0.04)
    _steps(s, 5)
    scheduled = apply_overrides(scenario_config("payload-change"), {})
    with pytest.raises(ParamError) as info:
        _hardware_session(scheduled)
    assert info.value.key == "payload.change_time"


def test_tip_mass_patch_in_simulation_changes_the_plant() -> None:
    s = RunSession(scenario_config("paper-exp1"), seed=0)
    _steps(s, 5)
    s.update_params({"plant.tip_mass": 0.055})
    _steps(s, 1)
    truth = s.backend.truth()
    assert truth is not None
    assert truth[1] == pytest.approx(np.sqrt(1.6 / (0.055 * 0.5**2)), rel=1e-12)  # eq 5, c = 1.6, L = 0.5
