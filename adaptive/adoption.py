"""Adoption tests of the adaptive agent: is a candidate model better than the model in force?

The precision gate of :class:`~adaptive.adaptive_control.AdaptiveTrackingAgent` asks whether an
estimate is precise *by itself* (relative standard errors ≤ 5 %).  After a grasp the model in force
is the body without the payload, often half the new mass, and it costs more than a biased but
better estimate (docs/docking.md#better-than-the-model-in-force).  The test here asks the data
which of the two explains the fit's rows better.

For a least-squares fit with factors ``(R, z)`` and minimum ``rss``, the residual sum of squares
of the fit's rows at any π is ``S(π) = rss + ‖R(π − π̂)‖²`` (π̂ the fit).  The residual reduction
from the model in force ``π_m`` to a candidate ``π_c``, in units of the rows' noise variance
``s² = (c σ̂)²`` (σ̂² = rss/(n − 10), c the method's row-noise inflation, as in the standard errors),

    D = (S(π_m) − S(π_c)) / s² = (‖R(π_m − π̂)‖² − ‖R(π_c − π̂)‖²) / s²,

is at most ``‖R(π_m − π̂)‖² / s²``, which is χ²₁₀-distributed when the model in force is the true
body (Gaussian rows of that variance).  So ``D > χ²₁₀(1 − α)`` happens with probability at most
α under the model in force: a false switch once in 1/α tests, whatever the candidate.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from adaptive.results import EstimateResult

__all__ = ["BETTER_MODEL_LEVEL", "better_model_threshold", "residual_reduction"]

#: Default level α of the better-than-the-model test (a false switch once in 1000 tests, as the
#: inertia test of the agent).
BETTER_MODEL_LEVEL = 1e-3


def better_model_threshold(level: float = BETTER_MODEL_LEVEL, n_params: int = 10) -> float:
    """``χ²_n(1 − level)``: the threshold of :func:`residual_reduction` at that level (``n_params``
    the fit's parameters, 10 for π)."""
    level = float(level)
    if not 0.0 < level < 1.0:
        raise ValueError(f"level: expected a probability in (0, 1), got {level!r}")
    from scipy.stats import chi2

    return float(chi2.isf(level, n_params))


def residual_reduction(result: EstimateResult, model_pi: ArrayLike, candidate_pi: ArrayLike) -> float:
    """``D = (S(model) − S(candidate)) / s²``: how much better (positive) the candidate π explains
    the fit's rows than the model's π, in units of the rows' noise variance (module docstring).
    NaN without a least-squares fit from data with residual degrees of freedom (a result whose π
    came from the SDP, ``constraint_active``, is not the minimiser of ``S``)."""
    R, pi = result.R, result.pi
    if R is None or pi is None or result.constraint_active or result.n_rows <= 10 or not result.rss > 0.0:
        return math.nan
    s2 = result.noise_inflation**2 * result.rss / (result.n_rows - 10)
    dm = R.dot(np.asarray(model_pi, dtype=float) - pi)
    dc = R.dot(np.asarray(candidate_pi, dtype=float) - pi)
    return float((dm.dot(dm) - dc.dot(dc)) / s2)
