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
variable-step block costs the uniform block's product plus the scalar coefficients (DQVI4: only
the 120 register entries its block uses, :func:`adaptive.stencil_tables._compact_dqvi4`).  The
rows are multiplied by their residual-variance weight (docs/irregular.md#row-weights,
:mod:`adaptive.row_weights`), folded into the coefficients; it is exactly 1 at equal steps.  Where a
command switches inside an interval (asynchronous streams) the wrench segments are scaled by 0 and
``T̄`` is formed from the moments instead.

At equal steps these equal the uniform rows up to rounding (the stencil uses its uniform matrices
there, bit for bit as before); the tests compare them with :mod:`adaptive.irregular` (1e-12).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.row_weights import EQUAL_STEPS_DELTA
from adaptive.stencil_tables import _compact_dqvi4

FloatArray = NDArray[np.float64]

_COMPACT_DQVI4 = _compact_dqvi4()

__all__ = ["dqvi4_block", "dqvi4_coefficients", "dqvi_block", "dqvi_coefficients"]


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


def dqvi4_weights_fast(
    hm2: float, hm1: float, hp0: float, hp1: float
) -> tuple[float, float, float, float, float, float, float, float]:
    """:func:`dqvi4_coefficients` with fewer operations, for the stencil's hot path:
    ``(β_f, β_g, α_f, α_g, s₀₂, s₁₃, s₀₃, s₁₂)`` with ``s_ij = q_i + q_j`` (from which the node
    wrench's weights follow, see :func:`dqvi4_block`).  The same minimum-norm weights in the raw
    steps instead of step ratios (the conditions are homogeneous, so the solution is the same), with
    ``v = u² + ab`` for ``a² − ab + b²`` and ``Σu = 2 (u₀ + u₁)`` on the product grid; equal to
    :func:`dqvi4_coefficients` up to rounding (the tests compare them)."""
    A2, B2 = hm2 + hm1, hp0 + hp1
    u0, u1, u2, u3 = hp0 - hm1, B2 - A2, B2 - hm1, hp0 - A2
    w0, w1, w2, w3 = u0 * u0, u1 * u1, u2 * u2, u3 * u3
    v0, v1, v2, v3 = w0 + hm1 * hp0, w1 + A2 * B2, w2 + hm1 * B2, w3 + A2 * hp0
    g01 = 2.0 * (u0 + u1)
    g02 = v0 + v1 + v2 + v3
    g11 = w0 + w1 + w2 + w3
    g12 = u0 * v0 + u1 * v1 + u2 * v2 + u3 * v3
    g22 = v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3
    c0 = g11 * g22 - g12 * g12  # first column of (A Aᵀ)⁻¹ by cofactors, times det
    c1 = g02 * g12 - g01 * g22
    c2 = g01 * g12 - g02 * g11
    d = 1.0 / (4.0 * c0 + g01 * c1 + g02 * c2)
    z0, z1, z2 = c0 * d, c1 * d, c2 * d
    q0 = (z0 + z1 * u0 + z2 * v0) / (hm1 + hp0)
    q1 = (z0 + z1 * u1 + z2 * v1) / (A2 + B2)
    q2 = (z0 + z1 * u2 + z2 * v2) / (hm1 + B2)
    q3 = (z0 + z1 * u3 + z2 * v3) / (A2 + hp0)
    s02, s13, s03, s12 = q0 + q2, q1 + q3, q0 + q3, q1 + q2
    return 4.0 * s02 / hm1, 4.0 * s13 / A2, 4.0 * s03 / hp0, 4.0 * s12 / B2, s02, s13, s03, s12


# ---------------------------------------------------------------------- the stencil's variable-step blocks
# (functions of a :class:`adaptive.stencil.Stencil` ``st``: its times ring, wrench moments, register
# and unit matrices; they write ``st.block``)


def _moments(st: Any, k: int) -> tuple[float, list[float], list[float]]:
    """``(h_k, first_k, rest_k)`` of interval k of a command stream (docs/irregular.md#node-impulse)."""
    hist = st._history
    h, mean, first = hist[(k + 1) & 255] - hist[k & 255], st._means[k % 4], st._firsts[k % 4]
    if first is None:
        half = [0.5 * w for w in mean]
        return h, half, half
    return h, first, [m - f for m, f in zip(mean, first, strict=True)]


def _scaled_block(st: Any, j: int, coefficients: list[float]) -> None:
    """The stencil's block = ``M_s (c ∘ register)`` with the per-segment coefficients c (window order:
    oldest sample first, its segments in register order)."""
    scaled, coef, s = st._scaled, st._coef, j % st._n_slots
    coef[:] = coefficients
    np.multiply(st._register_flat, coef[st._spread[s]], out=scaled)
    st._M_unit[s].dot(scaled, out=st.block_flat)


