"""The ``KEY=VALUE`` text form of parameter overrides, as every ``--set`` option takes it.

One parser for the CLI's ``simulate``, ``sweep`` and ``rig`` and the benchmarks: the key is a
dotted :data:`flexarm_core.PARAM_SPECS` key, the value its text (checked, with the key's
allowed range, by :func:`flexarm_core.apply_overrides`).
"""

from __future__ import annotations

from collections.abc import Iterable


def parse_set(text: str) -> tuple[str, str]:
    """``"controller.omega0_initial=20"`` -> ``("controller.omega0_initial", "20")``, both stripped.

    Raises ValueError naming what was given when there is no ``=`` or no key.
    """
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"expected KEY=VALUE (a dotted parameter key: controller.omega0_initial=20), got {text!r}")
    return key.strip(), value.strip()


def parse_sets(items: Iterable[str]) -> dict[str, str]:
    """Several :func:`parse_set` items as one overrides mapping (a later key wins)."""
    return dict(parse_set(item) for item in items)
