"""What two threads can gain on this machine at all: a compute-only Numba prange loop and a
memory-streaming one (s = 2 a + b over 40M doubles), each timed on 1 and 2 threads, alternating.
A pass of the step that gains about what the stream loop gains is bound by memory bandwidth,
not by serial code (bench/scaling.py times the step's passes; bench/RESULTS.md compares them).

    python bench/machine_scaling.py [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "2")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit, prange  # noqa: E402

STREAM_LENGTH = 40_000_000


@njit(parallel=True, cache=True)
def compute(n: int, k: int) -> np.ndarray:
    """k dependent multiply-adds per row: no memory traffic to speak of."""
    out = np.zeros(n)
    for i in prange(n):
        x = 1.0 + i * 1e-9
        for _ in range(k):
            x = x * 1.0000001 + 1e-9
        out[i] = x
    return out


@njit(parallel=True, cache=True)
def stream(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Three doubles moved per multiply-add: bound by memory bandwidth."""
    s = np.empty(a.shape[0])
    for i in prange(a.shape[0]):
        s[i] = a[i] * 2.0 + b[i]
    return s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    a, b = rng.random(STREAM_LENGTH), rng.random(STREAM_LENGTH)
    compute(1000, 10)
    stream(a, b)
    print(f"load {os.getloadavg()[0]:.2f}")
    for _ in range(args.rounds):
        for threads in (1, 2):
            numba.set_num_threads(threads)
            t0 = time.perf_counter()
            compute(2000, 200_000)
            t1 = time.perf_counter()
            for _ in range(5):
                stream(a, b)
            t2 = time.perf_counter()
            took = f"compute {t1 - t0:.3f} s, stream {t2 - t1:.3f} s"
            print(f"{threads} thread(s): {took}", flush=True)
    print(f"load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
