"""The rule behind ``smooth="auto"``: which smoothing window, if any (docs/smoothing.md#auto-rule).

:func:`smoothing_error_model` predicts the relative parameter error of a window from the pose
noise and the motion's acceleration spectra (docs/smoothing.md#error-model): the bias of the
filter against the noise it leaves in the regressor's second differences.
:func:`choose_smoothing` minimises it, :func:`com_bias_weight` weights the bias for the small
first-moment group, and :func:`auto_smoothing_window` chains noise estimate, spectrum and choice
on a whole log.  :func:`auto_rule` is the one rule: the estimator's ``smooth="auto"`` runs it on
its first samples, :func:`auto_smoothing_window` on a whole log.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from adaptive.smoothing._checks import (
    DEFAULT_KERNEL,
    FloatArray,
    check_h,
    check_poses,
    check_sigmas,
    check_window,
    plain,
)
from adaptive.smoothing.filters import savgol_centre_coefficients
from adaptive.smoothing.jumps import detect_velocity_jumps, longest_segment
from adaptive.smoothing.noise import EXACT_POSE_THRESHOLD, estimate_pose_noise
from adaptive.smoothing.noise_model import PoseNoiseModel
from adaptive.smoothing.spectrum import MotionScale, estimate_motion_scale

__all__ = [
    "ACCELERATION_STENCILS",
    "AUTO_COM_SIGNIFICANCE",
    "AUTO_EARLY_SAMPLES",
    "AUTO_EXACT_ACCEL",
    "AUTO_MAX_WINDOW_SECONDS",
    "AUTO_MIN_ERROR",
    "AUTO_SMOOTH_SECONDS",
    "FirstFit",
    "SmoothingErrorModel",
    "auto_max_window",
    "auto_rule",
    "auto_smooth_samples",
    "auto_smoothing_window",
    "choose_smoothing",
    "com_bias_weight",
    "smoothing_error_model",
]

#: Second-derivative stencils (weights on poses k−r … k+r, per h'²) of the pose-only regressors:
#: DQVI (docs/dqvi.md#regressor-rows) and the Richardson DQVI4 (docs/richardson.md#richardson-rows):
#: ``(4 Δ²_h − Δ²_2h / 4) / 3``, the 4th-order stencil.
ACCELERATION_STENCILS: dict[str, FloatArray] = {
    "dqvi": np.array([1.0, -2.0, 1.0]),
    "dqvi4": np.array([-1.0 / 12.0, 4.0 / 3.0, -5.0 / 2.0, 4.0 / 3.0, -1.0 / 12.0]),
}


class SmoothingErrorModel(NamedTuple):
    """Predicted relative parameter error contributions of one window (:func:`smoothing_error_model`)."""

    window: int
    bias_position: float
    bias_attitude: float
    noise_position: float
    noise_attitude: float

    @property
    def total(self) -> float:
        return self.bias_position + self.bias_attitude + self.noise_position + self.noise_attitude


@functools.lru_cache(maxsize=512, typed=True)
def _window_terms(
    window: int, polyorder: int, kernel: str, stencil: str, n: int, h: float
) -> tuple[FloatArray, FloatArray, float, FloatArray]:
    """The motion-free terms of :func:`smoothing_error_model` for one window (validated
    arguments), computed once per argument tuple (a decision evaluates every candidate window):
    the centre weights ``c``, the acceleration stencil at stride ``n`` applied to them ``d2``,
    its noise gain ``‖d2‖² / (n h)⁴`` and the sample offsets ``j h`` [s].  Arrays read-only."""
    c = savgol_centre_coefficients(window, polyorder, kernel)
    half = len(c) // 2
    # The regressor's acceleration stencil (per h'², at stride n) applied to the smoothed sequence.
    d = ACCELERATION_STENCILS[stencil]
    r = len(d) // 2
    d2 = np.zeros(len(c) + 2 * r * n)
    for i, di in enumerate(d):
        d2[i * n : i * n + len(c)] += di * c
    gain2 = float(d2 @ d2) / (n * h) ** 4  # noise variance of the acceleration per σ²
    jh = np.arange(-half, half + 1) * h
    for a in (c, d2, jh):
        a.setflags(write=False)
    return c, d2, gain2, jh


def smoothing_error_model(
    window: int | None,
    sigma_position_m: float,
    sigma_attitude_rad: float,
    h: float,
    motion: MotionScale,
    polyorder: int = 3,
    subsample: int = 1,
    n_samples: int | None = None,
    stencil: str = "dqvi",
    bias_weight: float = 1.0,
    kernel: str = DEFAULT_KERNEL,
    noise_model: PoseNoiseModel | None = None,
) -> SmoothingErrorModel:
    """The error model that :func:`choose_smoothing` minimises (see there for the formula).

    ``noise_model``: a declared correlated pose error (docs/sensors.md#declared-noise-model); the
    noise variance of each channel's accelerations is then its exact filtered variance
    (:meth:`~adaptive.smoothing.noise_model.PoseNoiseModel.filtered_variance`) instead of
    ``σ² ‖D_n c_w‖²`` (the σ arguments are ignored).  A white model is the same as its σ."""
    h = check_h(h)
    window = check_window(window, polyorder)
    if int(subsample) != subsample or subsample < 1:
        raise ValueError(f"subsample: expected an integer >= 1, got {plain(subsample)}")
    if stencil not in ACCELERATION_STENCILS:
        raise ValueError(f"stencil: expected one of {sorted(ACCELERATION_STENCILS)}, got {stencil!r}")
    if not np.isfinite(bias_weight) or bias_weight <= 0.0:
        raise ValueError(f"bias_weight: expected a positive number, got {plain(bias_weight)}")
    n = int(subsample)
    c, d2, gain2, jh = _window_terms(window, polyorder, kernel, stencil, n, h)
    H = np.cos(np.outer(motion.omega_rad_s, jh)) @ c  # SG frequency response (real, symmetric)
    correlated = noise_model is not None and not noise_model.white
    out = []
    for channel, sigma, S in (
        ("position", sigma_position_m, motion.psd_position),
        ("attitude", sigma_attitude_rad, motion.psd_attitude),
    ):
        tot = float(S.sum())
        if tot <= 0.0:
            out.append((0.0, 0.0))
            continue
        bias = bias_weight * abs(float(np.sum((1.0 - H) * S)) / tot)
        if correlated:
            assert noise_model is not None
            rho2 = noise_model.filtered_variance(channel, d2, h) / (n * h) ** 4 / tot
        else:
            rho2 = sigma**2 * gain2 / tot
        noise = rho2 + (np.sqrt(rho2 / n_samples) if n_samples else 0.0)
        out.append((bias, float(noise)))
    return SmoothingErrorModel(window, out[0][0], out[1][0], out[0][1], out[1][1])


def choose_smoothing(
    sigma_position_m: float,
    sigma_attitude_rad: float,
    h: float,
    motion: MotionScale,
    polyorder: int = 3,
    subsample: int = 1,
    n_samples: int | None = None,
    max_window: int = 101,
    stencil: str = "dqvi",
    bias_weight: float = 1.0,
    kernel: str = DEFAULT_KERNEL,
    noise_model: PoseNoiseModel | None = None,
) -> int | None:
    """The SG window for ``--smooth auto``: None (no smoothing) or an odd window.

    Derivation.  The regressor is (to leading order) linear in the accelerations, formed as second
    differences of the poses at step ``h' = n h`` (n = ``subsample``).  Smoothing with weights
    ``c_w`` multiplies each frequency of the acceleration by the filter response
    ``H_w(ω) = Σ_j c_j cos(ω j h)`` and turns white pose noise σ into acceleration noise of
    variance ``σ² ‖D_n c_w‖² / h'⁴`` (``D_n c`` the regressor's stencil, default ``[1, −2, 1]``,
    at stride n, convolved with the weights; no smoothing: ``6 σ²/h'⁴``).  For least squares on a
    regressor a = H·a_true + noise, the relative parameter error is, to leading order, the
    shrinkage of the signal plus the errors-in-variables attenuation plus the random part:

        e(w) = Σ_channels [ κ |Σ_ω (1 − H_w(ω)) S(ω)| / A²  +  ρ_w²  +  ρ_w / √N ],
        ρ_w² = σ² ‖D_n c_w‖² / (h'⁴ A²),     A² = Σ_ω S(ω),

    per channel (positions with σ_p and the translational acceleration spectrum S; attitudes with
    σ_a and the angular one), N = ``n_samples`` (term dropped when None), κ = ``bias_weight``.
    For small ωh the bias term is ``κ |β_w| (hΩ)^(p+1)`` with ``β_w = Σ_j c_j j^(p+1) / (p+1)!``
    (∝ w^(p+1)) and ``Ω^(p+1) = Σ ω^(p+1) S / Σ S`` (a ratio of higher-derivative to acceleration
    energies, :meth:`MotionScale.bandwidth_rad_s`); for the biweight kernel ρ_w² falls like
    w^(−5), so ``w* ≈ (5 C / (4 κ B))^(1/9)`` for ``e ≈ B w⁴ + C w⁻⁵`` (the code minimises the
    exact e(w)).  The rule returns the window minimising e(w) over {no smoothing} ∪ {odd w,
    p+2 ≤ w ≤ max_window}.  Exact poses (both σ below :data:`EXACT_POSE_THRESHOLD`) give None
    regardless of the spectrum.  Not modelled: the noise in the velocity terms (σ/h, smaller by
    h) and the DQVI truncation error (independent of w; it grows like h'² with subsampling, so
    compare subsampling choices with it added).

    ``bias_weight`` κ: the relative error of a *small* parameter group is amplified against the
    acceleration shrinkage.  For the CoM (first moment c = m r, seen through ``ω̇ × c``-type terms
    next to ``m v̇``) the amplification is at most ``κ = A_p / (|r| A_a)`` (:func:`com_bias_weight`).
    The optimum moves only like κ^(−1/9) (κ = 4: windows × 0.86).
    ``stencil`` selects the regressor's acceleration stencil (:data:`ACCELERATION_STENCILS`:
    "dqvi", or the Richardson "dqvi4" whose 4th-order stencil has noise gain 9.85 instead of 6).

    The derivation and the check of the rule against measured errors: docs/smoothing.md#error-model,
    docs/smoothing.md#checks.

    Args:
        sigma_position_m, sigma_attitude_rad: per-axis white-noise std (e.g. from
            :func:`estimate_pose_noise`).
        h: pose sample step [s].
        motion: acceleration spectra (:func:`estimate_motion_scale`).
        polyorder, subsample, n_samples, max_window, stencil, bias_weight: as above.
        kernel: the smoothing kernel that will be used (:data:`~adaptive.smoothing.KERNELS`).
        noise_model: a declared correlated pose error (:func:`smoothing_error_model`); the σ
            arguments are then its stds.
    """
    h = check_h(h)
    check_sigmas(sigma_position_m, sigma_attitude_rad)
    if sigma_position_m < EXACT_POSE_THRESHOLD and sigma_attitude_rad < EXACT_POSE_THRESHOLD:
        return None
    args = (
        sigma_position_m,
        sigma_attitude_rad,
        h,
        motion,
        polyorder,
        subsample,
        n_samples,
        stencil,
        bias_weight,
        kernel,
        noise_model,
    )
    best_w, best_e = None, smoothing_error_model(None, *args).total
    start = polyorder + 2 if polyorder % 2 else polyorder + 1
    for w in range(start, int(max_window) + 1, 2):
        e = smoothing_error_model(w, *args).total
        if e < best_e:
            best_w, best_e = w, e
    return best_w


def com_bias_weight(motion: MotionScale, com_offset_m: float | None) -> float:
    """Bias weight κ = max(1, A_p / (|r| A_a)) for the CoM group (see :func:`choose_smoothing`).

    Derivation: a relative shrinkage ε of the accelerations leaves a translational-row residual of
    order ``ε m A_p`` that the first-moment columns (magnitude ``m |r| A_a``) can absorb, so the
    CoM's relative error is up to ``ε A_p / (|r| A_a)`` (an upper bound: the two are not fully
    correlated).  ``com_offset_m`` = |r| from a prior or the current estimate; None or ≤ 1 mm
    gives 1 (the CoM metric is then absolute, not relative).
    """
    if com_offset_m is None or com_offset_m <= 1e-3:
        return 1.0
    a_p = float(np.sqrt(motion.psd_position.sum()))
    a_a = float(np.sqrt(motion.psd_attitude.sum()))
    if a_a <= 0.0:
        return 1.0
    return max(1.0, a_p / (float(com_offset_m) * a_a))


#: Time [s] of samples ``smooth="auto"`` buffers before the window is chosen (the motion spectra,
#: hence the CoM bias weight, need that much: their resolution is 1/(this) Hz whatever the sample
#: rate); an early check after AUTO_EARLY_SAMPLES lets poses whose noise is negligible through with
#: little delay (see :data:`AUTO_EXACT_ACCEL`).
AUTO_SMOOTH_SECONDS = 10.0
AUTO_EARLY_SAMPLES = 12
#: "No smoothing" early: the acceleration noise ``3 σ / h²`` the pose noise σ would put into the
#: rows is below this [m/s², rad/s²] for both channels (h = 0.05 s: σ < 8e-7 m / rad).
AUTO_EXACT_ACCEL = 1e-3
#: Smooth only when the error model predicts a relative parameter error above this without
#: smoothing (0.1 %).
AUTO_MIN_ERROR = 1e-3
#: Largest window [s] the rule may choose.  In time, not samples: the window the error model wants
#: spans about the same time at every rate (the biweight's noise gain per window falls like w⁻⁵
#: while the rows' noise per sample grows like h⁻⁴), so a cap in samples would starve fast rates
#: (docs/smoothing.md#auto-rule).
AUTO_MAX_WINDOW_SECONDS = 3.05
#: Without a prior, a first fit's CoM offset |r̂| sets the CoM bias weight (:func:`com_bias_weight`,
#: κ ∝ 1/|r|) only when it exceeds this many of its own standard errors; else r is treated as
#: unknown and κ = 1 (pure-noise offsets of a robot with r = 0 would otherwise halve the window;
#: docs/smoothing.md#auto-rule).
AUTO_COM_SIGNIFICANCE = 3.0

#: A first fit for the CoM offset: ``first_fit(window, change_times) → (|r̂| [m], its standard
#: error [m])`` of the buffered samples smoothed with ``window`` (changes declared at
#: ``change_times``), or None when that fit has no estimate.
FirstFit = Callable[[int, list[float]], "tuple[float, float] | None"]


def auto_smooth_samples(h: float) -> int:
    """Samples the rule needs at step ``h`` [s] before it decides: :data:`AUTO_SMOOTH_SECONDS`
    (200 at h = 0.05 s), at least ``2 · AUTO_EARLY_SAMPLES``."""
    return max(2 * AUTO_EARLY_SAMPLES, round(AUTO_SMOOTH_SECONDS / h))


def auto_max_window(h: float) -> int:
    """Largest odd window [samples] the rule may choose at step ``h`` [s]:
    :data:`AUTO_MAX_WINDOW_SECONDS` (61 at h = 0.05 s), at least 5."""
    n = max(5, round(AUTO_MAX_WINDOW_SECONDS / h))
    return n if n % 2 else n - 1


def auto_rule(
    times: Sequence[float],
    poses: ArrayLike,
    h: float,
    method: str,
    *,
    final: bool = True,
    change_times: Sequence[float] = (),
    com_offset_m: float | None = None,
    first_fit: FirstFit | None = None,
    noise_model: PoseNoiseModel | None = None,
) -> tuple[int | str | None, str]:
    """The ``smooth="auto"`` rule (docs/smoothing.md#auto-rule) on the samples ``times`` [s],
    ``poses`` (N, 7) at step ``h`` for the regressor ``method`` ("dqvi4" or "dqvi").

    No smoothing when the poses are exact, or when their acceleration noise is below
    :data:`AUTO_EXACT_ACCEL` (both decidable early: ``final=False``), or when the model of
    :func:`choose_smoothing` predicts an error below :data:`AUTO_MIN_ERROR` without smoothing; else
    the window that model picks, up to :func:`auto_max_window`.  The motion spectrum is taken on the
    longest stretch between ``change_times`` and the detected twist jumps (a grasp's twist jump
    would look like broadband acceleration).  The CoM bias weight comes from ``com_offset_m`` (a
    prior's |r|) or, when it is None, from ``first_fit`` if its |r̂| is significant.

    ``noise_model`` (docs/sensors.md#declared-noise-model): the declared pose error instead of the
    white noise estimated from the poses.  A white model is the estimate replaced by its σ; a
    correlated (Gauss–Markov) one also sets the noise variance of each window
    (:func:`smoothing_error_model`), the noise floor of the motion spectrum, and, for the tests on
    single second differences (early check, twist jumps), the white σ of the same
    second-difference variance.

    Returns ``(window or None, reason)``, or ``("pending", "")`` when ``final`` is False and the
    early checks do not decide.
    """
    poses = np.asarray(poses, dtype=float)
    correlated = None
    if noise_model is None:
        noise = estimate_pose_noise(poses, h)
        sp, sa = noise.sigma_position_m, noise.sigma_attitude_rad
        text = f"pose noise {sp:.3g} m, {sa:.3g} rad"
        sp_d, sa_d = sp, sa
    else:
        sp, sa = noise_model.position_std, noise_model.attitude_std
        text = f"declared pose noise {sp:.3g} m, {sa:.3g} rad"
        sp_d, sa_d = sp, sa
        if not noise_model.white:
            correlated = noise_model
            text += f", correlation time {noise_model.correlation_time:.3g} s"
            sp_d = noise_model.second_difference_white_std("position", h)
            sa_d = noise_model.second_difference_white_std("attitude", h)
    if sp < EXACT_POSE_THRESHOLD and sa < EXACT_POSE_THRESHOLD:
        return None, f"{text}: exact poses, no smoothing"
    accel_noise = 3.0 * max(sp_d, sa_d) / (h * h)
    if accel_noise < AUTO_EXACT_ACCEL:
        return None, f"{text}: acceleration noise {accel_noise:.2g} < {AUTO_EXACT_ACCEL:g}, no smoothing"
    if not final:
        return "pending", ""

    # undeclared changes (a grasp the gripper did not report) show as twist jumps: the motion
    # spectrum and the first fit below must not straddle them either
    jump_times = [times[int(c)] for c in detect_velocity_jumps(poses, h, sp_d, sa_d)]
    cuts = sorted(t_c for t_c in (*change_times, *jump_times) if times[0] < t_c < times[-1])
    lo, hi = longest_segment(len(times), [int(np.searchsorted(times, t_c)) for t_c in cuts])
    segment = poses[lo:hi] if hi - lo >= 16 else poses
    motion = estimate_motion_scale(segment, h, sp, sa, split_at_jumps=False, noise_model=correlated)
    kappa = com_bias_weight(motion, com_offset_m)
    stencil = "dqvi4" if method == "dqvi4" else "dqvi"
    args = (sp, sa, h, motion, 3, 1, len(poses), stencil, kappa)
    e_none = smoothing_error_model(None, *args, noise_model=correlated).total
    if e_none < AUTO_MIN_ERROR:
        return (
            None,
            f"{text}: predicted error without smoothing {e_none:.2g} < {AUTO_MIN_ERROR:g}, no smoothing",
        )

    def choose(bias_weight: float) -> int | None:
        return choose_smoothing(
            sp,
            sa,
            h,
            motion,
            3,
            1,
            n_samples=len(poses),
            max_window=auto_max_window(h),
            stencil=stencil,
            bias_weight=bias_weight,
            noise_model=correlated,
        )

    window = choose(kappa)
    com_source = "prior"
    if window is not None and com_offset_m is None:
        # no prior: |r| from a first fit of the samples smoothed with that window (with the changes
        # in the buffer declared, so that a fit across a grasp does not invent a large |r|)
        fitted = None if first_fit is None else first_fit(window, sorted({*change_times, *jump_times}))
        if fitted is not None:
            r, se = fitted
            if r > AUTO_COM_SIGNIFICANCE * se:
                window = choose(com_bias_weight(motion, r))
                com_source = f"a first fit, |r| = {r:.3g} m (standard error {se:.2g} m)"
            else:  # r is indistinguishable from 0: no CoM bias weight (κ = 1, the window above)
                com_source = (
                    f"a first fit, |r| = {r:.3g} m, not distinguishable from 0 (standard error "
                    f"{se:.2g} m): CoM bias weight 1"
                )
        else:
            com_source = "none"
    text += f", CoM offset from {com_source}"
    if window is None:
        return None, f"{text}: no smoothing (the error model prefers none)"
    return window, f"{text}: smoothing window {window} (rows delayed by {window // 2} samples)"


def auto_smoothing_window(
    poses: ArrayLike,
    h: float,
    method: str = "dqvi",
    com_offset_m: float | None = None,
    change_times: Sequence[float] = (),
    first_fit: FirstFit | None = None,
) -> int | None:
    """:func:`auto_rule` on a whole log of poses (N, 7) sampled at ``h`` [s] from t = 0: the window
    ``smooth="auto"`` would choose on these samples, or None (no smoothing)."""
    arr = check_poses(poses, min_len=16)
    h = check_h(h)
    times = (h * np.arange(len(arr))).tolist()
    window, _ = auto_rule(
        times, arr, h, method, change_times=change_times, com_offset_m=com_offset_m, first_fit=first_fit
    )
    return None if isinstance(window, str) else window
