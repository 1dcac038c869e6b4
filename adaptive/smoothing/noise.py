"""White pose-noise level estimated from the pose stream itself (docs/smoothing.md#noise-estimation).

High-order differences of the poses cancel the (smooth) motion and keep the noise; a median-based
scale makes the estimate robust to isolated jumps such as a grasp.  :func:`estimate_pose_noise`
works on a whole log, :class:`PoseNoiseEstimator` on a stream (same numbers on the same window).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import comb

from adaptive.dualquat import make_sign_continuous, quat_conjugate, quat_left_matrix
from adaptive.smoothing._checks import FloatArray, check_h, check_poses, checked_continuous_pose, plain

__all__ = [
    "EXACT_POSE_THRESHOLD",
    "NOISE_DIFFERENCE_ORDER",
    "PoseNoise",
    "PoseNoiseEstimator",
    "estimate_pose_noise",
    "row_noise_correlation_time",
]

#: Noise levels below this (m, and rad) count as exact poses: nothing is smoothed, and a channel
#: this quiet is left out of the jump test (its noise is the integrator's, not white).
EXACT_POSE_THRESHOLD = 1e-8

#: Default order of the difference used by the noise estimators (even).
NOISE_DIFFERENCE_ORDER = 8

_MAD_TO_STD = 0.674489750196081  # median |x| of a standard normal
_CHI2_3_MEDIAN = 2.365973884375338  # median of a chi-square with 3 degrees of freedom


class PoseNoise(NamedTuple):
    """Per-axis white-noise std of positions [m] and of the attitude rotation vector [rad]."""

    sigma_position_m: float
    sigma_attitude_rad: float


def _difference_weights(order: int) -> FloatArray:
    if int(order) != order or order < 2 or order % 2:
        raise ValueError(f"order: expected an even integer >= 2, got {plain(order)}")
    return np.array([(-1.0) ** (order - i) * comb(order, i, exact=True) for i in range(order + 1)])


def _noise_from_differences(dp: FloatArray, v_att: FloatArray, order: int) -> PoseNoise:
    """Robust σ from m-th differences: per-axis positions (M, 3), attitude 4-vectors (M, 4)."""
    gain2 = float(comb(2 * order, order, exact=True))  # Σ b_i² of the difference weights
    sig_axes = np.median(np.abs(dp), axis=0) / (_MAD_TO_STD * np.sqrt(gain2))
    sigma_p = float(np.sqrt(np.mean(sig_axes**2)))
    sq = np.einsum("ij,ij->i", v_att, v_att)
    sigma_a = float(np.sqrt(np.median(sq) / (_CHI2_3_MEDIAN * gain2)))
    return PoseNoise(sigma_p, sigma_a)


def _attitude_difference_vectors(q: FloatArray, weights: FloatArray) -> FloatArray:
    """``2 q_c* ∘ Σ_i b_i q_{k+i}`` for every full stencil of a sign-continuous sequence (M, 4)."""
    m = len(weights) - 1
    n_out = len(q) - m
    D = np.zeros((n_out, 4))
    for i, b in enumerate(weights):
        D += b * q[i : i + n_out]
    centre = q[m // 2 : m // 2 + n_out]
    return 2.0 * np.einsum("bij,bj->bi", quat_left_matrix(quat_conjugate(centre)), D)


def estimate_pose_noise(poses: ArrayLike, h: float, order: int = NOISE_DIFFERENCE_ORDER) -> PoseNoise:
    """White pose-noise level estimated from the pose sequence itself.

    Method: the m-th difference (m = ``order``, default 8) of white noise of std σ has std
    ``σ √C(2m, m)``, while the motion contributes ``(hΩ)^m`` times its amplitude (Ω the motion's
    frequency scale), negligible for the paper's excitation against noise of 1e-9 m and above
    (docs/smoothing.md#noise-estimation).  The scale is median-based (robust to isolated jumps,
    e.g. a grasp):

        σ_p,axis = median|Δ^m p_axis| / (0.6745 √C(2m,m)),   σ_p = √(mean over axes σ_p,axis²);
        σ_a = √(median |2 q_c* ∘ Δ^m q|² / (2.366 C(2m,m))),

    on the sign-continuous quaternions, ``q_c`` the stencil's centre sample (the map keeps the
    norm; 2.366 is the median of χ²₃): for the body-frame model ``q ∘ exp(½δθ)``,
    ``δθ ~ N(0, σ_a² I)`` this is the per-axis std.  Exact poses give values at the level of the
    motion leak / integrator error (≈ 1e-11).

    Args:
        poses: (N, 7) ``[p_I, q_IB]``, N ≥ order + 1 (use a few hundred for a ±10 % estimate).
        h: sample step [s] (validated; the estimator itself is scale-free in time).
        order: even difference order.
    """
    check_h(h)
    weights = _difference_weights(order)
    arr = check_poses(poses, min_len=order + 1)
    n_out = len(arr) - order
    dp = np.zeros((n_out, 3))
    for i, b in enumerate(weights):
        dp += b * arr[i : i + n_out, :3]
    v = _attitude_difference_vectors(make_sign_continuous(arr[:, 3:]), weights)
    return _noise_from_differences(dp, v, order)


class PoseNoiseEstimator:
    """Running :func:`estimate_pose_noise` over the last ``memory`` difference stencils.

    ``push(pose)`` costs O(order) small operations; ``estimate()`` takes medians over the stored
    differences (O(memory), call it when needed) and equals the batch function on the last
    ``memory + order`` poses.  Returns None until ``min_samples`` differences are stored.
    """

    def __init__(
        self, h: float, order: int = NOISE_DIFFERENCE_ORDER, memory: int = 2000, min_samples: int = 50
    ) -> None:
        self.h = check_h(h)
        self.order = int(order)
        self._weights = _difference_weights(order)
        if memory < 1 or min_samples < 1:
            raise ValueError(f"memory, min_samples: expected >= 1, got {memory}, {min_samples}")
        self.memory = int(memory)
        self.min_samples = int(min_samples)
        m1 = self.order + 1
        self._w_by_offset = np.stack([np.roll(self._weights, s) for s in range(m1)])
        self.reset()

    def reset(self) -> None:
        m1 = self.order + 1
        self._buf = np.zeros((m1, 7))
        self._quats: list[tuple[float, float, float, float]] = [(1.0, 0.0, 0.0, 0.0)] * m1
        self._last_q: tuple[float, float, float, float] | None = None
        self._dp = np.zeros((self.memory, 3))
        self._va = np.zeros((self.memory, 4))
        self.n_pushed = 0
        self.n_differences = 0

    def push(self, pose: ArrayLike) -> None:
        """Add one pose (7,) ``[p_I, q_IB]`` (renormalised, made sign-continuous)."""
        _, px, py, pz, q = checked_continuous_pose(pose, self._last_q)
        self._last_q = q
        m1 = self.order + 1
        slot = self.n_pushed % m1
        self._buf[slot] = (px, py, pz, *q)
        self._quats[slot] = q
        self.n_pushed += 1
        if self.n_pushed < m1:
            return
        dx, dy, dz, dw, d1, d2, d3 = self._w_by_offset[self.n_pushed % m1].dot(self._buf).tolist()
        cw, c1, c2, c3 = self._quats[(self.n_pushed + self.order // 2) % m1]
        slot = self.n_differences % self.memory
        self._dp[slot] = (dx, dy, dz)
        # 2 q_c* ∘ D (Hamilton product with the conjugate of the centre sample)
        self._va[slot] = (
            2.0 * (cw * dw + c1 * d1 + c2 * d2 + c3 * d3),
            2.0 * (cw * d1 - c1 * dw - c2 * d3 + c3 * d2),
            2.0 * (cw * d2 + c1 * d3 - c2 * dw - c3 * d1),
            2.0 * (cw * d3 - c1 * d2 + c2 * d1 - c3 * dw),
        )
        self.n_differences += 1

    def estimate(self) -> PoseNoise | None:
        n = min(self.n_differences, self.memory)
        if n < self.min_samples:
            return None
        return _noise_from_differences(self._dp[:n], self._va[:n], self.order)


def row_noise_correlation_time(smoothing_weights: ArrayLike, stencil: ArrayLike) -> float:
    """Correlation time τ = Σ_j ρ_j² [samples] of the squared row noise that white pose noise
    leaves in the regressor's accelerations (docs/changes.md#correlated-rows).

    The accelerations are the ``stencil`` (second-difference weights on consecutive poses) applied
    to the poses smoothed with ``smoothing_weights`` (the centre weights of the smoother, ``[1]``
    for none), i.e. the white noise filtered by ``d = stencil * weights``; its autocorrelation at
    lag j is ``ρ_j = Σ_i d_i d_(i+j) / Σ_i d_i²``.  For Gaussian noise the squares at lag j
    correlate by ``ρ_j²``, so the residual sum of squares of n such rows varies like that of n / τ
    independent ones: τ = 1 for white rows, ≈ 7 for a 27-sample biweight window under DQVI4.
    """
    c = np.asarray(smoothing_weights, dtype=float).ravel()
    s = np.asarray(stencil, dtype=float).ravel()
    d = np.convolve(s, c) if c.size and s.size else c[:0]
    if not (d.size and np.all(np.isfinite(d)) and np.any(d)):
        raise ValueError(
            "smoothing_weights, stencil: expected finite non-empty weights with a non-zero convolution"
        )
    a = np.correlate(d, d, "full")
    rho = a / a[d.size - 1]
    return float(rho @ rho)
