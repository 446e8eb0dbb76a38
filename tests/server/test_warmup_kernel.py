"""The loop process's warm-up loads the compiled kernels (plant, fit, monitor, detector, join search), so no
run's first period pays numba's load."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROBE = """
import sys
from server.rt.warmup import warm_up
before = "numba" in sys.modules
warm_up(None, steps=8)
kernels = ("arm.plant_kernel", "control.join_kernel", "identify.fit_kernel", "identify.monitor_kernel",
           "supervise.loss_kernel")
print(before, all(f"flexarm_core.{name}" in sys.modules for name in kernels))
"""


def test_the_warm_up_imports_numba_and_the_kernel_before_the_first_period() -> None:
    # a fresh interpreter: what this test process imported before does not count
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]
