"""capilla's simulation: scene model, neighbour grid, kernels, boundaries, IISPH, time stepping."""

import os
import sys

# OpenMP threads that spin at the end of each parallel loop (GNU OpenMP's default) are ruinous on
# a shared machine: measured with bench/bake.py at load 12 on 2 cores, the 515-particle drop took
# 96 ms a step on 2 threads, 4.0 ms with passive waiting (workqueue 8.9 ms). Set before numba
# loads its OpenMP runtime (at the first parallel call); a user's choice is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# Numba's default layer here is TBB (Debian's libtbb12 comes with python3-openvdb), whose workers
# spin in sched_yield and stay about 10x slower after the cores were shared with another busy
# process (bench/contention.py). OpenMP and workqueue recover at once, so they come first unless
# the user chose a layer or an order. Set through the environment, read when numba is imported,
# so that importing baker stays cheap and worker processes inherit the choice.
if "NUMBA_THREADING_LAYER" not in os.environ and "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ:
    os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = "omp workqueue tbb"
    # A program that imported numba before baker has read the environment already (measured: it
    # then ran on TBB); numba reads the order from its config when it starts its threads.
    if "numba" in sys.modules:
        sys.modules["numba"].config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
