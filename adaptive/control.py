"""Model-based SE(3) tracking controller for a free-flyer (computed-torque on the rigid body).

Inputs: the measured pose ``[p_I, q_IB]`` (7,), the measured body twist ``[ω; v]`` (6,) (``v`` the
velocity of the reference point B) and a :class:`~adaptive.trajectory.ReferenceState`.  Output:
the body wrench ``[τ; F]`` (6,), torque about B, body coordinates (docs/conventions.md#frames-and-orderings).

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

The law is continuous-time; the wrench is held over each control interval (zero-order hold), so
keep ``ω_n Δt ≤ 0.1`` (:data:`MAX_OMEGA_DT`; the defaults give 0.05 at Δt = 0.05 s).  The hold
makes the feed-forward lag by Δt/2 and turns the body-fixed force with the body within an
interval; the residual tracking error with the *true* model is first order in Δt and grows with
the reference's jerk.  Measured
(tests/adaptive/test_control.py scenarios, 5 kg robot + 4 kg payload at 0.48 m, Δt = 0.05 s):

    reference                     model        RMS position   RMS attitude
    2.3 m + 160° in 4 s           true          7.3 mm         0.35°
                                  pre-grasp     103 mm         3.1°
    2 m + 90° in 20 s             true          0.13 mm        0.005°
                                  pre-grasp     11.8 mm        0.42°

In micro-gravity a wrong model leaves no steady-state error at rest, only an error while the
reference accelerates, ``≈ (μ − 1) a_ref / (μ k_p)`` per axis for a model mass ``μ`` times the
truth's (what adaptation removes).  Stiffer gains divide it (:func:`robust_tracking_gains`
chooses them from the pose noise, the control interval and the largest model over-estimate the
sampled loop must tolerate); optional integral action (``TrackingGains`` integral rates) leaves
one proportional to the reference's jerk instead.  docs/control.md derives both, the sampled
loop's stability (:func:`zoh_error_matrix`) and the benchmark's laws (:data:`CONTROL_LAWS`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.control_gains import (
    CONTROL_LAWS,
    MAX_INERTIA_RATIO,
    MAX_MASS_RATIO,
    MAX_OMEGA_DT,
    TrackingGains,
    _finite_nonneg,
    robust_frequency,
    robust_tracking_gains,
    zoh_error_matrix,
)
from adaptive.inertia import InertialParameters, is_pd_pseudo_inertia
from adaptive.trajectory import QUAT_NORM_TOL, ReferenceState, as_twist

FloatArray = NDArray[np.float64]
SaturationMode = Literal["scale", "clip"]

__all__ = [
    "CONTROL_LAWS",
    "MAX_INERTIA_RATIO",
    "MAX_MASS_RATIO",
    "MAX_OMEGA_DT",
    "ControlTerms",
    "SE3TrackingController",
    "TrackingError",
    "TrackingGains",
    "robust_frequency",
    "robust_tracking_gains",
    "saturate_wrench",
    "tracking_error",
    "zoh_error_matrix",
]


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


# ---------------------------------------------------------------------------- scalar kernel
# The law runs once per control step next to a simulator step of some tens of µs, so it is written
# on Python floats (3-vectors as tuples, rotation matrices as row-major 9-tuples): numpy's per-call
# overhead on 3-vectors would dominate it.  Every formula below is one line of the module docstring.
Vec3 = tuple[float, float, float]
Mat3 = tuple[float, float, float, float, float, float, float, float, float]


def _components(value: ArrayLike, n: int, name: str, what: str) -> list[float]:
    """``value`` as ``n`` finite floats; ValueError naming ``name`` otherwise."""
    if type(value) is np.ndarray and value.shape == (n,) and value.dtype == np.float64:
        out = value.tolist()
    else:
        arr = np.asarray(value, dtype=float)
        if arr.shape != (n,):
            raise ValueError(f"{name}: expected {what} of shape ({n},), got {arr.shape}")
        out = arr.tolist()
    total = sum(out)
    if total - total != 0.0:  # NaN iff some entry is NaN or ±inf (or the sum overflows)
        raise ValueError(f"{name}: contains non-finite (or overflowing) values: {out}")
    return out


def _pose_components(pose_I: ArrayLike) -> list[float]:
    """``[px, py, pz, qw, qx, qy, qz]`` validated, the quaternion renormalised."""
    pose = _components(pose_I, 7, "pose_I", "pose [px, py, pz, qw, qx, qy, qz]")
    n = math.sqrt(pose[3] * pose[3] + pose[4] * pose[4] + pose[5] * pose[5] + pose[6] * pose[6])
    if abs(n - 1.0) > QUAT_NORM_TOL:
        raise ValueError(
            f"pose_I: quaternion [qw, qx, qy, qz] must have unit norm (within {QUAT_NORM_TOL:g}), "
            f"got norm {n:.6g}"
        )
    return pose[:3] + [x / n for x in pose[3:]]


def _check_ref(ref: Any) -> ReferenceState:
    if not isinstance(ref, ReferenceState):
        raise ValueError(f"ref: expected an adaptive.trajectory.ReferenceState, got {type(ref).__name__}")
    return ref


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _add(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _lincomb(ka: float, a: Sequence[float], kb: float, b: Sequence[float]) -> Vec3:
    """``ka a + kb b``."""
    return (ka * a[0] + kb * b[0], ka * a[1] + kb * b[1], ka * a[2] + kb * b[2])


def _mat_T_vec(R: Mat3, x: Sequence[float]) -> Vec3:
    """``Rᵀ x``."""
    return (
        R[0] * x[0] + R[3] * x[1] + R[6] * x[2],
        R[1] * x[0] + R[4] * x[1] + R[7] * x[2],
        R[2] * x[0] + R[5] * x[1] + R[8] * x[2],
    )


def _sym_vec(J: Sequence[float], x: Sequence[float]) -> Vec3:
    """``J x`` for ``J = [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz]``."""
    return (
        J[0] * x[0] + J[3] * x[1] + J[4] * x[2],
        J[3] * x[0] + J[1] * x[1] + J[5] * x[2],
        J[4] * x[0] + J[5] * x[1] + J[2] * x[2],
    )


def _rotation(q: Sequence[float]) -> Mat3:
    """``R(q)`` (body → inertial) of a unit quaternion, row-major."""
    w, x, y, z = q
    return (
        w * w + x * x - y * y - z * z,
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        w * w - x * x + y * y - z * z,
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        w * w - x * x - y * y + z * z,
    )


def _attitude_error(q_IB: Sequence[float], q_ref_IB: Sequence[float]) -> tuple[Vec3, Mat3]:
    """``(φ, R_e)``: rotation vector of ``q_e = q_ref* ∘ q`` (angle in [0, π]) and ``R_e = R(q_e)``."""
    a0, a1, a2, a3 = q_ref_IB[0], -q_ref_IB[1], -q_ref_IB[2], -q_ref_IB[3]
    b0, b1, b2, b3 = q_IB
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    x = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    y = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    z = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    R_e = _rotation((w, x, y, z))
    sign = 1.0 if w >= 0.0 else -1.0  # q and −q are the same attitude: take the short way
    vn = math.sqrt(x * x + y * y + z * z)
    k = sign * 2.0 * math.atan2(vn, abs(w)) / vn if vn > 1e-12 else 2.0 / w
    return (k * x, k * y, k * z), R_e


def tracking_error(pose_I: ArrayLike, twist_B: ArrayLike, ref: ReferenceState) -> TrackingError:
    """Errors of the measured pose ``[p_I, q_IB]`` (7,) and body twist (6,) w.r.t. ``ref``."""
    pose = _pose_components(pose_I)
    V = _components(twist_B, 6, "twist_B", "twist [wx, wy, wz, vx, vy, vz]")
    ref = _check_ref(ref)
    ref_pose, ref_twist = ref.pose_I.tolist(), ref.twist_B.tolist()
    phi, R_e = _attitude_error(pose[3:], ref_pose[3:])
    return TrackingError(
        position_I=np.array(_sub(pose[:3], ref_pose[:3])),
        attitude_B=np.array(phi),
        omega_B=np.array(_sub(V[:3], _mat_T_vec(R_e, ref_twist[:3]))),
        v_B=np.array(_sub(V[3:], _mat_T_vec(R_e, ref_twist[3:]))),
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
        control_dt: the control interval Δt [s] over which each wrench is held; required (and
            only used) when ``gains`` has integral action (:attr:`TrackingGains.has_integral`).

    Without integral action the only state is the model (and the fixed gains and limits):
    :meth:`compute` is a pure function of its arguments and the current model.  With it, each
    :meth:`compute` (or :meth:`compute_terms`) call is one control interval: the integrals of the
    position error (inertial) and of the attitude error (body) advance by ``e Δt`` after the call,
    unless the wrench was saturated (conditional integration, the anti-windup of
    docs/control.md#anti-windup-and-model-swaps).  A model swap keeps them; :meth:`reset_integral`
    clears them.
    """

    def __init__(
        self,
        model: InertialParameters | Any,
        gains: TrackingGains | None = None,
        torque_limit_B: ArrayLike | None = None,
        force_limit_B: ArrayLike | None = None,
        saturation: SaturationMode = "scale",
        control_dt: float | None = None,
    ) -> None:
        self.model_version = -1
        """Counts the model swaps (0 after construction): a cheap test whether the model changed."""
        self.set_model(model)
        if gains is None:
            gains = TrackingGains()
        if not isinstance(gains, TrackingGains):
            raise ValueError(f"gains: expected TrackingGains, got {type(gains).__name__}")
        self._gains = gains
        self._kp_R, self._kd_R = gains.kp_attitude, gains.kd_attitude
        self._kp_p, self._kd_p = gains.kp_position, gains.kd_position
        self._ki_R, self._ki_p = gains.ki_attitude, gains.ki_position
        self._integral = gains.has_integral
        if control_dt is not None:
            control_dt = _finite_nonneg(control_dt, "control_dt", positive=True)
        elif self._integral:
            raise ValueError(
                "control_dt: required (a positive interval [s]) when the gains have integral action"
            )
        self._dt = control_dt
        self._int_p: Vec3 = (0.0, 0.0, 0.0)
        self._int_R: Vec3 = (0.0, 0.0, 0.0)
        if saturation not in ("scale", "clip"):
            raise ValueError(f"saturation: expected 'scale' or 'clip', got {saturation!r}")
        self._saturation: SaturationMode = saturation
        limit = np.concatenate(
            [_limits(torque_limit_B, "torque_limit_B"), _limits(force_limit_B, "force_limit_B")]
        )
        limit.setflags(write=False)
        self._limit = limit
        self._limited = bool(np.any(np.isfinite(limit)))
        self._limit_list = limit.tolist()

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
        self._model: InertialParameters | None = model
        # m, c = m r and J_B (6 entries) as floats for the kernel
        self._mass = model.mass
        self._first_moment = tuple(model.first_moment_B.tolist())
        self._J6 = (*np.diag(model.inertia_B).tolist(), *model.inertia_B[[0, 0, 1], [1, 2, 2]].tolist())
        self._pi: FloatArray | None = None
        self.model_version += 1

    def set_model_pi(self, pi: ArrayLike) -> None:
        """Replace the model by the parameter vector ``π`` (10,) ``[J_B (6), m r (3), m]``: the
        cheap swap for an adaptive loop (no :class:`InertialParameters` is built until
        :attr:`model` is read).  ValueError unless ``π`` is 10 finite numbers with ``P(π) ≻ 0``
        (:func:`~adaptive.inertia.is_pd_pseudo_inertia`), as :meth:`set_model`."""
        if type(pi) is np.ndarray and pi.shape == (10,) and pi.dtype == np.float64:
            values = pi.tolist()  # (the adaptive loop's own candidates: no copy via asarray)
            if not math.isfinite(sum(values)):
                raise ValueError(f"model: contains non-finite values: {values}")
        else:
            values = _components(pi, 10, "model", "a pi 10-vector [J_B (6), m r (3), m]")
        if not is_pd_pseudo_inertia(values):
            raise ValueError(
                "model: not physically consistent (the pseudo-inertia P(pi) is not positive definite)"
            )
        self._pi = np.array(values)
        self._model = None
        self._mass = values[9]
        self._first_moment = (values[6], values[7], values[8])
        self._J6 = tuple(values[:6])
        self.model_version += 1

    @property
    def model(self) -> InertialParameters:
        """The inertial parameters the controller currently believes."""
        if self._model is None:
            assert self._pi is not None
            self._model = InertialParameters.from_pi(self._pi)
        return self._model

    def model_mass_com(self) -> tuple[float, FloatArray]:
        """The model's mass [kg] and CoM offset ``com_B`` (3,) [m], without building
        :attr:`model` after a :meth:`set_model_pi` swap."""
        if self._pi is None:
            return self.model.mass, self.model.com_B
        return float(self._pi[9]), self._pi[6:9] / self._pi[9]

    @property
    def model_pi(self) -> FloatArray:
        """The model's π (10,) (a copy)."""
        return self.model.pi if self._pi is None else self._pi.copy()

    @property
    def gains(self) -> TrackingGains:
        return self._gains

    @property
    def control_dt(self) -> float | None:
        """The control interval Δt [s] of the integral action (None if not given)."""
        return self._dt

    @property
    def integral_state(self) -> tuple[FloatArray, FloatArray]:
        """``(∫e_p dt [m s] inertial, ∫φ dt [rad s] body)``, zeros without integral action."""
        return np.array(self._int_p), np.array(self._int_R)

    def reset_integral(self) -> None:
        """Clear the integrals of the errors (e.g. at a new reference)."""
        self._int_p = (0.0, 0.0, 0.0)
        self._int_R = (0.0, 0.0, 0.0)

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
        return np.array(self._evaluate(pose_I, twist_B, ref)[0])

    def compute_terms(self, pose_I: ArrayLike, twist_B: ArrayLike, ref: ReferenceState) -> ControlTerms:
        """As :meth:`compute`, also returning the feed-forward and feedback parts and the errors."""
        wrench, unsaturated, feedforward, feedback, (e_p, phi, e_omega, e_v), saturated = self._evaluate(
            pose_I, twist_B, ref
        )
        error = TrackingError(np.array(e_p), np.array(phi), np.array(e_omega), np.array(e_v))
        return ControlTerms(
            np.array(wrench),
            np.array(unsaturated),
            np.array(feedforward),
            np.array(feedback),
            error,
            saturated,
        )

    def _spatial_inertia_times(self, alpha: Vec3, accel: Vec3) -> tuple[Vec3, Vec3]:
        """``M̂ [α; a] = [J_B α + c × a ; m a − c × α]`` (``c = m r``)."""
        c, m = self._first_moment, self._mass
        return _add(_sym_vec(self._J6, alpha), _cross(c, accel)), _lincomb(m, accel, -1.0, _cross(c, alpha))

    def _evaluate(self, pose_I: ArrayLike, twist_B: ArrayLike, ref: ReferenceState) -> tuple[Any, ...]:
        pose = _pose_components(pose_I)
        V = _components(twist_B, 6, "twist_B", "twist [wx, wy, wz, vx, vy, vz]")
        ref = _check_ref(ref)
        ref_pose, ref_twist, ref_twist_dot = (
            ref.pose_I.tolist(),
            ref.twist_B.tolist(),
            ref.twist_dot_B.tolist(),
        )
        omega, v = V[:3], V[3:]
        omega_ref, v_ref = ref_twist[:3], ref_twist[3:]

        # errors
        phi, R_e = _attitude_error(pose[3:], ref_pose[3:])
        omega_ref_B = _mat_T_vec(R_e, omega_ref)  # reference rates transported into the current body
        v_ref_B = _mat_T_vec(R_e, v_ref)
        e_p_I = _sub(pose[:3], ref_pose[:3])
        e_omega = _sub(omega, omega_ref_B)
        e_v = _sub(v, v_ref_B)

        # feed-forward acceleration: the reference's, transported, minus the frame terms
        alpha_ff = _sub(_mat_T_vec(R_e, ref_twist_dot[:3]), _cross(omega, omega_ref_B))
        accel_ref_B = _mat_T_vec(R_e, _add(ref_twist_dot[3:], _cross(omega_ref, v_ref)))
        accel_ff = _sub(accel_ref_B, _cross(omega, v))
        # feedback acceleration
        alpha_fb = _lincomb(-self._kp_R, phi, -self._kd_R, e_omega)
        R = _rotation(pose[3:])
        e_p_B = _mat_T_vec(R, e_p_I)
        accel_fb = _lincomb(-self._kp_p, e_p_B, -self._kd_p, e_v)
        if self._integral:  # − k_i ∫e dt, the position integral (inertial) rotated into the body
            alpha_fb = _lincomb(1.0, alpha_fb, -self._ki_R, self._int_R)
            accel_fb = _lincomb(1.0, accel_fb, -self._ki_p, _mat_T_vec(R, self._int_p))

        # inverse dynamics of the model at the measured twist: M̂ a_ff + [ω×L + v×p ; ω×p], [L; p] = M̂ V
        L, p = self._spatial_inertia_times(omega, v)
        tau_ff, force_ff = self._spatial_inertia_times(alpha_ff, accel_ff)
        tau_ff = _add(tau_ff, _add(_cross(omega, L), _cross(v, p)))
        force_ff = _add(force_ff, _cross(omega, p))
        tau_fb, force_fb = self._spatial_inertia_times(alpha_fb, accel_fb)
        feedforward = (*tau_ff, *force_ff)
        feedback = (*tau_fb, *force_fb)
        unsaturated = tuple(a + b for a, b in zip(feedforward, feedback, strict=True))
        wrench, saturated = self._saturate(unsaturated)
        if self._integral and not saturated:  # conditional integration (anti-windup)
            dt = self._dt
            self._int_p = _lincomb(1.0, self._int_p, dt, e_p_I)
            self._int_R = _lincomb(1.0, self._int_R, dt, phi)
        return wrench, unsaturated, feedforward, feedback, (e_p_I, phi, e_omega, e_v), saturated

    def _saturate(self, wrench: tuple[float, ...]) -> tuple[tuple[float, ...], bool]:
        if not self._limited:
            return wrench, False
        lim = self._limit_list
        if self._saturation == "clip":
            out = tuple(min(max(w, -li), li) for w, li in zip(wrench, lim, strict=True))
            return out, out != wrench
        worst = max(abs(w) / li for w, li in zip(wrench, lim, strict=True))
        return (tuple(w / worst for w in wrench), True) if worst > 1.0 else (wrench, False)

    def __repr__(self) -> str:
        return (
            f"SE3TrackingController(model={self.model!r}, gains={self._gains!r}, "
            f"wrench_limit_B={self._limit.tolist()}, saturation={self._saturation!r}, "
            f"control_dt={self._dt!r})"
        )
