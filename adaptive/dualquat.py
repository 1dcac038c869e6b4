"""Quaternion and dual-quaternion algebra (scalar first, ``[w, x, y, z]``).

Conventions (docs/conventions.md#quaternions-and-dual-quaternions): a unit quaternion ``q_IB``
maps body coordinates into inertial ones, ``x_I = R(q_IB) x_B``; the Hamilton product is
``a∘b = [a0 b0 − av·bv ; a0 bv + b0 av + av×bv]``.  All functions accept arrays with leading batch
dimensions (``(..., 4)``) unless stated otherwise and never modify their inputs.

scipy's ``Rotation`` is scalar *last*: convert only through :func:`quat_to_scipy` /
:func:`quat_from_scipy`.

Dual quaternions ``d = d_a + ε d_b`` (``ε² = 0``) are arrays of shape ``(..., 8)``:
``[d_a (w, x, y, z), d_b (w, x, y, z)]``.  Product
``(a1 + ε b1)⊗(a2 + ε b2) = a1∘a2 + ε (a1∘b2 + b1∘a2)``, conjugate ``d* = a* + ε b*`` (both parts;
the inverse of a unit DQ).  A pose (position ``l = p_I`` of B in I, attitude ``q = q_IB``) is the
unit DQ ``p = q + ε ½ l̂∘q``, and ``l = 2 vec(p_b∘q*)`` (the product and the conjugate as the
paper intends them, not as printed: docs/dqvi.md#differences-from-the-paper).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: How far from 1 a quaternion's norm may be before it is an input error; quaternions within it are
#: renormalised.  The one tolerance of the project (logs, estimator, regressors, references).
QUAT_NORM_TOL = 1e-3

#: The same tolerance on ``|q|²`` for hot paths that skip the square root: ``(1 + tol)² − 1``,
#: written ``2 tol + tol²`` (the float 2.001e-3 exactly).  ``| |q|² − 1 | ≤ QUAT_NORM2_TOL`` accepts
#: ``|q|`` in ``[√(1 − 2.001e-3), 1 + tol]`` = ``[0.998999, 1.001]``: the upper bound is that of
#: :data:`QUAT_NORM_TOL`, the lower one is looser by 1.0e-6.
QUAT_NORM2_TOL = 2.0 * QUAT_NORM_TOL + QUAT_NORM_TOL * QUAT_NORM_TOL

__all__ = [
    "QUAT_NORM2_TOL",
    "QUAT_NORM_TOL",
    "as_dual_quaternion",
    "as_quaternion",
    "dq_conjugate",
    "dq_multiply",
    "make_sign_continuous",
    "pose_to_dq",
    "quat_conjugate",
    "quat_exp",
    "quat_exp_fast",
    "quat_from_rotation_vector",
    "quat_from_scipy",
    "quat_left_matrix",
    "quat_log",
    "quat_log_continuous",
    "quat_multiply",
    "quat_to_rotation_matrix",
    "quat_to_rotation_vector",
    "quat_to_scipy",
    "rotation_angle_between",
    "skew",
    "so3_right_jacobian_times",
]


def as_quaternion(q: ArrayLike, name: str = "q") -> FloatArray:
    """Validate and return ``q`` as a float array of shape ``(..., 4)`` (not normalised)."""
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise ValueError(f"{name}: expected quaternion [w, x, y, z] of shape (..., 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: quaternion contains non-finite values")
    return arr


def skew(a: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix ``S(a)`` with ``S(a) b = a × b``; ``a`` of shape ``(..., 3)``."""
    a = np.asarray(a, dtype=float)
    if a.shape[-1] != 3:
        raise ValueError(f"skew: expected vector of shape (..., 3), got {a.shape}")
    out = np.zeros((*a.shape[:-1], 3, 3))
    out[..., 0, 1] = -a[..., 2]
    out[..., 0, 2] = a[..., 1]
    out[..., 1, 0] = a[..., 2]
    out[..., 1, 2] = -a[..., 0]
    out[..., 2, 0] = -a[..., 1]
    out[..., 2, 1] = a[..., 0]
    return out


