"""Gyro–pose attitude fusion: the estimator's optional gyro input (docs/sensors.md#attitude-fusion).

A pose sensor's attitude ``q_meas = q ∘ exp(v)`` carries white (or slowly correlated) noise ``v``
of std σ_θ per axis: twice differenced, as the pose rows do, it is amplified (√6 σ_θ per second
difference).  A gyro ``ω_g = ω + b + n`` (white noise density N, bias ``b`` a random walk of
density K) integrates to an attitude whose error grows slowly (N√Δt per interval) and is smooth.
:class:`AttitudeFusion` combines them: the gyro-integrated attitude at high frequency, the pose
attitude at low frequency, with the crossover and the bias estimate of the steady Kalman filter of
the two noise models.

The model, per body axis (the error state ``x = [θ, β]``: the attitude error
``q = q̂ ∘ exp(θ)`` and the bias error ``β = b − b̂``), over a gyro interval Δt::

    θ' = θ − Δt β + w_θ,    β' = β + w_β,
    Q = [[N²Δt + K²Δt³/3, −K²Δt²/2], [−K²Δt²/2, K²Δt]]

and at a pose, ``δ = log(q̂⁻¹ ∘ q_meas) = θ + v``, ``v ~ N(0, σ_θ²)``.  The covariance is the same
for the three axes (isotropic noise; the small rotation of the error frame within one interval is
neglected), so it is one 2×2 matrix: a few scalar operations per sample.  Without a bias
(K = 0, no initial bias) the steady gain is that of the random walk observed in white noise,
``P⁻ = Q/2 + √(Q²/4 + Q R)``, ``k = P⁻/(P⁻ + R)`` with ``Q = N²h``, ``R = σ_θ²``: the crossover
``ω_c ≈ k/h ≈ N/(σ_θ √h)`` [rad/s] for ``k ≪ 1`` (:func:`steady_attitude_gain`).

Asynchronous by construction: gyro samples and poses come in merged time order with their own
stamps; the rate between two gyro samples is interpolated linearly, after the last one it is held
(a pose between two gyro samples).  A gyro outage longer than ``max_gyro_gap`` re-initialises the
fused attitude on the next pose.  A pose whose innovation fails the χ² test (3 degrees of freedom,
false-rejection rate :data:`INNOVATION_ALPHA`) is not fused (the gyro attitude is output);
:data:`RESET_AFTER` consecutive rejections are a jump of the pose source (e.g. a relocalisation)
and re-initialise on the measured pose.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from adaptive.axis_kalman import AxisKalman, attitude_model, equivalent_white_variance
from adaptive.validation import finite_nonnegative as _finite_nonnegative

FloatArray = NDArray[np.float64]

__all__ = [
    "INNOVATION_ALPHA",
    "INNOVATION_CHI2",
    "RESET_AFTER",
    "AttitudeFusion",
    "fused_second_difference_variance",
    "steady_attitude_gain",
]

#: False-rejection rate of the innovation test of a pose.
INNOVATION_ALPHA = 1e-4
#: The χ² quantile with 3 degrees of freedom at 1 − INNOVATION_ALPHA (scipy.stats.chi2.ppf).
INNOVATION_CHI2 = 21.107513
#: Consecutive rejected poses that re-initialise the fused attitude on the measured pose.
RESET_AFTER = 3


def steady_attitude_gain(gyro_noise_density: float, attitude_noise_std: float, h: float) -> float:
    """The steady Kalman gain ``k`` of one axis without bias: a random walk of variance
    ``Q = N² h`` per pose step ``h`` [s] observed in white noise of variance ``R = σ_θ²``:
    ``P⁻ = Q/2 + √(Q²/4 + QR)``, ``k = P⁻/(P⁻ + R)`` (1 when R = 0)."""
    q = _finite_nonnegative(gyro_noise_density, "gyro_noise_density") ** 2 * float(h)
    r = _finite_nonnegative(attitude_noise_std, "attitude_noise_std") ** 2
    if r == 0.0:
        return 1.0
    p = 0.5 * q + math.sqrt(0.25 * q * q + q * r)
    return p / (p + r)


def _second_difference_energy(head: list[float], a: float) -> float:
    """``Σ_j (e_j − 2e_{j−1} + e_{j−2})²`` of the sequence ``e = head`` followed by
    ``e_{m+i} = head[-1] a^{i+1}`` (``e_j = 0`` before 0; ``0 ≤ a < 1``): the explicit terms up to
    two steps into the tail, then the geometric rest ``e_m² (1 − a)⁴/(1 − a²)``."""
    m = len(head)
    e = [0.0, 0.0, *head, head[-1] * a, head[-1] * a * a]
    total = sum((e[j] - 2.0 * e[j - 1] + e[j - 2]) ** 2 for j in range(2, m + 4))
    e_m = head[-1] * a
    return total + e_m**2 * (1.0 - a) ** 4 / (1.0 - a * a) if a < 1.0 else total


def fused_second_difference_variance(gyro_noise_density: float, attitude_noise_std: float, h: float) -> float:
    """Predicted variance (per axis) of the second difference ``e_{k+1} − 2e_k + e_{k−1}`` of the
    fused attitude's error ``e`` in steady state, without bias, one gyro sample at each pose stamp
    (step ``h`` [s]); white poses alone give ``6 σ_θ²`` (docs/sensors.md#attitude-fusion).

    The filter's error recursion (``q = q̂ ∘ exp(e)``): ``e⁻_k = e_{k−1} − w_k``, the innovation
    ``δ_k = e⁻_k + v_k``, the correction ``e_k = e⁻_k − k δ_k = a e⁻_k − k v_k`` (``a = 1 − k``, k of
    :func:`steady_attitude_gain`).  The rate between samples is linear, so ``w_k = (h/2)(n_{k−1} +
    n_k)`` with the samples' noise ``n ~ N(0, N²/h)``: one ``n_0`` starts ``e = [−a h/2,
    −a(a + 1) h/2, then × a per step]``, one ``v_0`` starts ``e = [−k, then × a]``.  The noises are
    independent: the variance is the sum of the squared second differences of these responses
    (:func:`_second_difference_energy`), weighted by the noise variances.
    """
    k = steady_attitude_gain(gyro_noise_density, attitude_noise_std, h)
    a = 1.0 - k
    h = float(h)
    rate_var = float(gyro_noise_density) ** 2 / h
    pose_var = float(attitude_noise_std) ** 2
    gyro_part = _second_difference_energy([-0.5 * a * h, -0.5 * a * (a + 1.0) * h], a)
    return rate_var * gyro_part + pose_var * _second_difference_energy([-k], a)


def _quat_mul(a: list[float], b: list[float]) -> list[float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]


def _quat_exp(rx: float, ry: float, rz: float) -> list[float]:
    """``exp(½ r)`` of a rotation vector r [rad] (unit quaternion, scalar first)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    half = 0.5 * angle
    s = 0.5 - angle * angle / 48.0 if angle < 1e-4 else math.sin(half) / angle
    return [math.cos(half), s * rx, s * ry, s * rz]


