"""Local-polynomial smoothing of pose sequences on SE(3) (docs/smoothing.md#local-polynomial-filter).

The DQVI regressor is a second difference of poses, so white pose noise enters it amplified by
``1/h²`` and biases the least-squares estimate towards zero (errors in variables).  This module
holds the filters of the pose-only remedy:

* :func:`savgol_centre_coefficients`: the centre weights of a polynomial fit, unweighted (classic
  Savitzky–Golay, ``"uniform"``) or biweight-weighted (``"biweight"``, the smoothers' default,
  :data:`DEFAULT_KERNEL`).  The regressor
  differences the smoothed poses twice; the biweight tapers the weights to zero at the window
  ends, where the jumps of the uniform weights dominate the second difference, so at equal bias
  it puts far less noise into the rows.
* :func:`smooth_poses` (batch) and :class:`PoseSmoother` (streaming, identical in the interior):
  poses ``(N, 7) = [p_I, q_IB]`` (``q`` scalar first).  Positions are filtered per axis.
  Attitudes are filtered in a local chart: for output sample k with stencil samples j,

      u_j = log(q_k* ∘ q_j)   (half rotation vector, on the sign-continuous sequence),
      q̂_k = q_k ∘ exp(Σ_j c_j u_j),

  with the weights ``c`` of the position channel.  This reproduces any rotation about a fixed
  axis whose angle is a polynomial of degree ≤ polyorder, which filtering the quaternion
  components (``attitude="quaternion"``, kept for its lower streaming cost) does not: the
  components mix the angle with its sine, a term a cubic fit does not follow.
* :func:`twists_from_poses`: body twists differentiated from the same fit (for the FD baseline).

Edges: the first and last ``window // 2`` samples of :func:`smooth_poses` use the unweighted
polynomial fitted to the first / last ``window`` samples evaluated at the sample (scipy's
``savgol_filter(mode="interp")``; weights from a well-conditioned basis,
:func:`edge_coefficients`).  They are one-sided fits with a larger noise gain and more
bias: treat them as untrusted (:func:`edge_width`).  :class:`PoseSmoother` only ever emits
centred (interior) samples, with a delay of ``window // 2`` samples.

No smoothing (``window`` None, 0 or 1) returns the input unchanged: exact poses stay exact.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import savgol_coeffs

from adaptive.dualquat import (
    make_sign_continuous,
    quat_conjugate,
    quat_exp_fast,
    quat_left_matrix,
    quat_log_continuous,
    quat_to_rotation_matrix,
    so3_right_jacobian_times,
)
from adaptive.smoothing._checks import (
    DEFAULT_KERNEL,
    KERNELS,
    FloatArray,
    IntArray,
    check_h,
    check_kernel,
    check_poses,
    check_window,
    checked_continuous_pose,
    plain,
)

__all__ = [
    "ATTITUDE_METHODS",
    "DEFAULT_KERNEL",
    "KERNELS",
    "PoseSmoother",
    "edge_coefficients",
    "edge_polynomial_basis",
    "edge_width",
    "savgol_centre_coefficients",
    "smooth_poses",
    "twists_from_poses",
]

#: Attitude smoothing methods of :func:`smooth_poses` / :class:`PoseSmoother`.
ATTITUDE_METHODS = ("chart", "quaternion")

_ONES3 = np.ones(3)


def edge_width(window: int | None) -> int:
    """Number of one-sided (untrusted) samples at each end of :func:`smooth_poses` (= window // 2)."""
    return 0 if window is None or window <= 1 else int(window) // 2


def savgol_centre_coefficients(
    window: int | None, polyorder: int = 3, kernel: str = "uniform", deriv: int = 0
) -> FloatArray:
    """Centre-point local-polynomial weights ``c`` (window,): ``x̂_k = Σ_j c_j x_{k − window//2 + j}``.

    ``kernel="uniform"`` is the classic Savitzky–Golay filter (unweighted least-squares polynomial
    fit); ``"biweight"`` fits the polynomial with weights ``(1 − (j/(window//2 + 1))²)²``
    (j = −window//2 … window//2), which tapers the weights to zero at the window ends.  Both
    reproduce polynomials of degree ≤ polyorder.  ``deriv`` = d gives the weights of the d-th
    derivative of the fitted polynomial at the centre per unit sample spacing (divide by h^d).
    No smoothing (None, 0, 1): ``[1]`` (deriv 0 only).
    """
    window = check_window(window, polyorder)
    check_kernel(kernel)
    if int(deriv) != deriv or not 0 <= deriv <= polyorder:
        raise ValueError(f"deriv: expected an integer in [0, polyorder], got {plain(deriv)}")
    if window == 0:
        if deriv:
            raise ValueError("window: a derivative needs a window (odd integer > polyorder)")
        return np.ones(1)
    return _centre_coefficients(window, polyorder, kernel, deriv).copy()


@functools.lru_cache(maxsize=256, typed=True)
def _centre_coefficients(window: int, polyorder: int, kernel: str, deriv: int) -> FloatArray:
    """:func:`savgol_centre_coefficients` for validated arguments and a window, computed once per
    argument tuple (the auto rule evaluates every candidate window at each decision); read-only."""
    out = _solve_centre_coefficients(window, polyorder, kernel, deriv)
    out.setflags(write=False)
    return out


def _solve_centre_coefficients(window: int, polyorder: int, kernel: str, deriv: int) -> FloatArray:
    if kernel == "uniform":
        return savgol_coeffs(window, polyorder, deriv=deriv, use="dot")
    half = window // 2
    j = np.arange(-half, half + 1, dtype=float)
    weights = (1.0 - (j / (half + 1)) ** 2) ** 2
    V = np.vander(j, polyorder + 1, increasing=True)
    A = V.T * weights
    return math.factorial(deriv) * np.linalg.solve(A @ V, A)[deriv]


# ----------------------------------------------------------------------------------------------
# batch smoothing
# ----------------------------------------------------------------------------------------------
#: Stencil entries (rows × window) a batch chunk holds at once: memory stays O(window), whatever N.
_CHUNK_ENTRIES = 4096 * 64
#: Rows per chunk for short windows (the chunk of the original all-rows layout).
_CHUNK_ROWS = 4096


def edge_polynomial_basis(window: int, polyorder: int) -> tuple[FloatArray, FloatArray]:
    """``(Q, R)``: the reduced QR of the Vandermonde matrix of the window's samples
    ``j = 0 … window − 1`` in the scaled coordinate ``x = (j − c)/c``, ``c = (window − 1)/2``
    (so that its columns ``x^i``, i ≤ polyorder, are of order 1 and the QR is well conditioned).

    ``Q`` (window, polyorder + 1) is an orthonormal basis of the polynomials on the window, so
    ``Q Qᵀ`` is the unweighted least-squares projection the edge samples use."""
    j = np.arange(window, dtype=float)
    c = (window - 1) / 2.0
    V = np.vander((j - c) / c, polyorder + 1, increasing=True)
    Q, R = np.linalg.qr(V)
    return Q, R


def edge_coefficients(Q: FloatArray, R: FloatArray, pos: int, deriv: int = 0) -> FloatArray:
    """Weights (window,) of the ``deriv``-th derivative (per unit sample spacing) at sample ``pos``
    of the unweighted polynomial fitted to the window's samples (``Q, R`` of
    :func:`edge_polynomial_basis`): ``Q R⁻ᵀ ∂ᵈv(pos)``, ``v = [x^i]``.  O(window · polyorder)
    work and memory: what :func:`scipy.signal.savgol_coeffs` with ``pos`` computes, but from a
    well-conditioned basis (scipy's unscaled Vandermonde loses digits as the window grows:
    relative differences up to 1e-10 at window 101, 1e-7 at 1001, and wrong weights at 10001)."""
    window, m = Q.shape
    c = (window - 1) / 2.0
    x = (pos - c) / c
    v = np.zeros(m)
    for i in range(deriv, m):
        v[i] = math.perm(i, deriv) * x ** (i - deriv) / c**deriv
    return Q @ np.linalg.solve(R.T, v)


class _Stencil:
    """The batch filter's stencils, built per chunk of output samples (O(rows · window) memory).

    Output sample k uses the samples ``start(k) … start(k) + window − 1``.  Interior: the centred
    weights of :func:`savgol_centre_coefficients` (one vector); the first / last window//2
    samples: the unweighted polynomial through the first / last ``window`` samples evaluated at the
    sample (scipy's ``savgol_filter(mode="interp")``), whatever the kernel
    (:func:`edge_coefficients`: O(window · polyorder) per edge sample, computed when its chunk is).
    """

    def __init__(self, n: int, window: int, polyorder: int, kernel: str, deriv: int = 0) -> None:
        self.n, self.window, self.deriv = n, window, deriv
        self.half = window // 2
        self.centre = savgol_centre_coefficients(window, polyorder, kernel, deriv)
        self.basis = edge_polynomial_basis(window, polyorder)
        self.rows = max(1, min(_CHUNK_ROWS, _CHUNK_ENTRIES // window))

    def chunks(self) -> range:
        """First output index of each chunk."""
        return range(0, self.n, self.rows)

    def chunk(self, lo: int) -> tuple[int, IntArray, FloatArray]:
        """``(hi, start (B,), weights (B, window))`` of the output samples ``lo … hi − 1``."""
        n, window, half, deriv = self.n, self.window, self.half, self.deriv
        Q, R = self.basis
        hi = min(n, lo + self.rows)
        start = np.clip(np.arange(lo, hi) - half, 0, n - window)
        weights = np.empty((hi - lo, window))
        weights[:] = self.centre
        for k in range(lo, min(hi, half)):
            weights[k - lo] = edge_coefficients(Q, R, k, deriv)
        for k in range(max(lo, n - half), hi):
            weights[k - lo] = edge_coefficients(Q, R, window - (n - k), deriv)
        return hi, start, weights


def _smooth_positions(p: FloatArray, stencil: _Stencil) -> FloatArray:
    out = np.empty_like(p)
    offsets = np.arange(stencil.window)
    for lo in stencil.chunks():
        hi, start, weights = stencil.chunk(lo)
        out[lo:hi] = np.einsum("bw,bwi->bi", weights, p[start[:, None] + offsets])
    return out


def _smooth_attitudes(
    q: FloatArray, stencil: _Stencil, deriv_stencil: _Stencil | None = None
) -> tuple[FloatArray, FloatArray | None]:
    """Local-chart smoothing of a sign-continuous quaternion sequence (N, 4).

    Returns the smoothed quaternions and, with ``deriv_stencil``, the derivative (per sample) of
    the fitted chart curve ``φ(j) = 2 u(j)`` (rotation vector) at each output sample, (N, 3).
    """
    n = stencil.n
    out = np.empty_like(q)
    phi_dot = None if deriv_stencil is None else np.empty((n, 3))
    offsets = np.arange(stencil.window)
    for lo in stencil.chunks():
        hi, start, weights = stencil.chunk(lo)
        base = q[lo:hi]  # (B, 4): each output sample is its own chart base
        st = q[start[:, None] + offsets]  # (B, W, 4)
        rel = np.einsum("bij,bwj->bwi", quat_left_matrix(quat_conjugate(base)), st)
        logs = quat_log_continuous(rel)
        u = np.einsum("bw,bwi->bi", weights, logs)
        out[lo:hi] = np.einsum("bij,bj->bi", quat_left_matrix(base), quat_exp_fast(u))
        if phi_dot is not None and deriv_stencil is not None:
            _, _, d_weights = deriv_stencil.chunk(lo)
            phi_dot[lo:hi] = 2.0 * np.einsum("bw,bwi->bi", d_weights, logs)
            # body rate of the fitted curve q_k ∘ exp(φ/2) at φ = 2û: ω = J_r(φ) φ̇
            phi_dot[lo:hi] = so3_right_jacobian_times(2.0 * u, phi_dot[lo:hi])
    return out / np.linalg.norm(out, axis=1, keepdims=True), phi_dot


def _check_attitude_method(attitude: str) -> None:
    if attitude not in ATTITUDE_METHODS:
        raise ValueError(f"attitude: expected one of {ATTITUDE_METHODS}, got {attitude!r}")


def smooth_poses(
    poses: ArrayLike,
    window: int | None,
    polyorder: int = 3,
    attitude: str = "chart",
    kernel: str = DEFAULT_KERNEL,
) -> FloatArray:
    """Savitzky–Golay smoothing of a pose sequence on SE(3).

    Args:
        poses: (N, 7) ``[p_I (m), q_IB (w, x, y, z)]`` at a uniform step.
        window: odd SG window (samples), ``> polyorder`` and ``≤ N``; None, 0 or 1: no smoothing.
        polyorder: SG polynomial degree (default cubic).
        attitude: "chart" (default: smooth the rotation vectors relative to each output sample,
            the more accurate, see the module docstring) or "quaternion" (smooth the quaternion
            components, renormalise: linear, so cheaper when streaming, but more bias).
        kernel: "biweight" (default: tapered weights, far less noise in the regressor's second
            differences) or "uniform" (classic SG); see the module docstring.

    Returns:
        (N, 7) smoothed poses.  Positions: SG per axis.  Attitudes: on the sign-continuous
        sequence (input quaternions renormalised first); the output quaternions are unit and
        sign-continuous (q_0's sign follows the input's).  The first and last ``window // 2``
        samples are one-sided polynomial fits (see :func:`edge_width`): trust them less.  With no
        smoothing the input is returned unchanged (a copy, not even renormalised).
    """
    arr = check_poses(poses)
    window = check_window(window, polyorder)
    _check_attitude_method(attitude)
    check_kernel(kernel)
    if window == 0:
        return np.array(poses, dtype=float)  # untouched (not even renormalised)
    if window > len(arr):
        raise ValueError(f"window: expected at most the number of samples ({len(arr)}), got {window}")
    stencil = _Stencil(len(arr), window, polyorder, kernel)
    out = np.empty_like(arr)
    out[:, :3] = _smooth_positions(arr[:, :3], stencil)
    q = make_sign_continuous(arr[:, 3:])
    if attitude == "chart":
        out[:, 3:] = _smooth_attitudes(q, stencil)[0]
    else:
        qs = _smooth_positions(q, stencil)
        out[:, 3:] = qs / np.linalg.norm(qs, axis=1, keepdims=True)
    return out


def twists_from_poses(
    poses: ArrayLike, h: float, window: int, polyorder: int = 3, kernel: str = DEFAULT_KERNEL
) -> FloatArray:
    """Body twists ``[ω_B; v_B]`` (N, 6) [rad/s, m/s] differentiated from (noisy) poses.

    The derivative of the same local polynomial fit as :func:`smooth_poses` (``attitude="chart"``):
    for sample k the chart curve ``q(j) = q_k ∘ exp(½ φ(j))`` is fitted, and
    ``ω_B = J_r(φ̂) φ̂'/h`` (J_r the right Jacobian of SO(3), φ̂ ≈ 0 up to the noise), while
    ``v_B = R(q̂_k)ᵀ ṗ_I`` with ``ṗ_I`` the derivative of the position fit and ``q̂_k`` the smoothed
    attitude.  Exact for positions polynomial of degree ≤ polyorder and rotations about a fixed
    axis by such an angle.  Edges as in :func:`smooth_poses` (one-sided unweighted fits: untrusted).
    This feeds the FD baseline from the same noisy poses as the DQVI (a fair comparison).
    """
    h = check_h(h)
    arr = check_poses(poses)
    check_kernel(kernel)
    window = check_window(window, polyorder)
    if window == 0:
        raise ValueError("window: differentiating poses needs a window (odd integer > polyorder)")
    if window > len(arr):
        raise ValueError(f"window: expected at most the number of samples ({len(arr)}), got {window}")
    stencil = _Stencil(len(arr), window, polyorder, kernel)
    d_stencil = _Stencil(len(arr), window, polyorder, kernel, deriv=1)
    q = make_sign_continuous(arr[:, 3:])
    q_hat, phi_dot = _smooth_attitudes(q, stencil, d_stencil)
    p_dot_I = _smooth_positions(arr[:, :3], d_stencil) / h
    R = quat_to_rotation_matrix(q_hat)
    out = np.empty((len(arr), 6))
    out[:, :3] = phi_dot / h
    out[:, 3:] = np.einsum("nji,nj->ni", R, p_dot_I)  # Rᵀ ṗ_I
    return out


class PoseSmoother:
    """Streaming centred pose smoother, identical to :func:`smooth_poses` in the interior (to 1e-14).

    ``push(pose_k)`` returns the smoothed pose of sample ``k − window // 2`` once ``window``
    samples have arrived (None before); the first and last ``window // 2`` samples of a stream
    are never emitted (they have no centred window).  Coefficients are precomputed for every
    ring-buffer offset, so a step is a few small matrix products (no rebuilding).  With no
    smoothing (``window`` None, 0 or 1) ``push`` returns the pose unchanged (delay 0).
    ``attitude`` and ``kernel`` as in :func:`smooth_poses`.

    The cost per sample does not depend on the window; ``attitude="chart"`` costs a few times
    ``"quaternion"`` (the per-sample logs of the local chart).

    Attributes:
        window, polyorder, attitude, kernel, delay (= window // 2, in samples), n_pushed.
    """

    def __init__(
        self, window: int | None, polyorder: int = 3, attitude: str = "chart", kernel: str = DEFAULT_KERNEL
    ) -> None:
        self.window = check_window(window, polyorder)
        _check_attitude_method(attitude)
        check_kernel(kernel)
        self.attitude = attitude
        self.kernel = kernel
        self.polyorder = int(polyorder)
        self.delay = edge_width(self.window)
        if self.window:
            c = savgol_centre_coefficients(self.window, self.polyorder, kernel)
            # ring slot of the j-th oldest sample after n pushes is (n + j) % W: the weights for
            # offset s are c rolled by s, which is the view c2[W − s : 2W − s] of c2 = [c, c]
            # (O(window) memory, not a W × W table of the rolls).
            self._c2 = np.concatenate([c, c])
        self.reset()

    def reset(self) -> None:
        """Forget all samples (e.g. after a gap in the pose stream)."""
        w = max(self.window, 1)
        self._buf_p = np.zeros((w, 3))
        self._buf_q = np.zeros((w, 4))
        self._quats: list[tuple[float, float, float, float]] = [(1.0, 0.0, 0.0, 0.0)] * w
        self._last_q: tuple[float, float, float, float] | None = None
        self.n_pushed = 0

    def push_list(self, pose: ArrayLike) -> list[float] | None:
        """:meth:`push` as a list of 7 floats (None before the window is full)."""
        out = self.push(pose)
        return None if out is None else out.tolist()

    def push(self, pose: ArrayLike) -> FloatArray | None:
        """Add pose k (7,) ``[p_I, q_IB]``; return the smoothed pose of sample k − delay, or None.

        The quaternion is renormalised and made sign-continuous before buffering (as in the batch
        function); a quaternion norm off by more than :data:`adaptive.dualquat.QUAT_NORM_TOL` or a
        non-finite value is a ValueError.
        """
        x, px, py, pz, q = checked_continuous_pose(pose, self._last_q)
        if self.window == 0:
            self.n_pushed += 1
            return np.array(x)  # untouched
        self._last_q = q
        w = self.window
        slot = self.n_pushed % w
        self._buf_p[slot] = (px, py, pz)
        self._buf_q[slot] = q
        self._quats[slot] = q
        self.n_pushed += 1
        if self.n_pushed < w:
            return None
        s = self.n_pushed % w
        c = self._c2[w - s : 2 * w - s]
        if self.attitude == "quaternion":
            out = np.empty(7)
            out[:3] = c.dot(self._buf_p)
            hw, hx, hy, hz = c.dot(self._buf_q).tolist()
            inv = 1.0 / math.sqrt(hw * hw + hx * hx + hy * hy + hz * hz)
            out[3:] = (hw * inv, hx * inv, hy * inv, hz * inv)
            return out
        bw, bx, by, bz = self._quats[(self.n_pushed + self.delay) % w]
        # rows of buf_q @ L(base) are q_base* ∘ q_j (L(base)ᵀ = L(base*)); unit quaternions.
        rel = self._buf_q.dot(  # (ndarray.dot: cheaper than @ on small arrays)
            np.array([[bw, -bx, -by, -bz], [bx, bw, -bz, by], [by, bz, bw, -bx], [bz, -by, bx, bw]])
        )
        v = rel[:, 1:]
        vn = np.sqrt((v * v).dot(_ONES3))
        # u = Σ c_j atan2(|v_j|, w_j) v_j/|v_j|  (v = 0 at the base itself, where any scale gives 0).
        ux, uy, uz = (c * np.arctan2(vn, rel[:, 0]) / np.maximum(vn, 1e-300)).dot(v).tolist()
        a = math.sqrt(ux * ux + uy * uy + uz * uz)
        s = math.sin(a) / a if a > 1e-8 else 1.0 - a * a / 6.0
        ew, ex, ey, ez = math.cos(a), s * ux, s * uy, s * uz
        hw = bw * ew - bx * ex - by * ey - bz * ez  # base ∘ exp(u)
        hx = bw * ex + bx * ew + by * ez - bz * ey
        hy = bw * ey - bx * ez + by * ew + bz * ex
        hz = bw * ez + bx * ey - by * ex + bz * ew
        inv = 1.0 / math.sqrt(hw * hw + hx * hx + hy * hy + hz * hz)
        ox, oy, oz = c.dot(self._buf_p).tolist()
        return np.array([ox, oy, oz, hw * inv, hx * inv, hy * inv, hz * inv])
