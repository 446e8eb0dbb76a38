"""Many closed-loop runs at once: numpy over the batch dimension.

``run_batch(configs, seeds)`` steps B runs of :class:`flexarm_core.RunSession`'s
loop together, identification, residual monitor, re-identification and payload
change included; each member's signals, identifications and events equal
``simulate(configs[i], seed=seeds[i])`` (see :mod:`flexarm_core.batch.loop` for
what the batch does not model).
"""

from flexarm_core.batch.loop import VARYING_KEYS, check_batch, run_batch
from flexarm_core.batch.result import RUN_FIELDS, BatchResult

__all__ = ["RUN_FIELDS", "VARYING_KEYS", "BatchResult", "check_batch", "run_batch"]
