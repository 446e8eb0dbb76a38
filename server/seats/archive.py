"""The instructor's archive of a class: every seat's records as .mat files in one zip.

One ``<seat id>[_<student>].mat`` per seat with its newest run, its earlier runs under
``earlier/`` with the run id added; each file is written by the ordinary record writer
(:func:`server.records.export_mat.write_mat`), with the seat's truth (``truth.json``: the hidden tip
mass, its omega0, the instructor's payload changes) in the ``metadata`` struct as ``truth``.
A seat without a run has no file; ``index.json`` lists every seat, its student and its files.
"""

from __future__ import annotations

import dataclasses
import json
import re
import tempfile
import zipfile
from pathlib import Path
from typing import Any

from server.records.atomic import read_json
from server.records.export_mat import write_mat
from server.records.export_source import from_run_dir
from server.seats.classroom import Classroom
from server.seats.seat import TRUTH_FILE

_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


def file_stem(seat_id: str, student: str | None) -> str:
    """``seat-03_Ada_Lovelace``: the seat, then its student's name in file-safe characters."""
    name = _UNSAFE.sub("_", student or "").strip("_")[:40]
    return f"{seat_id}_{name}" if name else seat_id


def write_archive(classroom: Classroom, out_path: Path) -> dict[str, Any]:
    """Write the class's zip at ``out_path``; returns its index (also stored as ``index.json``)."""
    index: list[dict[str, Any]] = []
    with zipfile.ZipFile(out_path, "w", compression=zipfile.ZIP_DEFLATED) as archive, \
            tempfile.TemporaryDirectory(prefix="flexarm-class-") as tmp:
        for seat in classroom.seats:
            stem = file_stem(seat.id, seat.student)
            files = []
            for position, run_id in enumerate(seat.store.ids()):  # newest first
                run_dir = seat.store.runs_dir / run_id
                source = from_run_dir(run_dir)
                truth_path = run_dir / TRUTH_FILE
                truth = read_json(truth_path) if truth_path.is_file() else None
                source = dataclasses.replace(source, metadata={**source.metadata, "truth": truth})
                name = f"{stem}.mat" if position == 0 else f"earlier/{stem}_{run_id}.mat"
                mat = Path(tmp) / "run.mat"
                write_mat(source, mat)
                archive.write(mat, name)
                files.append({"file": name, "run_id": run_id, "status": source.metadata.get("status"),
                              "samples": source.n_rows})
            index.append({"seat": seat.id, "student": seat.student, "tip_mass_kg": seat.tip_mass_kg, "files": files})
        archive.writestr("index.json", json.dumps({"class_seed": classroom.settings.class_seed, "seats": index},
                                                  indent=1))
    return {"seats": index}
