"""Twist jumps in a pose sequence (docs/smoothing.md#velocity-jumps).

A grasp or a release conserves momentum, so the twist jumps while the pose stays continuous.
Inside the auto rule's buffer such a jump is a one-sample acceleration impulse whose flat
spectrum would pass for fast motion; :func:`detect_velocity_jumps` finds it with a matched filter
(a polynomial plus a kink, fitted locally), and :func:`longest_segment` gives the stretch between
the jumps on which the motion spectrum is then taken.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import chdtri

from adaptive.dualquat import make_sign_continuous, quat_conjugate, quat_left_matrix, quat_log_continuous
from adaptive.smoothing._checks import FloatArray, IntArray, check_h, check_poses, check_sigmas, plain
from adaptive.smoothing.noise import EXACT_POSE_THRESHOLD

__all__ = [
    "JUMP_FALSE_ALARM",
    "JUMP_HALF_WINDOW_S",
    "JUMP_MARGIN",
    "JUMP_MAX_POLYORDER",
    "JUMP_MISFIT_RATIO",
    "JUMP_POLYORDER",
    "detect_velocity_jumps",
    "jump_half_window",
    "longest_segment",
    "velocity_jump_statistic",
]

#: Half-width [s] of the local fits of :func:`velocity_jump_statistic` (15 samples at h = 0.05 s).
JUMP_HALF_WINDOW_S = 0.75
#: Degree of the smooth-motion polynomial of the jump test (even: with a symmetric window the odd
#: terms of the motion are orthogonal to the kink, so the first misfit term is of degree 6).
JUMP_POLYORDER = 6
#: Highest degree :func:`detect_velocity_jumps` raises the polynomial to when the motion misfit
#: inflates the statistic by more than JUMP_MISFIT_RATIO (in median).
JUMP_MAX_POLYORDER = 12
JUMP_MISFIT_RATIO = 1.5
#: Probability that :func:`detect_velocity_jumps` reports a jump in a jump-free sequence
#: (Bonferroni over the candidate samples).
JUMP_FALSE_ALARM = 1e-3
#: Samples left out on each side of a jump (or a declared change) for the motion spectrum.
JUMP_MARGIN = 3


def _kink_weights(half: int, polyorder: int = JUMP_POLYORDER) -> FloatArray:
    """Least-squares weights g (2·half+1,) of the kink coefficient β in the local model
    ``x(τ) = Σ_{i≤p} a_i τ^i + β max(τ, 0)`` (τ in samples, centre τ = 0): ``β̂ = g · x`` is the
    change of the per-sample increment (velocity · h) at the centre sample."""
    tau = np.arange(-half, half + 1, dtype=float)
    V = np.vander(tau / half, polyorder + 1, increasing=True)  # scaled: conditioning at high degree
    return np.linalg.pinv(np.column_stack([V, np.maximum(tau, 0.0)]))[-1]


def jump_half_window(h: float) -> int:
    """Half-width [samples] of the jump test at step ``h``: :data:`JUMP_HALF_WINDOW_S`, at least
    :data:`JUMP_POLYORDER`."""
    return max(JUMP_POLYORDER, round(JUMP_HALF_WINDOW_S / check_h(h)))


def velocity_jump_statistic(
    poses: ArrayLike,
    h: float,
    sigma_position_m: float,
    sigma_attitude_rad: float,
    polyorder: int = JUMP_POLYORDER,
) -> tuple[IntArray, FloatArray]:
    """Matched-filter statistic of a velocity step (a grasp / release: momentum is conserved, the
    twist jumps) at each candidate sample: ``(centres (M,), T (M,))``.

    For each centre sample c, the positions and the attitudes (body-frame rotation vectors
    ``2 log(q_c* ∘ q_j)``) of the ``2L+1`` samples around it (L = :func:`jump_half_window`) are
    fitted, per axis, with a polynomial of degree ``polyorder`` (even) plus a kink
    ``β max(j − c, 0)``; ``T = Σ_axes (β̂ / (σ ‖g‖))²`` over the 3 position axes (σ_p) and the 3
    attitude axes (σ_a), g = :func:`_kink_weights`.  Under white pose noise and a motion that the
    polynomial follows, T ~ χ²₆.  A step Δv gives ``β = Δv h`` against a noise std ``σ ‖g‖``, with
    ``‖g‖ ≪ 1`` for a long window, while its acceleration spike Δv/h is only ``Δv h / (√6 σ)``
    noise stds of a second difference: the matched filter sees jumps that a per-sample test
    misses (docs/smoothing.md#velocity-jumps).  A channel whose σ is below
    :data:`EXACT_POSE_THRESHOLD` is left out of T (its noise is then the integrator's, not white).
    Fewer than ``2L+1`` poses: empty arrays.
    """
    h = check_h(h)
    arr = check_poses(poses)
    half = jump_half_window(h)
    n = len(arr)
    if n < 2 * half + 1:
        return np.zeros(0, dtype=int), np.zeros(0)
    g = _kink_weights(half, polyorder)
    g_norm = float(np.linalg.norm(g))
    m = n - 2 * half
    idx = np.arange(m)[:, None] + np.arange(2 * half + 1)
    T = np.zeros(m)
    if sigma_position_m >= EXACT_POSE_THRESHOLD:
        beta_p = np.einsum("w,mwi->mi", g, arr[:, :3][idx])
        T += np.sum((beta_p / (sigma_position_m * g_norm)) ** 2, axis=1)
    if sigma_attitude_rad >= EXACT_POSE_THRESHOLD:
        q = make_sign_continuous(arr[:, 3:])
        rel = np.einsum("mij,mwj->mwi", quat_left_matrix(quat_conjugate(q[half : half + m])), q[idx])
        beta_a = np.einsum("w,mwi->mi", g, 2.0 * quat_log_continuous(rel))
        T += np.sum((beta_a / (sigma_attitude_rad * g_norm)) ** 2, axis=1)
    return np.arange(half, half + m), T


def detect_velocity_jumps(
    poses: ArrayLike,
    h: float,
    sigma_position_m: float,
    sigma_attitude_rad: float,
    false_alarm: float = JUMP_FALSE_ALARM,
) -> IntArray:
    """Samples at which the twist jumps (sorted; empty for a smooth motion), from
    :func:`velocity_jump_statistic`.

    Threshold: the χ²_k quantile of ``false_alarm / M`` (M candidates, k = 3 per channel with
    noise; Bonferroni, so at most ``false_alarm`` false reports per sequence under white noise and
    a polynomial motion).  Motion misfit: where the local polynomial does not follow the motion
    (fast motion against very small pose noise) T is inflated everywhere, not only at a jump (a
    jump touches ~2L of the M candidates), so the median of T measures the inflation.  The degree
    starts at :data:`JUMP_POLYORDER` and grows by 2 (to at most :data:`JUMP_MAX_POLYORDER`) while
    ``median(T) > JUMP_MISFIT_RATIO · median(χ²_k)`` (on jump-free data the ratio stays near 1
    down to very small pose noise, docs/smoothing.md#velocity-jumps); then T is divided by
    ``max(1, median(T) / median(χ²_k))``, which keeps false alarms rare at some cost of power.
    Jumps are the local maxima above the threshold, at least L samples apart
    (L = :func:`jump_half_window`).
    """
    if not 0.0 < false_alarm < 1.0:
        raise ValueError(f"false_alarm: expected a probability in (0, 1), got {plain(false_alarm)}")
    check_sigmas(sigma_position_m, sigma_attitude_rad)
    dof = 3 * sum(int(s >= EXACT_POSE_THRESHOLD) for s in (sigma_position_m, sigma_attitude_rad))
    if dof == 0:
        return np.zeros(0, dtype=int)
    half = jump_half_window(h)
    chi2_median = float(chdtri(dof, 0.5))
    for polyorder in range(JUMP_POLYORDER, JUMP_MAX_POLYORDER + 1, 2):
        centres, T = velocity_jump_statistic(poses, h, sigma_position_m, sigma_attitude_rad, polyorder)
        if len(T) == 0:
            return np.zeros(0, dtype=int)
        inflation = float(np.median(T)) / chi2_median
        if inflation <= JUMP_MISFIT_RATIO or polyorder + 2 > min(JUMP_MAX_POLYORDER, 2 * half - 4):
            break
    T = T / max(1.0, inflation)
    threshold = float(chdtri(dof, false_alarm / len(T)))
    jumps = []
    T = T.copy()
    while True:
        i = int(np.argmax(T))
        if T[i] <= threshold:
            break
        jumps.append(int(centres[i]))
        T[max(0, i - half) : i + half + 1] = 0.0
    return np.array(sorted(jumps), dtype=int)


def longest_segment(n: int, cuts: ArrayLike, margin: int = JUMP_MARGIN) -> tuple[int, int]:
    """``(lo, hi)``: the longest stretch ``[lo, hi)`` of ``range(n)`` between the cut samples
    (a cut at sample c separates the samples before c from c on), ``margin`` samples away from
    each cut.  No cuts: ``(0, n)``."""
    edges = [0, *sorted(int(c) for c in np.atleast_1d(np.asarray(cuts, dtype=int)) if 0 < c < n), n]
    if len(edges) == 2:
        return 0, n
    pieces = [
        (lo + (margin if i else 0), hi - (margin if i < len(edges) - 2 else 0))
        for i, (lo, hi) in enumerate(itertools.pairwise(edges))
    ]
    return max(pieces, key=lambda p: p[1] - p[0])
