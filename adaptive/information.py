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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.inertia import InertialParameters
from adaptive.rigid_body import newton_euler_regressor

FloatArray = NDArray[np.float64]

__all__ = ["cramer_rao_bound", "fisher_information", "predicted_group_errors"]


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
