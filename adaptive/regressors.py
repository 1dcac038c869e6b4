"""Regressors linear in the inertial parameters π: DQVI (§3.5), Richardson DQVI4 (§11), FD (§4).

Every function here is pure (numpy in, numpy out).  Frames and orders follow ESTIMATOR_SPEC §1:
poses are ``(N, 7)`` arrays ``[p_I (3) [m], q_IB (4) [w, x, y, z]]`` (the robot-log order of
contract 4.1), twists ``(N, 6)`` ``[ω_B; v_B]`` [rad/s, m/s], wrenches ``(M, 6)`` ``[τ_B; F_B]``
[Nm, N] (torque about B, body coordinates), **``wrenches[k]`` held over ``[t_k, t_{k+1})``**,
``t_k = k h``.  ``M`` may be ``N − 1`` (one wrench per interval) or ``N`` (a wrench on every log row;
the last one is then unused by the DQVI rows).  Every regressor row is ``H̄ π ≈ T̄`` in **wrench
units** (the recommended scaling of §3.5), ``π = [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, m rx, m ry, m rz, m]``.

Batch API (whole logs, vectorised)
----------------------------------
* :func:`relative_pose_parameters` → Φ, Ψ, c, s of every interval (§3.1).
* :func:`dqvi_regressor` → rows at nodes ``k = 1 … N−2`` (poses ``p_{k−1}, p_k, p_{k+1}``,
  node wrench ``T̄_k = ½ (W_{k−1} + W_k)``).
* :func:`dqvi4_regressor` → Richardson rows ``(4 H̄(h) − H̄(2h))/3`` at every node ``k = 2 … N−3``
  (poses ``p_{k−2} … p_{k+2}``, wrenches ``W_{k−2} … W_{k+1}``).
* :func:`fd_regressor` → Newton–Euler rows with differenced twists (``forward`` is the paper's
  baseline; ``backward``, ``midpoint``, ``central`` as in §4).
* Step validity (§8 implementation notes): :func:`step_rotation_angles`,
  :func:`twist_step_angles`, :func:`check_steps` (per-interval flags) and
  :func:`rows_touching_invalid` (which rows' stencils touch a flagged interval).  Nothing is ever
  dropped here: the caller decides and reports.

All batch functions return a :class:`RegressorRows` ``(H (K, 6, 10), T (K, 6), nodes (K,))``;
``nodes[i]`` is the sample index ``k`` of row ``i`` (for ``fd_midpoint`` the row stands for the
interval ``[t_k, t_{k+1}]``).

Streaming API (one sample at a time, for the online estimator)
--------------------------------------------------------------
Per incoming pose sample ``p_{n}`` (with the wrench ``W_{n−1}`` that was held over the interval
that just ended):

1. ``rel = relative_pose(pose_{n−1}, pose_n)`` — once per interval (cost ≈ one row; it
   precomputes both 6×10 halves the interval contributes to the two rows that use it, and its
   rotation angle ``rel.angle`` for the step-validity rule).
2. ``H, T = dqvi_row(rel_prev, rel, W_{n−2}, W_{n−1}, h)`` — the DQVI row of node ``k = n − 1``.
   It needs ``p_{k−1}, p_k, p_{k+1}`` and ``W_{k−1}, W_k``: it becomes available when ``p_{k+1}``
   arrives, i.e. at ``t_{k+1}`` (one sample of latency).
3. DQVI4 (node ``k = n − 2``, available at ``t_{k+2}``, two samples of latency): also form
   ``rel2 = relative_pose(pose_{n−2}, pose_n)`` (the 2h interval ending at the new sample), then
   ``dqvi4_row(rel_h_prev, rel_h_curr, rel2_prev, rel2_curr, W_{k−2}, W_{k−1}, W_k, W_{k+1}, h)``
   with ``rel_h_prev = rel(p_{k−1}, p_k)``, ``rel_h_curr = rel(p_k, p_{k+1})``,
   ``rel2_prev = rel(p_{k−2}, p_k)``, ``rel2_curr = rel(p_k, p_{k+2})``.  The pieces are public too:
   :func:`dqvi_row_with_node_wrench`, :func:`node_wrench_2h`, :func:`richardson_row`.

The streaming functions use exactly the same floating-point operations as the batch ones, so the
two agree to the last bit (tested to 1e-14).  They do not validate their inputs (hot path): the
caller passes finite poses with unit quaternions (renormalised here) and (6,) float wrenches.
Measured cost per sample (this 2-core machine, shared and loaded, median over 5,000 samples,
Python 3.11, numpy): :func:`relative_pose` ≈ 11–17 µs, :func:`dqvi_row` ≈ 6–9 µs, so a DQVI row
costs ≈ 20–26 µs per sample and a DQVI4 row (two relative poses + :func:`dqvi4_row`) ≈ 40–54 µs.
The cost is Python-call and small-array overhead (≈ 250 scalar operations and ~8 numpy calls), not
arithmetic; an estimator that needs less can fuse the row into its QR update.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import QUAT_NORM_TOL
from adaptive.rigid_body import newton_euler_regressor

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = [
    "DEFAULT_MAX_STEP_ANGLE",
    "FD_SCHEMES",
    "STENCIL_INTERVALS",
    "RegressorRows",
    "RelativePose",
    "RelativePoseParameters",
    "StepCheck",
    "check_steps",
    "dqvi4_regressor",
    "dqvi4_row",
    "dqvi_regressor",
    "dqvi_row",
    "dqvi_row_with_node_wrench",
    "fd_regressor",
    "node_wrench_2h",
    "node_wrench_weights",
    "relative_pose",
    "relative_pose_parameters",
    "richardson_row",
    "rows_touching_invalid",
    "step_rotation_angles",
    "twist_step_angles",
]

#: Default per-sample rotation limit [rad] of :func:`check_steps`.  ESTIMATOR_SPEC §8: rows whose
#: stencil touches a step of more than about 0.25–0.5 rad had to be dropped for usable estimates;
#: steps beyond π cannot be represented at all (aliasing).
DEFAULT_MAX_STEP_ANGLE = 0.35

FD_SCHEMES = ("forward", "backward", "midpoint", "central")

#: Intervals ``j`` (``[t_j, t_{j+1}]``, as offsets from the row's node ``k``) each row type uses.
STENCIL_INTERVALS: dict[str, tuple[int, ...]] = {
    "dqvi": (-1, 0),
    "dqvi4": (-2, -1, 0, 1),
    "fd_forward": (0,),
    "fd_backward": (-1,),
    "fd_midpoint": (0,),
    "fd_central": (-1, 0),
}

#: Tolerance on ``| |q| − 1 |`` of input poses (as contract 4.1); within it, q is renormalised.


class RegressorRows(NamedTuple):
    """Stacked rows ``H π ≈ T``: ``H`` (K, 6, 10) [wrench units per unit π], ``T`` (K, 6) [Nm, N],
    ``nodes`` (K,) the sample index k of each row."""

    H: FloatArray
    T: FloatArray
    nodes: IntArray


class RelativePoseParameters(NamedTuple):
    """Parameters of the relative poses ``f_j = p_j* ⊗ p_{j+s}`` (§3.1), one per interval, shapes
    (J, 3) / (J,): ``phi = vec(f_a)``, ``psi = vec(f_b)``, ``c = f_a,0 ≥ 0``, ``s = f_b,0``,
    ``angle`` the rotation angle of the step [rad] in [0, π]."""

    phi: FloatArray
    psi: FloatArray
    c: FloatArray
    s: FloatArray
    angle: FloatArray


class RelativePose(NamedTuple):
    """One interval's relative pose (streaming form), from :func:`relative_pose`.

    ``phi``, ``psi`` (3 floats), ``c``, ``s``, ``angle`` [rad] as in :class:`RelativePoseParameters`;
    ``after`` and ``before`` ((39,) arrays, the structurally non-zero entries of a 6×10 row) are
    this interval's contributions (before the 2/h² scaling) to the row of the node at its start
    (``after``: the interval follows the node, ``f_k`` in row k) and at its end (``before``:
    ``f_{k−1}`` in row k); row k is ``(2/h²)(after_k − before_{k−1})``.
    """

    phi: tuple[float, float, float]
    psi: tuple[float, float, float]
    c: float
    s: float
    angle: float
    after: FloatArray
    before: FloatArray


class StepCheck(NamedTuple):
    """Per-interval step validity (§8 implementation notes), shapes (N−1,).

    ``pose_angle``: rotation angle from the poses [rad] (NaN if no poses were given; it cannot see
    aliasing); ``twist_angle``: ``max(|ω_j|, |ω_{j+1}|) h`` [rad] (NaN without twists);
    ``invalid``: True where either exceeds ``max_step_angle``; ``aliased``: True where
    ``twist_angle ≥ π`` (the step cannot be represented at all).
    """

    pose_angle: FloatArray
    twist_angle: FloatArray
    invalid: NDArray[np.bool_]
    aliased: NDArray[np.bool_]


# ---------------------------------------------------------------------------------- validation
def _check_h(h: float, name: str = "h") -> float:
    try:
        hf = float(h)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a positive sample period in s, got {h!r}") from None
    if not (math.isfinite(hf) and hf > 0.0):
        raise ValueError(f"{name}: expected a positive sample period in s, got {h!r}")
    return hf


def _check_poses(poses: ArrayLike, min_len: int) -> FloatArray:
    """(N, 7) [p_I, q_IB] → validated copy with unit quaternions."""
    P = np.asarray(poses, dtype=float)
    if P.ndim != 2 or P.shape[1] != 7:
        raise ValueError(f"poses: expected shape (N, 7) as [px, py, pz, qw, qx, qy, qz], got {P.shape}")
    if len(P) < min_len:
        raise ValueError(f"poses: expected at least {min_len} samples, got {len(P)}")
    if not np.all(np.isfinite(P)):
        bad = int(np.argwhere(~np.isfinite(P))[0, 0])
        raise ValueError(f"poses: non-finite value in row {bad}")
    norm = np.sqrt(P[:, 3] * P[:, 3] + P[:, 4] * P[:, 4] + P[:, 5] * P[:, 5] + P[:, 6] * P[:, 6])
    off = np.abs(norm - 1.0) > QUAT_NORM_TOL
    if np.any(off):
        bad = int(np.argmax(off))
        raise ValueError(
            f"poses: quaternion norm {norm[bad]:.6g} in row {bad} is off by more than {QUAT_NORM_TOL:g}"
        )
    out = P.copy()
    out[:, 3:] = P[:, 3:] / norm[:, None]
    return out


def _check_rows_array(arr: ArrayLike, name: str, n_expected: tuple[int, ...] | None, form: str) -> FloatArray:
    A = np.asarray(arr, dtype=float)
    if A.ndim != 2 or A.shape[1] != 6:
        raise ValueError(f"{name}: expected shape (M, 6) as {form}, got {A.shape}")
    if n_expected is not None and len(A) not in n_expected:
        want = " or ".join(str(n) for n in n_expected)
        raise ValueError(f"{name}: expected {want} rows to match the samples, got {len(A)}")
    if not np.all(np.isfinite(A)):
        bad = int(np.argwhere(~np.isfinite(A))[0, 0])
        raise ValueError(f"{name}: non-finite value in row {bad}")
    return A


def _check_wrenches(wrenches: ArrayLike, n_samples: int) -> FloatArray:
    return _check_rows_array(
        wrenches, "wrenches", (n_samples - 1, n_samples), "[tx, ty, tz, fx, fy, fz] (held over [t_k, t_k+1))"
    )


# ------------------------------------------------------------------ shared arithmetic (generic)
# The helpers below use only + − × ÷ so that they run unchanged on Python floats (streaming) and
# on numpy arrays (batch) and give bit-identical results.


def _relative_parts(ax, ay, az, aw, a1, a2, a3, bx, by, bz, bw, b1, b2, b3, sign_of):
    """Φ, Ψ, c, s of ``f = p_a* ⊗ p_b`` for unit quaternions a, b and positions (ax, ay, az), (bx, …).

    ``f_a = q_a*∘q_b``, ``t = R(q_a)ᵀ (l_b − l_a)``, ``Ψ = ½ (c t − Φ×t)``, ``s = −½ Φ·t`` (§3.1),
    after flipping the sign of f so that ``c = f_a,0 ≥ 0``.
    """
    f0 = aw * bw + a1 * b1 + a2 * b2 + a3 * b3
    f1 = aw * b1 - bw * a1 - (a2 * b3 - a3 * b2)
    f2 = aw * b2 - bw * a2 - (a3 * b1 - a1 * b3)
    f3 = aw * b3 - bw * a3 - (a1 * b2 - a2 * b1)
    sg = sign_of(f0)
    c = sg * f0
    p1 = sg * f1
    p2 = sg * f2
    p3 = sg * f3
    # t = R(q_a)ᵀ d = d − 2 a0 (a_v × d) + 2 a_v × (a_v × d)
    d1 = bx - ax
    d2 = by - ay
    d3 = bz - az
    u1 = a2 * d3 - a3 * d2
    u2 = a3 * d1 - a1 * d3
    u3 = a1 * d2 - a2 * d1
    t1 = d1 + 2.0 * (-aw * u1 + (a2 * u3 - a3 * u2))
    t2 = d2 + 2.0 * (-aw * u2 + (a3 * u1 - a1 * u3))
    t3 = d3 + 2.0 * (-aw * u3 + (a1 * u2 - a2 * u1))
    g1 = 0.5 * (c * t1 - (p2 * t3 - p3 * t2))
    g2 = 0.5 * (c * t2 - (p3 * t1 - p1 * t3))
    g3 = 0.5 * (c * t3 - (p1 * t2 - p2 * t1))
    s = -0.5 * (p1 * t1 + p2 * t2 + p3 * t3)
    return p1, p2, p3, g1, g2, g3, c, s


def _interval_blocks(p1, p2, p3, g1, g2, g3, c, s):
    """The 39 structurally non-zero entries (at :data:`_NZ_INDEX`) of ``after = E + O`` and of
    ``before = E − O`` of one interval.

    With ``X = cI − S(Φ)``, ``Y = cI + S(Φ)``, ``P = sI − S(Ψ)``, ``Q = sI + S(Ψ)`` (§3.1) the row
    of node k is ``H_k = U(f_k) − V(f_{k−1})`` with
    ``U = [[Y G(Φ), Q S(Φ) − Y S(Ψ), Q Ψ], [0, Y S(Φ), Y Ψ]]`` and
    ``V = [[X G(Φ), P S(Φ) − X S(Ψ), P Ψ], [0, X S(Φ), X Ψ]]`` (§3.5).  Split into the part even
    in (Φ, Ψ) and the odd part: ``E = [[c G, s S(Φ) − c S(Ψ), s Ψ], [0, c S(Φ), c Ψ]]``,
    ``O = [[S(Φ) G(Φ), S(Ψ×Φ), 0], [0, S(Φ)², Φ×Ψ]]`` (``S(Ψ)S(Φ) − S(Φ)S(Ψ) = S(Ψ×Φ)``), so that
    ``U = E + O`` and ``V = E − O``.  Written out entry by entry (no loops: this is the hot path).
    """
    cp1, cp2, cp3 = c * p1, c * p2, c * p3
    cg1, cg2, cg3 = c * g1, c * g2, c * g3
    sg1, sg2, sg3 = s * g1, s * g2, s * g3
    # s S(Φ) − c S(Ψ), entries (0,1), (0,2), (1,2); the lower ones are their negatives
    b01 = cg3 - s * p3
    b02 = s * p2 - cg2
    b12 = cg1 - s * p1
    q11, q22, q33 = p1 * p1, p2 * p2, p3 * p3
    q12, q13, q23 = p1 * p2, p1 * p3, p2 * p3
    d23 = q22 - q33
    d31 = q33 - q11
    d12 = q11 - q22
    # S(Φ)² diagonal
    e11 = -(q22 + q33)
    e22 = -(q11 + q33)
    e33 = -(q11 + q22)
    # w = Ψ × Φ
    w1 = g2 * p3 - g3 * p2
    w2 = g3 * p1 - g1 * p3
    w3 = g1 * p2 - g2 * p1
    # fmt: off
    after = [
        cp1, -q23, q23, cp2 - q13, cp3 + q12, d23, b01 - w3, b02 + w2, sg1,
        q13, cp2, -q13, cp1 + q23, d31, cp3 - q12, w3 - b01, b12 - w1, sg2,
        -q12, q12, cp3, d12, cp1 - q23, cp2 + q13, -b02 - w2, w1 - b12, sg3,
        e11, q12 - cp3, cp2 + q13, cg1 - w1,
        cp3 + q12, e22, q23 - cp1, cg2 - w2,
        q13 - cp2, cp1 + q23, e33, cg3 - w3,
    ]
    before = [
        cp1, q23, -q23, cp2 + q13, cp3 - q12, -d23, b01 + w3, b02 - w2, sg1,
        -q13, cp2, q13, cp1 - q23, -d31, cp3 + q12, -b01 - w3, b12 + w1, sg2,
        q12, -q12, cp3, -d12, cp1 + q23, cp2 - q13, w2 - b02, -b12 - w1, sg3,
        -e11, -cp3 - q12, cp2 - q13, cg1 + w1,
        cp3 - q12, -e22, -cp1 - q23, cg2 + w2,
        -cp2 - q13, cp1 - q23, -e33, cg3 + w3,
    ]
    # fmt: on
    return after, before


#: Flat (row-major 6×10) positions of the entries returned by :func:`_interval_blocks`; every
#: other entry of a DQVI row is structurally zero.
_NZ_INDEX = np.array(
    [*range(0, 6), 7, 8, 9, *range(10, 17), 18, 19, *range(20, 28), 29, *range(36, 40), *range(46, 50),
     *range(56, 60)]
)  # fmt: skip


def _row_scale(h: float) -> float:
    return 2.0 / (h * h)


def _combine_row(after_curr, before_prev, scale):
    return scale * (after_curr - before_prev)


def _node_wrench(w_prev, w_curr):
    return 0.5 * (w_prev + w_curr)


def _node_wrench_2h(w_km2, w_km1, w_k, w_kp1):
    return 0.375 * (w_km1 + w_k) + 0.125 * (w_km2 + w_kp1)


_C13_24 = 13.0 / 24.0
_C1_24 = 1.0 / 24.0


def _dqvi4_node_wrench(w_km2, w_km1, w_k, w_kp1):
    # (4 · ½(W_{k−1} + W_k) − [⅜(W_{k−1} + W_k) + ⅛(W_{k−2} + W_{k+1})]) / 3, simplified
    return _C13_24 * (w_km1 + w_k) - _C1_24 * (w_km2 + w_kp1)


def _richardson(a_h, a_2h):
    return (4.0 * a_h - a_2h) / 3.0


def _sign_array(x: FloatArray) -> FloatArray:
    return np.where(x < 0.0, -1.0, 1.0)


def _sign_scalar(x: float) -> float:
    return -1.0 if x < 0.0 else 1.0


# -------------------------------------------------------------------------------- batch API
def _relative_batch(P: FloatArray, stride: int) -> tuple[tuple[FloatArray, ...], FloatArray, FloatArray]:
    """Relative-pose parts and (J, 6, 10) after/before blocks of f_j = p_j* ⊗ p_{j+stride}."""
    a = P[:-stride]
    b = P[stride:]
    parts = _relative_parts(*(a[:, i] for i in range(7)), *(b[:, i] for i in range(7)), _sign_array)
    after_nz, before_nz = _interval_blocks(*parts)
    after = np.zeros((len(a), 60))
    before = np.zeros((len(a), 60))
    after[:, _NZ_INDEX] = np.stack(after_nz, axis=-1)
    before[:, _NZ_INDEX] = np.stack(before_nz, axis=-1)
    return parts, after.reshape(-1, 6, 10), before.reshape(-1, 6, 10)


def _angle_from_parts(p1, p2, p3, c):
    return 2.0 * np.arctan2(np.sqrt(p1 * p1 + p2 * p2 + p3 * p3), c)


def relative_pose_parameters(poses: ArrayLike, stride: int = 1) -> RelativePoseParameters:
    """Φ, Ψ, c, s and the rotation angle of ``f_j = p_j* ⊗ p_{j+stride}``, j = 0 … N−1−stride (§3.1).

    ``poses`` (N, 7) ``[p_I, q_IB]``.  The sign of f is chosen so that ``c = f_a,0 ≥ 0``;
    ``s = f_b,0 = −Φ·Ψ/c`` (computed as ``−½ Φ·t``, without dividing by c).
    """
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride: expected a positive integer, got {stride!r}")
    P = _check_poses(poses, stride + 1)
    p1, p2, p3, g1, g2, g3, c, s = _relative_parts(
        *(P[:-stride, i] for i in range(7)), *(P[stride:, i] for i in range(7)), _sign_array
    )
    return RelativePoseParameters(
        np.stack([p1, p2, p3], axis=-1),
        np.stack([g1, g2, g3], axis=-1),
        c,
        s,
        _angle_from_parts(p1, p2, p3, c),
    )


def dqvi_regressor(poses: ArrayLike, wrenches: ArrayLike, h: float) -> RegressorRows:
    """DQVI rows (§3.5, wrench units) at nodes ``k = 1 … N−2``.

    ``H̄_k = (2/h²) H_k`` from poses ``p_{k−1}, p_k, p_{k+1}``; ``T̄_k = ½ (W_{k−1} + W_k)`` (the
    symmetric node wrench of the zero-order hold, §3.4).  ``poses`` (N ≥ 3, 7), ``wrenches`` (N−1
    or N, 6), ``h`` [s].  Returns ``H`` (N−2, 6, 10), ``T`` (N−2, 6), ``nodes = 1 … N−2``.
    """
    h = _check_h(h)
    P = _check_poses(poses, 3)
    W = _check_wrenches(wrenches, len(P))
    _, after, before = _relative_batch(P, 1)
    H = _combine_row(after[1:], before[:-1], _row_scale(h))
    T = _node_wrench(W[: len(P) - 2], W[1 : len(P) - 1])
    return RegressorRows(H, T, np.arange(1, len(P) - 1))


def node_wrench_weights(n: int) -> FloatArray:
    """Hat weights of the node wrench for subsampling by ``n`` (§8 notes): ``(1 − (i + ½)/n)/n`` on
    the i-th held sample after the node (i = 0 … n−1), the same mirrored before it.  Sum of both
    sides = 1; n = 1 gives ½, n = 2 gives (3/8, 1/8)."""
    if int(n) != n or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    i = np.arange(n)
    return (1.0 - (i + 0.5) / n) / n


def dqvi4_regressor(poses: ArrayLike, wrenches: ArrayLike, h: float) -> RegressorRows:
    """Richardson-extrapolated DQVI rows (§11) at every node ``k = 2 … N−3``.

    ``H̃_k = (4 H̄_k(h) − H̄_k(2h))/3``, ``T̃_k = (4 T̄_k(h) − T̄_k(2h))/3``, where the 2h row uses the
    poses ``p_{k−2}, p_k, p_{k+2}`` and the n = 2 node wrench
    ``T̄_k(2h) = ⅜ (W_{k−1} + W_k) + ⅛ (W_{k−2} + W_{k+1})``.  Fourth-order consistent; needs only
    poses.  ``poses`` (N ≥ 5, 7), ``wrenches`` (N−1 or N, 6).  Returns K = N−4 rows.
    """
    h = _check_h(h)
    P = _check_poses(poses, 5)
    W = _check_wrenches(wrenches, len(P))
    N = len(P)
    _, after1, before1 = _relative_batch(P, 1)  # interval j: p_j → p_{j+1}, j = 0 … N−2
    _, after2, before2 = _relative_batch(P, 2)  # interval j: p_j → p_{j+2}, j = 0 … N−3
    k = np.arange(2, N - 2)
    Hh = _combine_row(after1[k], before1[k - 1], _row_scale(h))
    H2 = _combine_row(after2[k], before2[k - 2], _row_scale(2.0 * h))
    T = _dqvi4_node_wrench(W[k - 2], W[k - 1], W[k], W[k + 1])
    return RegressorRows(_richardson(Hh, H2), T, k)


def fd_regressor(twists: ArrayLike, wrenches: ArrayLike, h: float, scheme: str = "forward") -> RegressorRows:
    """Finite-difference Newton–Euler rows ``Y(ω, v, ω̇, v̇) π = W`` (§4) from sampled body twists.

    ``twists`` (N, 6) ``[ω_B; v_B]`` at ``t_k``; ``wrenches`` (N−1 or N, 6) held over
    ``[t_k, t_{k+1})``.  Schemes (row node k):

    * ``forward`` (the paper's baseline, O(h)): ``Y(V_k, (V_{k+1} − V_k)/h) = W_k``, k = 0 … N−2.
    * ``backward`` (O(h)): ``Y(V_k, (V_k − V_{k−1})/h) = W_k``, k = 1 … M−1 (M wrenches).
    * ``midpoint`` (O(h²)): ``Y(½(V_k + V_{k+1}), (V_{k+1} − V_k)/h) = W_k``, k = 0 … N−2 (the row
      stands for the interval ``[t_k, t_{k+1}]``).
    * ``central`` (O(h²)): ``Y(V_k, (V_{k+1} − V_{k−1})/2h) = ½ (W_{k−1} + W_k)``, k = 1 … N−2.
    """
    h = _check_h(h)
    if scheme not in FD_SCHEMES:
        raise ValueError(f"scheme: expected one of {FD_SCHEMES}, got {scheme!r}")
    V = _check_rows_array(twists, "twists", None, "[wx, wy, wz, vx, vy, vz]")
    N = len(V)
    if N < (3 if scheme == "central" else 2):
        raise ValueError(f"twists: expected at least {3 if scheme == 'central' else 2} samples, got {N}")
    W = _check_wrenches(wrenches, N)
    if scheme == "forward":
        k = np.arange(0, N - 1)
        vel, acc, T = V[k], (V[k + 1] - V[k]) / h, W[k]
    elif scheme == "backward":
        k = np.arange(1, len(W))
        vel, acc, T = V[k], (V[k] - V[k - 1]) / h, W[k]
    elif scheme == "midpoint":
        k = np.arange(0, N - 1)
        vel, acc, T = 0.5 * (V[k] + V[k + 1]), (V[k + 1] - V[k]) / h, W[k]
    else:
        k = np.arange(1, N - 1)
        vel, acc, T = V[k], (V[k + 1] - V[k - 1]) / (2.0 * h), _node_wrench(W[k - 1], W[k])
    H = newton_euler_regressor(vel[:, :3], vel[:, 3:], acc[:, :3], acc[:, 3:])
    return RegressorRows(H, np.array(T), k)


# ------------------------------------------------------------------------------ step validity
def step_rotation_angles(poses: ArrayLike) -> FloatArray:
    """Rotation angle [rad, in [0, π]] of each interval ``q_j* ∘ q_{j+1}`` from poses (N, 7) → (N−1,).

    A step whose true rotation θ exceeds π shows up here as 2π − θ (aliasing): use
    :func:`twist_step_angles` where twists are logged.
    """
    return relative_pose_parameters(poses).angle


def twist_step_angles(twists: ArrayLike, h: float) -> FloatArray:
    """``|ω_k| h`` [rad] at every sample, twists (N, 6) ``[ω_B; v_B]`` → (N,)."""
    h = _check_h(h)
    V = _check_rows_array(twists, "twists", None, "[wx, wy, wz, vx, vy, vz]")
    return np.linalg.norm(V[:, :3], axis=1) * h


def check_steps(
    poses: ArrayLike | None = None,
    twists: ArrayLike | None = None,
    h: float | None = None,
    max_step_angle: float = DEFAULT_MAX_STEP_ANGLE,
) -> StepCheck:
    """Flag intervals that rotate too far per sample (ESTIMATOR_SPEC §8 implementation notes).

    An interval ``[t_j, t_{j+1}]`` is ``invalid`` when its rotation angle from the poses, or (when
    twists are given, with ``h``) ``|ω| h`` at either end, exceeds ``max_step_angle`` [rad]; the
    spec found 0.25–0.5 rad per sample necessary for usable fits (default
    :data:`DEFAULT_MAX_STEP_ANGLE`).  ``aliased`` marks ``|ω| h ≥ π`` at either end: such a step
    looks like a rotation by 2π − θ in the poses and ``|Φ|`` near 1 does not catch it.  At least one
    of ``poses`` (N, 7) and ``twists`` (N, 6) is needed; with both, N must agree.
    """
    if poses is None and twists is None:
        raise ValueError("poses, twists: expected at least one of them")
    if not (math.isfinite(max_step_angle) and max_step_angle > 0.0):
        raise ValueError(f"max_step_angle: expected a positive angle in rad, got {max_step_angle!r}")
    pose_angle = None if poses is None else step_rotation_angles(poses)
    twist_angle = None
    if twists is not None:
        if h is None:
            raise ValueError("h: the sample period is needed to check twists")
        per_sample = twist_step_angles(twists, h)
        twist_angle = np.maximum(per_sample[:-1], per_sample[1:])
    if pose_angle is not None and twist_angle is not None and len(pose_angle) != len(twist_angle):
        raise ValueError(
            f"twists: expected {len(pose_angle) + 1} samples to match the poses, got {len(twist_angle) + 1}"
        )
    n = len(pose_angle) if pose_angle is not None else len(twist_angle)  # type: ignore[arg-type]
    nan = np.full(n, np.nan)
    pose_angle = nan if pose_angle is None else pose_angle
    twist_angle = nan.copy() if twist_angle is None else twist_angle
    with np.errstate(invalid="ignore"):
        invalid = (pose_angle > max_step_angle) | (twist_angle > max_step_angle)
        aliased = twist_angle >= np.pi
    return StepCheck(pose_angle, twist_angle, invalid, aliased)


def rows_touching_invalid(nodes: ArrayLike, invalid_intervals: ArrayLike, method: str) -> NDArray[np.bool_]:
    """True for each row whose stencil uses an interval flagged in ``invalid_intervals`` (N−1,).

    ``nodes`` are the row nodes returned by the regressor; ``method`` one of
    :data:`STENCIL_INTERVALS` (``dqvi``, ``dqvi4``, ``fd_forward``, ``fd_backward``,
    ``fd_midpoint``, ``fd_central``).  Intervals outside the log count as valid.
    """
    if method not in STENCIL_INTERVALS:
        raise ValueError(f"method: expected one of {tuple(STENCIL_INTERVALS)}, got {method!r}")
    bad = np.asarray(invalid_intervals, dtype=bool)
    k = np.asarray(nodes, dtype=np.int64)
    out = np.zeros(k.shape, dtype=bool)
    for off in STENCIL_INTERVALS[method]:
        j = k + off
        inside = (j >= 0) & (j < len(bad))
        out[inside] |= bad[j[inside]]
    return out


# ---------------------------------------------------------------------------- streaming API
def _scatter_row(values: FloatArray) -> FloatArray:
    out = np.zeros(60)
    out[_NZ_INDEX] = values
    return out.reshape(6, 10)


def relative_pose(pose_a: ArrayLike, pose_b: ArrayLike) -> RelativePose:
    """Relative pose ``f = p_a* ⊗ p_b`` of one interval, for the streaming rows (§3.1).

    ``pose_a``, ``pose_b``: (7,) ``[p_I, q_IB]`` (quaternions renormalised here, not validated).
    Computed once per interval; the result feeds the row of the node at its start and the row of
    the node at its end (see the module docstring).  Pure-Python arithmetic (hot path).
    """
    ax, ay, az, aw, a1, a2, a3 = np.asarray(pose_a, dtype=float).tolist()
    bx, by, bz, bw, b1, b2, b3 = np.asarray(pose_b, dtype=float).tolist()
    na = math.sqrt(aw * aw + a1 * a1 + a2 * a2 + a3 * a3)
    nb = math.sqrt(bw * bw + b1 * b1 + b2 * b2 + b3 * b3)
    aw, a1, a2, a3 = aw / na, a1 / na, a2 / na, a3 / na
    bw, b1, b2, b3 = bw / nb, b1 / nb, b2 / nb, b3 / nb
    parts = _relative_parts(ax, ay, az, aw, a1, a2, a3, bx, by, bz, bw, b1, b2, b3, _sign_scalar)
    p1, p2, p3, g1, g2, g3, c, s = parts
    after, before = _interval_blocks(*parts)
    blocks = np.array(after + before)
    angle = 2.0 * math.atan2(math.sqrt(p1 * p1 + p2 * p2 + p3 * p3), c)
    return RelativePose((p1, p2, p3), (g1, g2, g3), c, s, angle, blocks[:39], blocks[39:])


def dqvi_row_with_node_wrench(
    rel_prev: RelativePose, rel_curr: RelativePose, node_wrench: FloatArray, h: float
) -> tuple[FloatArray, FloatArray]:
    """DQVI row ``(H̄ (6, 10), T̄ (6,))`` at a node between two intervals of length ``h`` with a
    given node wrench ``T̄`` (e.g. :func:`node_wrench_2h` for the 2h rows of DQVI4)."""
    return _scatter_row(_combine_row(rel_curr.after, rel_prev.before, _row_scale(h))), node_wrench


def dqvi_row(
    rel_prev: RelativePose, rel_curr: RelativePose, w_prev: FloatArray, w_curr: FloatArray, h: float
) -> tuple[FloatArray, FloatArray]:
    """DQVI row of node k (§3.5, wrench units): ``(H̄_k (6, 10), T̄_k (6,))``.

    ``rel_prev = relative_pose(p_{k−1}, p_k)``, ``rel_curr = relative_pose(p_k, p_{k+1})``,
    ``w_prev = W_{k−1}``, ``w_curr = W_k`` (numpy (6,)), ``h`` [s].  Available at ``t_{k+1}``.
    """
    H = _scatter_row(_combine_row(rel_curr.after, rel_prev.before, _row_scale(h)))
    return H, _node_wrench(w_prev, w_curr)


def node_wrench_2h(w_km2: FloatArray, w_km1: FloatArray, w_k: FloatArray, w_kp1: FloatArray) -> FloatArray:
    """Node wrench of the 2h row at node k (n = 2 rule): ``⅜ (W_{k−1} + W_k) + ⅛ (W_{k−2} + W_{k+1})``."""
    return _node_wrench_2h(w_km2, w_km1, w_k, w_kp1)


def richardson_row(
    row_h: tuple[FloatArray, FloatArray], row_2h: tuple[FloatArray, FloatArray]
) -> tuple[FloatArray, FloatArray]:
    """``((4 H̄(h) − H̄(2h))/3, (4 T̄(h) − T̄(2h))/3)`` of the h row and the 2h row of one node (§11)."""
    return _richardson(row_h[0], row_2h[0]), _richardson(row_h[1], row_2h[1])


def dqvi4_row(
    rel_prev: RelativePose,
    rel_curr: RelativePose,
    rel2_prev: RelativePose,
    rel2_curr: RelativePose,
    w_km2: FloatArray,
    w_km1: FloatArray,
    w_k: FloatArray,
    w_kp1: FloatArray,
    h: float,
) -> tuple[FloatArray, FloatArray]:
    """Richardson DQVI row of node k (§11): ``(H̃_k (6, 10), T̃_k (6,))``, available at ``t_{k+2}``.

    ``rel_prev = relative_pose(p_{k−1}, p_k)``, ``rel_curr = relative_pose(p_k, p_{k+1})``,
    ``rel2_prev = relative_pose(p_{k−2}, p_k)``, ``rel2_curr = relative_pose(p_k, p_{k+2})``;
    wrenches ``W_{k−2}, W_{k−1}, W_k, W_{k+1}`` (numpy (6,)); ``h`` the sample period [s].
    Same numbers as ``richardson_row(dqvi_row(...), dqvi_row_with_node_wrench(..., 2h))`` (to
    rounding), fused; bit-identical to :func:`dqvi4_regressor`.  ``T̃_k = (13/24)(W_{k−1} + W_k) −
    (1/24)(W_{k−2} + W_{k+1})``.
    """
    H_h = _combine_row(rel_curr.after, rel_prev.before, _row_scale(h))
    H_2h = _combine_row(rel2_curr.after, rel2_prev.before, _row_scale(2.0 * h))
    return _scatter_row(_richardson(H_h, H_2h)), _dqvi4_node_wrench(w_km2, w_km1, w_k, w_kp1)
