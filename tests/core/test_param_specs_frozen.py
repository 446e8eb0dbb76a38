"""The parameter definitions are fixed at import: no code can add a key or a choice to PARAM_SPECS
afterwards (what a key allows is what param_groups.py says, in every process, whatever it imported)."""

from __future__ import annotations

import dataclasses

import pytest

from flexarm_core import PARAM_SPECS
from flexarm_core.config import params
from flexarm_core.identify.methods import ESTIMATORS


def test_param_specs_cannot_be_changed_after_import() -> None:
    spec = PARAM_SPECS["estimator.method"]
    with pytest.raises(TypeError):
        PARAM_SPECS["estimator.method"] = dataclasses.replace(spec, choices=(*spec.choices, "other"))  # type: ignore[index]
    with pytest.raises(TypeError):
        del PARAM_SPECS["estimator.method"]  # type: ignore[attr-defined]
    assert not hasattr(params, "register_choice")


def test_the_estimator_choices_are_the_definitions_own() -> None:
    # the choices are declared with the field (param_groups.py), not registered by the estimators' module
    assert PARAM_SPECS["estimator.method"].choices == ("algebraic", "svf-ls")
    assert set(ESTIMATORS) == set(PARAM_SPECS["estimator.method"].choices)
