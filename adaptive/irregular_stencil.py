"""Variable-step rows of the streaming stencil: the blocks of :class:`adaptive.stencil.Stencil` whose
intervals are not all of the nominal step (jitter, asynchronous command stamps).

The rows are those of :mod:`adaptive.irregular` (docs/irregular.md#variable-step-rows), evaluated
from what the stencil already holds: the products ``p(z)`` of each relative pose in its shift
register (so ``U(f) = A_U p(f)`` and ``V(f) = A_V p(f)`` are one matrix–vector product each, with
the polarised matrices of the uniform path) and, per pose interval ``j``, the two moments of the
held wrench ``first_j = ∫₀¹ u W du`` and ``rest_j = ∫₀¹ (1 − u) W du`` (docs/irregular.md#node-impulse;
a wrench held over the whole interval has ``first = rest = W/2``).

* DQVI at node k (steps ``h₀`` before, ``h₁`` after, ``ρ = (h₀ − h₁)/(h₀ + h₁)``):
  ``H̄ = (2/(h₀h₁)) [(U − V) + ρ (U + V)]``, ``T̄ = (1 + ρ) first_{k−1} + (1 − ρ) rest_k``.
* DQVI4 at node k: the four stencils of :data:`adaptive.irregular.DQVI4_STENCILS` combined with the
  step-ratio weights of :func:`adaptive.irregular.step_ratio_weights` (three conditions,
  minimum norm; docs/irregular.md#fourth-order-on-irregular-grids).  The weighted sum is collected
  per relative pose: ``H̄ = A_U (α_f p(f_k) + α_g p(g_k)) − A_V (β_f p(f_{k−1}) + β_g p(g_{k−2}))``
  and ``T̄`` is a linear combination of the moments of the four intervals.

At equal steps these equal the uniform rows up to rounding (the stencil uses its uniform matrices
there, bit for bit as before); the tests compare them with :mod:`adaptive.irregular` (1e-12).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["dqvi4_coefficients", "dqvi_coefficients", "min_norm_step_ratio_weights"]


def dqvi_coefficients(h0: float, h1: float) -> tuple[float, float, float, float]:
    """``(c_U, c_V, c_first, c_rest)`` of the variable-step DQVI row at a node with steps ``h0``
    before and ``h1`` after [s]: ``H̄ = c_U U(f_k) − c_V V(f_{k−1})`` and
    ``T̄ = c_first first_{k−1} + c_rest rest_k`` (docs/irregular.md#variable-step-rows)."""
    rho = (h0 - h1) / (h0 + h1)
    c = 2.0 / (h0 * h1)
    return c * (1.0 + rho), c * (1.0 - rho), 1.0 + rho, 1.0 - rho


def min_norm_step_ratio_weights(a: list[float], b: list[float]) -> list[float]:
    """Minimum-norm weights ``w`` (4) with ``Σ w = 1``, ``Σ w (b − a) = 0`` and
    ``Σ w (a² − ab + b²) = 0`` for the steps ``a`` (before) and ``b`` (after) of four stencils [s]:
    :func:`adaptive.irregular.step_ratio_weights` with three conditions, in scalar arithmetic
    (``w = Aᵀ (A Aᵀ)⁻¹ e₁`` on step ratios; the conditions are homogeneous)."""
    scale = 0.25 * (a[0] + b[0] + a[1] + b[1] + a[2] + b[2] + a[3] + b[3])
    x = [v / scale for v in a]
    y = [v / scale for v in b]
    r1 = [y[i] - x[i] for i in range(4)]
    r2 = [x[i] * x[i] - x[i] * y[i] + y[i] * y[i] for i in range(4)]
    # G = A Aᵀ with the rows [1, r1, r2]
    g00 = 4.0
    g01 = math.fsum(r1)
    g02 = math.fsum(r2)
    g11 = math.fsum(v * v for v in r1)
    g12 = math.fsum(r1[i] * r2[i] for i in range(4))
    g22 = math.fsum(v * v for v in r2)
    # first column of G⁻¹ (cofactors over the determinant)
    c0 = g11 * g22 - g12 * g12
    c1 = g02 * g12 - g01 * g22
    c2 = g01 * g12 - g02 * g11
    det = g00 * c0 + g01 * c1 + g02 * c2
    y0, y1, y2 = c0 / det, c1 / det, c2 / det
    return [y0 + y1 * r1[i] + y2 * r2[i] for i in range(4)]


def dqvi4_coefficients(
    h: list[float], intervals: list[tuple[list[float], list[float]]]
) -> tuple[float, float, float, float, FloatArray]:
    """Coefficients of the step-ratio DQVI4 row at node k from the steps ``h = [h_{k−2}, h_{k−1},
    h_k, h_{k+1}]`` [s] and the moments ``(first_j, rest_j)`` of those four intervals:
    ``(α_f, α_g, β_f, β_g, T̄)`` with ``H̄ = α_f U(f_k) + α_g U(g_k) − β_f V(f_{k−1}) − β_g V(g_{k−2})``.

    The stencils ``(−1, 1), (−2, 2), (−1, 2), (−2, 1)`` (offsets of the outer poses) have the steps
    ``a ∈ {h_{k−1}, h_{k−2} + h_{k−1}}`` before and ``b ∈ {h_k, h_k + h_{k+1}}`` after the node; each
    contributes ``w (2/(ab)) [(1 + ρ) U − (1 − ρ) V]`` and ``w [(1 + ρ) A_b + (1 − ρ) A_a]`` with
    the hat averages ``A_b``, ``A_a`` of its sides (docs/irregular.md#node-impulse).
    """
    hm2, hm1, hp0, hp1 = h
    A1, A2 = hm1, hm2 + hm1  # steps before the node: short, long
    B1, B2 = hp0, hp0 + hp1  # steps after
    aa = (A1, A2, A1, A2)
    bb = (B1, B2, B2, B1)
    w = min_norm_step_ratio_weights(list(aa), list(bb))
    af = ag = bf = bg = 0.0
    cb1 = cb2 = ca1 = ca2 = 0.0  # weights of the side averages A_b (short, long), A_a (short, long)
    for i in range(4):
        a, b = aa[i], bb[i]
        rho = (a - b) / (a + b)
        c = w[i] * 2.0 / (a * b)
        cu, cv, kb, ka = c * (1.0 + rho), c * (1.0 - rho), w[i] * (1.0 + rho), w[i] * (1.0 - rho)
        if i in (0, 2):
            bf += cv
            cb1 += kb
        else:
            bg += cv
            cb2 += kb
        if i in (0, 3):
            af += cu
            ca1 += ka
        else:
            ag += cu
            ca2 += ka
    (fm2, rm2), (fm1, rm1), (fp0, rp0), (fp1, rp1) = intervals
    # A_b short = first_{k−1}; long = (hm2/A2)² first_{k−2} + (hm1/A2)(first_{k−1} + (hm2/A2) rest_{k−1})
    # A_a short = rest_k; long = (hp0/B2)(rest_k + (hp1/B2) first_k) + (hp1/B2)² rest_{k+1}
    um2, um1 = hm2 / A2, hm1 / A2
    up0, up1 = hp0 / B2, hp1 / B2
    coef = np.array(
        [
            cb2 * um2 * um2,  # first_{k−2}
            0.0,  # rest_{k−2}
            cb1 + cb2 * um1,  # first_{k−1}
            cb2 * um1 * um2,  # rest_{k−1}
            ca2 * up0 * up1,  # first_k
            ca1 + ca2 * up0,  # rest_k
            0.0,  # first_{k+1}
            ca2 * up1 * up1,  # rest_{k+1}
        ]
    )
    moments = np.array([fm2, rm2, fm1, rm1, fp0, rp0, fp1, rp1])
    return af, ag, bf, bg, coef @ moments
