"""Operations that take a float (one run) or a (B,) array (a batch of runs) alike.

A block of the loop is written once over ``float | ndarray``: arithmetic, comparisons and
``&``/``|``/``^`` already work on both (``mask ^ True`` is "not mask"; a bool adds as 0 or 1);
what does not is here. On floats each is one type test and plain Python, no numpy call, so the
single run pays nothing for sharing the definition with the batch engine.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def select(cond: Any, a: Any, b: Any) -> Any:
    """``a`` where ``cond``, else ``b``."""
    return np.where(cond, a, b) if cond.__class__ is np.ndarray else (a if cond else b)


def any_of(mask: Any) -> bool:
    """Whether ``mask`` holds for any member."""
    return bool(mask.any()) if mask.__class__ is np.ndarray else bool(mask)


def sqrt(x: Any) -> Any:
    return np.sqrt(x) if x.__class__ is np.ndarray else math.sqrt(x)
