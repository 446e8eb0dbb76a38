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


def fmax(a: Any, b: Any) -> Any:
    """The larger of ``a`` and ``b``; ``a`` where ``b`` is NaN (Python's ``max(a, b)``, numpy's ``fmax``)."""
    return np.fmax(a, b) if (a.__class__ is np.ndarray or b.__class__ is np.ndarray) else (b if b > a else a)


def quotient(num: Any, den: Any) -> Any:
    """``num / den``, NaN where ``den`` is 0."""
    if den.__class__ is not np.ndarray:
        return num / den if den != 0.0 else math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den != 0.0, num / den, math.nan)


def reset(a: Any, members: Any, value: Any) -> Any:
    """``a`` with ``value`` for the ``members`` (a (B,) mask; True: one run's, or every member)."""
    if members.__class__ is np.ndarray:
        return np.where(members, value, a).astype(a.dtype) if a.__class__ is np.ndarray else np.where(members, value, a)
    if not members:
        return a
    return np.full_like(a, value) if a.__class__ is np.ndarray else value


def maximum(a: Any, b: Any) -> Any:
    """The larger of ``a`` and ``b``: numpy's ``maximum`` (NaN propagates) on arrays, Python's ``max`` on floats."""
    return np.maximum(a, b) if (a.__class__ is np.ndarray or b.__class__ is np.ndarray) else larger(a, b)


def larger(a: float, b: float) -> float:
    """Python's ``max(a, b)`` of two floats (``b`` where ``b > a``, else ``a``), at a third of the builtin's cost."""
    return b if b > a else a


def members(mask: Any) -> list[int]:
    """The members where ``mask`` holds, in order (one run: ``[0]`` or ``[]``): a record is built one member at a
    time."""
    if mask.__class__ is np.ndarray:
        return np.flatnonzero(mask).tolist()
    return [0] if mask else []


def at(x: Any, member: int) -> Any:
    """Member ``member``'s value of ``x`` as a Python scalar (one run: ``x`` itself)."""
    return x[member].item() if x.__class__ is np.ndarray else x


def put(a: Any, member: int, value: Any) -> Any:
    """``a`` with ``value`` for ``member``: an array set in place and returned, one run's value replaced."""
    if a.__class__ is np.ndarray:
        a[member] = value
        return a
    return value


def saturate(u: Any, limit: float) -> tuple[Any, Any]:
    """``u`` clipped to +/- ``limit``, and the saturation: +1.0/-1.0 where clipped high/low, else 0.0."""
    if u.__class__ is np.ndarray:
        hi, lo = u > limit, u < -limit
        return np.where(hi, limit, np.where(lo, -limit, u)), np.where(hi, 1.0, np.where(lo, -1.0, 0.0))
    if u > limit:
        return limit, 1.0
    if u < -limit:
        return -limit, -1.0
    return u, 0.0