def _rotvec_between(q: list[float], m: list[float]) -> tuple[float, float, float]:
    """The rotation vector of ``q⁻¹ ∘ m`` (shortest: q and −q alike)."""
    w, x, y, z = q
    mw, mx, my, mz = m
    rw = w * mw + x * mx + y * my + z * mz
    rx = w * mx - x * mw - y * mz + z * my
    ry = w * my + x * mz - y * mw - z * mx
    rz = w * mz - x * my + y * mx - z * mw
    if rw < 0.0:
        rw, rx, ry, rz = -rw, -rx, -ry, -rz
    vn = math.sqrt(rx * rx + ry * ry + rz * rz)
    if vn < 1e-300:
        return 0.0, 0.0, 0.0
    scale = 2.0 * math.atan2(vn, rw) / vn
    return scale * rx, scale * ry, scale * rz


class AttitudeFusion:
    """The gyro–pose attitude filter of the module doc (one per estimator stream).

    Arguments (validated, ValueError naming the argument):
        gyro_noise_density: N [rad/s/√Hz], the gyro's white rate noise density (angle random walk).
        gyro_bias_random_walk: K [rad/s²/√Hz = rad/s/√s], the density of the bias random walk.
        attitude_noise_std: σ_θ [rad] per axis of the pose attitude error (> 0: with exact poses
            there is nothing to fuse).
        initial_bias_std: std [rad/s] of the gyro bias before any data (the turn-on bias).
        max_gyro_gap: the longest gyro interval [s] integrated; a longer one re-initialises on the
            next pose.
        correlation_time: None (the pose error is white) or τ [s] of a first-order Gauss–Markov
            pose error of stationary std σ_θ (a localization filter's output), taken as white noise
            of its long-run variance (:func:`~adaptive.axis_kalman.equivalent_white_variance`).
    """

    def __init__(
        self,
        gyro_noise_density: float,
        gyro_bias_random_walk: float,
        attitude_noise_std: float,
        initial_bias_std: float = 0.0,
        max_gyro_gap: float = 0.5,
        correlation_time: float | None = None,
    ) -> None:
        self.gyro_noise_density = _finite_nonnegative(gyro_noise_density, "gyro_noise_density")
        self.gyro_bias_random_walk = _finite_nonnegative(gyro_bias_random_walk, "gyro_bias_random_walk")
        self.attitude_noise_std = _finite_nonnegative(attitude_noise_std, "attitude_noise_std")
        if self.attitude_noise_std == 0.0:
            raise ValueError(
                "attitude_noise_std: expected > 0 (with exact poses the fusion would add nothing)"
            )
        self.initial_bias_std = _finite_nonnegative(initial_bias_std, "initial_bias_std")
        gap = _finite_nonnegative(max_gyro_gap, "max_gyro_gap")
        if gap == 0.0:
            raise ValueError(f"max_gyro_gap: expected a positive interval [s], got {max_gyro_gap!r}")
        self.max_gyro_gap = gap
        self.correlation_time = _correlation_time(correlation_time)
        self._r = self.attitude_noise_std**2
        self.n_rejected = 0  # poses whose innovation failed the χ² test
        self.n_resets = 0  # re-initialisations (gyro outage or a jump of the pose source)
        self.clear()

    def clear(self) -> None:
        """A new stream: no attitude, no gyro sample, the bias estimate back to zero."""
        self.q: list[float] | None = None  # fused attitude q̂ at time t
        self.t: float | None = None
        self.bias = [0.0, 0.0, 0.0]
        self._gyro: tuple[float, list[float]] | None = None  # last gyro sample (t, ω)
        self._held: tuple[float, float] | None = None  # the span integrated with the held rate
        self._kf = self._initial_filter(self.initial_bias_std**2)
        self._streak = 0
        self._t_pose: float | None = None  # the last pose's stamp
        #: the last pose ``(t, raw, fused)`` (the stream answers a repeated stamp from it)
        self.last_pose: tuple[float, list[float], list[float]] | None = None

    def _initial_filter(self, bias_variance: float) -> AxisKalman:
        """The covariance right after initialising on a measured attitude (its variance)."""
        return AxisKalman(np.diag([self._r, bias_variance]))

    @property
    def last_gyro_time(self) -> float | None:
        """The stamp [s] of the last gyro sample (None: none yet)."""
        return None if self._gyro is None else self._gyro[0]

    @property
    def covariance(self) -> FloatArray:
        """The covariance of the error state ``[θ, β]`` of each axis (a copy)."""
        return np.array(self._kf.P)

    def attitude_at(self, t: float) -> list[float] | None:
        """q̂ (unit) if the filter's time is ``t`` (after the gyro sample at t), else None."""
        q = self.q
        if q is None or self.t != t:
            return None
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        return [q[0] / n, q[1] / n, q[2] / n, q[3] / n]

    def _propagate(self, t: float, rate: list[float]) -> None:
        """Rotate q̂ by ``(rate − b̂)(t − self.t)`` and propagate the covariance."""
        dt = t - self.t  # type: ignore[operator]
        if dt <= 0.0:
            return
        b = self.bias
        dq = _quat_exp((rate[0] - b[0]) * dt, (rate[1] - b[1]) * dt, (rate[2] - b[2]) * dt)
        self.q = _quat_mul(self.q, dq)  # type: ignore[arg-type]
        self._kf.predict(*attitude_model(dt, self.gyro_noise_density, self.gyro_bias_random_walk))
        self.t = t

    def add_gyro(self, t: float, omega_B: list[float]) -> None:
        """A gyro sample ``ω_g`` [rad/s] (body axes) at ``t`` [s] (not before the last pose or
        gyro sample: the caller checks the order)."""
        last = self._gyro
        if self.q is not None and last is not None:
            t0, w0 = last
            span = t - t0
            if span > self.max_gyro_gap:
                self._gyro = (t, omega_B)
                self.q = None  # an outage: re-initialise on the next pose
                self.n_resets += 1
                return
            held = self._held
            if held is not None and span > 0.0:
                # a pose since the last sample was reached with the rate held: add the difference
                # of the line's mean rate over that piece to the held rate
                a, b = held
                u = 0.5 * ((a - t0) + (b - t0)) / span
                rot = [(u * (omega_B[i] - w0[i])) * (b - a) for i in range(3)]
                self.q = _quat_mul(self.q, _quat_exp(*rot))  # type: ignore[arg-type]
            if t > self.t:  # type: ignore[operator]
                # the mean rate over [self.t, t] of the line through the two samples
                u = 0.5 * ((self.t - t0) / span + 1.0) if span > 0.0 else 1.0  # type: ignore[operator]
                rate = [w0[i] + u * (omega_B[i] - w0[i]) for i in range(3)]
                self._propagate(t, rate)
        self._held = None
        self._gyro = (t, omega_B)

    def fuse(self, t: float, q_meas: list[float]) -> list[float]:
        """The fused attitude at the pose time ``t`` [s] for the measured ``q_meas`` (unit, scalar
        first); the measurement itself before the first gyro sample or after an outage."""
        last = self._gyro
        if self.q is None or last is None or t - last[0] > self.max_gyro_gap:
            return self._start(t, q_meas)
        if t > self.t:  # type: ignore[operator]
            start = self.t if self._held is None else self._held[0]
            self._propagate(t, last[1])  # hold the last rate (made good at the next sample)
            self._held = (start, t)
        dx, dy, dz = _rotvec_between(self.q, q_meas)  # type: ignore[arg-type]
        kf = self._kf
        r = equivalent_white_variance(self.attitude_noise_std, self.correlation_time, t - self._t_pose)  # type: ignore[operator]
        self._t_pose = t
        s = kf.innovation_variance(r)
        if (dx * dx + dy * dy + dz * dz) > INNOVATION_CHI2 * s:
            self.n_rejected += 1
            self._streak += 1
            if self._streak >= RESET_AFTER:
                self.n_resets += 1
                return self._start(t, q_meas)
            return self._output(q_meas)
        self._streak = 0
        gain = kf.correct(s)
        kt, kb = gain[0], gain[1]
        self.q = _quat_mul(self.q, _quat_exp(kt * dx, kt * dy, kt * dz))  # type: ignore[arg-type]
        b = self.bias
        # the correction x̂ = K δ of x = [θ, β]: β = b − b̂, so b̂ += kb δ (kb < 0: θ̇ = −β)
        self.bias = [b[0] + kb * dx, b[1] + kb * dy, b[2] + kb * dz]
        return self._output(q_meas)

    def _start(self, t: float, q_meas: list[float]) -> list[float]:
        """(Re-)initialise on a measured attitude (its covariance; the bias estimate kept)."""
        self.q = list(q_meas)
        self.t = self._t_pose = t
        self._held = None
        bias_variance = max(self._kf.P[1][1], self.initial_bias_std**2)
        self._kf = self._initial_filter(bias_variance)
        self._streak = 0
        return list(q_meas)

    def _output(self, q_meas: list[float]) -> list[float]:
        """q̂ normalised, in the hemisphere of ``q_meas`` (so the stream keeps the measured sign)."""
        q = self.q
        assert q is not None
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        q = [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
        self.q = q
        if q[0] * q_meas[0] + q[1] * q_meas[1] + q[2] * q_meas[2] + q[3] * q_meas[3] < 0.0:
            return [-q[0], -q[1], -q[2], -q[3]]
        return list(q)


def _correlation_time(value: float | None) -> float | None:
    """None, or a positive finite correlation time [s] (ValueError naming ``correlation_time``)."""
    if value is None:
        return None
    tau = _finite_nonnegative(value, "correlation_time")
    if tau == 0.0:
        raise ValueError(f"correlation_time: expected None or a positive time [s], got {value!r}")
    return tau
