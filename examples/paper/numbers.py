"""Number formatting and summary statistics shared by the report, the checks and the figures."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["fmt_g", "fmt_median_iqr", "fmt_spans", "fmt_triple", "median_iqr", "rel_diff"]


def median_iqr(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Median, 25th and 75th percentile over the first axis (seeds)."""
    return np.median(x, axis=0), np.percentile(x, 25, axis=0), np.percentile(x, 75, axis=0)


def fmt_g(x: float) -> str:
    """Three significant digits, plain for 0.01 … 1000, else scientific."""
    if x == 0.0 or not math.isfinite(x):
        return f"{x:g}"
    return f"{x:.3g}" if 1e-2 <= abs(x) < 1e3 else f"{x:.2e}"


def fmt_median_iqr(med: float, lo: float, hi: float) -> str:
    """``median [q25, q75]``."""
    return f"{fmt_g(med)} [{fmt_g(lo)}, {fmt_g(hi)}]"


def fmt_triple(values: Iterable[float]) -> str:
    """Group values as ``a / b / c``."""
    return " / ".join(fmt_g(v) for v in values)


def fmt_spans(lo: Iterable[float], hi: Iterable[float]) -> str:
    """Per-group spans as ``lo–hi / lo–hi / lo–hi``."""
    return " / ".join(f"{fmt_g(a)}–{fmt_g(b)}" for a, b in zip(lo, hi, strict=True))


def rel_diff(ours: float, ref: float) -> float:
    """``|ours − ref| / |ref|``."""
    return abs(ours - ref) / abs(ref)
