"""Issue 11 (c), finding 7: duration, number of moves, amplitude and method are set in the page
through the same parameter definitions (PARAM_SPECS) as the API, and reach the run."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import viser

from flexarm_core import PARAM_SPECS, config_from_nested
from web.browser import wait_for
from web.controls import CHOICE_CONTROLS, PARAM_CONTROLS, ClientControls, assign_value, slider_value
from web.fake_source import FakeSource


@pytest.fixture
def page() -> Iterator[tuple[ClientControls, FakeSource]]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    source = FakeSource(speed=1.0)
    controls = ClientControls(server.gui, source, operator=True, order=0.0)
    yield controls, source
    source.close()
    server.stop()


def test_run_setup_controls_come_from_param_specs() -> None:
    keys = {c.key for c in PARAM_CONTROLS if c.folder == "Run setup"} | {k for k, _ in CHOICE_CONTROLS}
    assert keys == {"run.duration", "trajectory.moves", "trajectory.amplitude", "estimator.method"}
    for control in PARAM_CONTROLS:
        spec = PARAM_SPECS[control.key]
        low, high = control.span()
        assert spec.low is not None and spec.high is not None
        assert spec.low * control.scale <= low < high <= spec.high * control.scale  # the label's unit
    assert slider_value("trajectory.moves", 3.0) == 3 and isinstance(slider_value("trajectory.moves", 3.0), int)


def test_the_pages_run_setup_reaches_the_run(page: tuple[ClientControls, FakeSource]) -> None:
    controls, source = page
    assert set(controls.choices["estimator.method"].options) == set(PARAM_SPECS["estimator.method"].choices)
    assign_value(controls.params["run.duration"], 3.5)
    assign_value(controls.params["trajectory.moves"], 3.0)
    assign_value(controls.params["trajectory.amplitude"], -0.5)
    assign_value(controls.choices["estimator.method"], "svf-ls")
    command = controls._start_command()
    assert command["type"] == "start"
    params = command["params"]  # type: ignore[typeddict-item]
    assert params["run"]["duration"] == 3.5 and params["trajectory"]["moves"] == 3
    assert params["trajectory"]["amplitude"] == -0.5 and params["estimator"]["method"] == "svf-ls"
    source.send(command)
    wait_for(lambda: source.snapshot()["phase"] == "running", timeout_s=30, what="running")
    snap = source.snapshot()
    assert snap["run"] is not None and snap["run"]["method"] == "svf-ls"
    run = snap["params"]
    assert (run["run"]["duration"], run["trajectory"]["moves"], run["trajectory"]["amplitude"]) == (3.5, 3, -0.5)
    assert config_from_nested(run).estimator.method == "svf-ls"


def test_a_value_outside_the_spec_is_refused_and_changes_nothing(page: tuple[ClientControls, FakeSource]) -> None:
    """A forged message can send any number; the source validates it as the API does."""
    _controls, source = page
    before = source.snapshot()["params"]["trajectory"]["moves"]
    source.send({"type": "set_params", "params": {"trajectory": {"moves": 0}}})  # spec: [1, 1000]
    source.send({"type": "set_params", "params": {"run": {"duration": 2.5}}})  # a valid one after it
    wait_for(lambda: source.snapshot()["params"]["run"]["duration"] == 2.5, timeout_s=10, what="the valid change")
    assert source.snapshot()["params"]["trajectory"]["moves"] == before
