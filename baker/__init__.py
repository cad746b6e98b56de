"""capilla's simulation: scene model, neighbour grid, kernels, boundaries, IISPH, time stepping."""

import os

# Numba's default layer here is TBB (Debian's libtbb12 comes with python3-openvdb), whose workers
# spin in sched_yield and stay about 10x slower after the cores were shared with another busy
# process (bench/contention.py). OpenMP and workqueue recover at once, so they come first unless
# the user chose a layer or an order.
if "NUMBA_THREADING_LAYER" not in os.environ and "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ:
    import numba

    numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
