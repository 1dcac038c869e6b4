"""Pose smoothing on SE(3) and pose-noise estimation for noisy localization (docs/smoothing.md).

The DQVI regressor is a second difference of poses, so white pose noise of std σ enters it as an
acceleration noise of std ``≈ σ √6 / h²`` and the least-squares estimate shrinks towards zero
(errors in variables).  This package holds the pose-only remedy, one concern per module:

* :mod:`~adaptive.smoothing.filters`: local-polynomial (Savitzky–Golay family) smoothing of a pose
  sequence ``(N, 7) = [p_I, q_IB]`` (``q`` scalar first), batch (:func:`smooth_poses`) and
  streaming (:class:`PoseSmoother`), and body twists from the same fit
  (:func:`twists_from_poses`, for the FD baseline)  (docs/smoothing.md#local-polynomial-filter).
* :mod:`~adaptive.smoothing.noise`: the white-noise level of positions and attitudes, from the pose
  stream itself (:func:`estimate_pose_noise`, :class:`PoseNoiseEstimator`)
  (docs/smoothing.md#noise-estimation).
* :mod:`~adaptive.smoothing.spectrum`: the motion's acceleration spectra
  (:func:`estimate_motion_scale`).
* :mod:`~adaptive.smoothing.jumps`: twist jumps (an undeclared grasp / release) in a pose sequence,
  so that the spectrum is not taken across them (:func:`detect_velocity_jumps`)
  (docs/smoothing.md#velocity-jumps).
* :mod:`~adaptive.smoothing.auto`: the rule behind ``smooth="auto"``: the error model of a window
  and the window that minimises it (:func:`choose_smoothing`, :func:`auto_smoothing_window`)
  (docs/smoothing.md#error-model, docs/smoothing.md#auto-rule).

The quaternion helpers these use (left-multiplication matrix, sign continuity, SO(3) right
Jacobian) live in :mod:`adaptive.dualquat`.  Every public name is importable from here.
"""

from __future__ import annotations

from adaptive.dualquat import make_sign_continuous
from adaptive.smoothing._checks import DEFAULT_KERNEL, KERNELS, MAX_WINDOW
from adaptive.smoothing.auto import (
    ACCELERATION_STENCILS,
    SmoothingErrorModel,
    auto_smoothing_window,
    choose_smoothing,
    com_bias_weight,
    smoothing_error_model,
)
from adaptive.smoothing.filters import (
    ATTITUDE_METHODS,
    PoseSmoother,
    edge_coefficients,
    edge_polynomial_basis,
    edge_width,
    savgol_centre_coefficients,
    smooth_poses,
    twists_from_poses,
)
from adaptive.smoothing.jumps import (
    JUMP_FALSE_ALARM,
    JUMP_HALF_WINDOW_S,
    JUMP_MARGIN,
    JUMP_MAX_POLYORDER,
    JUMP_MISFIT_RATIO,
    JUMP_POLYORDER,
    detect_velocity_jumps,
    jump_half_window,
    longest_segment,
    velocity_jump_statistic,
)
from adaptive.smoothing.noise import (
    EXACT_POSE_THRESHOLD,
    NOISE_DIFFERENCE_ORDER,
    PoseNoise,
    PoseNoiseEstimator,
    estimate_pose_noise,
)
from adaptive.smoothing.spectrum import MotionScale, estimate_motion_scale

__all__ = [
    "ACCELERATION_STENCILS",
    "ATTITUDE_METHODS",
    "DEFAULT_KERNEL",
    "EXACT_POSE_THRESHOLD",
    "JUMP_FALSE_ALARM",
    "JUMP_HALF_WINDOW_S",
    "JUMP_MARGIN",
    "JUMP_MAX_POLYORDER",
    "JUMP_MISFIT_RATIO",
    "JUMP_POLYORDER",
    "KERNELS",
    "MAX_WINDOW",
    "NOISE_DIFFERENCE_ORDER",
    "MotionScale",
    "PoseNoise",
    "PoseNoiseEstimator",
    "PoseSmoother",
    "SmoothingErrorModel",
    "auto_smoothing_window",
    "choose_smoothing",
    "com_bias_weight",
    "detect_velocity_jumps",
    "edge_coefficients",
    "edge_polynomial_basis",
    "edge_width",
    "estimate_motion_scale",
    "estimate_pose_noise",
    "jump_half_window",
    "longest_segment",
    "make_sign_continuous",
    "savgol_centre_coefficients",
    "smooth_poses",
    "smoothing_error_model",
    "twists_from_poses",
    "velocity_jump_statistic",
]
