"""``python -m adaptive LOG.csv ...``: the same command as ``freeflyer-estimate`` (ARCHITECTURE.md §4.2)."""

import sys

from adaptive.cli import main

sys.exit(main())
