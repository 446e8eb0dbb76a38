"""``flexarm scenarios`` and ``flexarm simulate``, called as a user would (in-process)."""

from __future__ import annotations

import contextlib
import csv
import json
import math
from pathlib import Path

import pytest

from flexarm_core import COLUMNS, SCENARIOS
from server.cli import main


def test_scenarios_lists_every_preset(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("paper-exp1", "paper-exp2", "fixed-omega0", "payload-change"):
        assert name in SCENARIOS
        assert name in out


def test_simulate_json_has_the_documented_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--scenario", "paper-exp1", "--seed", "3", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)  # strict JSON: NaN would not parse as a number here
    for key in (
        "omega0_initial", "omega0_estimate", "t_update", "omega0_final", "identifications", "moves",
        "controller_initial", "controller_updated", "feedforward", "rms_tip_error",
        "max_abs_voltage", "saturated_fraction", "loss_of_control", "simulation_only",
    ):  # fmt: skip
        assert key in s, key
    assert s["omega0_initial"] == 9.0
    assert s["t_update"] == pytest.approx(0.5)
    # Within 1% by Delta is the acceptance figure (METHOD-NOTES: ~0.3% is typical).
    assert abs(s["omega0_estimate"] / s["simulation_only"]["omega0_true_initial"] - 1.0) < 0.01
    for loop in ("outer", "inner"):
        assert set(s["controller_initial"][loop]) == {"num", "den"}
    assert s["controller_initial"]["outer"]["den"] == [1.0, 30.0]
    assert set(s["feedforward"]) >= {"inv_A", "B_over_A"}
    ident = s["identifications"][0]
    assert set(ident) >= {"t_start", "t_update", "omega0_estimate", "after_update", "simulation_only"}
    assert set(ident["simulation_only"]) >= {"omega0_true", "t_within_1pct"}


def test_simulate_without_a_scenario_runs_the_products_method(capsys: pytest.CaptureFixture[str]) -> None:
    """No --scenario: flexarm-exp1 (the defaults, every mechanism on), not the paper's mechanisms-off preset."""
    assert main(["simulate", "--json", "--set", "run.known_shadow_max=0"]) == 0
    default = json.loads(capsys.readouterr().out)
    assert main(["simulate", "--scenario", "flexarm-exp1", "--json", "--set", "run.known_shadow_max=0"]) == 0
    named = json.loads(capsys.readouterr().out)
    assert default["scenario"] == "flexarm-exp1" and default == named
    assert default["moves"][0]["t_start"] == 0.0 and default["t_update"] < 0.5  # the move at once, the early update
    assert main(["simulate", "--scenario", "paper-exp1", "--json", "--set", "run.known_shadow_max=0"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert paper["t_update"] == pytest.approx(0.5)  # the paper's: at Delta


def test_simulate_csv_has_a_row_per_sample_at_full_precision(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    assert main(["simulate", "--scenario", "fixed-omega0", "--csv", str(out), "--set", "run.duration=0.2"]) == 0
    with out.open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == COLUMNS
    assert len(rows) - 1 == 100  # 0.2 s at 2 ms
    t = [float(r[0]) for r in rows[1:]]
    assert t[1] - t[0] == pytest.approx(0.002, abs=1e-15)
    # repr() round-trips: a value re-read equals the float that was written
    theta = [float(r[COLUMNS.index("theta_t_true")]) for r in rows[1:]]
    assert any(len(r[COLUMNS.index("theta_t_true")]) > 12 for r in rows[2:])
    assert all(math.isfinite(v) for v in theta)


def test_simulate_plot_writes_a_png(tmp_path: Path) -> None:
    out = tmp_path / "fig.png"
    assert main(["simulate", "--scenario", "paper-exp2", "--plot", str(out), "--set", "run.duration=1.0"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("setting", "names"),
    [
        ("plant.tip_mass=-0.01", ["plant.tip_mass", "[0.001, 1] kg"]),
        ("plant.tip_mass=abc", ["plant.tip_mass", "expected a number"]),
        ("sensors.encoder_resolution=nan", ["sensors.encoder_resolution", "finite"]),
        ("controller.adapt=maybe", ["controller.adapt", "true or false"]),
        ("estimator.delta=100", ["estimator.delta", "[0.01, 10] s"]),
        ("plant.no_such_thing=1", ["plant.no_such_thing", "unknown parameter"]),
        ("noequals", ["KEY=VALUE"]),
    ],
)
def test_bad_settings_exit_nonzero_naming_the_key(
    setting: str, names: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) if "=" not in setting else contextlib.nullcontext():
        code = main(["simulate", "--set", setting, "--json"])
        assert code == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # nothing half-printed on stdout
    for name in names:
        assert name in captured.err


def test_unknown_scenario_names_the_known_ones(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--scenario", "nope"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "paper-exp1" in err
