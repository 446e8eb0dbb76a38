"""A run as a MATLAB v5 .mat file (scipy.io.savemat), one variable per signal.

Variables: ``t``, ``theta_m``, ``theta_t``, ``theta_t_ref``, ``theta_m_ref``, ``u``,
``gamma_coup``, ``omega0_estimate``, ``omega0_used``, ``theta_t_true``, ``omega0_true``,
``residual_ratio``, ``estimator_num``, ``estimator_den`` (column vectors, SI units, NaN where
the record has none), and the structs ``summary``,
``controller`` (initial, updated and every retune's coefficients), ``params`` (nested by
group), ``metadata`` and ``events`` (a cell array of structs).

Memory: savemat needs each variable in memory, so the file is written one variable at a
time (savemat on the same open file appends after the header): one column, 8 bytes x rows
(58 MB for 1 h at 0.5 ms), and savemat's copy of it while writing (so ~2 columns at peak),
plus one chunk of rows read to fill it
(:data:`MAT_CHUNK_ROWS`); the samples are read once per signal.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io

from flexarm_core import Config, RunResult
from flexarm_core.run.record import COLUMNS
from server.jsonsafe import json_safe
from server.records.export_source import RecordSource, from_result, from_run_dir, timeline
from server.textfiles import open_atomic

_FIELD = re.compile(r"[^A-Za-z0-9_]")
MAT_CHUNK_ROWS = 8192  # rows per read while a column is filled: 0.7 MB, small next to a column


def _field(name: str) -> str:
    """A MATLAB field name: letters, digits and underscores, starting with a letter."""
    out = _FIELD.sub("_", str(name))
    return out if out[:1].isalpha() else f"x{out}"


def _mat(value: Any) -> Any:
    """JSON-like data as savemat takes it: dicts -> structs, None -> [], lists of numbers -> rows."""
    if isinstance(value, dict):
        return {_field(k): _mat(v) for k, v in value.items()}
    if value is None:
        return np.empty((0, 0))
    if isinstance(value, list):
        if value and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return np.asarray(value, dtype=float)
        cell = np.empty((len(value), 1), dtype=object)
        for i, v in enumerate(value):
            cell[i, 0] = _mat(v)
        return cell
    return value


def _retunes(events: list[dict[str, Any]]) -> dict[str, Any]:
    """Every ``omega0_update``: vectors t, omega0 and one row of coefficients per retune."""
    ups = [e for e in events if e["type"] == "omega0_update" and "controller" in e]
    out: dict[str, Any] = {"t": np.array([float(e["t"]) for e in ups]),
                           "omega0": np.array([float(e["omega0"]) for e in ups])}
    for loop in ("outer", "inner"):
        for part in ("num", "den"):
            rows = [e["controller"][loop][part] for e in ups]
            out[f"{loop}_{part}"] = np.array(rows, dtype=float) if rows else np.empty((0, 0))
    return out


def write_mat(src: RecordSource, out_path: Path) -> None:
    """Write ``src`` as a .mat file at ``out_path`` (atomically), one variable at a time."""
    summary = json_safe(src.summary) if src.summary is not None else None
    events = timeline(src)
    structs = {
        "summary": _mat(summary) if summary is not None else np.empty((0, 0)),
        "controller": {
            "initial": _mat((summary or {}).get("controller_initial")),
            "updated": _mat((summary or {}).get("controller_updated")),
            "feedforward": _mat((summary or {}).get("feedforward")),
            "retunes": _retunes(events),
        },
        "params": _mat(json_safe(src.params)),
        "metadata": _mat(json_safe(src.metadata)),
        "events": _mat(json_safe(events)),
    }
    with open_atomic(out_path, "wb") as fh:
        for index, name in enumerate(COLUMNS):
            # one column in memory at a time; savemat appends to an open file after its header
            scipy.io.savemat(fh, {name: src.column(index, chunk_rows=MAT_CHUNK_ROWS)}, oned_as="column")
        for name, value in structs.items():
            scipy.io.savemat(fh, {name: value}, long_field_names=True, oned_as="row")


def export_mat(run_dir: Path, out_path: Path) -> None:
    """The record in ``run_dir`` as a .mat file at ``out_path``."""
    write_mat(from_run_dir(run_dir), out_path)


def result_to_mat(result: RunResult, out_path: Path, *, scenario: str | None = None, seed: int | None = None,
                  start_config: Config | None = None) -> None:
    """An offline run (``flexarm simulate --mat``) as a .mat file at ``out_path``."""
    write_mat(from_result(result, scenario=scenario, seed=seed, start_config=start_config), out_path)
