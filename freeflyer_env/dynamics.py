"""Rigid-body dynamics of a free-flyer in micro-gravity (the simulator's ground truth).

State (13,): ``[q_IB (w, x, y, z), p_I (3), omega_B (3), v_B (3)]`` — attitude body→inertial
(scalar first), position of the reference point B in inertial coordinates [m], body angular
velocity [rad/s] and body velocity of B [m/s].  The body wrench ``[τ_B; F_B]`` (torque about B)
is held constant over each control interval (zero-order hold).  Continuous Newton–Euler about B
with a CoM offset (ESTIMATOR_SPEC §2):

    M V̇ = W − [ω×L + v×p ; ω×p] + M d,    q̇ = ½ q∘[0, ω],    ṗ_I = R(q) v_B,

with ``d`` an optional unmeasured disturbance acceleration (body twist rate, held per interval).

This module integrates those equations directly; it never uses the DQVI (which would test the
estimator against its own model).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from adaptive.dualquat import quat_to_rotation_matrix
from adaptive.inertia import InertialParameters

FloatArray = NDArray[np.float64]

STATE_DIM = 13
IDX_Q = slice(0, 4)
IDX_P = slice(4, 7)
IDX_OMEGA = slice(7, 10)
IDX_V = slice(10, 13)

__all__ = [
    "STATE_DIM",
    "RigidBodyModel",
    "initial_state",
    "integrate_interval",
    "integrate_interval_reference",
    "simulate",
    "simulate_reference",
    "state_derivative",
]


def initial_state(
    q_IB: ArrayLike = (1.0, 0.0, 0.0, 0.0),
    p_I: ArrayLike = (0.0, 0.0, 0.0),
    omega_B: ArrayLike = (0.0, 0.0, 0.0),
    v_B: ArrayLike = (0.0, 0.0, 0.0),
) -> FloatArray:
    """Pack a 13-vector state (the quaternion is normalised)."""
    q = np.asarray(q_IB, dtype=float)
    return np.concatenate([q / np.linalg.norm(q), p_I, omega_B, v_B]).astype(float)


def state_derivative(
    state: ArrayLike,
    params: InertialParameters,
    wrench_B: ArrayLike,
    accel_disturbance_B: ArrayLike | None = None,
) -> FloatArray:
    """Time derivative of the 13-vector state (reference implementation, plain numpy)."""
    x = np.asarray(state, dtype=float)
    q, omega, v = x[IDX_Q], x[IDX_OMEGA], x[IDX_V]
    M = params.spatial_inertia()
    V = x[7:13]
    L, p = (M @ V)[:3], (M @ V)[3:]
    bias = np.concatenate([np.cross(omega, L) + np.cross(v, p), np.cross(omega, p)])
    V_dot = np.linalg.solve(M, np.asarray(wrench_B, dtype=float) - bias)
    if accel_disturbance_B is not None:
        V_dot = V_dot + np.asarray(accel_disturbance_B, dtype=float)
    w, qx, qy, qz = q
    ox, oy, oz = omega
    q_dot = 0.5 * np.array(
        [
            -qx * ox - qy * oy - qz * oz,
            w * ox + qy * oz - qz * oy,
            w * oy - qx * oz + qz * ox,
            w * oz + qx * oy - qy * ox,
        ]
    )
    p_dot = quat_to_rotation_matrix(q) @ v
    return np.concatenate([q_dot, p_dot, V_dot])


def integrate_interval_reference(
    state: ArrayLike,
    params: InertialParameters,
    wrench_B: ArrayLike,
    dt: float,
    accel_disturbance_B: ArrayLike | None = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> FloatArray:
    """One held-wrench interval with scipy ``solve_ivp`` (DOP853); renormalises q at the end.

    This is the accuracy reference, not the simulator's hot path.
    """
    sol = solve_ivp(
        lambda _t, x: state_derivative(x, params, wrench_B, accel_disturbance_B),
        (0.0, dt),
        np.asarray(state, dtype=float),
        method="DOP853",
        rtol=rtol,
        atol=atol,
    )
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    out = sol.y[:, -1].copy()
    out[IDX_Q] /= np.linalg.norm(out[IDX_Q])
    return out


def simulate_reference(
    state0: ArrayLike,
    params: InertialParameters,
    wrenches_B: ArrayLike,
    dt: float,
    accel_disturbances_B: ArrayLike | None = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> FloatArray:
    """States (N+1, 13) at ``t_k = k dt`` under held wrenches (N, 6), by :func:`solve_ivp`."""
    W = np.asarray(wrenches_B, dtype=float)
    D = None if accel_disturbances_B is None else np.asarray(accel_disturbances_B, dtype=float)
    out = np.empty((len(W) + 1, STATE_DIM))
    out[0] = state0
    for k in range(len(W)):
        out[k + 1] = integrate_interval_reference(
            out[k], params, W[k], dt, None if D is None else D[k], rtol, atol
        )
    return out


class RigidBodyModel:
    """Quantities of one parameter set precomputed for fast integration (built once per
    parameter change, e.g. at a grasp).  PLACEHOLDER: the fast integrator replaces this."""

    def __init__(self, params: InertialParameters) -> None:
        self.params = params

    @classmethod
    def from_params(cls, params: InertialParameters) -> RigidBodyModel:
        return cls(params)


def integrate_interval(
    state: ArrayLike,
    model: RigidBodyModel,
    wrench_B: ArrayLike,
    dt: float,
    accel_disturbance_B: ArrayLike | None = None,
) -> FloatArray:
    """Advance the state over one held-wrench interval of length ``dt`` (q renormalised).

    PLACEHOLDER (slow, exact): delegates to the solve_ivp reference until the fixed-step
    high-order integrator lands; the signature is final.
    """
    return integrate_interval_reference(state, model.params, wrench_B, dt, accel_disturbance_B)


def simulate(
    state0: ArrayLike,
    params: InertialParameters,
    wrenches_B: ArrayLike,
    dt: float,
    accel_disturbances_B: ArrayLike | None = None,
) -> FloatArray:
    """States (N+1, 13) at ``t_k = k dt`` under held wrenches (N, 6) with the fast integrator."""
    model = RigidBodyModel.from_params(params)
    W = np.asarray(wrenches_B, dtype=float)
    D = None if accel_disturbances_B is None else np.asarray(accel_disturbances_B, dtype=float)
    out = np.empty((len(W) + 1, STATE_DIM))
    out[0] = state0
    for k in range(len(W)):
        out[k + 1] = integrate_interval(out[k], model, W[k], dt, None if D is None else D[k])
    return out
