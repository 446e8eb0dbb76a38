"""A simulated server run's price of not knowing omega0 (issue 13, simulation only).

The loop process computes the run's summary with a backend it was handed, so it cannot
replay the run's noise and leaves ``simulation_only.known_omega0`` empty; the loop must
not spend a period on a second simulation anyway. After the record is closed,
:class:`KnownRatios` replays the run on a thread of this (the API's) process with
:func:`flexarm_core.run.known_shadow.move_ratios`: the run's start parameters and seed with the
controller knowing the true omega0 (the simulated arm draws its sensor noise from the seed
alone, so the shadow sees the same noise), compared move by move with the recorded true
tip. The figures go into the record's own ``known_omega0.json`` (written once, atomically;
``GET /api/runs/{id}`` shows it as ``known_omega0``) and into ``/api/state``'s
``known_omega0`` while that run is the last one. ``summary.json`` is never touched: the
record's data and summary are final the moment its status says so, and a derived,
simulation-only figure arrives beside them. Hardware runs have no truth: nothing is
computed and the field stays absent.
"""

from __future__ import annotations

import copy
import logging
import queue
import threading
from typing import Any

from flexarm_core import ParamError, config_from_nested
from flexarm_core.run.known_shadow import move_ratios
from server.lab.state import FromRequest, KnownOmega0
from server.records.atomic import write_json_atomic
from server.records.store import RunStore

log = logging.getLogger(__name__)
FILE = "known_omega0.json"


def ratios_of_record(store: RunStore, run_id: str) -> KnownOmega0:
    """Replay ``run_id``'s known-omega0 shadow and write its figures to the record's :data:`FILE`.

    Returns the figures; ``unavailable`` says why there are none (no summary, no truth, shadow off
    by ``run.known_shadow_max = 0``, no valid known-omega0 controller). The file holds the same
    fields plus ``moves``: per judged move, its ``index``, ``known_true_rms_tip_error`` [rad] and
    ``ratio_to_known``.
    """
    result, moves = _replay(store, run_id)
    path = store.runs_dir / run_id
    if path.is_dir():  # the record was not deleted meanwhile
        write_json_atomic(path / FILE, {**result.model_dump(), "moves": moves})
    return result


def _replay(store: RunStore, run_id: str) -> tuple[KnownOmega0, list[dict[str, Any]]]:
    record = store.get(run_id)
    summary = record.get("summary")
    if not isinstance(summary, dict) or summary.get("simulation_only") is None:
        return KnownOmega0(run_id=run_id, status="unavailable",
                           unavailable="the run has no summary with the truth (not a simulated arm, or it was cut)"), []
    seed = summary.get("seed", record.get("seed"))
    try:
        config = config_from_nested(record["params"])
    except ParamError as err:
        return KnownOmega0(run_id=run_id, status="unavailable", unavailable=f"its parameters do not load: {err}"), []
    moves = copy.deepcopy(summary.get("moves") or [])  # the summary itself stays as recorded
    figures = move_ratios(store.columns(run_id), moves, config, int(seed)) if seed is not None else None
    if figures is None:
        why = ("run.known_shadow_max = 0 turns the replay off" if config.run.known_shadow_max <= 0.0
               else "no move was judged, or the run has no true omega0")
        return KnownOmega0(run_id=run_id, status="unavailable", unavailable=why), []
    per_move = [{"index": i, **{k: m["simulation_only"][k] for k in ("known_true_rms_tip_error", "ratio_to_known")}}
                for i, m in enumerate(moves) if "ratio_to_known" in m.get("simulation_only", {})]
    first, payload = figures["first_move_ratio_to_known"], figures["payload_move_ratio_to_known"]
    request = figures["first_move_from_request"]
    return KnownOmega0(run_id=run_id, status="done" if figures["unavailable"] is None else "unavailable",
                       first_move_ratio_to_known=first, payload_move_ratio_to_known=payload,
                       first_move_from_request=FromRequest(**request) if request is not None else None,
                       unavailable=figures["unavailable"]), per_move


class KnownRatios:
    """One thread that replays each closed simulated run's shadow, newest run's figures kept.

    :meth:`submit` only enqueues (the engine's pump thread calls it when a run ends); the
    replay holds no lock anything else takes, and the loop process never sees it.
    """

    def __init__(self, store: RunStore) -> None:
        self.store = store
        self._jobs: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._done = threading.Condition(self._lock)
        self._latest: KnownOmega0 | None = None
        self._thread = threading.Thread(target=self._work, name="known-omega0-shadow", daemon=True)
        self._thread.start()

    def submit(self, run_id: str) -> None:
        """Replay ``run_id`` (its record closed) after the runs submitted before it."""
        with self._lock:
            self._latest = KnownOmega0(run_id=run_id, status="computing")
        self._jobs.put(run_id)

    def latest(self, run_id: str | None) -> KnownOmega0 | None:
        """The figures of ``run_id`` if it is the newest run submitted, else None."""
        with self._lock:
            latest = self._latest
        return latest if latest is not None and run_id is not None and latest.run_id == run_id else None

    def wait(self, run_id: str, *, timeout_s: float) -> KnownOmega0 | None:
        """Block until ``run_id``'s figures are in (None on timeout or if a newer run replaced it)."""
        with self._done:
            self._done.wait_for(lambda: self._latest is None or self._latest.run_id != run_id
                                or self._latest.status != "computing", timeout=timeout_s)
            latest = self._latest
        return latest if latest is not None and latest.run_id == run_id and latest.status != "computing" else None

    def close(self) -> None:
        self._jobs.put(None)
        self._thread.join(10.0)

    def _work(self) -> None:
        while (run_id := self._jobs.get()) is not None:
            try:
                result = ratios_of_record(self.store, run_id)
            except Exception as exc:  # a figure for the record: it must not take the thread down
                log.warning("known-omega0 replay of %s failed: %s", run_id, exc)
                result = KnownOmega0(run_id=run_id, status="unavailable", unavailable=f"the replay failed: {exc}")
            with self._done:
                if self._latest is not None and self._latest.run_id == run_id:
                    self._latest = result
                self._done.notify_all()

    @staticmethod
    def wanted(summary: dict[str, Any] | None, *, backend: str) -> bool:
        """Whether a run that ended with ``summary`` on ``backend`` gets a replay: the simulated arm only."""
        return backend == "sim" and isinstance(summary, dict) and summary.get("simulation_only") is not None
