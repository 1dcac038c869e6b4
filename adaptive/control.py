"""Model-based SE(3) tracking controller for a free-flyer (computed-torque on the rigid body).

Inputs: the measured pose ``[p_I, q_IB]`` (7,), the measured body twist ``[ω; v]`` (6,) (``v`` the
velocity of the reference point B) and a :class:`~adaptive.trajectory.ReferenceState`.  Output:
the body wrench ``[τ; F]`` (6,), torque about B, body coordinates (ARCHITECTURE §2).

Errors (no Euler angles; the rotational and translational errors are decoupled, so the position
of B converges along a straight line whatever the attitude error):

* attitude ``φ`` = rotation vector of ``q_e = q_ref* ∘ q`` (``R_e = R_refᵀ R``), shortest way
  round, ``|φ| ≤ π`` [rad]; the axis is the same in the current and the reference body frame;
* angular velocity ``e_ω = ω − R_eᵀ ω_ref`` (reference rate transported into the current body
  frame) [rad/s];
* position of B ``e_p = p − p_ref`` (inertial) [m] and ``e_v = v − R_eᵀ v_ref = Rᵀ (ṗ − ṗ_ref)``
  [m/s] (body).

Commanded body acceleration ``a = a_ff + a_fb`` with the reference acceleration transported into
the current body frame (exactly what keeps the errors' rates constant)

    a_ff = [R_eᵀ ω̇_ref − ω × (R_eᵀ ω_ref) ;  R_eᵀ (v̇_ref + ω_ref × v_ref) − ω × v]
    a_fb = [−k_R φ − d_R e_ω ;  −k_p Rᵀ e_p − d_p e_v]

and the wrench is the model's inverse dynamics at the measured twist,
``W = newton_euler_wrench(model, V, a) = M̂ a + bias_M̂(V)``.  With the true model, the closed loop
is exactly ``ë_p + d_p ė_p + k_p e_p = 0`` (inertial) and ``ė_ω = −k_R φ − d_R e_ω`` with
``φ̇ = J_r⁻¹(φ) e_ω`` (almost-globally asymptotically stable: ``½k_R|φ|² + ½|e_ω|²`` decreases at
the rate ``d_R|e_ω|²``), independent of the robot: the feedback gains are accelerations, scaled by
the model's spatial inertia ``M̂``, so one set of gains in rad/s works for any mass and inertia.
A wrong model leaves a tracking error ``≈ M⁻¹(M̂ − M) a`` divided by the gains: this is what the
online estimator removes.

The wrench is held over each control interval (zero-order hold); keep ``ω_n Δt ≲ 0.2`` (the
defaults give 0.05 at Δt = 0.05 s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.inertia import InertialParameters
from adaptive.trajectory import (
    ReferenceState,
    _cross3,
    _quat_conj_mul,
    _rotation_matrix,
    _rotvec_from_quat,
    as_pose,
    as_twist,
)

FloatArray = NDArray[np.float64]
SaturationMode = Literal["scale", "clip"]

__all__ = [
    "ControlTerms",
    "SE3TrackingController",
    "TrackingError",
    "TrackingGains",
    "saturate_wrench",
    "tracking_error",
]


def _finite_nonneg(value: float, name: str, positive: bool = False) -> float:
    x = float(value)
    if not np.isfinite(x) or x < 0.0 or (positive and x == 0.0):
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name}: expected a finite {kind} number, got {value!r}")
    return x


@dataclass(frozen=True)
class TrackingGains:
    """Feedback gains as second-order error dynamics per axis, ``ë + 2ζω_n ė + ω_n² e = 0``.

    * ``natural_frequency_position`` ω_n [rad/s] and ``damping_position`` ζ [-] of the position of
      B (default 1 rad/s, ζ = 1: critically damped, no overshoot towards a docking port;
      an initial error decays to 2 % in ≈ 5.8 s);
    * ``natural_frequency_attitude`` [rad/s] and ``damping_attitude`` [-] likewise for the attitude.

    Zero natural frequency and damping (:meth:`zero`) give pure feed-forward.
    """

    natural_frequency_position: float = 1.0
    damping_position: float = 1.0
    natural_frequency_attitude: float = 1.0
    damping_attitude: float = 1.0

    def __post_init__(self) -> None:
        for name in (
            "natural_frequency_position",
            "damping_position",
            "natural_frequency_attitude",
            "damping_attitude",
        ):
            object.__setattr__(self, name, _finite_nonneg(getattr(self, name), name))

    @classmethod
    def zero(cls) -> TrackingGains:
        """No feedback (feed-forward only)."""
        return cls(0.0, 0.0, 0.0, 0.0)

    @property
    def kp_position(self) -> float:
        """Position stiffness ``ω_n²`` [1/s²] (acceleration per metre of error)."""
        return self.natural_frequency_position**2

    @property
    def kd_position(self) -> float:
        """Velocity damping ``2ζω_n`` [1/s]."""
        return 2.0 * self.damping_position * self.natural_frequency_position

    @property
    def kp_attitude(self) -> float:
        """Attitude stiffness ``ω_n²`` [1/s²] (angular acceleration per radian of error)."""
        return self.natural_frequency_attitude**2

    @property
    def kd_attitude(self) -> float:
        """Angular-rate damping ``2ζω_n`` [1/s]."""
        return 2.0 * self.damping_attitude * self.natural_frequency_attitude


class TrackingError(NamedTuple):
    """Tracking errors of the measured state w.r.t. a reference (see the module docstring)."""

    position_I: FloatArray
    """``p − p_ref`` [m], inertial coordinates."""
    attitude_B: FloatArray
    """Rotation vector of ``q_ref* ∘ q`` [rad], body coordinates, norm ≤ π."""
    omega_B: FloatArray
    """``ω − R_eᵀ ω_ref`` [rad/s], body coordinates."""
    v_B: FloatArray
    """``v − R_eᵀ v_ref = Rᵀ(ṗ − ṗ_ref)`` [m/s], body coordinates."""

    @property
    def position_norm(self) -> float:
        """Distance of B from the reference's B [m]."""
        return float(np.linalg.norm(self.position_I))

    @property
    def attitude_angle(self) -> float:
        """Angle of the rotation from the reference attitude [rad], in [0, π]."""
        return float(np.linalg.norm(self.attitude_B))


