"""Sampled signals of a run, kept in fixed-size chunks.

Columns (units): t [s], theta_m [rad, measured], theta_t [rad, computed from
the sensors by eq 30], theta_t_ref [rad], theta_m_ref [rad], u [V],
gamma_coup [N m, measured], omega0_estimate [rad/s, NaN while not ready],
omega0_used [rad/s, the controller's], theta_t_true [rad, simulation only,
else NaN], omega0_true [rad/s, simulation only, else NaN], residual_ratio [1,
the residual monitor's mismatch w_fit^2/omega0^2 - 1 where it judged, else NaN],
estimator_num [N m s^2] and estimator_den [N m s^4, the algebraic estimator's
omega0^2 = num/den: (c/n) F n_e and F d_e of eqs 11-16, while identifying, else
NaN; NaN throughout for svf-ls].
"""

from __future__ import annotations

import io
import math
from itertools import chain

import numpy as np

from flexarm_core.run.controller import StepSignals

COLUMNS: tuple[str, ...] = (
    "t",
    "theta_m",
    "theta_t",
    "theta_t_ref",
    "theta_m_ref",
    "u",
    "gamma_coup",
    "omega0_estimate",
    "omega0_used",
    "theta_t_true",
    "omega0_true",
    "residual_ratio",
    "estimator_num",
    "estimator_den",
)
#: rows per chunk (0.5 s at 2 ms). The period that fills a chunk turns its rows into an array: 256 rows
#: cost 0.15 ms on the loaded 2-core VM (4096 rows, the earlier size, cost 2.5-5 ms: a missed period of
#: the real-time loop every 8 s), while keeping rows as tuples until then keeps the per-period append cheap
CHUNK = 256
_NO_TRUTH = (math.nan, math.nan)


def row(s: StepSignals, truth: tuple[float, float] | None) -> tuple[float, ...]:
    """One sample as a row in :data:`COLUMNS` order; ``truth`` is (theta_t, omega0) or None (hardware)."""
    tt, wt = truth if truth is not None else _NO_TRUTH
    return (s.t, s.theta_m, s.theta_t, s.theta_t_ref, s.theta_m_ref, s.u, s.gamma_coup,
            s.omega0_estimate, s.omega0_used, tt, wt, s.residual_ratio, s.estimator_num,
            s.estimator_den)  # fmt: skip


class Recorder:
    """Appends one row per period; completed chunks are immutable (a writer may flush them)."""

    def __init__(self) -> None:
        self.chunks: list[np.ndarray] = []
        self._open: list[tuple[float, ...]] = []  # rows of the open chunk (tuples: cheaper than numpy rows)

    def __len__(self) -> int:
        return len(self.chunks) * CHUNK + len(self._open)

    def append(self, s: StepSignals, truth: tuple[float, float] | None) -> None:
        rows = self._open
        rows.append(row(s, truth))
        if len(rows) == CHUNK:
            self.chunks.append(_block(rows))
            self._open = []

    def rows(self, start: int = 0) -> np.ndarray:
        """All rows from ``start`` on, shape (n, len(COLUMNS))."""
        return np.concatenate([*self.chunks, _block(self._open)])[start:]

    def columns(self) -> dict[str, np.ndarray]:
        data = self.rows()
        return {name: data[:, i].copy() for i, name in enumerate(COLUMNS)}


def _block(rows: list[tuple[float, ...]]) -> np.ndarray:
    """``rows`` as an array (len(rows), len(COLUMNS)); np.fromiter over the flat values: half np.array's cost."""
    width = len(COLUMNS)
    return np.fromiter(chain.from_iterable(rows), float, len(rows) * width).reshape(len(rows), width)


def to_csv(columns: dict[str, np.ndarray]) -> str:
    """CSV text with a header and full float precision (``repr`` round-trips)."""
    out = io.StringIO()
    out.write(",".join(COLUMNS) + "\n")
    data = np.column_stack([columns[c] for c in COLUMNS]) if columns["t"].size else np.empty((0, len(COLUMNS)))
    for row in data.tolist():
        out.write(",".join(repr(v) for v in row) + "\n")
    return out.getvalue()
