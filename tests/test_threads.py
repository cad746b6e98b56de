"""baker/threads.py: small frames step on one thread unless --threads fixed the count."""

from __future__ import annotations

import numba
import pytest

from baker.threads import ONE_THREAD_BELOW, StepThreads


@pytest.fixture
def restore_threads():
    before = numba.get_num_threads()
    yield
    numba.set_num_threads(before)


def test_automatic_count_is_one_for_small_frames_and_all_for_large(restore_threads):
    most = numba.config.NUMBA_NUM_THREADS
    auto = StepThreads()
    assert auto.for_particles(515) == 1 and numba.get_num_threads() == 1
    assert auto.for_particles(ONE_THREAD_BELOW) == most and numba.get_num_threads() == most
    assert auto.for_particles(ONE_THREAD_BELOW - 1) == 1  # an emitter's scene shrinks back


def test_requested_count_is_kept_for_every_frame_and_capped_by_numba(restore_threads):
    most = numba.config.NUMBA_NUM_THREADS
    fixed = StepThreads(2)
    assert fixed.for_particles(515) == min(2, most) == numba.get_num_threads()
    assert StepThreads(10 * most).for_particles(10**6) == most