def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product ``a∘b`` of scalar-first quaternions, shapes broadcast over ``(..., 4)``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    b0, b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate ``q* = [q0, −qv]`` (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    out = q.copy()
    out[..., 1:] *= -1.0
    return out


def quat_left_matrix(q: ArrayLike) -> FloatArray:
    """Matrix ``L(q)`` (..., 4, 4) of left multiplication, ``q ∘ x = L(q) x``, for ``q`` (..., 4).

    ``L(q)ᵀ = L(q*)``, so for unit ``q`` the rows of ``X @ L(q)`` are ``q* ∘ x_j``.
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([w, -x, -y, -z], -1),
            np.stack([x, w, -z, y], -1),
            np.stack([y, z, w, -x], -1),
            np.stack([z, -y, x, w], -1),
        ],
        axis=-2,
    )


def make_sign_continuous(q: ArrayLike) -> FloatArray:
    """Sequence of quaternions (N, 4) with signs flipped so that ``q_k · q_{k−1} ≥ 0`` (q_0 kept).

    ``q`` and ``−q`` are the same rotation; a sequence without sign jumps can be differenced,
    filtered or logged relative to one of its samples along the continuous branch.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"q: expected quaternions of shape (N, 4), got {q.shape}")
    if len(q) < 2:
        return q.copy()
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    sign = np.ones(len(q))
    sign[1:] = np.cumprod(np.where(dots < 0.0, -1.0, 1.0))
    return q * sign[:, None]


def quat_to_rotation_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrix ``R(q)`` (body → inertial) of a unit quaternion, shape ``(..., 3, 3)``.

    ``R(q) = (q0² − |qv|²) I + 2 qv qvᵀ + 2 q0 S(qv)``.
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = w * w + x * x - y * y - z * z
    out[..., 0, 1] = 2.0 * (x * y - w * z)
    out[..., 0, 2] = 2.0 * (x * z + w * y)
    out[..., 1, 0] = 2.0 * (x * y + w * z)
    out[..., 1, 1] = w * w - x * x + y * y - z * z
    out[..., 1, 2] = 2.0 * (y * z - w * x)
    out[..., 2, 0] = 2.0 * (x * z - w * y)
    out[..., 2, 1] = 2.0 * (y * z + w * x)
    out[..., 2, 2] = w * w - x * x - y * y + z * z
    return out


def quat_exp(half_rotvec: ArrayLike) -> FloatArray:
    """Quaternion exponential of a pure quaternion ``[0, u]``: ``[cos|u|, sin|u| u/|u|]``."""
    u = np.asarray(half_rotvec, dtype=float)
    angle = np.linalg.norm(u, axis=-1, keepdims=True)
    # sinc(x) = sin(pi x)/(pi x); numerically safe at 0.
    sin_over = np.sinc(angle / np.pi)
    return np.concatenate([np.cos(angle), sin_over * u], axis=-1)


def quat_exp_fast(half_rotvec: ArrayLike) -> FloatArray:
    """:func:`quat_exp` for large batches ``(..., 3)`` → ``(..., 4)``: the same formula, with the
    norm summed by ``einsum`` (faster on large batches; it can differ from :func:`quat_exp` in the
    last bit).  The smoothing filters use it, so their outputs are defined by it."""
    u = np.asarray(half_rotvec, dtype=float)
    a = np.sqrt(np.einsum("...i,...i->...", u, u))
    return np.concatenate([np.cos(a)[..., None], (np.sinc(a / np.pi))[..., None] * u], axis=-1)


def quat_from_rotation_vector(rotvec: ArrayLike) -> FloatArray:
    """Unit quaternion of the rotation by ``|θ|`` [rad] about ``θ/|θ|`` (``θ`` of shape (..., 3))."""
    rotvec = np.asarray(rotvec, dtype=float)
    if rotvec.shape[-1] != 3:
        raise ValueError(f"rotvec: expected shape (..., 3), got {rotvec.shape}")
    return quat_exp(0.5 * rotvec)


def quat_log(q: ArrayLike) -> FloatArray:
    """Vector part of the logarithm of a unit quaternion (half the rotation vector)."""
    q = np.asarray(q, dtype=float)
    w = np.clip(q[..., :1], -1.0, 1.0)
    v = q[..., 1:]
    vn = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = np.arctan2(vn, w)
    scale = np.where(vn > 1e-300, angle / np.where(vn > 1e-300, vn, 1.0), 1.0)
    return scale * v


def quat_log_continuous(q: ArrayLike) -> FloatArray:
    """Half rotation vector ``(..., 3)`` of unit quaternions ``(..., 4)``, *without* a sign flip.

    The formula of :func:`quat_log` without its clip of ``w`` and with the norm summed by
    ``einsum`` (faster on large batches; it can differ from :func:`quat_log` in the last bit).  For
    a sign-continuous sequence (:func:`make_sign_continuous`) taken relative to one of its own
    samples, ``q_c* ∘ q_j``, this is the continuous branch (valid for relative rotations below 2π
    within the stencil).  The smoothing filters use it, so their outputs are defined by it.
    """
    q = np.asarray(q, dtype=float)
    v = q[..., 1:]
    vn = np.sqrt(np.einsum("...i,...i->...", v, v))
    angle = np.arctan2(vn, q[..., 0])
    safe = np.where(vn > 1e-300, vn, 1.0)
    scale = np.where(vn > 1e-300, angle / safe, 1.0)
    return scale[..., None] * v


