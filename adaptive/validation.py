"""Argument checks shared by every layer (``adaptive`` is the bottom one: ``freeflyer_env`` and
``agents`` import from it)."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["finite_nonnegative"]


def finite_nonnegative(value: Any, name: str, unit: str | None = None) -> float:
    """``value`` as a finite float ≥ 0; otherwise a ``ValueError`` naming ``name`` and the expected
    form (with ``unit`` in brackets when given)."""
    form = "a finite number >= 0" + (f" [{unit}]" if unit else "")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {form}, got {value!r}") from None
    if not (math.isfinite(x) and x >= 0.0):
        raise ValueError(f"{name}: expected {form}, got {value!r}")
    return x
