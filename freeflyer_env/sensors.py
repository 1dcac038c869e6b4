"""Sensor, actuator and disturbance models (small frozen dataclasses + pure functions).

Everything is off by default.  All randomness comes from a ``numpy.random.Generator`` passed in
(the env passes its ``np_random``), so a seed fixes every draw.

* **Pose sensor** (:class:`SensorNoise`): position ``p_meas = p_I + n_p``, ``n_p ~ N(0, σ_p² I)`` [m];
  attitude ``q_meas = q_IB ∘ exp(½ δθ)``, ``δθ ~ N(0, σ_θ² I)`` a small rotation vector in body
  coordinates [rad] (so the per-axis std of the body-frame attitude error is σ_θ).
* **Twist sensor**: ``ω_meas = ω_B + n_ω`` [rad/s], ``v_meas = v_B + n_v`` [m/s].
* **Actuators** (:class:`ActuatorModel`): per-axis limits ``|τ_i| ≤ τ_max,i`` [Nm], ``|F_i| ≤ F_max,i``
  [N]; the applied wrench is ``clip(commanded + n_W, −limit, limit)`` with ``n_W ~ N(0, diag σ_W²)``.
  The commanded wrench is what a controller/estimator knows; the applied one is the truth.
  For reference, the seed paper's wrench noise is ``σ_W = 1e-3/√h = 4.47e-3`` (N, Nm) at h = 0.05 s.
* **Process disturbance** (:class:`ProcessDisturbance`): an unmeasured body acceleration
  ``d ~ N(0, diag σ_d²)`` ([rad/s², m/s²], twist order ``[ω̇; v̇]``) held over each control step and
  passed to ``integrate_interval``; the seed paper's value is ``1e-5/√h = 4.47e-5``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_from_rotation_vector, quat_multiply

FloatArray = NDArray[np.float64]

__all__ = [
    "ActuatorModel",
    "ProcessDisturbance",
    "SensorNoise",
    "actuate",
    "measure_pose",
    "measure_twist",
    "nonnegative_axes",
    "perturb_attitude",
    "sample_disturbance",
    "saturate_wrench",
]


def nonnegative_axes(value: Any, name: str, n: int = 3, positive: bool = False) -> FloatArray:
    """A scalar (same for every axis) or an ``n``-vector of finite values ``>= 0`` (``> 0`` with
    ``positive``), as a read-only float array of shape ``(n,)``; ValueError naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number or a {n}-vector, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected a number or a {n}-vector, got shape {arr.shape}")
    bad = ~np.isfinite(arr) | ((arr <= 0.0) if positive else (arr < 0.0))
    if np.any(bad):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"{name}: expected finite values {bound}, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the pose and twist sensors (0 = exact)."""

    position_std: float = 0.0  #: [m], per axis, inertial
    attitude_std: float = 0.0  #: [rad], per axis of the body-frame rotation vector
    angular_velocity_std: float = 0.0  #: [rad/s], per axis, body
    linear_velocity_std: float = 0.0  #: [m/s], per axis, body

    def __post_init__(self) -> None:
        for name in ("position_std", "attitude_std", "angular_velocity_std", "linear_velocity_std"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: expected a finite standard deviation >= 0, got {value!r}")
            object.__setattr__(self, name, value)

    @property
    def pose_enabled(self) -> bool:
        return self.position_std > 0.0 or self.attitude_std > 0.0

    @property
    def twist_enabled(self) -> bool:
        return self.angular_velocity_std > 0.0 or self.linear_velocity_std > 0.0


def perturb_attitude(q_IB: ArrayLike, rotvec_B: ArrayLike) -> FloatArray:
    """``q_IB ∘ exp(½ δθ)``: ``q_IB`` followed by a rotation ``δθ`` [rad] about body axes (normalised)."""
    q = quat_multiply(q_IB, quat_from_rotation_vector(rotvec_B))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def measure_pose(
    p_I: ArrayLike, q_IB: ArrayLike, noise: SensorNoise, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Noisy ``(p_meas_I, q_meas_IB)``; exact copies when the pose noise is off (no draws)."""
    p = np.array(p_I, dtype=float)
    q = np.array(q_IB, dtype=float)
    if not noise.pose_enabled:
        return p, q
    draws = rng.standard_normal(6)
    p += noise.position_std * draws[:3]
    if noise.attitude_std > 0.0:
        q = perturb_attitude(q, noise.attitude_std * draws[3:])
    return p, q


def measure_twist(twist_B: ArrayLike, noise: SensorNoise, rng: np.random.Generator) -> FloatArray:
    """Noisy body twist ``[ω; v]``; an exact copy when the twist noise is off (no draws)."""
    V = np.array(twist_B, dtype=float)
    if noise.twist_enabled:
        draws = rng.standard_normal(6)
        V[:3] += noise.angular_velocity_std * draws[:3]
        V[3:] += noise.linear_velocity_std * draws[3:]
    return V


@dataclass(frozen=True, eq=False)
class ActuatorModel:
    """Per-axis wrench limits and additive actuation noise, ``[τ; F]`` order.

    ``torque_limit`` [Nm] and ``force_limit`` [N]: a number (all axes) or a 3-vector, > 0.
    ``torque_noise_std`` [Nm] and ``force_noise_std`` [N]: a number or a 3-vector, >= 0.
    """

    torque_limit: Any = 2.0
    force_limit: Any = 3.0
    torque_noise_std: Any = 0.0
    force_noise_std: Any = 0.0
    #: ``[τ_max; F_max]`` (6,), derived.
    limits: FloatArray = field(init=False, repr=False)
    #: ``[σ_τ; σ_F]`` (6,), derived.
    noise_std: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        tl = nonnegative_axes(self.torque_limit, "torque_limit", positive=True)
        fl = nonnegative_axes(self.force_limit, "force_limit", positive=True)
        tn = nonnegative_axes(self.torque_noise_std, "torque_noise_std")
        fn = nonnegative_axes(self.force_noise_std, "force_noise_std")
        object.__setattr__(self, "torque_limit", tl)
        object.__setattr__(self, "force_limit", fl)
        object.__setattr__(self, "torque_noise_std", tn)
        object.__setattr__(self, "force_noise_std", fn)
        limits = np.concatenate([tl, fl])
        std = np.concatenate([tn, fn])
        limits.setflags(write=False)
        std.setflags(write=False)
        object.__setattr__(self, "limits", limits)
        object.__setattr__(self, "noise_std", std)

    @property
    def noise_enabled(self) -> bool:
        return bool(np.any(self.noise_std > 0.0))


def saturate_wrench(wrench_B: ArrayLike, limits: ArrayLike) -> FloatArray:
    """Per-axis saturation ``clip(W, −limits, limits)`` of a body wrench ``[τ; F]`` (6,)."""
    lim = np.asarray(limits, dtype=float)
    return np.minimum(np.maximum(np.asarray(wrench_B, dtype=float), -lim), lim)


def actuate(wrench_commanded_B: ArrayLike, actuator: ActuatorModel, rng: np.random.Generator) -> FloatArray:
    """The applied wrench: ``clip(commanded + noise, −limits, limits)`` (draws only if noise is on)."""
    W = np.asarray(wrench_commanded_B, dtype=float)
    if actuator.noise_enabled:
        W = W + actuator.noise_std * rng.standard_normal(6)
    return saturate_wrench(W, actuator.limits)


@dataclass(frozen=True, eq=False)
class ProcessDisturbance:
    """Unmeasured body acceleration held per step: ``angular_accel_std`` [rad/s²] and
    ``linear_accel_std`` [m/s²], a number or a 3-vector each, >= 0."""

    angular_accel_std: Any = 0.0
    linear_accel_std: Any = 0.0
    #: ``[σ_ω̇; σ_v̇]`` (6,), derived.
    std: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        a = nonnegative_axes(self.angular_accel_std, "angular_accel_std")
        b = nonnegative_axes(self.linear_accel_std, "linear_accel_std")
        object.__setattr__(self, "angular_accel_std", a)
        object.__setattr__(self, "linear_accel_std", b)
        std = np.concatenate([a, b])
        std.setflags(write=False)
        object.__setattr__(self, "std", std)

    @property
    def enabled(self) -> bool:
        return bool(np.any(self.std > 0.0))


def sample_disturbance(disturbance: ProcessDisturbance, rng: np.random.Generator) -> FloatArray | None:
    """One held disturbance acceleration ``[ω̇; v̇]`` (6,), or ``None`` when off (no draws)."""
    if not disturbance.enabled:
        return None
    return disturbance.std * rng.standard_normal(6)
