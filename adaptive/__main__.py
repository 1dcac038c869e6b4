"""``python -m adaptive LOG.csv ...``: the same command as ``freeflyer-estimate``
(docs/contracts.md#freeflyer-estimate)."""

import sys

from adaptive.cli import main

sys.exit(main())
