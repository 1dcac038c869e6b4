"""The seed paper's experiment signals: its multi-sine body wrench and its noise model.

Definitions: docs/experiments.md#excitation and docs/experiments.md#noise-model.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.inertia import InertialParameters

FloatArray = NDArray[np.float64]

__all__ = [
    "PAPER_AMPLITUDES",
    "PAPER_DISTURBANCE_DENSITY",
    "PAPER_FREQUENCIES_HZ",
    "PAPER_PHASES_RAD",
    "PAPER_WRENCH_NOISE_DENSITY",
    "PaperNoise",
    "paper_excitation",
    "paper_noise",
    "sinusoid_wrenches",
]

#: ``[τx, τy, τz] Nm, [Fx, Fy, Fz] N`` amplitudes of the main set.
PAPER_AMPLITUDES = np.array([0.8, 1.0, 1.2, 1.5, 1.2, 1.0])
PAPER_FREQUENCIES_HZ = np.array([0.11, 0.17, 0.23, 0.13, 0.19, 0.29])
PAPER_PHASES_RAD = np.array([0.0, 1.1, 2.3, 0.5, 1.9, 3.1])


def sinusoid_wrenches(
    t: ArrayLike, amplitudes: ArrayLike, frequencies_hz: ArrayLike, phases_rad: ArrayLike
) -> FloatArray:
    """``W_i(t_k) = A_i sin(2π f_i t_k + φ_i)`` for sample times ``t`` (N,) → (N, 6)."""
    t = np.asarray(t, dtype=float)[:, None]
    return np.asarray(amplitudes) * np.sin(
        2.0 * np.pi * np.asarray(frequencies_hz) * t + np.asarray(phases_rad)
    )


def paper_excitation(
    n_samples: int, h: float, params: InertialParameters | None = None, body_scaled: bool = True
) -> FloatArray:
    """The paper's excitation sampled at ``t_k = k h`` (k < n_samples), held over each interval
    (docs/experiments.md#excitation).

    With ``body_scaled`` and ``params`` given, torque amplitudes are multiplied by
    ``tr(J_B)/6.5`` and force amplitudes by ``m/5`` so that all bodies move like the main set.
    """
    if n_samples < 1 or h <= 0.0:
        raise ValueError(f"n_samples, h: expected n_samples >= 1 and h > 0, got {n_samples}, {h}")
    amp = PAPER_AMPLITUDES.copy()
    if body_scaled and params is not None:
        amp[:3] *= np.trace(params.inertia_B) / 6.5
        amp[3:] *= params.mass / 5.0
    return sinusoid_wrenches(np.arange(n_samples) * h, amp, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD)


#: The seed paper's wrench-noise density [N/√Hz, Nm/√Hz] (docs/experiments.md#noise-model).
PAPER_WRENCH_NOISE_DENSITY = 1e-3
#: The seed paper's velocity process-noise density [m/s²/√Hz, rad/s²/√Hz] (docs/experiments.md#noise-model).
PAPER_DISTURBANCE_DENSITY = 1e-5


class PaperNoise(NamedTuple):
    """Per-sample standard deviations of the seed paper's noise at one sample period."""

    wrench: float
    """white noise on every measured wrench component ``W_k`` [N, Nm]"""
    acceleration: float
    """unmeasured disturbance acceleration held over each interval [m/s², rad/s²]"""


def paper_noise(h: float) -> PaperNoise:
    """The seed paper's noise densities as per-sample standard deviations at sample period ``h`` [s].

    A white density σ_d [unit/√Hz] sampled every h seconds has per-sample std ``σ_d/√h``: wrench
    ``1e-3/√h`` (4.47e-3 at h = 0.05 s) and disturbance acceleration ``1e-5/√h``.
    """
    h = float(h)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"h: expected a positive sample period in seconds, got {h!r}")
    root_h = math.sqrt(h)
    return PaperNoise(PAPER_WRENCH_NOISE_DENSITY / root_h, PAPER_DISTURBANCE_DENSITY / root_h)
