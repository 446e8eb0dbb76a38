"""What a batch returns: per-run figures (:data:`RUN_FIELDS`), and optionally every signal."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Per-run figures (B,) in BatchResult.runs. Times in s, omega0 in rad/s, errors in rad, relative errors unitless.
# status .. max_rel_dev_after_settle and the *_after_update/freeze figures describe the first identification
# (the summary's top level: the paper's experiment); the last block counts all of them.
RUN_FIELDS = (
    "seed", "tip_mass", "omega0_true", "omega0_initial", "torque_noise_std", "adapt", "method", "status",
    "omega0_estimate", "rel_error", "t_update", "accepted", "omega0_final", "t_within_1pct", "settled_at",
    "false_settle", "max_rel_dev_after_settle", "rms_tip_error", "rms_tip_error_after_update",
    "max_abs_tip_error_after_update", "rms_tip_error_after_freeze", "max_abs_tip_error_after_freeze",
    "max_abs_voltage", "saturated_fraction",
    "identifications", "reidentifications", "accepted_identifications", "failed_identifications",
    "omega0_true_final", "final_rel_error", "loss_episodes", "lost_at_end",
)  # fmt: skip
# identifications: how many started (the first at t = 0 included); reidentifications: how many the residual
# monitor started; omega0_true_final: the plant's omega0 at the end (after a payload change);
# final_rel_error: (omega0_final - omega0_true_final) / omega0_true_final, the error the arm ends the run on;
# loss_episodes, lost_at_end: the loss-of-control detector's (divergence.enabled), as the summary's loss_of_control.


@dataclass
class BatchResult:
    """``runs[name]`` (B,) for each of :data:`RUN_FIELDS`; ``columns[name]`` (B, n) per :data:`COLUMNS` if recorded.

    NaN marks a figure that does not apply (no estimate, no update...); ``method``
    and ``status`` are string arrays. ``identifications[i]`` and ``events[i]`` are run i's, as
    :func:`flexarm_core.simulate`'s summary lists them (``Identification.as_dict``, controller events), and
    ``loss_of_control[i]`` its summary's ``loss_of_control``.
    """

    runs: dict[str, np.ndarray]
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    identifications: list[list[dict[str, Any]]] = field(default_factory=list)
    events: list[list[dict[str, Any]]] = field(default_factory=list)
    loss_of_control: list[dict[str, Any] | None] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.runs["seed"].size)

    def rows(self) -> list[dict[str, object]]:
        """One dict per run (for CSV/JSON), NaN as None."""
        # a field's values at once (tolist: the values .item() gives, at a third of 320,000 calls' cost)
        columns = [self.runs[k].tolist() for k in RUN_FIELDS]
        return [
            {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in zip(RUN_FIELDS, values, strict=True)}
            for values in zip(*columns, strict=True)
        ]
