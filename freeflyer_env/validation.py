"""Argument validators shared by the env modules (``freeflyer_env.envs``).

Each takes the raw value and the name of the argument it came from, and returns the value in its
canonical form or raises ``ValueError`` naming that argument and the expected form (never a silent
NaN).  The per-axis noise/limit vectors are validated by :func:`freeflyer_env.sensors.nonnegative_axes`.
``unit_state`` takes the simulator's layout (:mod:`freeflyer_env.state`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.dualquat import QUAT_NORM_TOL
from adaptive.inertia import InertialParameters
from adaptive.log_model import PHYSICAL_RANGE
from adaptive.robots import PRESETS
from freeflyer_env.state import IDX_OMEGA, IDX_P, IDX_Q, IDX_V, STATE_DIM

FloatArray = NDArray[np.float64]

__all__ = [
    "MAX_STATE_MAGNITUDE",
    "coerce_robot",
    "finite_number",
    "finite_range",
    "reset_options",
    "unit_pose",
    "unit_state",
]

#: Bound on every component of a start state's position [m], angular velocity [rad/s] and
#: velocity [m/s]: beyond it the input is an error (far outside any free-flyer's range), not a
#: state to integrate until it overflows.  The same bound as the estimator's inputs and logs
#: (one home: :data:`adaptive.log_model.PHYSICAL_RANGE`).
MAX_STATE_MAGNITUDE = PHYSICAL_RANGE


def finite_number(value: Any, name: str, *, positive: bool = False, allow_inf: bool = False) -> float:
    """``value`` as a float that is finite and ``>= 0`` (``> 0`` with ``positive``); ``allow_inf``
    also accepts ``+inf`` (e.g. a threshold that disables a check)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    ok = (math.isfinite(x) or (allow_inf and x == math.inf)) and (x > 0.0 if positive else x >= 0.0)
    if not ok:
        raise ValueError(f"{name}: expected a finite number {'> 0' if positive else '>= 0'}, got {value!r}")
    return x


def finite_range(
    value: Any, name: str, *, positive: bool = False, upper: float | None = None
) -> tuple[float, float]:
    """``value`` as a finite range ``(low, high)`` with ``0 <= low <= high`` (``0 < low`` with
    ``positive``; ``high <= upper`` if ``upper`` is given)."""
    try:
        lo, hi = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a range (low, high), got {value!r}") from None
    ok = math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi and (lo > 0.0 or not positive)
    if not ok or (upper is not None and hi > upper):
        bound = ("0 < low" if positive else "0 <= low") + " <= high"
        bound += "" if upper is None else f" <= {upper:g}"
        raise ValueError(f"{name}: expected a finite range (low, high) with {bound}, got {value!r}")
    return lo, hi


def unit_pose(value: Any, name: str) -> FloatArray:
    """A pose ``[p_I (3) [m], q_IB (w, x, y, z)]`` as a new float array (7,), finite, with its
    quaternion normalised (its norm must be 1 within ``QUAT_NORM_TOL``)."""
    arr = np.array(value, dtype=float)
    if arr.shape != (7,) or not np.all(np.isfinite(arr)):
        raise ValueError(
            f"{name}: expected a finite pose [p_I (3), q_IB (w, x, y, z)] of shape (7,), got {arr!r}"
        )
    n = np.linalg.norm(arr[3:])
    if abs(n - 1.0) > QUAT_NORM_TOL:
        raise ValueError(f"{name}: quaternion norm {n:.6g} is not 1 (tolerance {QUAT_NORM_TOL:g})")
    arr[3:] /= n
    return arr


def unit_state(value: Any, name: str) -> FloatArray:
    """A rigid-body state ``[q_IB (w, x, y, z), p_I [m], ω_B [rad/s], v_B [m/s]]`` (the layout of
    ``freeflyer_env.dynamics``) as a new float array (13,), finite, with its quaternion normalised
    (its norm must be 1 within ``QUAT_NORM_TOL``)."""
    try:
        state = np.array(value, dtype=float)
    except (TypeError, ValueError):
        state = None
    if state is None or state.shape != (STATE_DIM,) or not np.all(np.isfinite(state)):
        raise ValueError(f"{name}: expected a finite 13-vector [q_IB, p_I, omega_B, v_B]")
    qn = np.linalg.norm(state[IDX_Q])
    if abs(qn - 1.0) > QUAT_NORM_TOL:
        raise ValueError(f"{name}: quaternion norm {qn:.6g} is not 1 (tolerance {QUAT_NORM_TOL:g})")
    for idx, part, unit in ((IDX_P, "p_I", "m"), (IDX_OMEGA, "omega_B", "rad/s"), (IDX_V, "v_B", "m/s")):
        largest = float(np.abs(state[idx]).max())
        if largest > MAX_STATE_MAGNITUDE:
            raise ValueError(
                f"{name}: {part} component {largest:.6g} {unit} is beyond the physical range "
                f"(|x| <= {MAX_STATE_MAGNITUDE:g})"
            )
    state[IDX_Q] /= qn
    return state


def reset_options(options: Any, allowed: Sequence[str]) -> dict[str, Any]:
    """``reset(options=...)`` as a new dict: None (no options) or a mapping whose keys are among
    ``allowed``; anything else is a ValueError naming ``options``."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(
            f"options: expected None or a mapping with keys among {', '.join(allowed)}, "
            f"got {type(options).__name__} {options!r}"
        )
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(f"options: unknown keys {sorted(map(str, unknown))}; allowed: {', '.join(allowed)}")
    return dict(options)


def coerce_robot(value: Any, name: str = "robot") -> InertialParameters:
    """An :class:`InertialParameters`, a mapping (``mass``, ``com_B``, ``inertia_B``), or a preset
    name of :data:`adaptive.robots.PRESETS`; must be physically consistent."""
    if isinstance(value, str):
        if value not in PRESETS:
            raise ValueError(f"{name}: unknown preset {value!r}; expected one of {sorted(PRESETS)}")
        return PRESETS[value]
    params = InertialParameters.coerce(value, name)
    params.require_consistent(name)
    return params
