"""How many threads a step uses: small scenes run on one.

A step is about twenty parallel regions, each with a thread hand-off of tens of microseconds, so a
scene whose whole step is a few milliseconds of work loses more to the hand-offs than a second
thread gains (bench/RESULTS.md, "Small drops"). Results are bitwise the same at every thread count
(docs/method.md), so this choice changes only speed.
"""

from __future__ import annotations

# Below this many fluid particles a step runs on one thread (bench/RESULTS.md, "Small drops").
ONE_THREAD_BELOW = 10_000


class StepThreads:
    """Numba's thread count for each frame: `requested` threads exactly when given (--threads),
    else every thread Numba may use, or one below ONE_THREAD_BELOW fluid particles."""

    def __init__(self, requested: int | None = None) -> None:
        import numba  # here, so that the CLI can read ONE_THREAD_BELOW without loading numba

        self.fixed = requested is not None
        most = numba.config.NUMBA_NUM_THREADS  # all cores, or NUMBA_NUM_THREADS
        self.limit = max(1, min(requested or most, most))
        numba.set_num_threads(self.limit)

    def for_particles(self, fluid_particles: int) -> int:
        import numba

        small = not self.fixed and fluid_particles < ONE_THREAD_BELOW
        threads = 1 if small else self.limit
        if numba.get_num_threads() != threads:
            numba.set_num_threads(threads)
        return threads
