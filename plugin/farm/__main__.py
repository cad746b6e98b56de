"""The child process of a wedge task: `python -m plugin.farm PARENT_PID ARGS...` runs the
`capilla` command ARGS and dies with PARENT_PID (the Dask worker that started it)."""

from __future__ import annotations

import sys

from baker.process import die_with_parent

if __name__ == "__main__":
    die_with_parent(int(sys.argv[1]))
    from plugin.cli import main

    sys.exit(main(sys.argv[2:]))
