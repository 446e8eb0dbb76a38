"""A run recorded before the held moves, the identification probe and the safe first tuning were removed names
their keys in its parameters (and its summary has ``holds``, its events ``move_held``). Loading, exporting and
replaying it must go on, and where its parameters are needed say why they no longer load, not crash."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flexarm_core import COLUMNS, ParamError, apply_overrides, config_from_nested, scenario_config, simulate
from flexarm_core.config.params import REMOVED_KEYS, config_to_nested
from server.lab.known_ratio import ratios_of_record
from server.records.export_csv import export_csv
from server.records.export_mcap import export_mcap
from server.records.export_source import from_run_dir, timeline
from server.records.store import RunStore
from web.replay import _config

OLD_KEYS = {"trajectory": {"hold_probe": 0.05, "hold_max": 1, "probe_amplitude": 0.0, "probe_time": 0.5,
                           "probe_rest": 1.0, "probe_listen": 0.0, "probe_per_noise": 0.0,
                           "probe_amplitude_max": 0.1},
            "controller": {"first_tuning": "guess"}}  # fmt: skip


def _old_record(data_dir: Path) -> str:
    """A short simulated run written as the earlier version wrote it: today's fields plus the removed ones."""
    config = apply_overrides(scenario_config("flexarm-exp1"), {"run.duration": 0.4, "run.known_shadow_max": 30.0})
    result = simulate(config, seed=0)
    run_id = "20261220T120000-00a0b1"
    run_dir = data_dir / "runs" / run_id
    run_dir.mkdir(parents=True)
    params = config_to_nested(config)
    for group, values in OLD_KEYS.items():
        params[group].update(values)
    summary = {**result.summary, "seed": 0, "holds": [{"move": 0, "t": 0.0, "length": 1.5, "base": 0.0,
                                                       "amplitude": 0.05}]}  # fmt: skip
    summary["events"] = [{"t": 0.0, "type": "move_held", "move": 0, "length": 1.5, "base": 0.0, "amplitude": 0.05,
                          "reason": "an identification is open"}, *summary["events"]]  # fmt: skip
    summary["simulation_only"]["known_omega0"] = None
    meta = {"id": run_id, "kind": "live", "status": "finished", "scenario": "flexarm-exp1", "seed": 0,
            "sample_time": config.run.sample_time, "columns": list(COLUMNS)}  # fmt: skip
    for name, obj in (("metadata.json", meta), ("params.json", params), ("param_log.json", []),
                      ("summary.json", summary)):
        (run_dir / name).write_text(json.dumps(obj, default=float))
    rows = np.column_stack([result.columns[c] for c in COLUMNS]).astype("<f8")
    (run_dir / "samples.f64").write_bytes(rows.tobytes())
    return run_id


def test_a_removed_key_is_refused_saying_it_was_removed() -> None:
    assert set(REMOVED_KEYS) == {f"trajectory.{k}" for k in OLD_KEYS["trajectory"]} | {"controller.first_tuning"}
    with pytest.raises(ParamError, match=r"trajectory.hold_probe: no longer a parameter \(the held moves were"
                                         r" removed.*made by an earlier version"):
        apply_overrides(scenario_config("flexarm-exp1"), {"trajectory.hold_probe": 0.05})
    with pytest.raises(ParamError, match=r"controller.first_tuning: no longer a parameter"):
        config_from_nested({"controller": {"first_tuning": "safe"}})
    with pytest.raises(ParamError, match=r"unknown parameter; known keys"):  # not a removed one: the usual text
        apply_overrides(scenario_config("flexarm-exp1"), {"trajectory.hold_prob": 0.05})


def test_an_old_record_loads_exports_and_says_why_it_does_not_replay(tmp_path: Path) -> None:
    run_id = _old_record(tmp_path)
    store = RunStore(tmp_path)
    record = store.get(run_id)
    assert record["params"]["trajectory"]["hold_probe"] == 0.05  # kept as recorded
    run_dir = tmp_path / "runs" / run_id
    events = timeline(from_run_dir(run_dir))  # its coefficients are left out: the parameters do not load
    assert any(e["type"] == "move_held" for e in events)
    export_csv(run_dir, tmp_path / "r.csv")
    assert export_mcap(run_dir, tmp_path / "r.mcap") > 0
    assert (tmp_path / "r.csv").read_text().count("\n") > 200
    assert _config(record["params"]) is None  # the dashboard's replay: no controller view, the rest shown
    known = ratios_of_record(store, run_id)  # the known-omega0 replay: unavailable, and why
    assert known.status == "unavailable" and known.unavailable is not None
    assert "its parameters do not load" in known.unavailable and "no longer a parameter" in known.unavailable
