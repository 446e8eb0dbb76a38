"""The suite's processes run OpenBLAS on one thread however pytest is started (tests/conftest.py), as
scripts/test.sh and the CLI run it: its thread pool made a run's plan 30x slower on two shared cores."""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numpy as np
import pytest


def _openblas() -> ctypes.CDLL | None:
    """numpy's own OpenBLAS (the wheel bundles it in numpy.libs), or None where numpy links another BLAS."""
    libs = Path(np.__file__).resolve().parent.parent / "numpy.libs"
    found = sorted(libs.glob("libscipy_openblas*.so*")) if libs.is_dir() else []
    return ctypes.CDLL(str(found[0])) if found else None


def test_openblas_runs_one_thread() -> None:
    assert os.environ.get("OPENBLAS_NUM_THREADS") == "1"
    lib = _openblas()
    if lib is None:
        pytest.skip("numpy does not bundle OpenBLAS here")
    names = ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_", "openblas_get_num_threads")
    getter = next((getattr(lib, name) for name in names if hasattr(lib, name)), None)
    if getter is None:
        pytest.skip("this OpenBLAS does not export its thread count")
    assert getter() == 1
