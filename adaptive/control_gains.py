"""The gains of the tracking controller (:mod:`adaptive.control`): :class:`TrackingGains`, the
sampled one-axis loop (:func:`zoh_error_matrix`) and the rules that choose the benchmark's gains
from the pose noise, the control interval and the largest model over-estimate
(:func:`robust_tracking_gains`, :data:`CONTROL_LAWS`); docs/control.md derives them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "CONTROL_LAWS",
    "MAX_INERTIA_RATIO",
    "MAX_MASS_RATIO",
    "MAX_OMEGA_DT",
    "TrackingGains",
    "robust_frequency",
    "robust_tracking_gains",
    "zoh_error_matrix",
]


def _finite_nonneg(value: float, name: str, positive: bool = False) -> float:
    x = float(value)
    if not np.isfinite(x) or x < 0.0 or (positive and x == 0.0):
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name}: expected a finite {kind} number, got {value!r}")
    return x


@dataclass(frozen=True)
class TrackingGains:
    """Feedback gains as error dynamics per axis: ``ë + 2ζω_n ė + ω_n² e = 0`` (PD), or with an
    integral rate λ > 0 the third-order ``(d/dt + λ)(ë + 2ζω_n ė + ω_n² e) = 0`` (PID, see
    docs/control.md#integral-action).

    * ``natural_frequency_position`` ω_n [rad/s] and ``damping_position`` ζ [-] of the position of
      B (default 1 rad/s, ζ = 1: critically damped, no overshoot towards a docking port;
      an initial error decays to 2 % in ≈ 5.8 s);
    * ``natural_frequency_attitude`` [rad/s] and ``damping_attitude`` [-] likewise for the attitude;
    * ``integral_rate_position`` / ``integral_rate_attitude`` λ [rad/s] (default 0: no integral
      action): the extra real closed-loop pole at −λ that the integral of the error adds.  The
      gains are those of the polynomial ``(s + λ)(s² + 2ζω_n s + ω_n²)``:
      ``k_d = 2ζω_n + λ``, ``k_p = ω_n² + 2ζω_n λ``, ``k_i = λ ω_n²``.

    Zero natural frequency and damping (:meth:`zero`) give pure feed-forward.
    """

    natural_frequency_position: float = 1.0
    damping_position: float = 1.0
    natural_frequency_attitude: float = 1.0
    damping_attitude: float = 1.0
    integral_rate_position: float = 0.0
    integral_rate_attitude: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "natural_frequency_position",
            "damping_position",
            "natural_frequency_attitude",
            "damping_attitude",
            "integral_rate_position",
            "integral_rate_attitude",
        ):
            object.__setattr__(self, name, _finite_nonneg(getattr(self, name), name))

    @classmethod
    def zero(cls) -> TrackingGains:
        """No feedback (feed-forward only)."""
        return cls(0.0, 0.0, 0.0, 0.0)

    @property
    def kp_position(self) -> float:
        """Position stiffness ``ω_n² + 2ζω_n λ`` [1/s²] (acceleration per metre of error)."""
        w, lam = self.natural_frequency_position, self.integral_rate_position
        return w**2 + 2.0 * self.damping_position * w * lam

    @property
    def kd_position(self) -> float:
        """Velocity damping ``2ζω_n + λ`` [1/s]."""
        return 2.0 * self.damping_position * self.natural_frequency_position + self.integral_rate_position

    @property
    def ki_position(self) -> float:
        """Integral gain ``λ ω_n²`` [1/s³] (acceleration per metre-second of error)."""
        return self.integral_rate_position * self.natural_frequency_position**2

    @property
    def kp_attitude(self) -> float:
        """Attitude stiffness ``ω_n² + 2ζω_n λ`` [1/s²] (angular acceleration per radian of error)."""
        w, lam = self.natural_frequency_attitude, self.integral_rate_attitude
        return w**2 + 2.0 * self.damping_attitude * w * lam

    @property
    def kd_attitude(self) -> float:
        """Angular-rate damping ``2ζω_n + λ`` [1/s]."""
        return 2.0 * self.damping_attitude * self.natural_frequency_attitude + self.integral_rate_attitude

    @property
    def ki_attitude(self) -> float:
        """Integral gain ``λ ω_n²`` [1/s³] (angular acceleration per radian-second of error)."""
        return self.integral_rate_attitude * self.natural_frequency_attitude**2

    @property
    def has_integral(self) -> bool:
        """True if either integral rate is positive (the law then has state)."""
        return self.integral_rate_position > 0.0 or self.integral_rate_attitude > 0.0


#: The named laws of the docking benchmark (docs/control.md#the-benchmarks-laws): ``"pd"`` the
#: original law (:class:`TrackingGains` defaults: ω_n = 1 rad/s, ζ = 1); ``"robust"`` the PD gains
#: of :func:`robust_tracking_gains` for the robot's sensor noise and control interval;
#: ``"robust-pid"`` those gains with integral action at λ = ω_n / 4.
CONTROL_LAWS: tuple[str, ...] = ("pd", "robust", "robust-pid")

#: ``robust_tracking_gains``: the largest ``ω_n Δt`` (the sampled loop's response from an offset
#: stays within 2 % of the continuous design's, docs/control.md#stability-with-zero-order-hold).
MAX_OMEGA_DT = 0.1


def robust_frequency(
    relative_model_error: float,
    max_accel: float,
    noise_std: float,
    control_dt: float,
    max_model_ratio: float = 1.0,
) -> float:
    """The natural frequency [rad/s] of one loop (critically damped) for a model that may be off:

    * ``√(δ a_max / σ)``: a relative model error δ at the reference's acceleration ``a_max``
      leaves a tracking error ``δ a_max / ω_n²`` equal to the sensor's noise std σ
      (docs/control.md#choosing-the-gain; σ = 0: no such bound);
    * at most ``MAX_OMEGA_DT / Δt`` (the sampled response within 2 % of the design);
    * at most ``1 / (2 μ_max Δt)``: the sampled loop stays stable (``μ k_d Δt < 2``,
      docs/control.md#stability-with-zero-order-hold) up to twice ``max_model_ratio`` μ_max, the
      largest ratio of the model's mass (or inertia) to the truth's that the loop must tolerate.

    Units: ``a_max`` [m/s²] with σ [m], or [rad/s²] with [rad]."""
    delta = _finite_nonneg(relative_model_error, "relative_model_error", positive=True)
    a = _finite_nonneg(max_accel, "max_accel", positive=True)
    sigma = _finite_nonneg(noise_std, "noise_std")
    dt = _finite_nonneg(control_dt, "control_dt", positive=True)
    mu = _finite_nonneg(max_model_ratio, "max_model_ratio", positive=True)
    cap = min(MAX_OMEGA_DT / dt, 1.0 / (2.0 * mu * dt))
    return cap if sigma == 0.0 else min(math.sqrt(delta * a / sigma), cap)


#: ``"robust"``'s largest model-to-truth ratios (docs/control.md#choosing-the-gain): the mass is
#: gated by the agent's precision test, the inertia is the poorly determined part under pose noise
#: (an adopted inertia 10.4 times the truth's was seen with a detected grasp).
MAX_MASS_RATIO, MAX_INERTIA_RATIO = 3.0, 10.0


def robust_tracking_gains(
    relative_model_error: float,
    max_accel: float,
    max_angular_accel: float,
    position_noise_std: float,
    attitude_noise_std: float,
    control_dt: float,
    integral_fraction: float = 0.0,
    max_mass_ratio: float = MAX_MASS_RATIO,
    max_inertia_ratio: float = MAX_INERTIA_RATIO,
) -> TrackingGains:
    """Critically damped gains (:func:`robust_frequency` per loop) for a relative model error δ at
    the plan's accelerations (``max_accel`` [m/s²], ``max_angular_accel`` [rad/s²]), the pose
    noise (``position_noise_std`` [m], ``attitude_noise_std`` [rad]) and the control interval,
    stable for models up to ``max_mass_ratio`` / ``max_inertia_ratio`` times the truth's (twice,
    with margin).  ``integral_fraction`` f > 0 adds integral action at ``λ = f ω_n``; the caps
    then apply to ``ω_n + λ`` (docs/control.md#integral-action)."""
    f = _finite_nonneg(integral_fraction, "integral_fraction")
    w_p = robust_frequency(relative_model_error, max_accel, position_noise_std, control_dt, max_mass_ratio)
    w_R = robust_frequency(
        relative_model_error, max_angular_accel, attitude_noise_std, control_dt, max_inertia_ratio
    )
    cap_p = robust_frequency(relative_model_error, max_accel, 0.0, control_dt, max_mass_ratio) / (1.0 + f)
    cap_R = robust_frequency(relative_model_error, max_angular_accel, 0.0, control_dt, max_inertia_ratio)
    w_p, w_R = min(w_p, cap_p), min(w_R, cap_R / (1.0 + f))
    return TrackingGains(w_p, 1.0, w_R, 1.0, f * w_p, f * w_R)


def zoh_error_matrix(kp: float, kd: float, ki: float, dt: float, gain_ratio: float = 1.0) -> FloatArray:
    """One axis of the sampled closed loop: ``x_{k+1} = A x_k`` for the error state
    ``x = [e, ė]`` (``ki = 0``) or ``[e, ė, ∫e]`` (``ki > 0``), when the commanded acceleration
    ``a_k = −kp e_k − kd ė_k − ki I_k`` is held over ``[t_k, t_k + dt)`` (zero-order hold) on a
    double integrator whose acceleration is ``gain_ratio · a_k`` (``gain_ratio = m̂/m``: the model's
    mass over the truth's; 1 for the true model) and ``I_{k+1} = I_k + dt e_k``.

    The loop is asymptotically stable iff the spectral radius of ``A`` is below 1
    (docs/control.md#stability-with-zero-order-hold).
    """
    for value, name in ((kp, "kp"), (kd, "kd"), (ki, "ki")):
        _finite_nonneg(value, name)
    dt = _finite_nonneg(dt, "dt", positive=True)
    mu = _finite_nonneg(gain_ratio, "gain_ratio", positive=True)
    A = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [dt, 0.0, 1.0]])
    B = np.array([0.5 * dt * dt, dt, 0.0])
    A -= mu * np.outer(B, [kp, kd, ki])
    return A if ki > 0.0 else A[:2, :2].copy()
