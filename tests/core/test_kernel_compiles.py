"""What each compiled kernel compiles, and when: a cold numba cache's first single run compiled every entry
point of the four kernel modules at import (13-14 s of CPU at load 6 for a first ``simulate``), most of
them for a batch. What a single run calls is compiled at import, with its signature; what only a batch (or
a block built alone) calls is compiled at its first call, once: its callers pass it one type each (the
batch-only kernels' ``BATCH_SIGNATURE``, where a module gives one).

In a fresh process, so the signatures counted are the ones this process's calls compiled.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

_PROBE = """
import json
from numba.core import sigutils
from flexarm_core import apply_overrides, scenario_config, simulate
from flexarm_core.arm import plant_kernel
from flexarm_core.control import join_kernel
from flexarm_core.batch.sweep import grid_points, run_sweep
from flexarm_core.identify import fit_kernel, monitor_kernel
from flexarm_core.supervise import loss_kernel

MODULES = {"plant": plant_kernel, "join": join_kernel, "fit": fit_kernel, "monitor": monitor_kernel, "loss":
loss_kernel}
ENTRY_POINTS = ENTRY_POINTS_HERE

def compiled():
    out = {}
    for name in ENTRY_POINTS:
        m, n = name.split(".")
        count = len(getattr(MODULES[m], n).signatures)
        if count:
            out[name] = count
    return out

def as_declared():
    out = {}
    for m, mod in MODULES.items():
        if hasattr(mod, "BATCH_SIGNATURE"):
            kernel = mod.step_batch if hasattr(mod, "step_batch") else mod.judge_batch
            declared = sigutils.normalize_signature(mod.BATCH_SIGNATURE)[0]
            out[m] = [tuple(s) == tuple(declared) for s in kernel.signatures]
    return out

base = apply_overrides(scenario_config("payload-change"), {"run.duration": 3.0})
seen = {"import": compiled()}
simulate(base, seed=0)
seen["one run"] = compiled()
run_sweep(grid_points([10.0, 20.0], [9.0], [1.0], ["algebraic", "svf-ls"], range(2)), base=base, workers=1)
seen["batch"] = compiled()
seen["declared"] = as_declared()
print(json.dumps(seen))
"""

# the entry points Python calls (the helpers they call are compiled with them, or loaded with them from the
# cache, which leaves their own dispatchers empty: not counted)
ONE_RUN = {"plant.step": 1, "join.coefficients": 1, "join.shortest": 1, "fit.observe": 1, "fit.statistics": 1,
           "fit.energy_batch": 1, "monitor.judge": 1, "loss.step": 1}  # fmt: skip
BATCH = {"plant.step_batch": 1, "fit.observe_batch": 1, "fit.statistics_batch": 1, "monitor.judge_batch": 1,
         "loss.step_batch": 1}  # fmt: skip
ALONE = ["fit.link_batch", "fit.accumulate_batch", "fit.take_batch", "fit.skip_batch"]  # blocks built alone
_PROBE = _PROBE.replace("ENTRY_POINTS_HERE", repr([*ONE_RUN, *BATCH, *ALONE]))


def test_a_single_run_compiles_its_kernels_only_and_a_batch_each_of_its_once() -> None:
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": os.getcwd()}, cwd=os.getcwd())  # fmt: skip
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["import"] == ONE_RUN, seen["import"]
    assert seen["one run"] == ONE_RUN, seen["one run"]
    assert seen["batch"] == {**ONE_RUN, **BATCH}, seen["batch"]
    assert seen["declared"] == {"plant": [True], "monitor": [True], "loss": [True]}, seen["declared"]
