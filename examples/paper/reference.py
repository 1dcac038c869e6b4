"""The reference numbers the reproduction is compared with, read from ``reference.json``.

Two sources (their provenance is in the JSON file): the paper's Table I and the design reference
values recorded for this implementation.  The same file is read by
``tests/examples/test_reproduce_paper.py``, so the script and its test cannot disagree on them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = [
    "AGREEMENT_RTOL",
    "DESIGN_ABS_ERRORS",
    "DESIGN_DQVI4_NOISE_FREE_MAIN",
    "DESIGN_DQVI4_NOISY",
    "DESIGN_MIDPOINT_SPANS",
    "DESIGN_NOISE_X10_SET_II",
    "DESIGN_RATIOS",
    "DESIGN_RATIOS_NOISE_FREE",
    "DESIGN_SWEEP_SPANS",
    "PAPER_RATIOS",
    "REFERENCE_PATH",
    "TARGETS",
    "load_reference",
]

REFERENCE_PATH = Path(__file__).with_name("reference.json")

Triple = tuple[float, float, float]


def load_reference(path: Path = REFERENCE_PATH) -> dict[str, Any]:
    """The reference data as parsed JSON (lists, dicts, floats, None)."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def _triple(values: list[float]) -> Triple:
    if len(values) != 3:
        raise ValueError(f"reference: expected 3 group values (inertia, CoM, mass), got {values!r}")
    return (float(values[0]), float(values[1]), float(values[2]))


_DATA = load_reference()
_DESIGN = _DATA["design"]

#: The paper's Table I, accuracy FD / DQVI (inertia, CoM, mass); main: None (Fig. 5 text "≥ 10×").
PAPER_RATIOS: dict[str, Triple | None] = {
    name: None if v is None else _triple(v) for name, v in _DATA["paper"]["ratios"].items()
}
#: Ratio FD forward / DQVI, 10 seeds: (median, q25, q75) per group.
DESIGN_RATIOS: dict[str, tuple[Triple, Triple, Triple]] = {
    name: (_triple(v[0]), _triple(v[1]), _triple(v[2]))
    for name, v in _DESIGN["ratios_median_q25_q75"].items()
}
#: Noise-free ratio FD forward / DQVI per group.
DESIGN_RATIOS_NOISE_FREE: dict[str, Triple] = {
    name: _triple(v) for name, v in _DESIGN["ratios_noise_free"].items()
}
#: Median absolute errors with noise per method ("dqvi", "fd_forward").
DESIGN_ABS_ERRORS: dict[str, dict[str, Triple]] = {
    name: {m: _triple(v) for m, v in per.items()} for name, per in _DESIGN["abs_errors_median"].items()
}
#: Noise-free ratio spans FD forward / DQVI over the excitation sweep: group → (low, high).
DESIGN_SWEEP_SPANS: dict[str, tuple[float, float]] = {
    g: (float(a), float(b)) for g, (a, b) in _DESIGN["sweep_ratio_spans_noise_free"].items()
}
#: FD-midpoint / DQVI ratio spans over the four sets: group → (low, high).
DESIGN_MIDPOINT_SPANS: dict[str, tuple[float, float]] = {
    g: (float(a), float(b)) for g, (a, b) in _DESIGN["midpoint_ratio_spans"].items()
}
#: DQVI4 final errors with the paper's noise (median of 3 seeds, rows at even nodes only).
DESIGN_DQVI4_NOISY: dict[str, Triple] = {
    name: _triple(v) for name, v in _DESIGN["dqvi4_noisy_median_3_seeds_even_nodes"].items()
}
#: DQVI4 noise-free final errors on the main set.
DESIGN_DQVI4_NOISE_FREE_MAIN: Triple = _triple(_DESIGN["dqvi4_noise_free_main"])
#: Set (ii) with the noise × 10: FD forward / DQVI ratios.
DESIGN_NOISE_X10_SET_II: Triple = _triple(_DESIGN["noise_x10_set_ii_ratios"])
#: A reproduced number "agrees" with a design reference value within this relative difference.
AGREEMENT_RTOL: float = float(_DESIGN["agreement_rtol"])
#: Issue 4 targets of the beyond-the-paper runs (see the JSON file).
TARGETS: dict[str, Any] = _DATA["targets"]
