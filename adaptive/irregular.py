"""DQVI rows on irregular time grids: variable steps, commands with their own stamps, gaps.

The batch counterpart of :mod:`adaptive.regressors` for logs whose pose samples come at arbitrary
increasing times ``t`` (N,) and whose command is a piecewise-constant wrench with its own
breakpoints ``command_t`` (M,): command i holds on ``[command_t[i], command_t[i+1])`` (the last one
until ``command_end``, or to the end of the log).  A synchronous log passes ``command_t = t``.
Derivation and checks: docs/irregular.md.  Frames, orderings and units as in
:mod:`adaptive.regressors` (docs/conventions.md#frames-and-orderings): poses ``[p_I, q_IB]``,
wrenches ``[τ_B; F_B]``, ``π`` as in docs/conventions.md#parameter-vector.

Times are seconds, best relative to the first sample: every formula uses differences of ``t``
only, and absolute clocks (~1e9 s) lose digits in float64 (docs/irregular.md#variable-step-rows).

* :func:`interval_wrench_moments` → per pose interval the mean and the first moment of the held
  wrench (exact for any placement of the command switches, docs/irregular.md#node-impulse).
* :func:`variable_step_rows` → the row of any stencil ``(before, node, after)`` of pose indices:
  ``H̄ = (2/(h_b h_a)) [(U − V) + ρ (U + V)]``, ``T̄ = (A_b + A_a) + ρ (A_b − A_a)``,
  ``ρ = (h_b − h_a)/(h_b + h_a)`` (docs/irregular.md#variable-step-rows).
* :func:`dqvi_regressor_irregular` → variable-step DQVI rows at every node whose stencil is valid;
  identical to :func:`adaptive.regressors.dqvi_regressor` when the steps are equal.
* :func:`step_ratio_weights` and :func:`dqvi4_regressor_irregular` → fourth-order rows from four
  stencils of the same node with weights from the local steps
  (docs/irregular.md#fourth-order-on-irregular-grids).
* :func:`valid_intervals` → which pose intervals may carry a row (known wrench, no gap).

All return :class:`adaptive.regressors.RegressorRows` ``(H (K, 6, 10), T (K, 6), nodes (K,))``;
``nodes`` are the pose indices of the rows formed, so callers can tell which were skipped.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.regressors import (
    RegressorRows,
    _check_poses,
    _check_rows_array,
    _relative_parts,
    dqvi_half_blocks,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "DQVI4_STENCILS",
    "WrenchMoments",
    "dqvi4_regressor_irregular",
    "dqvi_regressor_irregular",
    "interval_wrench_moments",
    "step_ratio_weights",
    "valid_intervals",
    "variable_step_rows",
]

#: The four stencils ``(before, after)`` (offsets of the outer poses from the node) that
#: :func:`dqvi4_regressor_irregular` combines: the DQVI stencil, the wide one and the two mixed ones.
DQVI4_STENCILS: tuple[tuple[int, int], ...] = ((-1, 1), (-2, 2), (-1, 2), (-2, 1))


class WrenchMoments(NamedTuple):
    """The held wrench over each pose interval ``[t_j, t_{j+1}]`` (docs/irregular.md#node-impulse),
    shapes (N−1, 6) and (N−1,).

    With ``u = (t − t_j)/h_j ∈ [0, 1]``: ``mean = ∫₀¹ W du`` and ``first = ∫₀¹ u W du``; so
    ``∫ g(t) W(t) dt = h_j [g(t_j) (mean − first) + g(t_{j+1}) first]`` for any g linear on the
    interval.  ``known`` is False where part of the interval lies before the first command or after
    ``command_end`` (the wrench is unknown there; the moments count it as zero).
    """

    mean: FloatArray
    first: FloatArray
    known: BoolArray


# ---------------------------------------------------------------------------------- validation
def _check_times(t: ArrayLike, name: str, min_len: int) -> FloatArray:
    """1-D, finite, strictly increasing times [s]."""
    T = np.asarray(t, dtype=float)
    if T.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array of times in s, got shape {T.shape}")
    if len(T) < min_len:
        raise ValueError(f"{name}: expected at least {min_len} times, got {len(T)}")
    if not np.all(np.isfinite(T)):
        bad = int(np.argmax(~np.isfinite(T)))
        raise ValueError(f"{name}: non-finite time at index {bad}")
    steps = np.diff(T)
    if np.any(steps <= 0.0):
        bad = int(np.argmax(steps <= 0.0))
        raise ValueError(
            f"{name}: expected strictly increasing times, got {T[bad + 1]!r} after {T[bad]!r} "
            f"at index {bad + 1}"
        )
    return T


def _check_optional_time(value: float | None, name: str, what: str) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {what} or None, got {value!r}") from None
    if math.isnan(v):
        raise ValueError(f"{name}: expected {what} or None, got {value!r}")
    return v


def _check_commands(
    t: FloatArray, command_t: ArrayLike | None, command_wrenches: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    W = _check_rows_array(command_wrenches, "command_wrenches", None, "[tx, ty, tz, fx, fy, fz] (held)")
    if command_t is None:
        if len(W) not in (len(t) - 1, len(t)):
            raise ValueError(
                f"command_wrenches: expected {len(t) - 1} or {len(t)} rows (one per pose sample) "
                f"when command_t is None, got {len(W)}"
            )
        return t[: len(W)], W
    C = _check_times(command_t, "command_t", 1)
    if len(C) != len(W):
        raise ValueError(f"command_wrenches: expected {len(C)} rows (one per command_t), got {len(W)}")
    return C, W


# ------------------------------------------------------------------------------ node impulse
def interval_wrench_moments(
    t: ArrayLike,
    command_t: ArrayLike | None,
    command_wrenches: ArrayLike,
    command_end: float | None = None,
) -> WrenchMoments:
    """Mean and first moment of the held wrench on each pose interval (docs/irregular.md#node-impulse).

    ``t`` (N,) pose times [s]; ``command_t`` (M,) command stamps [s] (None: the pose times, one
    command per pose row) and ``command_wrenches`` (M, 6) ``[τ_B; F_B]``, command i held on
    ``[command_t[i], command_t[i+1])``, the last one until ``command_end`` [s] (None: to the end).
    The wrench is constant between consecutive breakpoints of the merged time axis, so the midpoint
    rule on each of those pieces is exact.  An interval with a single piece gets ``mean = W`` and
    ``first = W/2`` exactly.
    """
    T = _check_times(t, "t", 2)
    C, W = _check_commands(T, command_t, command_wrenches)
    end = _check_optional_time(command_end, "command_end", "a time in s")
    breaks = np.union1d(T, C)
    breaks = breaks[(breaks >= T[0]) & (breaks <= T[-1])]
    a, b = breaks[:-1], breaks[1:]
    j = np.searchsorted(T, a, side="right") - 1  # pose interval of each piece
    i = np.searchsorted(C, a, side="right") - 1  # command active on each piece (−1: none yet)
    h = np.diff(T)
    ua = (a - T[j]) / h[j]
    ub = (b - T[j]) / h[j]
    known = i >= 0
    if end is not None:
        known &= b <= end
    Wp = np.where(known[:, None], W[np.maximum(i, 0)], 0.0)
    starts = np.searchsorted(j, np.arange(len(h)))  # every pose interval holds at least one piece
    mean = np.add.reduceat((ub - ua)[:, None] * Wp, starts, axis=0)
    first = np.add.reduceat((0.5 * (ub * ub - ua * ua))[:, None] * Wp, starts, axis=0)
    return WrenchMoments(mean, first, np.logical_and.reduceat(known, starts))


def valid_intervals(t: ArrayLike, moments: WrenchMoments, max_step: float | None = None) -> BoolArray:
    """(N−1,) True where a pose interval may carry rows: its wrench is known and, when ``max_step``
    [s] is given, it is not longer than ``max_step`` (longer intervals are gaps: an outage, or a
    missing row whose command is unknown; docs/irregular.md#variable-step-rows)."""
    T = _check_times(t, "t", 2)
    limit = _check_optional_time(max_step, "max_step", "a positive step in s")
    if limit is not None and not limit > 0.0:
        raise ValueError(f"max_step: expected a positive step in s or None, got {max_step!r}")
    ok = np.asarray(moments.known, dtype=bool).copy()
    if len(ok) != len(T) - 1:
        raise ValueError(f"moments: expected {len(T) - 1} intervals to match t, got {len(ok)}")
    if limit is not None:
        ok &= np.diff(T) <= limit
    return ok


# ------------------------------------------------------------------------------------- rows
def _side_average(
    T: FloatArray, moments: WrenchMoments, lo: IntArray, hi: IntArray, rising: bool
) -> FloatArray:
    """``(1/H) ∫ hat W dt`` over ``[t_lo, t_hi]`` (H = t_hi − t_lo) for the hat rising from 0 at
    t_lo to 1 at t_hi (``rising``) or falling from 1 to 0; (K, 6)."""
    H = T[hi] - T[lo]
    out = np.zeros((len(lo), 6))
    rest = moments.mean - moments.first
    for off in range(int(np.max(hi - lo)) if len(lo) else 0):
        j = lo + off
        inside = j < hi
        js = np.where(inside, j, 0)
        if rising:
            g0, g1 = (T[js] - T[lo]) / H, (T[js + 1] - T[lo]) / H
        else:
            g0, g1 = (T[hi] - T[js]) / H, (T[hi] - T[js + 1]) / H
        w = (T[js + 1] - T[js]) / H
        part = w[:, None] * (g0[:, None] * rest[js] + g1[:, None] * moments.first[js])
        out += np.where(inside[:, None], part, 0.0)
    return out


def _rows(
    T: FloatArray, P: FloatArray, moments: WrenchMoments, kb: IntArray, kn: IntArray, ka: IntArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`variable_step_rows` on validated inputs."""
    hb = T[kn] - T[kb]
    ha = T[ka] - T[kn]
    rho = (hb - ha) / (hb + ha)
    U, _ = dqvi_half_blocks(*_relative_parts(P[kn], P[ka]))
    _, V = dqvi_half_blocks(*_relative_parts(P[kb], P[kn]))
    H = (2.0 / (hb * ha))[:, None, None] * ((U - V) + rho[:, None, None] * (U + V))
    Ab = _side_average(T, moments, kb, kn, rising=True)
    Aa = _side_average(T, moments, kn, ka, rising=False)
    return H, (Ab + Aa) + rho[:, None] * (Ab - Aa)


def variable_step_rows(
    t: ArrayLike,
    poses: ArrayLike,
    moments: WrenchMoments,
    before: ArrayLike,
    node: ArrayLike,
    after: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """The DEL rows (wrench units) at pose ``node`` from the poses ``before`` and ``after`` it
    (index arrays (K,), ``before < node < after``), docs/irregular.md#variable-step-rows.

    With ``h_b = t_node − t_before``, ``h_a = t_after − t_node``, ``ρ = (h_b − h_a)/(h_b + h_a)``,
    ``U = U(f_after)``, ``V = V(f_before)`` (:func:`adaptive.regressors.dqvi_half_blocks` of the
    relative poses ``p_node* ⊗ p_after`` and ``p_before* ⊗ p_node``):

        H̄ = (2/(h_b h_a)) [(U − V) + ρ (U + V)],     T̄ = (A_b + A_a) + ρ (A_b − A_a),

    ``A_b``, ``A_a`` the hat-weighted averages of the wrench before and after the node
    (``moments`` from :func:`interval_wrench_moments`).  This is ``[(4/h_a) U − (4/h_b) V]/(h_b + h_a)``
    and ``F/((h_b + h_a)/2)``, F the hat impulse, written so that equal steps give the uniform row
    bit for bit.  No validity check: see :func:`dqvi_regressor_irregular`.  Returns ``H̄``
    (K, 6, 10), ``T̄`` (K, 6).
    """
    T = _check_times(t, "t", 3)
    P = _check_poses(poses, 3)
    if len(P) != len(T):
        raise ValueError(f"poses: expected {len(T)} rows to match t, got {len(P)}")
    if len(moments.known) != len(T) - 1:
        raise ValueError(f"moments: expected {len(T) - 1} intervals to match t, got {len(moments.known)}")
    kb, kn, ka = (np.asarray(x, dtype=np.int64) for x in (before, node, after))
    if not (kb.shape == kn.shape == ka.shape and kb.ndim == 1):
        raise ValueError(
            "before, node, after: expected 1-D index arrays of one shape, "
            f"got {kb.shape}, {kn.shape}, {ka.shape}"
        )
    if len(kn) and not (np.all(kb < kn) and np.all(kn < ka) and kb.min() >= 0 and ka.max() < len(T)):
        raise ValueError(f"before, node, after: expected 0 <= before < node < after < {len(T)}")
    return _rows(T, P, moments, kb, kn, ka)


def _stencil_ok(ok: BoolArray, lo: IntArray, hi: IntArray) -> BoolArray:
    """True where every interval ``lo … hi−1`` is valid (cumulative count of bad intervals)."""
    bad = np.concatenate([[0], np.cumsum(~ok)])
    return bad[hi] - bad[lo] == 0


def _valid_nodes(
    t: ArrayLike,
    poses: ArrayLike,
    command_t: ArrayLike | None,
    command_wrenches: ArrayLike,
    command_end: float | None,
    max_step: float | None,
    reach: int,
) -> tuple[FloatArray, FloatArray, WrenchMoments, IntArray]:
    """The checked log of the batch regressors and the pose nodes ``k`` whose stencil
    ``[t_{k−reach}, t_{k+reach}]`` has a known wrench and no gap."""
    T = _check_times(t, "t", 2 * reach + 1)
    P = _check_poses(poses, 2 * reach + 1)
    if len(P) != len(T):
        raise ValueError(f"poses: expected {len(T)} rows to match t, got {len(P)}")
    moments = interval_wrench_moments(T, command_t, command_wrenches, command_end)
    ok = valid_intervals(T, moments, max_step)
    k = np.arange(reach, len(T) - reach)
    return T, P, moments, k[_stencil_ok(ok, k - reach, k + reach)]


def dqvi_regressor_irregular(
    t: ArrayLike,
    poses: ArrayLike,
    command_t: ArrayLike | None,
    command_wrenches: ArrayLike,
    *,
    max_step: float | None = None,
    command_end: float | None = None,
) -> RegressorRows:
    """Variable-step DQVI rows (docs/irregular.md#variable-step-rows) at every pose node
    ``k = 1 … N−2`` whose stencil ``[t_{k−1}, t_{k+1}]`` has a known wrench and no gap.

    ``t`` (N ≥ 3,) increasing pose times [s]; ``poses`` (N, 7) ``[p_I, q_IB]``; ``command_t`` (M,)
    increasing command stamps [s], or None for a synchronous log (one wrench per pose row, (N−1 or
    N, 6)); ``command_wrenches`` (M, 6) ``[τ_B; F_B]``, each held until the next command (the last
    until ``command_end`` [s], None: to the end).  ``max_step`` [s]: intervals longer than this are
    gaps and no row touches them (None: no limit).  At equal steps the rows equal
    :func:`adaptive.regressors.dqvi_regressor`'s.  Returns the rows formed and their ``nodes``.
    """
    T, P, moments, k = _valid_nodes(t, poses, command_t, command_wrenches, command_end, max_step, 1)
    H, Tbar = _rows(T, P, moments, k - 1, k, k + 1)
    return RegressorRows(H, Tbar, k)


# ---------------------------------------------------------------------- fourth order
def step_ratio_weights(before: ArrayLike, after: ArrayLike, n_conditions: int = 3) -> FloatArray:
    """Weights ``w`` (K, R) of R rows at one node that cancel the leading error terms
    (docs/irregular.md#fourth-order-on-irregular-grids).

    ``before``, ``after`` (K, R): the steps ``(a, b)`` of each row's stencil [s].  The residual of a
    variable-step row is ``2 d₂ (b − a) + 2 d₃ (a² − ab + b²) + 2 d₄ (b − a)(a² + b²) + O(h⁴)`` with
    ``d_n`` functions of the node only, so the conditions are ``Σ w = 1`` and, in turn, ``Σ w (b − a)``,
    ``Σ w (a² − ab + b²)``, ``Σ w (b − a)(a² + b²)`` = 0; ``n_conditions`` (2 … 4) keeps the first
    ones.  Returns the minimum-norm solution (least squares where the conditions cannot all be met:
    on the four stencils of :data:`DQVI4_STENCILS` the fourth depends on the first three, so ask
    for at most 3 there).
    """
    a = np.asarray(before, dtype=float)
    b = np.asarray(after, dtype=float)
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(f"before, after: expected step arrays of one shape (K, R), got {a.shape}, {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(a > 0.0) and np.all(b > 0.0)):
        raise ValueError("before, after: expected positive finite steps in s")
    if n_conditions not in (2, 3, 4):
        raise ValueError(f"n_conditions: expected 2, 3 or 4, got {n_conditions!r}")
    scale = np.mean(a + b, axis=1, keepdims=True)  # the conditions are homogeneous: use step ratios
    x, y = a / scale, b / scale
    rows = [np.ones_like(x), y - x, x * x - x * y + y * y, (y - x) * (x * x + y * y)][:n_conditions]
    A = np.stack(rows, axis=1)  # (K, n, R)
    rhs = np.zeros((A.shape[0], n_conditions, 1))
    rhs[:, 0, 0] = 1.0
    return (np.linalg.pinv(A, rcond=1e-10) @ rhs)[..., 0]


def dqvi4_regressor_irregular(
    t: ArrayLike,
    poses: ArrayLike,
    command_t: ArrayLike | None,
    command_wrenches: ArrayLike,
    *,
    max_step: float | None = None,
    command_end: float | None = None,
) -> RegressorRows:
    """Fourth-order rows on irregular grids (docs/irregular.md#fourth-order-on-irregular-grids):
    at each node k = 2 … N−3 with a valid five-pose stencil, the combination
    ``Σ_i w_i [H̄_i | T̄_i]`` of the variable-step rows of the stencils :data:`DQVI4_STENCILS`
    with the weights of :func:`step_ratio_weights` that cancel the first- and second-order terms.
    At equal steps these are the Richardson rows (:func:`adaptive.regressors.dqvi4_regressor`).

    Arguments as :func:`dqvi_regressor_irregular`.  Returns the rows formed and their ``nodes``.
    """
    T, P, moments, k = _valid_nodes(t, poses, command_t, command_wrenches, command_end, max_step, 2)
    steps_b = np.stack([T[k] - T[k + ob] for ob, _ in DQVI4_STENCILS], axis=1)
    steps_a = np.stack([T[k + oa] - T[k] for _, oa in DQVI4_STENCILS], axis=1)
    w = step_ratio_weights(steps_b, steps_a, 3)
    H = np.zeros((len(k), 6, 10))
    Tbar = np.zeros((len(k), 6))
    for i, (ob, oa) in enumerate(DQVI4_STENCILS):
        Hi, Ti = _rows(T, P, moments, k + ob, k, k + oa)
        H += w[:, i, None, None] * Hi
        Tbar += w[:, i, None] * Ti
    return RegressorRows(H, Tbar, k)
