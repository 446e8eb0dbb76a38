"""What a tunable is: its key, kind, unit, range and text (:class:`ParamSpec`), and the error
that names a rejected one (:class:`ParamError`). The parameter groups declare their fields with
:func:`param`; :mod:`flexarm_core.config.params` builds :data:`~flexarm_core.config.params.PARAM_SPECS` from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

ParamKind = Literal["float", "int", "bool", "choice"]


class ParamError(ValueError):
    """A parameter key or value was rejected; ``key`` names it."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


@dataclass(frozen=True)
class ParamSpec:
    """Unit, range and meaning of one dotted parameter key."""

    key: str
    kind: ParamKind
    unit: str
    low: float | None
    high: float | None
    doc: str
    choices: tuple[str, ...] = ()
    optional: bool = False  # accepts "none" (feature off)
    detail: str = ""  # why the default, what was measured ("" when the one-line doc says it all)

    def describe_range(self) -> str:
        if self.kind == "bool":
            return "true or false"
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        text = f"[{self.low:g}, {self.high:g}] {self.unit}".rstrip()
        return text + (" or none" if self.optional else "")

    def parse(self, value: object) -> Any:
        """Check ``value`` (a string from the CLI or a JSON value) and return it typed."""
        if self.optional and (value is None or (isinstance(value, str) and value.lower() in {"none", "null", ""})):
            return None
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in {"true", "1", "yes", "on", "false", "0", "no", "off"}:
                return value.lower() in {"true", "1", "yes", "on"}
            raise ParamError(self.key, f"expected true or false, got {value!r}")
        if self.kind == "choice":
            if isinstance(value, str) and value in self.choices:
                return value
            raise ParamError(self.key, f"expected {self.describe_range()}, got {value!r}")
        if isinstance(value, bool):
            raise ParamError(self.key, f"expected a number in {self.describe_range()}, got {value!r}")
        try:
            number = float(value) if isinstance(value, (int, float, str)) else math.nan
        except ValueError:
            raise ParamError(self.key, f"expected a number in {self.describe_range()}, got {value!r}") from None
        except OverflowError:  # an int beyond float range (JSON allows 10**400)
            raise ParamError(self.key, f"too large: expected a number in {self.describe_range()}") from None
        if not math.isfinite(number):
            raise ParamError(self.key, f"must be a finite number in {self.describe_range()}, got {value!r}")
        assert self.low is not None and self.high is not None
        if not self.low <= number <= self.high:
            raise ParamError(self.key, f"{number:g} is outside the allowed range {self.describe_range()}")
        if self.kind == "int":
            if number != int(number):
                raise ParamError(self.key, f"expected a whole number in {self.describe_range()}, got {value!r}")
            return int(number)
        return number


def param(default: Any, unit: str, low: float | None, high: float | None, doc: str, **kw: Any) -> Any:
    """A dataclass field with its unit, range [low, high] (None: open) and text; ``choices=(...)``
    makes it a choice, ``optional=True`` allows None. ``doc`` is one line (``--set``'s help, the
    dashboard's hint); ``detail=...``, why the default and what was measured, goes only to
    docs/parameters.md (``scripts/parameters_doc.py``)."""
    return field(default=default, metadata={"unit": unit, "low": low, "high": high, "doc": doc, **kw})
