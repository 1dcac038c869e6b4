"""Continuous Newton–Euler equations of a free rigid body about its reference point B.

Body twist ``V = [ω; v]`` (``v`` the velocity of B), body wrench ``W = [τ; F]`` (torque about B),
both in body coordinates (docs/dynamics.md#newton-euler-about-b):

    M V̇ + [ω×L + v×p ; ω×p] = W,     [L; p] = M V.

The same equations are linear in π: ``Y(ω, v, ω̇, v̇) π = W``.  These functions are the ground
truth that every discrete regressor and the simulator are tested against.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import skew
from adaptive.inertia import InertialParameters

FloatArray = NDArray[np.float64]

__all__ = [
    "G_matrix",
    "newton_euler_bias",
    "newton_euler_regressor",
    "newton_euler_wrench",
]


def G_matrix(phi: ArrayLike) -> FloatArray:
    """``G(φ)`` with ``J_B φ = G(φ) [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz]``; shape (..., 3, 6)."""
    phi = np.asarray(phi, dtype=float)
    p1, p2, p3 = phi[..., 0], phi[..., 1], phi[..., 2]
    out = np.zeros((*phi.shape[:-1], 3, 6))
    out[..., 0, 0] = p1
    out[..., 0, 3] = p2
    out[..., 0, 4] = p3
    out[..., 1, 1] = p2
    out[..., 1, 3] = p1
    out[..., 1, 5] = p3
    out[..., 2, 2] = p3
    out[..., 2, 4] = p1
    out[..., 2, 5] = p2
    return out


def newton_euler_bias(params: InertialParameters, twist_B: ArrayLike) -> FloatArray:
    """Velocity-dependent wrench ``[ω×L + v×p ; ω×p]`` [Nm, N] for the body twist ``[ω; v]``."""
    V = np.asarray(twist_B, dtype=float)
    omega, v = V[:3], V[3:]
    Lp = params.spatial_inertia() @ V
    L, p = Lp[:3], Lp[3:]
    return np.concatenate([np.cross(omega, L) + np.cross(v, p), np.cross(omega, p)])


def newton_euler_wrench(params: InertialParameters, twist_B: ArrayLike, twist_dot_B: ArrayLike) -> FloatArray:
    """Inverse dynamics: the body wrench ``[τ_B; F_B]`` producing ``V̇`` at twist ``V``."""
    return params.spatial_inertia() @ np.asarray(twist_dot_B, dtype=float) + newton_euler_bias(
        params, twist_B
    )


def newton_euler_regressor(
    omega_B: ArrayLike, v_B: ArrayLike, omega_dot_B: ArrayLike, v_dot_B: ArrayLike
) -> FloatArray:
    """6×10 regressor ``Y`` with ``Y π = W`` (docs/dynamics.md#regressor-y); inputs of shape (..., 3).

    ``Y = [[G(ω̇) + S(ω) G(ω), −S(v̇) + S(v×ω), 0], [0, S(ω̇) + S(ω)², v̇ + ω×v]]``.
    """
    w = np.asarray(omega_B, dtype=float)
    v = np.asarray(v_B, dtype=float)
    wd = np.asarray(omega_dot_B, dtype=float)
    vd = np.asarray(v_dot_B, dtype=float)
    Sw = skew(w)
    out = np.zeros((*w.shape[:-1], 6, 10))
    out[..., :3, :6] = G_matrix(wd) + Sw @ G_matrix(w)
    out[..., :3, 6:9] = -skew(vd) + skew(np.cross(v, w))
    out[..., 3:, 6:9] = skew(wd) + Sw @ Sw
    out[..., 3:, 9] = vd + np.cross(w, v)
    return out
