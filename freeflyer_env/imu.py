"""A MEMS IMU and a correlated localization-pose error: the realistic sensor models of the env
(docs/sensors.md).  Off by default; every draw from the ``numpy.random.Generator`` passed in.

* :class:`ImuModel`: a gyro and an accelerometer, body axes, at the mounting point ``r_B`` (from
  B), sampled ``samples_per_step`` times per control step.  Per axis, the standard continuous
  model ``y(t) = x(t) + b(t) + n(t)`` with white noise of density N and a bias random walk
  ``ḃ = K w(t)``, discretised for the sample interval Δt: ``n_k ~ N(0, N²/Δt)``,
  ``b_k = b_{k−1} + K √Δt ξ_k`` (docs/sensors.md#imu-model).  The gyro measures ``ω_B``; the
  accelerometer the specific force at ``r``: ``f_r = v̇_B + ω × v_B + ω̇ × r + ω × (ω × r)``
  (no gravity: free flight in orbit, where the station and the robot fall together).
  :meth:`ImuModel.astrobee_class` gives the values of docs/sensors.md#parameters.
* :class:`PoseErrorModel`: a first-order Gauss–Markov error on the measured position and attitude,
  ``e_k = φ e_{k−1} + √(1 − φ²) σ ξ_k`` with ``φ = exp(−Δt/τ)``, stationary std σ and correlation
  time τ, the output of a localization filter rather than a white sensor
  (docs/sensors.md#pose-error).
* :class:`RealisticSensors`: both models as an env holds them (states, the last step's IMU
  samples, ``info["imu"]``).
* :func:`imu_samples`, :func:`specific_force_B`: the pure functions; :func:`allan_deviation` the
  overlapping Allan deviation used to check the noise model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.inertia import InertialParameters
from adaptive.validation import finite_nonnegative as _nonneg
from freeflyer_env.dynamics import RigidBodyModel, integrate_interval
from freeflyer_env.sensors import perturb_attitude
from freeflyer_env.state import IDX_OMEGA, IDX_TWIST, IDX_V

FloatArray = NDArray[np.float64]

__all__ = [
    "ImuModel",
    "ImuState",
    "PoseErrorModel",
    "PoseErrorState",
    "RealisticSensors",
    "allan_deviation",
    "imu_samples",
    "specific_force_B",
    "twist_derivative",
]


@dataclass(frozen=True, eq=False)
class ImuModel:
    """A body-fixed gyro and accelerometer (module doc); every density per axis.

    ``gyro_noise_density`` N_g [rad/s/√Hz], ``gyro_bias_random_walk`` K_g [rad/s²/√Hz],
    ``gyro_bias_std`` [rad/s] (the turn-on bias, drawn at reset); ``accel_noise_density`` N_a
    [m/s²/√Hz], ``accel_bias_random_walk`` K_a [m/s³/√Hz], ``accel_bias_std`` [m/s²];
    ``mounting_point_B`` r [m] (3,) from B in body axes; ``samples_per_step`` (an integer ≥ 1: the
    sample interval is ``control_dt / samples_per_step``, the last sample at the step's end).
    """

    gyro_noise_density: float = 0.0
    gyro_bias_random_walk: float = 0.0
    gyro_bias_std: float = 0.0
    accel_noise_density: float = 0.0
    accel_bias_random_walk: float = 0.0
    accel_bias_std: float = 0.0
    mounting_point_B: Any = (0.0, 0.0, 0.0)
    samples_per_step: int = 1
    #: ``[N_g, N_g, N_g, N_a, N_a, N_a]`` (6,), derived.
    noise_density: FloatArray = field(init=False, repr=False)
    #: ``[K_g ×3, K_a ×3]`` (6,), derived.
    bias_random_walk: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.init and f.name not in ("mounting_point_B", "samples_per_step"):
                object.__setattr__(self, f.name, _nonneg(getattr(self, f.name), f.name))
        r = np.array(self.mounting_point_B, dtype=float) if _is_numeric(self.mounting_point_B) else None
        if r is None or r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ValueError(
                f"mounting_point_B: expected a finite 3-vector [m], got {self.mounting_point_B!r}"
            )
        r.setflags(write=False)
        object.__setattr__(self, "mounting_point_B", r)
        n = self.samples_per_step
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"samples_per_step: expected an integer >= 1, got {n!r}")
        object.__setattr__(self, "samples_per_step", int(n))
        nd = np.repeat([self.gyro_noise_density, self.accel_noise_density], 3)
        rw = np.repeat([self.gyro_bias_random_walk, self.accel_bias_random_walk], 3)
        nd.setflags(write=False)
        rw.setflags(write=False)
        object.__setattr__(self, "noise_density", nd)
        object.__setattr__(self, "bias_random_walk", rw)

    @classmethod
    def astrobee_class(cls, **overrides: Any) -> ImuModel:
        """A MEMS IMU of Astrobee's class (docs/sensors.md#parameters): gyro N = 1.45e-4 rad/s/√Hz
        (0.5°/√h angle random walk), K = 1e-5 rad/s²/√Hz, turn-on bias 1e-3 rad/s; accelerometer
        N = 1.67e-3 m/s²/√Hz (0.1 m/s/√h velocity random walk), K = 1e-4 m/s³/√Hz, turn-on bias
        5e-3 m/s²; at B, one sample per step (``overrides`` replace any field)."""
        values: dict[str, Any] = {
            "gyro_noise_density": math.radians(0.5) / 60.0,
            "gyro_bias_random_walk": 1e-5,
            "gyro_bias_std": 1e-3,
            "accel_noise_density": 0.1 / 60.0,
            "accel_bias_random_walk": 1e-4,
            "accel_bias_std": 5e-3,
        }
        values.update(overrides)
        return cls(**values)

    @classmethod
    def coerce(cls, value: Any, name: str = "imu") -> ImuModel | None:
        """None, an :class:`ImuModel`, ``"astrobee"`` or a mapping of its fields (ValueError naming
        ``name``)."""
        if value is None or isinstance(value, ImuModel):
            return value
        if isinstance(value, str):
            if value == "astrobee":
                return cls.astrobee_class()
            raise ValueError(f"{name}: expected None, 'astrobee', an ImuModel or a mapping, got {value!r}")
        if isinstance(value, Mapping):
            known = {f.name for f in fields(cls) if f.init}
            bad = sorted(set(value) - known)
            if bad:
                raise ValueError(f"{name}: unknown field(s) {bad}; expected some of {sorted(known)}")
            return cls(**dict(value))
        raise ValueError(f"{name}: expected None, 'astrobee', an ImuModel or a mapping, got {value!r}")


def _is_numeric(value: Any) -> bool:
    try:
        np.array(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


@dataclass(frozen=True, eq=False)
class PoseErrorModel:
    """First-order Gauss–Markov errors of the measured pose (module doc): ``position_std`` [m] per
    axis (inertial), ``attitude_std`` [rad] per axis of the body-frame rotation vector (as
    :class:`~freeflyer_env.sensors.SensorNoise`), ``correlation_time`` τ [s] (> 0)."""

    position_std: float = 0.0
    attitude_std: float = 0.0
    correlation_time: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_std", _nonneg(self.position_std, "position_std"))
        object.__setattr__(self, "attitude_std", _nonneg(self.attitude_std, "attitude_std"))
        tau = _nonneg(self.correlation_time, "correlation_time")
        if tau == 0.0:
            raise ValueError(f"correlation_time: expected a positive time [s], got {self.correlation_time!r}")
        object.__setattr__(self, "correlation_time", tau)

    @property
    def enabled(self) -> bool:
        return self.position_std > 0.0 or self.attitude_std > 0.0

    def correlation(self, dt: float) -> float:
        """``φ = exp(−Δt/τ)``: the error's correlation over ``dt`` [s]."""
        return math.exp(-float(dt) / self.correlation_time)

    @classmethod
    def coerce(cls, value: Any, name: str = "pose_error") -> PoseErrorModel | None:
        """None, a :class:`PoseErrorModel` or a mapping of its fields (ValueError naming ``name``)."""
        if value is None or isinstance(value, PoseErrorModel):
            return value
        if isinstance(value, Mapping):
            known = {f.name for f in fields(cls)}
            bad = sorted(set(value) - known)
            if bad:
                raise ValueError(f"{name}: unknown field(s) {bad}; expected some of {sorted(known)}")
            return cls(**dict(value))
        raise ValueError(f"{name}: expected None, a PoseErrorModel or a mapping, got {value!r}")


class PoseErrorState:
    """The current Gauss–Markov error ``[e_p (3), e_θ (3)]`` of one episode."""

    def __init__(self, model: PoseErrorModel, dt: float) -> None:
        self.model = model
        phi = model.correlation(dt)
        self._phi = phi
        self._std = np.repeat([model.position_std, model.attitude_std], 3)
        self._innovation_std = math.sqrt(1.0 - phi * phi) * self._std
        self.error = np.zeros(6)
        self._fresh = True

    def reset(self, rng: np.random.Generator) -> None:
        """A stationary draw ``e ~ N(0, σ²)`` (used as is by the next observation)."""
        self.error = self._std * rng.standard_normal(6)
        self._fresh = True

    def apply(self, pose: FloatArray, rng: np.random.Generator) -> None:
        """Advance the error by one step (except right after :meth:`reset`) and add it to ``pose``
        ``[p_I, q_IB]`` (7,) in place: ``p + e_p``, ``q ∘ exp(½ e_θ)``."""
        if self._fresh:
            self._fresh = False
        else:
            self.error = self._phi * self.error + self._innovation_std * rng.standard_normal(6)
        e = self.error
        pose[:3] += e[:3]
        if self.model.attitude_std > 0.0:
            pose[3:7] = perturb_attitude(pose[3:7], e[3:])


def _cross(a: Any, b: Any) -> tuple[float, float, float]:
    """``a × b`` of two 3-sequences (plain floats: ``np.cross`` costs ~30 µs a call)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def specific_force_B(
    omega_B: ArrayLike, omega_dot_B: ArrayLike, v_B: ArrayLike, v_dot_B: ArrayLike, r_B: ArrayLike
) -> FloatArray:
    """The specific force [m/s²] (body axes) at the point ``r_B`` [m] from B of a free body:
    ``v̇_B + ω × v_B`` (B's inertial acceleration in body axes) ``+ ω̇ × r + ω × (ω × r)``."""
    w = np.asarray(omega_B, dtype=float).tolist()
    r = np.asarray(r_B, dtype=float).tolist()
    wv = _cross(w, np.asarray(v_B, dtype=float).tolist())
    tangential = _cross(np.asarray(omega_dot_B, dtype=float).tolist(), r)
    centripetal = _cross(w, _cross(w, r))
    a = np.asarray(v_dot_B, dtype=float)
    return a + np.array(wv) + np.array(tangential) + np.array(centripetal)


class ImuState:
    """The biases ``[b_g (3), b_a (3)]`` of one episode's IMU."""

    def __init__(self, model: ImuModel, control_dt: float) -> None:
        self.model = model
        self.dt = float(control_dt) / model.samples_per_step
        self._noise_std = model.noise_density / math.sqrt(self.dt)
        self._walk_std = model.bias_random_walk * math.sqrt(self.dt)
        self.bias = np.zeros(6)
        self._inertia: tuple[InertialParameters, FloatArray, FloatArray] | None = None

    def spatial_inertia(self, params: InertialParameters) -> tuple[FloatArray, FloatArray]:
        """``(M, M⁻¹)`` of the body about B, cached while the body is the same object."""
        cached = self._inertia
        if cached is None or cached[0] is not params:
            M = params.spatial_inertia()
            cached = self._inertia = (params, M, np.linalg.inv(M))
        return cached[1], cached[2]

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the turn-on biases ``b ~ N(0, diag(σ_bg², σ_ba²))``."""
        std = np.repeat([self.model.gyro_bias_std, self.model.accel_bias_std], 3)
        self.bias = std * rng.standard_normal(6)

    def measure(self, truth: FloatArray, rng: np.random.Generator) -> FloatArray:
        """One sample ``[ω_g (3), f_a (3)]`` of the true ``[ω_B, f_r]``: the bias steps first
        (``b_k = b_{k−1} + K √Δt ξ``), then ``y = x + b_k + N/√Δt ξ'`` (12 draws)."""
        draws = rng.standard_normal(12)
        self.bias = self.bias + self._walk_std * draws[:6]
        return truth + self.bias + self._noise_std * draws[6:]


def imu_samples(
    imu: ImuState,
    state0: FloatArray,
    state1: FloatArray,
    params: InertialParameters,
    model: RigidBodyModel,
    wrench_B: FloatArray,
    accel_disturbance_B: FloatArray | None,
    control_dt: float,
    rng: np.random.Generator,
) -> FloatArray:
    """The IMU samples of one control step from ``state0`` (at its start) to ``state1`` (at its
    end, the simulator's result): ``(n, 6)`` rows ``[ω_g, f_a]`` at the ``n = samples_per_step``
    instants ``t0 + j Δt`` (j = 1 … n).  The states inside the step come from the simulator over
    the sub-intervals (the held wrench and disturbance: the same trajectory); the accelerations are
    the left limits at the sample (the step's wrench), from the Newton–Euler equations."""
    n = imu.model.samples_per_step
    r = imu.model.mounting_point_B
    M, M_inv = imu.spatial_inertia(params)
    out = np.empty((n, 6))
    state = state0
    for j in range(n):
        if j == n - 1:
            state = state1
        else:
            state = integrate_interval(state, model, wrench_B, imu.dt, accel_disturbance_B)
        V_dot = twist_derivative(state[IDX_TWIST], M, M_inv, wrench_B, accel_disturbance_B)
        omega, v = state[IDX_OMEGA], state[IDX_V]
        truth = np.concatenate([omega, specific_force_B(omega, V_dot[:3], v, V_dot[3:], r)])
        out[j] = imu.measure(truth, rng)
    return out


class RealisticSensors:
    """The optional IMU and correlated pose error of an env, with their states: validated from the
    env's ``imu`` / ``pose_error`` arguments (``None`` = off), reset at the end of the env's reset
    (drawn last, so the task's draws stay those without sensors), the pose error applied to each
    measured pose, the IMU sampled after each step (:func:`imu_samples`) and reported as
    ``info["imu"]`` (:meth:`info`)."""

    def __init__(self, imu: Any, pose_error: Any, control_dt: float) -> None:
        self.imu = ImuModel.coerce(imu, "imu")
        self.pose_error = PoseErrorModel.coerce(pose_error, "pose_error")
        self.control_dt = control_dt
        self.imu_state = None if self.imu is None else ImuState(self.imu, control_dt)
        self.pose_error_state = (
            PoseErrorState(self.pose_error, control_dt)
            if self.pose_error is not None and self.pose_error.enabled
            else None
        )
        self.block: FloatArray = np.empty((0, 6))

    @property
    def samples_inertial(self) -> bool:
        """Whether an IMU is sampled after each step."""
        return self.imu_state is not None

    def reset(self, rng: np.random.Generator) -> None:
        if self.imu_state is not None:
            self.imu_state.reset(rng)
            self.block = np.empty((0, 6))
        if self.pose_error_state is not None:
            self.pose_error_state.reset(rng)

    def perturb_pose(self, pose7: FloatArray, rng: np.random.Generator) -> None:
        """Add the correlated pose error to a measured pose ``[p_I, q_IB]`` in place (if enabled)."""
        if self.pose_error_state is not None:
            self.pose_error_state.apply(pose7, rng)

    def sample(self, *args: Any) -> None:
        """The IMU samples of the step just integrated: :func:`imu_samples` ``(self.imu_state,
        *args)``."""
        assert self.imu_state is not None
        self.block = imu_samples(self.imu_state, *args)

    def info(self, t_end: float) -> dict[str, FloatArray]:
        """The IMU samples of the last step, which ended at ``t_end`` [s]: ``t`` (n,) [s],
        ``gyro_B`` (n, 3), ``accel_B`` (n, 3); empty after reset."""
        block = self.block
        n = block.shape[0]
        dt = self.imu_state.dt if self.imu_state is not None else self.control_dt
        return {"t": t_end - dt * np.arange(n - 1, -1, -1.0), "gyro_B": block[:, :3], "accel_B": block[:, 3:]}


def twist_derivative(
    twist_B: FloatArray,
    M: FloatArray,
    M_inv: FloatArray,
    wrench_B: FloatArray,
    accel_disturbance_B: FloatArray | None = None,
) -> FloatArray:
    """``V̇ = M⁻¹(W − [ω × L + v × p; ω × p]) (+ d)`` with ``[L; p] = M V``: the Newton–Euler
    equations about B (as :func:`freeflyer_env.dynamics.state_derivative`, with M and M⁻¹ given)."""
    V = twist_B.tolist()
    h = (M @ twist_B).tolist()
    omega, v, L, p = V[:3], V[3:], h[:3], h[3:]
    wL, vp, wp = _cross(omega, L), _cross(v, p), _cross(omega, p)
    bias = np.array([wL[0] + vp[0], wL[1] + vp[1], wL[2] + vp[2], *wp])
    V_dot = M_inv @ (np.asarray(wrench_B, dtype=float) - bias)
    return V_dot if accel_disturbance_B is None else V_dot + accel_disturbance_B


def allan_deviation(samples: ArrayLike, m: int) -> float:
    """The overlapping Allan deviation of a rate series ``samples`` (n,) sampled every Δt, at the
    cluster time ``τ = m Δt``: ``σ²(τ) = ⟨(ȳ_{k+m} − ȳ_k)²⟩ / 2`` over the overlapping cluster
    means ``ȳ``.  White noise of density N gives ``N/√τ``; a bias random walk of density K gives
    ``K √(τ/3)``."""
    y = np.asarray(samples, dtype=float)
    if y.ndim != 1 or m < 1 or 2 * m >= y.size:
        raise ValueError(f"m: expected 1 <= m < n/2 for a series of {y.size} samples, got {m!r}")
    c = np.concatenate([[0.0], np.cumsum(y)])
    means = (c[m:] - c[:-m]) / m  # the cluster means starting at every sample
    d = means[m:] - means[:-m]
    return float(math.sqrt(0.5 * np.mean(d * d)))
