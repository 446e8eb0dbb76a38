"""A run as an MCAP file (the ``mcap`` package) that Foxglove and PlotJuggler plot as is.

Topics (JSON messages, each channel with a JSON schema, timestamps in ns since the run's start):

- ``/flexarm/signals``: one message per sample with every sampled signal (docs/records.md);
  non-finite values (an estimate not ready yet, the truth on hardware) are left out of the
  message rather than sent as null, so plots show a gap.
- ``/flexarm/events``: identification starts and failures, retunes with the controller's
  coefficients, residual mismatches, payload and parameter changes, emergency stops, the run's end.
- ``/flexarm/identifications``: one message per identification window, at its end.

Metadata records ``flexarm.run``, ``flexarm.params``, ``flexarm.summary`` (strings), and the
record's JSON files as attachments. One message per sample with all fields (rather than a
topic per signal) keeps the signals of a sample on one timestamp and lets PlotJuggler's JSON
parser make one series per field (``/flexarm/signals/theta_t``, ...) from a single channel.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from flexarm_core import Config, RunResult
from flexarm_core.events import EVENT_TYPES
from flexarm_core.run.record import COLUMNS
from server.jsonsafe import json_safe
from server.records.export_source import (
    RecordSource,
    from_result,
    from_run_dir,
    identifications,
    identifying_mask,
    timeline,
)
from server.textfiles import open_atomic

#: Sampled fields in message order, with (unit, meaning). ``identifying`` and ``estimate_ready``
#: are derived: the record keeps the estimate, not the estimator's status per sample.
SIGNAL_FIELDS: dict[str, tuple[str, str]] = {
    "t": ("s", "time since the run's start"),
    "theta_m": ("rad", "motor angle, measured"),
    "theta_t": ("rad", "tip angle computed from the sensors (eq 30)"),
    "theta_t_ref": ("rad", "tip reference theta_t*"),
    "theta_m_ref": ("rad", "motor reference theta_m* from the outer loop"),
    "u": ("V", "motor voltage written"),
    "gamma_coup": ("N m", "coupling torque, measured"),
    "omega0_estimate": ("rad/s", "omega0 estimate; absent while not ready"),
    "omega0_used": ("rad/s", "omega0 the controller uses"),
    "theta_t_true": ("rad", "true tip angle; simulation only"),
    "omega0_true": ("rad/s", "true omega0; simulation only"),
    "residual_ratio": ("1", "residual monitor's mismatch w_fit^2/omega0^2 - 1 where it judged; absent elsewhere"),
    "estimator_num": ("N m s^2", "algebraic estimator's numerator (c/n) F n_e while identifying; absent elsewhere"),
    "estimator_den": ("N m s^4", "its denominator F d_e (omega0^2 = num/den); absent elsewhere"),
    "identifying": ("1", "1 inside an identification window (from the summary), else 0"),
    "estimate_ready": ("1", "1 when omega0_estimate is finite, else 0"),
}
_DERIVED = ("identifying", "estimate_ready")
_INT_FIELDS = set(_DERIVED)
#: Rows per read: small, because each row becomes Python floats (~100 bytes each) while encoded.
MCAP_CHUNK_ROWS = 4096
TOPICS = ("/flexarm/signals", "/flexarm/events", "/flexarm/identifications")


def _signals_schema() -> dict[str, Any]:
    return {
        "title": "flexarm.Signals", "type": "object",
        "description": "One sample of the control loop (SI units).",
        "properties": {name: {"type": "integer" if name in _INT_FIELDS else "number",
                              "description": f"{doc} [{unit}]"} for name, (unit, doc) in SIGNAL_FIELDS.items()},
        "required": ["t", "theta_m", "theta_t", "theta_t_ref", "theta_m_ref", "u", "gamma_coup", "omega0_used",
                     *_DERIVED],
    }


_EVENTS_SCHEMA: dict[str, Any] = {
    "title": "flexarm.Event", "type": "object",
    "description": "Something that happened in the run at time t; fields depend on type (docs/records.md).",
    "properties": {
        "t": {"type": "number", "description": "run time [s]"},
        "type": {"type": "string", "enum": list(EVENT_TYPES)},
        "reason": {"type": ["string", "null"]},
        "omega0": {"type": "number", "description": "new omega0 in use [rad/s] (omega0_update)"},
        "ratio": {"type": "number", "description": "residual ratio that triggered (residual_mismatch) [1]"},
        "tip_mass": {"type": "number", "description": "new tip mass [kg] (payload_change)"},
        "changes": {"type": "object", "description": "dotted parameter keys and new values (param_change)"},
        "controller": {"type": "object", "description": "outer and inner transfer functions {num, den} "
                                                        "after the retune, descending powers of s"},
        "trigger": {"type": "string", "description": "what the divergence detector saw (loss_of_control)"},
        "response": {"type": "string", "description": "what the loop did about it (loss_of_control)"},
        "tip_error_rms": {"type": "number", "description": "over the detector's window [rad] (loss_of_control)"},
        "saturated_fraction": {"type": "number", "description": "over the detector's window [1] (loss_of_control)"},
        "status": {"type": "string", "description": "how the run ended (run_end)"},
        "fault_reason": {"type": ["string", "null"]},
    },
    "required": ["t", "type"],
}

_IDENT_SCHEMA: dict[str, Any] = {
    "title": "flexarm.Identification", "type": "object",
    "description": "One omega0 identification window, sent at its end.",
    "properties": {
        "t_start": {"type": "number", "description": "window start [s]"},
        "t_end": {"type": "number", "description": "window end [s]"},
        "ended_by": {"type": "string", "enum": ["update", "failure", "next", "run_end"]},
        "reason": {"type": "string", "description": "start, residual, command, hold or move"},
        "t_update": {"type": ["number", "null"], "description": "time the estimate was applied [s]"},
        "omega0_estimate": {"type": ["number", "null"], "description": "[rad/s]"},
        "accepted": {"type": "boolean"},
        "failure": {"type": ["string", "null"]},
        "omega0_true": {"type": ["number", "null"], "description": "[rad/s], simulation only"},
        "t_within_1pct": {"type": ["number", "null"], "description": "settling of the estimate [s]"},
    },
    "required": ["t_start", "t_end", "reason"],
}


def channel_schemas() -> dict[str, dict[str, Any]]:
    """Each topic's JSON schema: of the MCAP file and of the live Foxglove bridge (server/live)."""
    return dict(zip(TOPICS, (_signals_schema(), _EVENTS_SCHEMA, _IDENT_SCHEMA), strict=True))


