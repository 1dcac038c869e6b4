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
  per relative pose: ``H̄ = α_f U(f_k) + α_g U(g_k) − β_f V(f_{k−1}) − β_g V(g_{k−2})``, and ``T̄`` is
  a linear combination of the moments of the four intervals.

Every block is then ``M_s (c ∘ register)``: one constant matrix per method (unit coefficients on
the half blocks, identity on the held wrenches; rotated with the register ring like the uniform
matrices) times the register scaled segment by segment with the coefficients above, so the
variable-step block costs the uniform block's product plus the scalar coefficients.  Where a
command switches inside an interval (asynchronous streams) the wrench segments are scaled by 0 and
``T̄`` is formed from the moments instead.

At equal steps these equal the uniform rows up to rounding (the stencil uses its uniform matrices
there, bit for bit as before); the tests compare them with :mod:`adaptive.irregular` (1e-12).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["dqvi4_coefficients", "dqvi_coefficients"]


def dqvi_coefficients(h0: float, h1: float) -> tuple[float, float, float, float]:
    """``(c_V, c_U, m_b, m_a)`` of the variable-step DQVI row at a node with steps ``h0`` before and
    ``h1`` after [s] (docs/irregular.md#variable-step-rows): ``H̄ = c_U U(f_k) − c_V V(f_{k−1})``
    with ``c_U = 4/(h₁(h₀ + h₁))``, ``c_V = 4/(h₀(h₀ + h₁))``, and, for wrenches held over whole
    intervals, ``T̄ = m_b W_{k−1} + m_a W_k`` with ``m_b = h₀/(h₀ + h₁)``, ``m_a = h₁/(h₀ + h₁)``
    (in general ``T̄ = 2 m_b first_{k−1} + 2 m_a rest_k``)."""
    s = 1.0 / (h0 + h1)
    return 4.0 * s / h0, 4.0 * s / h1, h0 * s, h1 * s


def dqvi4_coefficients(
    hm2: float, hm1: float, hp0: float, hp1: float
) -> tuple[float, float, float, float, tuple[float, ...], tuple[float, ...]]:
    """Coefficients of the step-ratio DQVI4 row at node k from the steps ``h_{k−2}, h_{k−1}, h_k,
    h_{k+1}`` [s]: ``(β_f, β_g, α_f, α_g, mean, moments)`` with
    ``H̄ = α_f U(f_k) + α_g U(g_k) − β_f V(f_{k−1}) − β_g V(g_{k−2})``, ``T̄ = Σ_j mean_j W_j`` over the
    intervals k−2 … k+1 for held wrenches, and in general ``T̄ = Σ moments · [first_{k−2}, first_{k−1},
    rest_{k−1}, first_k, rest_k, rest_{k+1}]``.

    The stencils ``(−1, 1), (−2, 2), (−1, 2), (−2, 1)`` have the steps ``a ∈ {A₁, A₂}`` before and
    ``b ∈ {B₁, B₂}`` after the node (``A₁ = h_{k−1}``, ``A₂ = h_{k−2} + h_{k−1}``, ``B₁ = h_k``,
    ``B₂ = h_k + h_{k+1}``).  Their weights ``w`` are the minimum-norm solution of ``Σ w = 1``,
    ``Σ w (b − a) = 0``, ``Σ w (a² − ab + b²) = 0`` in step ratios
    (:func:`adaptive.irregular.step_ratio_weights` with three conditions, ``w = Aᵀ (A Aᵀ)⁻¹ e₁``).
    Stencil i contributes
    ``(4 q_i / b_i) U − (4 q_i / a_i) V`` and ``2 q_i (a_i A_b + b_i A_a)`` with ``q_i = w_i/(a_i + b_i)``
    and the hat averages ``A_b``, ``A_a`` of its sides (docs/irregular.md#node-impulse).
    """
    A1, A2, B1, B2 = hm1, hm2 + hm1, hp0, hp0 + hp1
    r = 2.0 / (A1 + A2 + B1 + B2)  # the conditions are homogeneous: step ratios
    x1, x2, y1, y2 = A1 * r, A2 * r, B1 * r, B2 * r
    u0, u1, u2, u3 = y1 - x1, y2 - x2, y2 - x1, y1 - x2
    xx1, xx2, yy1, yy2 = x1 * x1, x2 * x2, y1 * y1, y2 * y2
    v0 = xx1 - x1 * y1 + yy1
    v1 = xx2 - x2 * y2 + yy2
    v2 = xx1 - x1 * y2 + yy2
    v3 = xx2 - x2 * y1 + yy1
    g01 = u0 + u1 + u2 + u3
    g02 = v0 + v1 + v2 + v3
    g11 = u0 * u0 + u1 * u1 + u2 * u2 + u3 * u3
    g12 = u0 * v0 + u1 * v1 + u2 * v2 + u3 * v3
    g22 = v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3
    c0 = g11 * g22 - g12 * g12  # first column of (A Aᵀ)⁻¹ by cofactors
    c1 = g02 * g12 - g01 * g22
    c2 = g01 * g12 - g02 * g11
    d = 1.0 / (4.0 * c0 + g01 * c1 + g02 * c2)
    z0, z1, z2 = c0 * d, c1 * d, c2 * d
    q0 = (z0 + z1 * u0 + z2 * v0) / (A1 + B1)
    q1 = (z0 + z1 * u1 + z2 * v1) / (A2 + B2)
    q2 = (z0 + z1 * u2 + z2 * v2) / (A1 + B2)
    q3 = (z0 + z1 * u3 + z2 * v3) / (A2 + B1)
    bf, bg = 4.0 * (q0 + q2) / A1, 4.0 * (q1 + q3) / A2
    af, ag = 4.0 * (q0 + q3) / B1, 4.0 * (q1 + q2) / B2
    cb1, cb2 = 2.0 * A1 * (q0 + q2), 2.0 * A2 * (q1 + q3)  # weights of the side averages
    ca1, ca2 = 2.0 * B1 * (q0 + q3), 2.0 * B2 * (q1 + q2)
    # long sides: A_b = um2² first_{k−2} + um1 (first_{k−1} + um2 rest_{k−1}),
    #             A_a = up0 (rest_k + up1 first_k) + up1² rest_{k+1}
    um2, um1, up0, up1 = hm2 / A2, hm1 / A2, hp0 / B2, hp1 / B2
    moments = (
        cb2 * um2 * um2,  # first_{k−2}
        cb1 + cb2 * um1,  # first_{k−1}
        cb2 * um1 * um2,  # rest_{k−1}
        ca2 * up0 * up1,  # first_k
        ca1 + ca2 * up0,  # rest_k
        ca2 * up1 * up1,  # rest_{k+1}
    )
    mean = (
        0.5 * moments[0],
        0.5 * (moments[1] + moments[2]),
        0.5 * (moments[3] + moments[4]),
        0.5 * moments[5],
    )
    return bf, bg, af, ag, mean, moments
