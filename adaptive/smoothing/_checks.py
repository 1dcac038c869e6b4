"""Input checks shared by the smoothing modules (ValueError naming the argument and the form)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import QUAT_NORM2_TOL, QUAT_NORM_TOL

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int_]

#: Weightings of the local polynomial fit (:func:`adaptive.smoothing.savgol_centre_coefficients`).
KERNELS = ("uniform", "biweight")
DEFAULT_KERNEL = "biweight"
#: Largest smoothing window [samples] (docs/smoothing.md#window-bound).  A local polynomial of
#: degree ≤ 3 follows the motion only over a fraction of its time scale; the auto rule never
#: picks more than 3.05 s (61 samples at 20 Hz), and 10,001 samples are 10 s even at 1 kHz, 100 s
#: at 100 Hz.  The bound keeps a stream's memory (O(window)) and per-sample work (O(window))
#: bounded whatever the caller passes.
MAX_WINDOW = 10_001


def plain(value: object) -> str:
    """``value`` as an error message prints it: a numpy scalar as the Python number it holds
    (``7``, ``0.5``, never ``np.int64(7)`` / ``np.float64(0.5)``), anything else by ``repr``."""
    if isinstance(value, np.generic):
        value = value.item()
    return repr(value)


def check_poses(poses: ArrayLike, min_len: int = 1, name: str = "poses") -> FloatArray:
    """Validated copy (N, 7) ``[p_I, q_IB]`` of ``poses`` with the quaternions renormalised.

    A quaternion norm off by more than :data:`adaptive.dualquat.QUAT_NORM_TOL` is an input error.
    """
    arr = np.asarray(poses, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise ValueError(f"{name}: expected array of shape (N, 7) [p_I, q_IB (w, x, y, z)], got {arr.shape}")
    if arr.shape[0] < min_len:
        raise ValueError(f"{name}: expected at least {min_len} samples, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    norms = np.linalg.norm(arr[:, 3:], axis=1)
    if np.any(np.abs(norms - 1.0) > QUAT_NORM_TOL):
        bad = int(np.argmax(np.abs(norms - 1.0)))
        raise ValueError(f"{name}: quaternion of row {bad} has norm {norms[bad]:.6g}, expected unit norm")
    out = arr.copy()
    out[:, 3:] /= norms[:, None]
    return out


def check_h(h: float) -> float:
    """The sample step ``h`` [s] as a positive finite float."""
    h = float(h)
    if not np.isfinite(h) or h <= 0.0:
        raise ValueError(f"h: expected a positive finite sample step [s], got {h}")
    return h


def check_window(window: int | None, polyorder: int, name: str = "window") -> int:
    """0 for 'no smoothing' (None, 0 or 1), else the validated odd window (> polyorder, at most
    :data:`MAX_WINDOW`); errors name ``name``."""
    if window is None:
        return 0
    try:
        integral = not isinstance(window, bool) and int(window) == window
    except (TypeError, ValueError, OverflowError):
        integral = False
    if not integral:
        raise ValueError(f"{name}: expected an odd integer (or None/0 for no smoothing), got {plain(window)}")
    window = int(window)
    if window in (0, 1):
        return 0
    if int(polyorder) != polyorder or polyorder < 0:
        raise ValueError(f"polyorder: expected a non-negative integer, got {plain(polyorder)}")
    if window < 0 or window % 2 == 0 or window <= polyorder:
        raise ValueError(f"{name}: expected an odd integer > polyorder ({polyorder}), got {window}")
    if window > MAX_WINDOW:
        raise ValueError(
            f"{name}: expected a window of at most {MAX_WINDOW} samples (the smoothing bound, "
            f"docs/smoothing.md#window-bound), got {window}"
        )
    return window


def check_kernel(kernel: str) -> None:
    """ValueError unless ``kernel`` is one of :data:`KERNELS`."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel: expected one of {KERNELS}, got {kernel!r}")


def check_sigmas(sigma_position_m: float, sigma_attitude_rad: float) -> None:
    """ValueError unless both noise stds are finite and non-negative."""
    for name, s in (("sigma_position_m", sigma_position_m), ("sigma_attitude_rad", sigma_attitude_rad)):
        if not np.isfinite(s) or s < 0.0:
            raise ValueError(f"{name}: expected a finite non-negative std, got {s}")


def checked_continuous_pose(
    pose: ArrayLike, last_q: tuple[float, float, float, float] | None
) -> tuple[FloatArray, float, float, float, tuple[float, float, float, float]]:
    """Validate one streamed pose (7,) ``[p_I, q_IB]``.

    Returns the pose as an array, its three position components and its quaternion renormalised
    with the sign continuous with ``last_q`` (ValueError for a bad shape, a non-finite value or a
    quaternion norm off by more than :data:`adaptive.dualquat.QUAT_NORM2_TOL` in ``|q|²``).
    """
    x = np.asarray(pose, dtype=float)
    if x.shape != (7,):
        raise ValueError(f"pose: expected an array of shape (7,) [p_I, q_IB], got {x.shape}")
    px, py, pz, qw, qx, qy, qz = x.tolist()
    nq2 = qw * qw + qx * qx + qy * qy + qz * qz
    if not (math.isfinite(px + py + pz + nq2) and abs(nq2 - 1.0) <= QUAT_NORM2_TOL):
        raise ValueError(f"pose: expected finite values and a unit quaternion, got {x.tolist()}")
    inv = 1.0 / math.sqrt(nq2)
    if last_q is not None and qw * last_q[0] + qx * last_q[1] + qy * last_q[2] + qz * last_q[3] < 0.0:
        inv = -inv
    return x, px, py, pz, (qw * inv, qx * inv, qy * inv, qz * inv)
