"""Child processes that die with their parent: a killed `capilla mesh` leaves no worker meshing
frames it will never record, and a killed Dask worker leaves no wedge bake writing behind it."""

from __future__ import annotations

import os
import signal
import sys


def die_with_parent(parent: int) -> None:
    """Ask Linux to SIGKILL this process when its parent (pid `parent`) dies (PR_SET_PDEATHSIG);
    elsewhere nothing. If the parent is gone already, exit at once."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(137)