class ControlTerms(NamedTuple):
    """The parts of one controller evaluation (all wrenches ``[τ about B; F]`` body, (6,))."""

    wrench_B: FloatArray
    """Commanded wrench after the actuator limits."""
    unsaturated_wrench_B: FloatArray
    """``feedforward_B + feedback_B`` before the limits."""
    feedforward_B: FloatArray
    """``M̂ a_ff + bias_M̂(V)``: inverse dynamics along the transported reference."""
    feedback_B: FloatArray
    """``M̂ a_fb``: the gains' acceleration scaled by the model's spatial inertia."""
    error: TrackingError
    saturated: bool
    """True if the limits changed the wrench."""


def _rotation_error(q_IB: FloatArray, q_ref_IB: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(φ, R_e)``: rotation vector of ``q_ref* ∘ q`` and ``R_e = R_refᵀ R``."""
    q_e = _quat_conj_mul(q_ref_IB, q_IB)
    return _rotvec_from_quat(q_e), _rotation_matrix(q_e)


def _inverse_dynamics(M: FloatArray, twist_B: FloatArray, twist_dot_B: FloatArray) -> FloatArray:
    """``M V̇ + [ω×L + v×p ; ω×p]`` with ``[L; p] = M V``: the same as
    :func:`adaptive.rigid_body.newton_euler_wrench` (tested), with ``M`` precomputed."""
    Lp = M @ twist_B
    omega, v, L, p = twist_B[:3], twist_B[3:], Lp[:3], Lp[3:]
    bias = np.concatenate([_cross3(omega, L) + _cross3(v, p), _cross3(omega, p)])
    return M @ twist_dot_B + bias


def _check_ref(ref: Any) -> ReferenceState:
    if not isinstance(ref, ReferenceState):
        raise ValueError(f"ref: expected an adaptive.trajectory.ReferenceState, got {type(ref).__name__}")
    return ref


def tracking_error(pose_I: ArrayLike, twist_B: ArrayLike, ref: ReferenceState) -> TrackingError:
    """Errors of the measured pose ``[p_I, q_IB]`` (7,) and body twist (6,) w.r.t. ``ref``."""
    pose = as_pose(pose_I, "pose_I")
    V = as_twist(twist_B, "twist_B")
    ref = _check_ref(ref)
    phi, R_e = _rotation_error(pose[3:], ref.q_IB)
    return TrackingError(
        position_I=pose[:3] - ref.p_I,
        attitude_B=phi,
        omega_B=V[:3] - R_e.T @ ref.omega_B,
        v_B=V[3:] - R_e.T @ ref.v_B,
    )


def _limits(value: ArrayLike | None, name: str) -> FloatArray:
    if value is None:
        return np.full(3, np.inf)
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(
            f"{name}: expected a positive scalar or a 3-vector per body axis, got shape {arr.shape}"
        )
    if np.any(np.isnan(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"{name}: limits must be positive (np.inf for none), got {arr}")
    return arr.copy()


def _saturate(wrench_B: FloatArray, limit_B: FloatArray, mode: str) -> tuple[FloatArray, bool]:
    if mode == "clip":
        out = np.clip(wrench_B, -limit_B, limit_B)
        return out, bool(np.any(out != wrench_B))
    if mode != "scale":
        raise ValueError(f"saturation: expected 'scale' or 'clip', got {mode!r}")
    worst = max((np.abs(wrench_B) / limit_B).tolist())
    return (wrench_B / worst, True) if worst > 1.0 else (wrench_B.copy(), False)


def saturate_wrench(wrench_B: ArrayLike, limit_B: ArrayLike, mode: SaturationMode = "scale") -> FloatArray:
    """Respect per-axis limits ``|W_i| ≤ limit_B[i]`` (6,) of a wrench ``[τ; F]`` [Nm, N].

    ``"scale"`` multiplies the whole wrench by the largest factor ``α ≤ 1`` that fits, keeping its
    direction; ``"clip"`` clips each component independently (uses every actuator fully but
    changes the direction).
    """
    W = as_twist(wrench_B, "wrench_B")
    lim = np.asarray(limit_B, dtype=float)
    if lim.shape != (6,) or np.any(np.isnan(lim)) or np.any(lim <= 0.0):
        raise ValueError(f"limit_B: expected 6 positive limits (np.inf for none), got {lim}")
    return _saturate(W, lim, mode)[0]


class SE3TrackingController:
    """Computed-torque SE(3) tracking controller using an inertial-parameter model (estimate).

    Arguments:
        model: the controller's belief about the robot (an :class:`InertialParameters`, a mapping
            with ``mass``, ``com_B``, ``inertia_B``, or a π 10-vector); must be physically
            consistent (so that the spatial inertia is positive definite).  Swap it with
            :meth:`set_model` whenever the estimator updates.
        gains: :class:`TrackingGains` (default ω_n = 1 rad/s, ζ = 1 for position and attitude).
        torque_limit_B: per-axis torque limit about B [Nm] (scalar or (3,)), ``None`` = unlimited.
        force_limit_B: per-axis force limit [N] (scalar or (3,)), ``None`` = unlimited.
        saturation: ``"scale"`` (default) scales the whole wrench down to the limits, keeping its
            direction: with a CoM offset the torque about B and the force are coupled
            (``τ ∋ m r × a``), and clipping one axis alone would turn a translation command into
            an unintended rotation (and vice versa); scaling instead slows the manoeuvre along
            the commanded screw.  ``"clip"`` clips per axis.

    The only state is the model (and the fixed gains and limits): :meth:`compute` is a pure
    function of its arguments and the current model.
    """

    def __init__(
        self,
        model: InertialParameters | Any,
        gains: TrackingGains | None = None,
        torque_limit_B: ArrayLike | None = None,
        force_limit_B: ArrayLike | None = None,
        saturation: SaturationMode = "scale",
    ) -> None:
        self.set_model(model)
        if gains is None:
            gains = TrackingGains()
        if not isinstance(gains, TrackingGains):
            raise ValueError(f"gains: expected TrackingGains, got {type(gains).__name__}")
        self._gains = gains
        self._kp_R, self._kd_R = gains.kp_attitude, gains.kd_attitude
        self._kp_p, self._kd_p = gains.kp_position, gains.kd_position
        if saturation not in ("scale", "clip"):
            raise ValueError(f"saturation: expected 'scale' or 'clip', got {saturation!r}")
        self._saturation: SaturationMode = saturation
        limit = np.concatenate(
            [_limits(torque_limit_B, "torque_limit_B"), _limits(force_limit_B, "force_limit_B")]
        )
        limit.setflags(write=False)
        self._limit = limit
        self._limited = bool(np.any(np.isfinite(limit)))

    # ------------------------------------------------------------------ configuration
    def set_model(self, params: InertialParameters | Any) -> None:
        """Replace the model (e.g. with the estimator's latest estimate); ValueError if it is not
        physically consistent."""
        try:
            model = InertialParameters.coerce(params, "model")
        except ValueError as exc:
            msg = str(exc)
            raise ValueError(msg if msg.startswith("model") else f"model: {msg}") from None
        model.require_consistent("model")
        self._model = model
        self._M = model.spatial_inertia()

    @property
    def model(self) -> InertialParameters:
        """The inertial parameters the controller currently believes."""
        return self._model

    @property
    def gains(self) -> TrackingGains:
        return self._gains

    @property
    def saturation(self) -> SaturationMode:
        return self._saturation

    @property
    def wrench_limit_B(self) -> FloatArray:
        """Per-axis limits ``[τx, τy, τz, Fx, Fy, Fz]`` [Nm, N] (inf = unlimited), read-only."""
        return self._limit

    # ------------------------------------------------------------------ control law
    def compute(self, pose_I: ArrayLike, twist_B: ArrayLike, ref: ReferenceState) -> FloatArray:
        """Body wrench ``[τ about B; F]`` (6,) [Nm, N] for the measured pose ``[p_I, q_IB]`` (7,)
        and body twist ``[ω; v]`` (6,), tracking ``ref``; within the actuator limits."""
        return self.compute_terms(pose_I, twist_B, ref).wrench_B

    def compute_terms(self, pose_I: ArrayLike, twist_B: ArrayLike, ref: ReferenceState) -> ControlTerms:
        """As :meth:`compute`, also returning the feed-forward and feedback parts and the errors."""
        pose = as_pose(pose_I, "pose_I")
        V = as_twist(twist_B, "twist_B")
        ref = _check_ref(ref)
        omega, v = V[:3], V[3:]
        phi, R_e = _rotation_error(pose[3:], ref.q_IB)
        omega_ref, v_ref = ref.twist_B[:3], ref.twist_B[3:]
        omega_dot_ref, v_dot_ref = ref.twist_dot_B[:3], ref.twist_dot_B[3:]
        # Reference vectors transported into the current body frame, R_eᵀ x, computed as rows xᵀ R_e:
        # rates, angular acceleration, and the body-coordinate acceleration of B, v̇ + ω × v.
        omega_ref_B, v_ref_B, omega_dot_ref_B, accel_ref_B = (
            np.array([omega_ref, v_ref, omega_dot_ref, v_dot_ref + _cross3(omega_ref, v_ref)]) @ R_e
        )
        position_error_I = pose[:3] - ref.p_I
        err = TrackingError(position_error_I, phi, omega - omega_ref_B, v - v_ref_B)

        a_ff = np.concatenate(
            [omega_dot_ref_B - _cross3(omega, omega_ref_B), accel_ref_B - _cross3(omega, v)]
        )
        a_fb = np.concatenate(
            [
                -self._kp_R * phi - self._kd_R * err.omega_B,
                -self._kp_p * (position_error_I @ _rotation_matrix(pose[3:])) - self._kd_p * err.v_B,
            ]
        )
        feedforward = _inverse_dynamics(self._M, V, a_ff)
        feedback = self._M @ a_fb
        unsaturated = feedforward + feedback
        if self._limited:
            wrench, saturated = _saturate(unsaturated, self._limit, self._saturation)
        else:
            wrench, saturated = unsaturated, False
        return ControlTerms(wrench, unsaturated, feedforward, feedback, err, saturated)

    def __repr__(self) -> str:
        return (
            f"SE3TrackingController(model={self._model!r}, gains={self._gains!r}, "
            f"wrench_limit_B={self._limit.tolist()}, saturation={self._saturation!r})"
        )