def quat_to_rotation_vector(q: ArrayLike) -> FloatArray:
    """Rotation vector (axis × angle, angle in [0, π]) of a unit quaternion; ``q`` and ``−q`` agree."""
    q = np.asarray(q, dtype=float)
    sign = np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return 2.0 * quat_log(sign * q)


def rotation_angle_between(q_a: ArrayLike, q_b: ArrayLike) -> FloatArray:
    """Angle [rad] of the relative rotation ``q_a* ∘ q_b``, in [0, π]."""
    rel = quat_multiply(quat_conjugate(q_a), q_b)
    return np.linalg.norm(quat_to_rotation_vector(rel), axis=-1)


def so3_right_jacobian_times(phi: ArrayLike, x: ArrayLike) -> FloatArray:
    """``J_r(φ) x`` for rotation vectors ``φ`` [rad] and vectors ``x``, both (..., 3).

    ``J_r = I − a S(φ) + b S(φ)²`` with ``a = (1 − cos θ)/θ²``, ``b = (θ − sin θ)/θ³``,
    ``θ = |φ|`` (Taylor series below θ = 1e-4).  It maps the rate of a rotation vector to the body
    rate: ``d/dt exp(φ) = exp(φ) S(J_r(φ) φ̇)``, so ``ω_B = J_r(φ) φ̇`` for ``q = q_0 ∘ exp(φ/2)``.
    """
    phi = np.asarray(phi, dtype=float)
    x = np.asarray(x, dtype=float)
    th2 = np.einsum("...i,...i->...", phi, phi)
    th = np.sqrt(th2)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (ths - np.sin(ths)) / ths**3)
    cx = np.cross(phi, x)
    return x - a[..., None] * cx + b[..., None] * np.cross(phi, cx)


def quat_to_scipy(q: ArrayLike) -> FloatArray:
    """Scalar-first ``[w, x, y, z]`` → scipy's scalar-last ``[x, y, z, w]``."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def quat_from_scipy(q_xyzw: ArrayLike) -> FloatArray:
    """scipy's scalar-last ``[x, y, z, w]`` → scalar-first ``[w, x, y, z]``."""
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


# ---------------------------------------------------------------------------- dual quaternions
def as_dual_quaternion(d: ArrayLike, name: str = "d") -> FloatArray:
    """Validate and return ``d`` as a float array of shape ``(..., 8)`` = ``[d_a, d_b]``."""
    arr = np.asarray(d, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 8:
        raise ValueError(
            f"{name}: expected dual quaternion [a_w, a_x, a_y, a_z, b_w, b_x, b_y, b_z] of shape "
            f"(..., 8), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: dual quaternion contains non-finite values")
    return arr


def dq_multiply(d1: ArrayLike, d2: ArrayLike) -> FloatArray:
    """Dual-quaternion product ``d1⊗d2 = a1∘a2 + ε (a1∘b2 + b1∘a2)``; shapes broadcast over (..., 8)."""
    d1 = as_dual_quaternion(d1, "d1")
    d2 = as_dual_quaternion(d2, "d2")
    a1, b1 = d1[..., :4], d1[..., 4:]
    a2, b2 = d2[..., :4], d2[..., 4:]
    return np.concatenate([quat_multiply(a1, a2), quat_multiply(a1, b2) + quat_multiply(b1, a2)], axis=-1)


def dq_conjugate(d: ArrayLike) -> FloatArray:
    """Conjugate of both parts, ``d* = a* + ε b*`` (the inverse of a unit dual quaternion)."""
    d = as_dual_quaternion(d)
    out = d.copy()
    out[..., 1:4] *= -1.0
    out[..., 5:8] *= -1.0
    return out


def pose_to_dq(p_I: ArrayLike, q_IB: ArrayLike) -> FloatArray:
    """Unit DQ ``p = q + ε ½ l̂∘q`` of the pose (position ``p_I`` (..., 3) [m], attitude ``q_IB``
    (..., 4), assumed unit) → (..., 8)."""
    q = as_quaternion(q_IB, "q_IB")
    l = np.asarray(p_I, dtype=float)
    if l.ndim == 0 or l.shape[-1] != 3:
        raise ValueError(f"p_I: expected position of shape (..., 3), got {l.shape}")
    l_hat = np.concatenate([np.zeros((*l.shape[:-1], 1)), l], axis=-1)
    q_b, l_hat = np.broadcast_arrays(q, l_hat)
    return np.concatenate([q_b, 0.5 * quat_multiply(l_hat, q_b)], axis=-1)
