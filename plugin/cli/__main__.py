"""`python -m plugin.cli ARGS` runs the `capilla` command."""

import sys

from plugin.cli import main

sys.exit(main())
