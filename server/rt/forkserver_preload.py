"""What the fork server imports once (server.rt.parentage.LOOP_PRELOAD): the loop's and the seats' modules.

OpenBLAS's thread pool does not survive a fork: a forked child that multiplies matrices waits forever
for pool threads it does not have (a hang in ``exec_blas_async_wait``, found on the first forkserver
start). So the fork server loads BLAS with one thread, whatever the environment says: the loop's
matrices are 5x5 and server/cli.py sets the same for the whole server, for the same core's sake.
The arm's compiled step (flexarm_core.arm.plant_kernel: numba, compiled on import) is loaded here too, so a
loop or seat process forks with it in memory instead of loading it from numba's cache (~0.5 s) itself;
so are the estimator's link filter and running fit (fit_kernel), the residual monitor's and the
loss-of-control detector's (monitor_kernel, loss_kernel), and the re-plan's join search (join_kernel).
"""

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"  # before numpy and scipy load their BLAS

import flexarm_core.arm.plant_kernel
import flexarm_core.control.join_kernel
import flexarm_core.identify.fit_kernel
import flexarm_core.identify.monitor_kernel
import flexarm_core.supervise.loss_kernel  # noqa: F401
import server.rt.loop
import server.rt.seat_process  # noqa: F401
