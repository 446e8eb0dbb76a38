"""The backend contract, passed by the simulated arm and by the UDP bridge to a rig emulator."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from flexarm_core import Config
from flexarm_core.arm.backend import Backend, SimulatedArm
from server.io.rig import RigEmulator
from server.io.udp_bridge import RigUnavailableError, UdpBridge


@pytest.fixture
def rig() -> Iterator[RigEmulator]:
    emulator = RigEmulator(Config(), address=("127.0.0.1", 0), seed=0)
    thread = threading.Thread(target=emulator.serve_forever, daemon=True)
    thread.start()
    yield emulator
    emulator.close()
    thread.join(5)


def _simulated(_: RigEmulator) -> Backend:
    return SimulatedArm(Config(), np.random.default_rng(0))


def _bridge(rig: RigEmulator) -> Backend:
    # a generous read timeout: this checks the contract, not the rig's latency
    return UdpBridge(rig.address, read_timeout_s=0.5)


@pytest.mark.parametrize("make", [_simulated, _bridge], ids=["simulated", "udp-bridge"])
def test_backend_contract(make: Callable[[RigEmulator], Backend], rig: RigEmulator) -> None:
    backend = make(rig)
    assert isinstance(backend, Backend)
    first = backend.read()
    assert first.ok and first.t == 0.0
    for _ in range(10):
        backend.write(1.0)
        meas = backend.read()
        assert meas.ok
    ts = Config().run.sample_time
    assert meas.t == pytest.approx(10 * ts, abs=1e-12)  # one sample per write (ZOH)
    assert meas.theta_m > 0.0  # a positive voltage turns the motor the positive way
    truth = backend.truth()
    assert truth is None or len(truth) == 2
    if backend.name == "udp-bridge":
        with pytest.raises(NotImplementedError):
            backend.set_tip_mass(0.04)
    backend.close()


def test_the_bridge_and_the_plant_agree_sample_by_sample(rig: RigEmulator) -> None:
    """Lock step over loopback gives the same samples as the arm in-process (same seed)."""
    local, remote = _simulated(rig), _bridge(rig)
    voltages = np.sin(np.arange(50) * 0.1) * 5.0
    for u in voltages:
        a, b = local.read(), remote.read()
        assert (a.t, a.theta_m, a.gamma_coup) == (b.t, b.theta_m, b.gamma_coup)
        local.write(float(u))
        remote.write(float(u))
    remote.close()


def test_no_rig_is_reported_by_name() -> None:
    with pytest.raises(RigUnavailableError, match="flexarm rig"):
        UdpBridge(("127.0.0.1", 9), sync_timeout_s=0.2)
