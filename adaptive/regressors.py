"""Regressors linear in the inertial parameters π: DQVI, Richardson DQVI4, finite differences.

Every function here is pure (numpy in, numpy out).  Frames and orderings follow
docs/conventions.md#frames-and-orderings: poses are ``(N, 7)`` arrays ``[p_I (3) [m], q_IB (4)
[w, x, y, z]]`` (the robot-log order, docs/contracts.md#robot-logs), twists ``(N, 6)``
``[ω_B; v_B]`` [rad/s, m/s], wrenches ``(M, 6)`` ``[τ_B; F_B]`` [Nm, N] (torque about B, body
coordinates), **``wrenches[k]`` held over ``[t_k, t_{k+1})``**, ``t_k = k h``.  ``M`` may be
``N − 1`` (one wrench per interval) or ``N`` (a wrench on every log row; the last one is then
unused by the DQVI rows).  Every regressor row is ``H̄ π ≈ T̄`` in **wrench units**
(docs/dqvi.md#regressor-rows), ``π = [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, m rx, m ry, m rz, m]``
(docs/conventions.md#parameter-vector).

* :func:`relative_pose_parameters` → Φ, Ψ, c, s of every interval (docs/dqvi.md#relative-pose).
* :func:`dqvi_half_blocks` → the two one-interval halves ``U(f)``, ``V(f)`` of a DQVI row: the
  one definition of the rows, used vectorised by the batch functions below and, through a
  precomputed quadratic map, by the online estimator.
* :func:`dqvi_regressor` → rows at nodes ``k = 1 … N−2`` (poses ``p_{k−1}, p_k, p_{k+1}``,
  node wrench ``T̄_k = ½ (W_{k−1} + W_k)``, docs/dqvi.md#forcing).
* :func:`dqvi4_regressor` → Richardson rows ``(4 H̄(h) − H̄(2h))/3`` at every node ``k = 2 … N−3``
  (poses ``p_{k−2} … p_{k+2}``, wrenches ``W_{k−2} … W_{k+1}``, docs/richardson.md#richardson-rows).
* :func:`fd_regressor` → Newton–Euler rows with differenced twists (``forward`` is the paper's
  baseline; ``backward``, ``midpoint``, ``central``: docs/fd.md#fd-schemes).
* Step validity (docs/dqvi.md#step-rejection): :func:`step_rotation_angles`,
  :func:`twist_step_angles`, :func:`check_steps` (per-interval flags) and
  :func:`rows_touching_invalid` (which rows' stencils touch a flagged interval).  Nothing is ever
  dropped here: the caller decides and reports.

Logs with irregular or asynchronous time stamps (a step per interval, commands with their own
stamps, gaps): :mod:`adaptive.irregular` (docs/irregular.md), built on :func:`dqvi_half_blocks`.

All regressors return a :class:`RegressorRows` ``(H (K, 6, 10), T (K, 6), nodes (K,))``;
``nodes[i]`` is the sample index ``k`` of row ``i`` (for ``fd_midpoint`` the row stands for the
interval ``[t_k, t_{k+1}]``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import QUAT_NORM_TOL, skew
from adaptive.rigid_body import G_matrix, newton_euler_regressor

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = [
    "DEFAULT_MAX_STEP_ANGLE",
    "FD_SCHEMES",
    "STENCIL_INTERVALS",
    "RegressorRows",
    "RelativePoseParameters",
    "StepCheck",
    "check_steps",
    "dqvi4_regressor",
    "dqvi_half_blocks",
    "dqvi_regressor",
    "fd_regressor",
    "node_wrench_weights",
    "relative_pose_parameters",
    "rows_touching_invalid",
    "step_rotation_angles",
    "twist_step_angles",
]

#: Default per-sample rotation limit [rad] of :func:`check_steps`: rows whose stencil touches a
#: step of more than about 0.25–0.5 rad have to be dropped for usable estimates; steps beyond π
#: cannot be represented at all (aliasing).  See docs/dqvi.md#step-rejection.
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


class RegressorRows(NamedTuple):
    """Stacked rows ``H π ≈ T``: ``H`` (K, 6, 10) [wrench units per unit π], ``T`` (K, 6) [Nm, N],
    ``nodes`` (K,) the sample index k of each row."""

    H: FloatArray
    T: FloatArray
    nodes: IntArray


class RelativePoseParameters(NamedTuple):
    """Parameters of the relative poses ``f_j = p_j* ⊗ p_{j+s}`` (docs/dqvi.md#relative-pose), one
    per interval, shapes
    (J, 3) / (J,): ``phi = vec(f_a)``, ``psi = vec(f_b)``, ``c = f_a,0 ≥ 0``, ``s = f_b,0``,
    ``angle`` the rotation angle of the step [rad] in [0, π]."""

    phi: FloatArray
    psi: FloatArray
    c: FloatArray
    s: FloatArray
    angle: FloatArray


class StepCheck(NamedTuple):
    """Per-interval step validity (docs/dqvi.md#step-rejection), shapes (N−1,).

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


# ------------------------------------------------------------------------------- the rows
def _relative_parts(pa: FloatArray, pb: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(Φ (J, 3), Ψ (J, 3), c (J,), s (J,))`` of ``f_j = pa_j* ⊗ pb_j`` for validated poses
    ``pa``, ``pb`` (J, 7) ``[p_I, q_IB]`` with unit quaternions.

    ``f_a = q_a*∘q_b``, ``t = R(q_a)ᵀ (l_b − l_a)``, ``Ψ = ½ (c t − Φ×t)``, ``s = −½ Φ·t``
    (docs/dqvi.md#relative-pose), after flipping the sign of f so that ``c = f_a,0 ≥ 0``.
    """
    ax, ay, az, aw, a1, a2, a3 = (pa[:, i] for i in range(7))
    bx, by, bz, bw, b1, b2, b3 = (pb[:, i] for i in range(7))
    f0 = aw * bw + a1 * b1 + a2 * b2 + a3 * b3
    f1 = aw * b1 - bw * a1 - (a2 * b3 - a3 * b2)
    f2 = aw * b2 - bw * a2 - (a3 * b1 - a1 * b3)
    f3 = aw * b3 - bw * a3 - (a1 * b2 - a2 * b1)
    sg = np.where(f0 < 0.0, -1.0, 1.0)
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
    return np.stack([p1, p2, p3], axis=-1), np.stack([g1, g2, g3], axis=-1), c, s


def dqvi_half_blocks(
    phi: ArrayLike, psi: ArrayLike, c: ArrayLike, s: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """The two one-interval parts ``(U, V)`` of the DQVI row (docs/dqvi.md#regressor-rows).

    For the relative pose ``f = (Φ, Ψ, c, s)`` (:func:`relative_pose_parameters`) with
    ``X = cI − S(Φ)``, ``Y = cI + S(Φ)``, ``P = sI − S(Ψ)``, ``Q = sI + S(Ψ)``:

        U(f) = [[Y G(Φ), Q S(Φ) − Y S(Ψ), sΨ], [0, Y S(Φ), YΨ]]
        V(f) = [[X G(Φ), P S(Φ) − X S(Ψ), sΨ], [0, X S(Φ), XΨ]]

    (``QΨ = sΨ`` since ``Ψ × Ψ = 0``), and the row of node k is ``H̄_k = (2/h²) (U(f_k) − V(f_{k−1}))``
    with ``f_k`` the interval after the node and ``f_{k−1}`` the one before it.  ``phi``, ``psi``
    of shape (..., 3), ``c``, ``s`` of shape (...) (one interval, or a batch); returns ``U``, ``V``
    of shape (..., 6, 10).
    """
    phi = np.asarray(phi, dtype=float)
    psi = np.asarray(psi, dtype=float)
    c = np.asarray(c, dtype=float)
    s = np.asarray(s, dtype=float)
    if phi.ndim == 0 or phi.shape[-1] != 3 or psi.shape != phi.shape:
        raise ValueError(f"phi, psi: expected vectors of one shape (..., 3), got {phi.shape} and {psi.shape}")
    if c.shape != phi.shape[:-1] or s.shape != phi.shape[:-1]:
        raise ValueError(
            f"c, s: expected scalars of shape {phi.shape[:-1]} (one per phi), got {c.shape}, {s.shape}"
        )
    c = c[..., None, None]
    s = s[..., None, None]
    I3 = np.eye(3)
    S_phi, S_psi = skew(phi), skew(psi)
    X, Y = c * I3 - S_phi, c * I3 + S_phi
    P, Q = s * I3 - S_psi, s * I3 + S_psi
    G = G_matrix(phi)
    U = np.zeros((*phi.shape[:-1], 6, 10))
    V = np.zeros((*phi.shape[:-1], 6, 10))
    U[..., :3, :6], V[..., :3, :6] = Y @ G, X @ G
    U[..., :3, 6:9], V[..., :3, 6:9] = Q @ S_phi - Y @ S_psi, P @ S_phi - X @ S_psi
    U[..., :3, 9] = V[..., :3, 9] = s[..., 0] * psi
    U[..., 3:, 6:9], V[..., 3:, 6:9] = Y @ S_phi, X @ S_phi
    U[..., 3:, 9], V[..., 3:, 9] = (Y @ psi[..., None])[..., 0], (X @ psi[..., None])[..., 0]
    return U, V


def _row_scale(h: float) -> float:
    return 2.0 / (h * h)


def _combine_row(u_after: FloatArray, v_before: FloatArray, scale: float) -> FloatArray:
    """``scale (U(f_k) − V(f_{k−1}))``: the row of the node between the two intervals."""
    return scale * (u_after - v_before)


def _node_wrench(w_prev: FloatArray, w_curr: FloatArray) -> FloatArray:
    return 0.5 * (w_prev + w_curr)


_C13_24 = 13.0 / 24.0
_C1_24 = 1.0 / 24.0


def _dqvi4_node_wrench(
    w_km2: FloatArray, w_km1: FloatArray, w_k: FloatArray, w_kp1: FloatArray
) -> FloatArray:
    # (4 · ½(W_{k−1} + W_k) − [⅜(W_{k−1} + W_k) + ⅛(W_{k−2} + W_{k+1})]) / 3, simplified
    return _C13_24 * (w_km1 + w_k) - _C1_24 * (w_km2 + w_kp1)


def _richardson(a_h: FloatArray, a_2h: FloatArray) -> FloatArray:
    return (4.0 * a_h - a_2h) / 3.0


# -------------------------------------------------------------------------------- batch API
def _relative_batch(P: FloatArray, stride: int) -> tuple[FloatArray, FloatArray]:
    """The (J, 6, 10) half blocks ``U(f_j)``, ``V(f_j)`` of ``f_j = p_j* ⊗ p_{j+stride}``."""
    return dqvi_half_blocks(*_relative_parts(P[:-stride], P[stride:]))


def relative_pose_parameters(poses: ArrayLike, stride: int = 1) -> RelativePoseParameters:
    """Φ, Ψ, c, s and the rotation angle of ``f_j = p_j* ⊗ p_{j+stride}``, j = 0 … N−1−stride
    (docs/dqvi.md#relative-pose).

    ``poses`` (N, 7) ``[p_I, q_IB]``.  The sign of f is chosen so that ``c = f_a,0 ≥ 0``;
    ``s = f_b,0 = −Φ·Ψ/c`` (computed as ``−½ Φ·t``, without dividing by c).
    """
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride: expected a positive integer, got {stride!r}")
    P = _check_poses(poses, stride + 1)
    phi, psi, c, s = _relative_parts(P[:-stride], P[stride:])
    p1, p2, p3 = phi[:, 0], phi[:, 1], phi[:, 2]
    angle = 2.0 * np.arctan2(np.sqrt(p1 * p1 + p2 * p2 + p3 * p3), c)
    return RelativePoseParameters(phi, psi, c, s, angle)


def dqvi_regressor(poses: ArrayLike, wrenches: ArrayLike, h: float) -> RegressorRows:
    """DQVI rows (docs/dqvi.md#regressor-rows, wrench units) at nodes ``k = 1 … N−2``.

    ``H̄_k = (2/h²) (U(f_k) − V(f_{k−1}))`` (:func:`dqvi_half_blocks`) from poses
    ``p_{k−1}, p_k, p_{k+1}``; ``T̄_k = ½ (W_{k−1} + W_k)`` (the symmetric node wrench of the
    zero-order hold, docs/dqvi.md#forcing).  ``poses`` (N ≥ 3, 7), ``wrenches`` (N−1 or N, 6),
    ``h`` [s].  Returns ``H`` (N−2, 6, 10), ``T`` (N−2, 6), ``nodes = 1 … N−2``.
    """
    h = _check_h(h)
    P = _check_poses(poses, 3)
    W = _check_wrenches(wrenches, len(P))
    U, V = _relative_batch(P, 1)
    H = _combine_row(U[1:], V[:-1], _row_scale(h))
    T = _node_wrench(W[: len(P) - 2], W[1 : len(P) - 1])
    return RegressorRows(H, T, np.arange(1, len(P) - 1))


def node_wrench_weights(n: int) -> FloatArray:
    """Hat weights of the node wrench for subsampling by ``n`` (docs/dqvi.md#step-rejection).

    ``(1 − (i + ½)/n)/n`` on the i-th held sample after the node (i = 0 … n−1), the same mirrored
    before it.  Sum of both sides = 1; n = 1 gives ½, n = 2 gives (3/8, 1/8)."""
    if int(n) != n or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    i = np.arange(n)
    return (1.0 - (i + 0.5) / n) / n


def dqvi4_regressor(poses: ArrayLike, wrenches: ArrayLike, h: float) -> RegressorRows:
    """Richardson-extrapolated DQVI rows at every node ``k = 2 … N−3`` (docs/richardson.md#richardson-rows).

    ``H̃_k = (4 H̄_k(h) − H̄_k(2h))/3``, ``T̃_k = (4 T̄_k(h) − T̄_k(2h))/3``, where the 2h row uses the
    poses ``p_{k−2}, p_k, p_{k+2}`` and the n = 2 node wrench
    ``T̄_k(2h) = ⅜ (W_{k−1} + W_k) + ⅛ (W_{k−2} + W_{k+1})``.  Fourth-order consistent; needs only
    poses.  ``poses`` (N ≥ 5, 7), ``wrenches`` (N−1 or N, 6).  Returns K = N−4 rows.
    """
    h = _check_h(h)
    P = _check_poses(poses, 5)
    W = _check_wrenches(wrenches, len(P))
    N = len(P)
    U1, V1 = _relative_batch(P, 1)  # interval j: p_j → p_{j+1}, j = 0 … N−2
    U2, V2 = _relative_batch(P, 2)  # interval j: p_j → p_{j+2}, j = 0 … N−3
    k = np.arange(2, N - 2)
    Hh = _combine_row(U1[k], V1[k - 1], _row_scale(h))
    H2 = _combine_row(U2[k], V2[k - 2], _row_scale(2.0 * h))
    T = _dqvi4_node_wrench(W[k - 2], W[k - 1], W[k], W[k + 1])
    return RegressorRows(_richardson(Hh, H2), T, k)


def fd_regressor(twists: ArrayLike, wrenches: ArrayLike, h: float, scheme: str = "forward") -> RegressorRows:
    """Finite-difference Newton–Euler rows ``Y(ω, v, ω̇, v̇) π = W`` from sampled body twists
    (docs/fd.md#fd-schemes).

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
    """Flag intervals that rotate too far per sample (docs/dqvi.md#step-rejection).

    An interval ``[t_j, t_{j+1}]`` is ``invalid`` when its rotation angle from the poses, or (when
    twists are given, with ``h``) ``|ω| h`` at either end, exceeds ``max_step_angle`` [rad]; the
    rows need 0.25–0.5 rad per sample or less for usable fits (default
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
