"""Reproduce the seed paper's Fig. 4 / Fig. 5 and Table I (Ekal & Ventura, ICRA 2020) with the
library's streaming estimator, beside the paper's numbers and the design reference values.

    python examples/reproduce_paper.py [--out DIR] [--seeds N] [--quick] [--docs DIR]

The work is done by the package ``examples/paper`` (one job per module, see its ``__init__``):
the experiments of docs/experiments.md on the four parameter sets, every estimate the online one
after every sample; the reference numbers are data (``examples/paper/reference.json``).  Besides
Table I it runs conditions the paper does not treat on data flown by ``FreeFlyer-v0``: pose
noise with ``smooth="auto"``, a payload grasp/release with ``detect_changes=True`` and false
detections in event-free runs.  ``--docs docs`` regenerates docs/table1.md and its figure.
"""

from __future__ import annotations

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:  # run as a script, examples/ is on the path already; imported, it is not
    sys.path.insert(0, _HERE)

from paper.cli import main  # noqa: E402
from paper.estimators import OnlineTrace, online_trace, parameter_errors  # noqa: E402
from paper.experiment import Config, SimulatedLog, simulate_log  # noqa: E402

__all__ = [
    "Config",
    "OnlineTrace",
    "SimulatedLog",
    "main",
    "online_trace",
    "parameter_errors",
    "simulate_log",
]

if __name__ == "__main__":
    sys.exit(main())