def _ns(t: float) -> int:
    return round(t * 1e9)  # half to even, like np.rint for the samples


class SignalEncoder:
    """``%``-templates per pattern of present fields: a row's JSON with ``repr`` floats (exact round trip)."""

    def __init__(self) -> None:
        self.names = list(SIGNAL_FIELDS)
        self.weights = 1 << np.arange(len(self.names), dtype=np.int64)
        self._templates: dict[int, str] = {}

    def template(self, key: int) -> str:
        tmpl = self._templates.get(key)
        if tmpl is None:
            parts = [f'"{n}":{"%d" if n in _INT_FIELDS else "%r"}' for i, n in enumerate(self.names)
                     if key >> i & 1]
            tmpl = self._templates[key] = "{" + ",".join(parts) + "}"
        return tmpl

    def encode(self, chunk: np.ndarray) -> Iterator[bytes]:
        finite = np.isfinite(chunk)
        keys = (finite * self.weights).sum(axis=1).tolist()
        full = int(self.weights.sum())
        for key, values in zip(keys, chunk.tolist(), strict=True):
            if key == full:
                yield (self.template(key) % tuple(values)).encode()
            else:
                yield (self.template(key) % tuple(v for v, ok in zip(values, self._bits(key), strict=True) if ok)
                       ).encode()

    def _bits(self, key: int) -> list[bool]:
        return [bool(key >> i & 1) for i in range(len(self.names))]