def dqvi_block(st: Any, j: int) -> None:
    """Variable-step DQVI block at node k = j − 1 (:func:`dqvi_coefficients`, inlined), multiplied by
    its residual-variance weight (docs/irregular.md#row-weights; exactly 1 at equal steps)."""
    hist = st._history
    t1 = hist[(j - 1) & 255]
    h0, h1 = t1 - hist[(j - 2) & 255], hist[j & 255] - t1
    model = st.row_variance
    d = (h1 - h0) / st.h
    d2 = d * d if not -EQUAL_STEPS_DELTA <= d <= EQUAL_STEPS_DELTA else 0.0  # (step_difference)
    w = math.sqrt(model.mean_variance / (1.0 + model.lam * d2))
    ws = w / (h0 + h1)
    m_b, m_a = h0 * ws, h1 * ws  # w (h₀, h₁)/(h₀ + h₁)
    coef = st._coef
    firsts = st._firsts
    held = firsts[(j - 2) & 3] is None and firsts[(j - 1) & 3] is None
    # window: sample j − 1 holds [f_{k−1}, W_{k−1}], sample j holds [f_k, W_k]
    if held:
        coef[:] = [4.0 * ws / h0, m_b, 4.0 * ws / h1, m_a]
    else:
        coef[:] = [4.0 * ws / h0, 0.0, 4.0 * ws / h1, 0.0]
    s = j & 1
    np.multiply(st._register_flat, coef[st._spread[s]], out=st._scaled)
    st._M_unit[s].dot(st._scaled, out=st.block_flat)
    if not held:
        _, b_first, _ = _moments(st, j - 2)
        _, _, a_rest = _moments(st, j - 1)
        m_b, m_a = 2.0 * m_b, 2.0 * m_a
        st.block_T[:] = [m_b * x + m_a * y for x, y in zip(b_first, a_rest, strict=True)]
    seen = model.n_seen  # (RowVarianceModel.observe, inlined)
    model.n_seen = seen + 1
    if not seen % model.stride:
        model.keep(st.block, w, d2)


def dqvi4_block(st: Any, j: int) -> None:
    """Step-ratio DQVI4 block at node k = j − 2 (:func:`dqvi4_coefficients`, evaluated as
    :func:`dqvi4_weights_fast`), multiplied by its residual-variance weight (δ of the steps next
    to the node; docs/irregular.md#row-weights)."""
    f = st._firsts
    hist = st._history  # times of samples j − 4 … j (_HISTORY = 256)
    t2, t1 = hist[(j - 2) & 255], hist[(j - 1) & 255]
    hm2, hm1 = hist[(j - 3) & 255] - hist[(j - 4) & 255], t2 - hist[(j - 3) & 255]  # steps k−2, k−1
    hp0, hp1 = t1 - t2, hist[j & 255] - t1  # steps k, k+1
    bf, bg, af, ag, s02, s13, s03, s12 = dqvi4_weights_fast(hm2, hm1, hp0, hp1)
    A2, B2 = hm2 + hm1, hp0 + hp1
    # the node wrench: 2 q_i (a_i A_b + b_i A_a) summed over the stencils, per interval
    # (docs/irregular.md#node-impulse; A_b, A_a the hat averages of the sides)
    r13, r12 = s13 / A2, s12 / B2
    held = f[0] is None and f[1] is None and f[2] is None and f[3] is None
    if held:  # one wrench per interval: T̄ = Σ mean_j W_j
        m0 = r13 * hm2 * hm2
        m1 = hm1 * (s02 + r13 * (A2 + hm2))
        m2 = hp0 * (s03 + r12 * (B2 + hp1))
        m3 = r12 * hp1 * hp1
    else:
        m0 = m1 = m2 = m3 = 0.0
    # the used segments of the window (stencil_tables._DQVI4_USED): V(f_{k−1}), V(g_{k−2}), U(f_k),
    # U(g_k) and the wrenches W_{k−2} … W_{k+1}
    coef, s = st._coef, j & 3
    model = st.row_variance  # (None: unweighted, stencil.WEIGHTED_METHODS)
    w = d2 = 1.0
    if model is not None:
        d = (hp0 - hm1) / st.h
        d2 = d * d if not -EQUAL_STEPS_DELTA <= d <= EQUAL_STEPS_DELTA else 0.0
        w = math.sqrt(model.mean_variance / (1.0 + model.lam * d2))
        bf, bg, af, ag, m0, m1, m2, m3 = w * bf, w * bg, w * af, w * ag, w * m0, w * m1, w * m2, w * m3
    coef[:] = [bf, bg, af, ag, m0, m1, m2, m3]
    gather, expand, mats = _COMPACT_DQVI4
    np.multiply(st._register_flat.take(gather[s]), coef[expand], out=st._scaled)
    mats[s].dot(st._scaled, out=st.block_flat)
    if not held:
        moments = (
            2.0 * r13 * hm2 * hm2,  # first_{k−2}
            2.0 * hm1 * (s02 + s13),  # first_{k−1}
            2.0 * r13 * hm1 * hm2,  # rest_{k−1}
            2.0 * r12 * hp0 * hp1,  # first_k
            2.0 * hp0 * (s03 + s12),  # rest_k
            2.0 * r12 * hp1 * hp1,  # rest_{k+1}
        )
        parts = [_moments(st, i) for i in range(j - 4, j)]
        vectors = (parts[0][1], parts[1][1], parts[1][2], parts[2][1], parts[2][2], parts[3][2])
        T = [0.0] * 6
        for c, vec in zip(moments, vectors, strict=True):
            for n in range(6):
                T[n] += c * vec[n]
        st.block_T[:] = [w * x for x in T]
    if model is not None:
        seen = model.n_seen
        model.n_seen = seen + 1
        if not seen % model.stride:
            model.keep(st.block, w, d2)
