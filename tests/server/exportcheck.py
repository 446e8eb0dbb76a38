"""Independent readers of the exports (the ``mcap`` package's reader, ``scipy.io.loadmat``,
the CSV parsed with ``float``), shared by the export tests."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
from mcap.reader import make_reader

from flexarm_core import COLUMNS

TOPICS = {"/flexarm/signals", "/flexarm/events", "/flexarm/identifications"}


def csv_columns(text: str) -> dict[str, np.ndarray]:
    """The CSV's columns, each value parsed by ``float`` (repr round-trips: bit for bit)."""
    reader = csv.reader(io.StringIO(text))
    header = next(reader)
    assert tuple(header) == COLUMNS
    rows = [[float(v) for v in row] for row in reader]
    data = np.array(rows, dtype=float).reshape(-1, len(COLUMNS))
    return {name: data[:, i] for i, name in enumerate(COLUMNS)}


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal bit for bit (NaN == NaN, -0.0 != 0.0)."""
    a, b = np.ascontiguousarray(a, dtype="<f8"), np.ascontiguousarray(b, dtype="<f8")
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def read_mcap(path: Path) -> dict[str, Any]:
    """Every message of every channel, decoded with ``json.loads``; schemas and metadata too."""
    out: dict[str, Any] = {"messages": {}, "log_times": {}, "schemas": {}, "metadata": {}, "attachments": {}}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        out["counts"] = {summary.channels[cid].topic: n
                         for cid, n in summary.statistics.channel_message_counts.items()}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            out["schemas"][channel.topic] = json.loads(schema.data)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            assert message.publish_time == message.log_time
            out["messages"].setdefault(channel.topic, []).append(json.loads(message.data))
            out["log_times"].setdefault(channel.topic, []).append(message.log_time)
        for record in reader.iter_metadata():
            out["metadata"][record.name] = record.metadata
        for att in reader.iter_attachments():
            out["attachments"][att.name] = json.loads(att.data)
    return out


def check_signals_match(mcap: dict[str, Any], cols: dict[str, np.ndarray]) -> None:
    """/flexarm/signals has one message per row, in time order, with the record's values."""
    msgs = mcap["messages"]["/flexarm/signals"]
    n = cols["t"].size
    assert len(msgs) == n == mcap["counts"]["/flexarm/signals"]
    stamps = np.array(mcap["log_times"]["/flexarm/signals"])
    assert np.all(np.diff(stamps) > 0), "timestamps strictly increase"
    # ns since the start, rounded: |error| <= 0.5 ns plus the product's rounding (t*1e9 < 2**53 for t < 104 days)
    assert np.all(np.abs(stamps - cols["t"] * 1e9) <= 0.5 + 1e-6 * np.maximum(cols["t"], 1.0))
    for name in COLUMNS:
        got = np.array([m.get(name, math.nan) for m in msgs], dtype=float)  # absent = not finite in the record
        want = np.where(np.isfinite(cols[name]), cols[name], math.nan)
        assert same_bits(got, want), name
    ready = np.array([m["estimate_ready"] for m in msgs])
    assert np.array_equal(ready, np.isfinite(cols["omega0_estimate"]).astype(int))


def check_mat_matches(path: Path, cols: dict[str, np.ndarray]) -> dict[str, Any]:
    """Each signal variable equals the column bit for bit; returns what loadmat read."""
    mat = scipy.io.loadmat(path, simplify_cells=True)
    for name in COLUMNS:
        assert same_bits(np.asarray(mat[name], dtype=float).ravel(), cols[name]), name
    return mat