def _strings(obj: dict[str, Any]) -> dict[str, str]:
    """An MCAP metadata map: strings as they are, everything else as JSON."""
    return {str(k): v if isinstance(v, str) else json.dumps(json_safe(v)) for k, v in obj.items()}


def write_mcap(src: RecordSource, out_path: Path) -> int:
    """Write ``src`` as MCAP to ``out_path`` (atomically: a temp file renamed); returns messages written."""
    with open_atomic(out_path, "wb") as fh:
        return _write(src, fh)


def _write(src: RecordSource, fh: Any) -> int:
    writer = Writer(fh, compression=CompressionType.ZSTD)
    writer.start(profile="", library="flexarm")
    channels = {}
    for topic, schema in channel_schemas().items():
        schema_id = writer.register_schema(name=schema["title"], encoding="jsonschema",
                                           data=json.dumps(schema).encode())
        channels[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)

    events = timeline(src)
    windows = identifications(src, events)
    pending = sorted(
        [(_ns(float(e["t"])), "/flexarm/events", e) for e in events]
        + [(_ns(float(w["t_end"])), "/flexarm/identifications", w) for w in windows],
        key=lambda item: item[0])
    seq = dict.fromkeys(TOPICS, 0)

    def emit(topic: str, ns: int, data: bytes) -> None:
        writer.add_message(channels[topic], log_time=ns, publish_time=ns, data=data, sequence=seq[topic])
        seq[topic] += 1

    encoder, at = SignalEncoder(), 0
    for chunk in src.rows(MCAP_CHUNK_ROWS):
        t = chunk[:, 0]
        extra = np.column_stack([identifying_mask(t, windows), np.isfinite(chunk[:, COLUMNS.index("omega0_estimate")])])
        full = np.hstack([chunk, extra])
        ns_list = np.rint(t * 1e9).astype(np.int64).tolist()
        for ns, data in zip(ns_list, encoder.encode(full), strict=True):
            while at < len(pending) and pending[at][0] <= ns:
                emit(pending[at][1], pending[at][0], json.dumps(json_safe(pending[at][2])).encode())
                at += 1
            emit("/flexarm/signals", ns, data)
    for ns, topic, payload in pending[at:]:
        emit(topic, ns, json.dumps(json_safe(payload)).encode())

    writer.add_metadata("flexarm.run", _strings(src.metadata))
    writer.add_metadata("flexarm.params", _strings({f"{g}.{k}": v for g, vals in src.params.items()
                                                     for k, v in (vals or {}).items()}))
    if src.summary is not None:
        writer.add_metadata("flexarm.summary", _strings({k: v for k, v in src.summary.items()
                                                          if not isinstance(v, (dict, list))}))
    for name, obj in (("metadata.json", src.metadata), ("params.json", src.params),
                      ("param_log.json", src.param_log), ("summary.json", src.summary)):
        if obj is not None:
            writer.add_attachment(create_time=0, log_time=0, name=name, media_type="application/json",
                                  data=json.dumps(json_safe(obj), indent=2).encode())
    writer.finish()
    return sum(seq.values())


def export_mcap(run_dir: Path, out_path: Path) -> int:
    """The record in ``run_dir`` as MCAP at ``out_path``; returns the number of messages."""
    return write_mcap(from_run_dir(run_dir), out_path)


def result_to_mcap(result: RunResult, out_path: Path, *, scenario: str | None = None, seed: int | None = None,
                  start_config: Config | None = None) -> int:
    """An offline run (``flexarm simulate --mcap``) as MCAP at ``out_path``."""
    return write_mcap(from_result(result, scenario=scenario, seed=seed, start_config=start_config), out_path)
