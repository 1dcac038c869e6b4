"""How well can a motion determine the inertial parameters?  Fisher information and the Cramér–Rao bound.

For a rigid body whose poses (hence twists and accelerations) are known and whose held body wrench
``W_k`` over ``[t_k, t_k + h)`` is measured with white noise of std σ per component and sample,
Newton–Euler holds at every instant of the interval (docs/dynamics.md#newton-euler-about-b):

    W_k = Y(V(t), V̇(t)) π,       W_k^measured = W_k + e_k,   e_k ~ N(0, σ² I₆),

so each sample carries the information ``Y_kᵀ Y_k / σ²`` about π, whatever estimator is used, and
no unbiased estimator has a covariance below the Cramér–Rao bound ``(Σ_k Y_kᵀ Y_k)⁻¹ σ²``.  Here
``Y_k`` is the regressor at the start of the interval, with ``V̇ = M⁻¹ (W_k − bias(V_k))`` from
the parameters (the truth on simulated data; on a real log, an estimate: the plug-in bound).
Sampling Y at the end of the interval instead changes the bound by O(h)
(docs/information.md#cramer-rao-bound).

The checks (tests/adaptive/test_information.py, test_estimator.py; docs/information.md#checks):
on the paper's main set the DQVI4 and DQVI fits' exact covariances meet this bound on every
parameter (the fits are efficient).  Use it to judge an excitation before flying it, or to tell
whether an accuracy target is reachable at all on given data.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from adaptive.inertia import InertialParameters
from adaptive.regressors import dqvi4_regressor
from adaptive.rigid_body import newton_euler_regressor
from adaptive.signals import PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD

FloatArray = NDArray[np.float64]
#: ``rollout(nominal, wrenches (n, 6), dt) -> states (k + 1, 13)``: a noise-free simulation from
#: rest at the origin, states ``[q_IB, p_I, ω_B, v_B]`` (docs/conventions.md#state-layouts); it
#: stops early (k < n) where the motion is lost (e.g. tumbling or out of the workspace).
Rollout = Callable[[InertialParameters, FloatArray, float], FloatArray]
#: ``sample(amplitude_rad, amplitude_m) -> (twists (N, 6), twist_rates (N, 6))`` of a manoeuvre
#: family (e.g. :meth:`adaptive.trajectory.ExcitationManoeuvre.sample` at the control times).
ManoeuvreSampler = Callable[[float, float], tuple[FloatArray, FloatArray]]

__all__ = [
    "FREQ_BOUNDS_HZ",
    "ExcitationDesign",
    "ManoeuvreSampler",
    "Multisine",
    "Rollout",
    "bound_relative_std",
    "cramer_rao_bound",
    "design_excitation",
    "fisher_information",
    "information_objective",
    "information_optimal_multisine",
    "inverse_dynamics",
    "predicted_group_errors",
    "reference_information",
    "wrench_limits",
]


def _as_samples(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 6 or arr.shape[0] < 1:
        raise ValueError(f"{name}: expected an array of shape (N, 6), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values")
    return arr


def fisher_information(
    params: InertialParameters, twists_B: ArrayLike, wrenches_B: ArrayLike, wrench_noise_std: float
) -> FloatArray:
    """Fisher information (10, 10) about π of N wrench samples with white noise.

    Arguments:
        params: the body (truth, or an estimate for the plug-in bound); it gives the accelerations
            ``V̇_k = M⁻¹ (W_k − bias(V_k))`` of the commanded motion.
        twists_B: body twists ``[ω_B; v_B]`` at the start of each interval, (N, 6) [rad/s, m/s]
            (an (N + 1, 6) log of samples is accepted: its last row is not used).
        wrenches_B: the held body wrenches ``[τ_B; F_B]`` about B, (N, 6) [Nm, N].
        wrench_noise_std: σ, the std of the wrench measurement noise per component and sample
            (same for torque and force, in their units), > 0.
    """
    params = InertialParameters.coerce(params, "params")
    W = _as_samples(wrenches_B, "wrenches_B")
    V = _as_samples(twists_B, "twists_B")
    if V.shape[0] not in (W.shape[0], W.shape[0] + 1):
        raise ValueError(
            f"twists_B: expected {W.shape[0]} or {W.shape[0] + 1} rows to match wrenches_B, got {V.shape[0]}"
        )
    sigma = float(wrench_noise_std)
    if not (np.isfinite(sigma) and sigma > 0.0):
        raise ValueError(f"wrench_noise_std: expected a positive number, got {wrench_noise_std!r}")
    V = V[: W.shape[0]]
    M = params.spatial_inertia()
    Lp = V @ M.T  # [L; p] = M V per sample
    omega, v, L, p = V[:, :3], V[:, 3:], Lp[:, :3], Lp[:, 3:]
    bias = np.concatenate([np.cross(omega, L) + np.cross(v, p), np.cross(omega, p)], axis=1)
    V_dot = np.linalg.solve(M, (W - bias).T).T
    Y = newton_euler_regressor(omega, v, V_dot[:, :3], V_dot[:, 3:])
    return np.einsum("kji,kjm->im", Y, Y) / sigma**2


def cramer_rao_bound(
    params: InertialParameters, twists_B: ArrayLike, wrenches_B: ArrayLike, wrench_noise_std: float
) -> FloatArray:
    """The Cramér–Rao bound (10, 10) on the covariance of any unbiased estimate of π from these
    samples: the inverse of :func:`fisher_information` (same arguments).  Raises ValueError when
    the motion does not determine π (singular information, e.g. a body at rest)."""
    info = fisher_information(params, twists_B, wrenches_B, wrench_noise_std)
    scale = np.sqrt(np.diag(info))
    if not np.all(scale > 0.0):
        raise ValueError(
            "twists_B, wrenches_B: the motion does not excite every parameter (zero information)"
        )
    info_s = info / np.outer(scale, scale)  # equilibrated: the test below is independent of units
    eig = np.linalg.eigvalsh(info_s)
    if not eig[0] > 1e-12 * eig[-1]:
        raise ValueError(
            f"twists_B, wrenches_B: the motion does not determine pi (equilibrated information "
            f"eigenvalues {eig[0]:.3g} … {eig[-1]:.3g})"
        )
    return np.linalg.inv(info_s) / np.outer(scale, scale)


def predicted_group_errors(
    params: InertialParameters, covariance: ArrayLike, n_draws: int = 20_000, seed: int = 0
) -> dict[str, float]:
    """Median group errors (inertia, CoM, mass; as :func:`adaptive.inertia.group_errors`,
    docs/experiments.md#error-metrics) of
    estimates ``π̂ ~ N(π, covariance)``, by Monte Carlo with ``n_draws`` draws (seeded)."""
    params = InertialParameters.coerce(params, "params")
    cov = np.asarray(covariance, dtype=float)
    if cov.shape != (10, 10) or not np.all(np.isfinite(cov)):
        raise ValueError(f"covariance: expected a finite (10, 10) matrix, got shape {cov.shape}")
    draws = np.random.default_rng(seed).multivariate_normal(params.pi, cov, int(n_draws))
    j_true = params.pi[:6]
    r_true = params.com_B
    r_norm = float(np.linalg.norm(r_true))
    com = np.linalg.norm(draws[:, 6:9] / draws[:, 9:10] - r_true, axis=1)
    return {
        "inertia": float(np.median(np.linalg.norm(draws[:, :6] - j_true, axis=1)) / np.linalg.norm(j_true)),
        "com": float(np.median(com) / r_norm if r_norm > 0.0 else np.median(com)),
        "mass": float(np.median(np.abs(draws[:, 9] - params.mass)) / abs(params.mass)),
    }


# ---------------------------------------------------------------------------- designs from the bound
def inverse_dynamics(params: InertialParameters, twists_B: ArrayLike, twist_dots_B: ArrayLike) -> FloatArray:
    """Body wrenches ``W = M V̇ + bias(V)`` (N, 6) [Nm about B, N] that move ``params`` along the
    twists (N, 6) with the twist rates (N, 6) (docs/dynamics.md#newton-euler-about-b)."""
    params = InertialParameters.coerce(params, "params")
    V = _as_samples(twists_B, "twists_B")
    V_dot = _as_samples(twist_dots_B, "twist_dots_B")
    if V.shape != V_dot.shape:
        raise ValueError(f"twist_dots_B: expected shape {V.shape} to match twists_B, got {V_dot.shape}")
    M = params.spatial_inertia()
    Lp = V @ M.T
    omega, v, L, p = V[:, :3], V[:, 3:], Lp[:, :3], Lp[:, 3:]
    bias = np.concatenate([np.cross(omega, L) + np.cross(v, p), np.cross(omega, p)], axis=1)
    return V_dot @ M.T + bias


def reference_information(
    twists_B: ArrayLike, twist_dots_B: ArrayLike, wrench_noise_std: float
) -> FloatArray:
    """Fisher information (10, 10) about π of wrench samples along a *planned* motion: the
    regressor ``Y(V, V̇)`` of the reference twists and rates (N, 6) that a tracking controller
    makes the body follow, ``Σ Yᵀ Y / σ²`` (:func:`fisher_information` with the accelerations of the
    plan instead of those of the commanded wrenches; the two agree when the body tracks the plan)."""
    V = _as_samples(twists_B, "twists_B")
    V_dot = _as_samples(twist_dots_B, "twist_dots_B")
    if V.shape != V_dot.shape:
        raise ValueError(f"twist_dots_B: expected shape {V.shape} to match twists_B, got {V_dot.shape}")
    sigma = float(wrench_noise_std)
    if not (math.isfinite(sigma) and sigma > 0.0):
        raise ValueError(f"wrench_noise_std: expected a positive number, got {wrench_noise_std!r}")
    Y = newton_euler_regressor(V[:, :3], V[:, 3:], V_dot[:, :3], V_dot[:, 3:])
    return np.einsum("kji,kjm->im", Y, Y) / sigma**2


def bound_relative_std(params: InertialParameters, covariance: ArrayLike) -> dict[str, float]:
    """The group uncertainties of a covariance of π (e.g. :func:`cramer_rao_bound`) relative to
    ``params``, defined as :attr:`adaptive.results.EstimateResult.relative_std`: ``inertia``
    ‖sd(J₆)‖/‖J₆‖, ``mass`` sd(m)/m and ``com_m`` ‖sd(m r)‖/m [m]."""
    params = InertialParameters.coerce(params, "params")
    cov = np.asarray(covariance, dtype=float)
    if cov.shape != (10, 10) or not np.all(np.isfinite(cov)):
        raise ValueError(f"covariance: expected a finite (10, 10) matrix, got shape {cov.shape}")
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    pi = params.pi
    m = abs(float(pi[9]))
    return {
        "inertia": float(np.linalg.norm(sd[:6]) / np.linalg.norm(pi[:6])),
        "mass": float(sd[9] / m),
        "com_m": float(np.linalg.norm(sd[6:9]) / m),
    }


class ExcitationDesign(NamedTuple):
    """The amplitudes :func:`design_excitation` chose and what they cost."""

    amplitude_rad: float
    amplitude_m: float
    log_det: float
    """``log det`` of the manoeuvre's information at unit wrench noise (the D-optimality criterion)."""
    peaks: dict[str, float]
    """Peak ``angular_speed`` [rad/s], ``angular_accel`` [rad/s²], ``speed`` [m/s], ``accel``
    [m/s²] and ``wrench_fraction`` (the largest ``|W_i| / limit_i`` of the design body)."""


def _manoeuvre_peaks(
    params: InertialParameters, sample: ManoeuvreSampler, a_rad: float, a_m: float, inv_limit: FloatArray
) -> tuple[dict[str, float], FloatArray, FloatArray]:
    V, V_dot = sample(a_rad, a_m)
    V = np.asarray(V, dtype=float)
    V_dot = np.asarray(V_dot, dtype=float)
    accel = V_dot[:, 3:] + np.cross(V[:, :3], V[:, 3:])  # d/dt of the inertial velocity, body axes
    W = inverse_dynamics(params, V, V_dot)
    peaks = {
        "angular_speed": float(np.max(np.linalg.norm(V[:, :3], axis=1))),
        "angular_accel": float(np.max(np.linalg.norm(V_dot[:, :3], axis=1))),
        "speed": float(np.max(np.linalg.norm(V[:, 3:], axis=1))),
        "accel": float(np.max(np.linalg.norm(accel, axis=1))),
        "wrench_fraction": float(np.max(np.abs(W) * inv_limit)),
    }
    return peaks, V, V_dot


def design_excitation(
    params: InertialParameters,
    sample: ManoeuvreSampler,
    wrench_limit_B: ArrayLike,
    *,
    max_amplitude_rad: float,
    max_amplitude_m: float,
    max_angular_speed: float = math.inf,
    max_angular_accel: float = math.inf,
    max_speed: float = math.inf,
    max_accel: float = math.inf,
    limit_fraction: float = 0.5,
    n_split: int = 6,
    tol: float = 1e-3,
) -> ExcitationDesign:
    """D-optimal amplitudes of a manoeuvre family within limits: maximise ``log det`` of
    :func:`reference_information` (equivalently, minimise the volume of the Cramér–Rao bound) of
    ``sample(amplitude_rad, amplitude_m)`` for the body ``params`` subject to

    * ``amplitude_rad ≤ max_amplitude_rad``, ``amplitude_m ≤ max_amplitude_m`` (bounded
      displacement);
    * peak angular speed / acceleration and speed / acceleration of B within the given limits
      (e.g. those the rest of the plan respects);
    * the inverse-dynamics wrench of ``params`` within ``limit_fraction`` of the actuator limits
      ``wrench_limit_B`` (6,) (the rest is left to feedback and to the model's error).

    The information grows with both amplitudes, so the optimum lies on the limits: the largest
    feasible rotation amplitude is found by bisection (to ``tol`` relative), then for
    ``n_split`` rotation amplitudes from it down to a sixth of it the largest feasible translation
    amplitude, and the best split is returned.  ValueError if no split determines π (e.g. a zero
    amplitude bound)."""
    params = InertialParameters.coerce(params, "params")
    limit = np.asarray(wrench_limit_B, dtype=float)
    if limit.shape != (6,) or np.any(np.isnan(limit)) or np.any(limit <= 0.0):
        raise ValueError(f"wrench_limit_B: expected 6 positive limits (np.inf for none), got {limit}")
    for name, value in (("max_amplitude_rad", max_amplitude_rad), ("max_amplitude_m", max_amplitude_m)):
        if not (math.isfinite(float(value)) and float(value) > 0.0):
            raise ValueError(f"{name}: expected a positive finite amplitude, got {value!r}")
    if not (0.0 < float(limit_fraction) <= 1.0):
        raise ValueError(f"limit_fraction: expected a value in (0, 1], got {limit_fraction!r}")
    bounds = {
        "angular_speed": float(max_angular_speed),
        "angular_accel": float(max_angular_accel),
        "speed": float(max_speed),
        "accel": float(max_accel),
        "wrench_fraction": float(limit_fraction),
    }
    inv_limit = 1.0 / limit

    def feasible(a_rad: float, a_m: float) -> bool:
        peaks = _manoeuvre_peaks(params, sample, a_rad, a_m, inv_limit)[0]
        return all(peaks[k] <= bounds[k] for k in bounds)

    def largest(f: Callable[[float], bool], hi: float) -> float:
        if f(hi):
            return hi
        lo = 0.0
        while hi - lo > tol * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if f(mid) else (lo, mid)
        return lo

    r_max = largest(lambda a: feasible(a, 0.0), float(max_amplitude_rad))
    best: ExcitationDesign | None = None
    for fraction in np.linspace(1.0, 1.0 / n_split, n_split):
        a_rad = r_max * float(fraction)
        a_m = largest(lambda a, a_rad=a_rad: feasible(a_rad, a), float(max_amplitude_m))
        if a_rad <= 0.0 or a_m <= 0.0:
            continue
        peaks, V, V_dot = _manoeuvre_peaks(params, sample, a_rad, a_m, inv_limit)
        sign, log_det = np.linalg.slogdet(reference_information(V, V_dot, 1.0))
        if sign > 0 and (best is None or log_det > best.log_det):
            best = ExcitationDesign(a_rad, a_m, float(log_det), peaks)
    if best is None:
        raise ValueError("sample: no amplitudes within the limits determine pi (singular information)")
    return best


# ---------------------------------------------------------------------------- D-optimal multisine
#: Frequency bounds of the optimised multisine [Hz] (0.05 Hz: one period in 20 s; 1 Hz: 20 samples
#: per period).
FREQ_BOUNDS_HZ = (0.05, 1.0)


@dataclass(frozen=True)
class Multisine:
    """Normalised open-loop action ``clip(A sin(2π f t + φ), −1, 1)`` per axis (6 each): times the
    actuator limits ``[τ_max (3); F_max (3)]``, a body wrench within them."""

    amplitudes: FloatArray
    frequencies_hz: FloatArray
    phases_rad: FloatArray
    name: str = "multisine"

    def action(self, t: float) -> FloatArray:
        a = self.amplitudes * np.sin(2.0 * np.pi * self.frequencies_hz * t + self.phases_rad)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def actions(self, n: int, dt: float) -> FloatArray:
        """Actions at ``t_k = k dt``, k < n → (n, 6)."""
        t = np.arange(n)[:, None] * dt
        a = self.amplitudes * np.sin(2.0 * np.pi * self.frequencies_hz * t + self.phases_rad)
        return np.clip(a, -1.0, 1.0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "amplitudes": self.amplitudes.tolist(),
            "frequencies_hz": self.frequencies_hz.tolist(),
            "phases_rad": self.phases_rad.tolist(),
        }


def wrench_limits(torque_limit: float, force_limit: float) -> FloatArray:
    """``[τ_max (3); F_max (3)]`` (6,) from per-axis scalar limits [Nm, N]."""
    return np.array([torque_limit] * 3 + [force_limit] * 3, dtype=float)


def information_objective(
    x: FloatArray,
    nominal: InertialParameters,
    rollout: Rollout,
    n_steps: int = 400,
    dt: float = 0.05,
    torque_limit: float = 2.0,
    force_limit: float = 3.0,
    workspace_half_width: float = 1.0,
    max_angular_speed: float = 2.0,
    max_linear_speed: float = 0.5,
    penalty_weight: float = 10.0,
) -> float:
    """``−log det(S HᵀH S) + penalty_weight · (workspace + speed penalties)`` for the multisine
    ``x = [A (6), f (6) Hz, φ (6)]`` on the noise-free ``nominal`` body from rest at the origin,
    simulated by ``rollout`` (to be minimised).  H: the Richardson-DQVI rows of the simulated poses
    (``adaptive.regressors.dqvi4_regressor``), S the parameter scaling ``[tr J_B / 2 (6),
    0.1 m (3), m]``; a rollout lost at step k scores ``1e4 (2 − k/n_steps)`` (the sooner, the
    worse); penalties: the distance outside the box ``|p_i| ≤ workspace_half_width`` and the
    relative excess over the speed limits, summed over the samples."""
    ms = Multisine(x[:6], x[6:12], x[12:18])
    actions = ms.actions(n_steps, dt)
    W = actions * wrench_limits(torque_limit, force_limit)
    X = rollout(nominal, W, dt)
    if len(X) < n_steps + 1:
        return 1e4 * (2.0 - (len(X) - 2) / n_steps)
    poses = X[:, [4, 5, 6, 0, 1, 2, 3]]
    rows = dqvi4_regressor(poses, W, dt)
    tr = float(np.trace(nominal.inertia_B))
    scale = np.array([tr / 2.0] * 6 + [nominal.mass * 0.1] * 3 + [nominal.mass])
    H = rows.H.reshape(-1, 10) * scale
    sign, logdet = np.linalg.slogdet(H.T @ H)
    if sign <= 0:
        return 1e6
    out = np.maximum(np.abs(X[1:, 4:7]) - workspace_half_width, 0.0)
    d_out = np.sqrt((out * out).sum(axis=1)).sum()
    w = np.linalg.norm(X[1:, 7:10], axis=1)
    v = np.linalg.norm(X[1:, 10:13], axis=1)
    over = (np.maximum(w - max_angular_speed, 0.0) / max_angular_speed).sum() + (
        np.maximum(v - max_linear_speed, 0.0) / max_linear_speed
    ).sum()
    return float(-logdet + penalty_weight * (d_out + over))


def information_optimal_multisine(
    nominal: InertialParameters,
    rollout: Rollout,
    n_starts: int = 4,
    seed: int = 0,
    maxiter: int = 60,
    name: str = "information-optimal multisine",
    **objective_kwargs: Any,
) -> tuple[Multisine, dict[str, Any]]:
    """Optimise the multisine for ``nominal`` (:func:`information_objective` with ``rollout``;
    L-BFGS-B from ``n_starts`` starts: the paper's frequencies and torque phases at half the
    paper's body-scaled amplitudes, force phases π/2, then random ones on that scale); returns it
    and a record of the run."""
    rng = np.random.default_rng(seed)
    bounds = [(0.0, 1.0)] * 6 + [FREQ_BOUNDS_HZ] * 6 + [(0.0, 2 * np.pi)] * 6
    # starts on the body's scale: half the paper's body-scaled amplitudes, then random ones
    # (per group at most that scale); otherwise a light body starts out tumbling
    lim = wrench_limits(objective_kwargs.get("torque_limit", 2.0), objective_kwargs.get("force_limit", 3.0))
    body = PAPER_AMPLITUDES.copy()
    body[:3] *= np.trace(nominal.inertia_B) / 6.5
    body[3:] *= nominal.mass / 5.0
    body = np.minimum(body / lim, 1.0)
    # force phases π/2 (cosines): a force A cos(2πft) from rest gives a bounded, drift-free
    # displacement, so the starts stay in the box (with the paper's phases the body drifts away)
    drift_free = np.concatenate([PAPER_PHASES_RAD[:3], np.full(3, np.pi / 2)])
    starts = [np.concatenate([0.5 * body, PAPER_FREQUENCIES_HZ, drift_free])]
    for _ in range(n_starts - 1):
        phases = np.concatenate([rng.uniform(0, 2 * np.pi, 3), np.full(3, np.pi / 2)])
        starts.append(
            np.concatenate([body * rng.uniform(0.2, 0.8, 6), rng.uniform(*FREQ_BOUNDS_HZ, 6), phases])
        )
    best = None
    t0 = time.perf_counter()
    n_eval = 0
    for x0 in starts:
        res = (
            minimize(
                information_objective,
                x0,
                args=(nominal, rollout),
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": maxiter, "eps": 1e-4},
            )
            if not objective_kwargs
            else minimize(
                lambda x: information_objective(x, nominal, rollout, **objective_kwargs),
                x0,
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": maxiter, "eps": 1e-4},
            )
        )
        n_eval += int(res.nfev)
        if best is None or res.fun < best.fun:
            best = res
    assert best is not None
    x = best.x
    ms = Multisine(x[:6].copy(), x[6:12].copy(), x[12:18].copy(), name)
    record = {
        "objective": float(best.fun),
        "evaluations": n_eval,
        "seconds": round(time.perf_counter() - t0, 1),
        **ms.to_dict(),
    }
    return ms, record
