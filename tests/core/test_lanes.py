"""The float forms in flexarm_core.lanes that stand in for a builtin on the single run's hot path."""

from __future__ import annotations

import math
import struct

from hypothesis import given
from hypothesis import strategies as st

from flexarm_core.lanes import larger, maximum


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


# every float, NaN, the infinities and both zeros included: the single run's rows must not change by a bit
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True))
def test_larger_is_builtin_max_bit_for_bit(a: float, b: float) -> None:
    # (max(0.0, -0.0) is 0.0 and max(-0.0, 0.0) is -0.0; max(NaN, 1.0) is NaN and max(1.0, NaN) is 1.0)
    assert _bits(larger(a, b)) == _bits(max(a, b))
    assert _bits(maximum(a, b)) == _bits(max(a, b))


def test_larger_keeps_max_order_on_ties_and_nan() -> None:
    assert math.copysign(1.0, larger(-0.0, 0.0)) == -1.0  # the first of equal values, as max
    assert math.isnan(larger(math.nan, 1.0))
    assert larger(1.0, math.nan) == 1.0
