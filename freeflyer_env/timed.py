"""True states at arbitrary time stamps under a piecewise-constant command stream.

A robot's log has two clocks: the commands switch at their own stamps and the pose is sampled at
other instants (jitter, latency, dropped samples).  :func:`simulate_at` gives the exact states at
the sample instants by integrating :func:`freeflyer_env.dynamics.integrate_interval` over the merged
breakpoints of both streams, each command held from its stamp until the next (zero before the
first), so the result is exact up to the integrator's accuracy wherever the switches fall
(docs/dynamics.md#simulator).  :func:`state_after` advances one state by a sub-interval of a held
command (the building block, also used by the log-recording wrapper).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.inertia import InertialParameters
from freeflyer_env.dynamics import RigidBodyModel, integrate_interval
from freeflyer_env.state import STATE_DIM

FloatArray = NDArray[np.float64]

__all__ = ["simulate_at", "state_after"]


def state_after(state: FloatArray, model: RigidBodyModel, wrench_B: ArrayLike, tau: float) -> FloatArray:
    """The state (13,) ``tau`` seconds after ``state`` under the held ``wrench_B`` [τ_B; F_B];
    ``state`` itself (not a copy) when ``tau == 0``."""
    if tau == 0.0:
        return state
    return integrate_interval(state, model, wrench_B, tau)


def _increasing(values: ArrayLike, name: str, strict: bool) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1 or arr.shape[0] == 0:
        raise ValueError(f"{name}: expected a non-empty 1-D array of times [s], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite times [s], got non-finite values")
    steps = np.diff(arr)
    if np.any(steps <= 0.0 if strict else steps < 0.0):
        i = int(np.flatnonzero(steps <= 0.0 if strict else steps < 0.0)[0]) + 1
        order = "increasing" if strict else "non-decreasing"
        raise ValueError(f"{name}: expected {order} times, got {arr[i]!r} after {arr[i - 1]!r} (index {i})")
    return arr


def simulate_at(
    params: InertialParameters | RigidBodyModel,
    state0: ArrayLike,
    command_t: ArrayLike,
    command_wrenches: ArrayLike,
    sample_t: ArrayLike,
    *,
    t_start: float | None = None,
) -> FloatArray:
    """States (N, 13) ``[q_IB, p_I, ω_B, v_B]`` at the sample times ``sample_t`` (N,) [s].

    The body starts in ``state0`` (13,) at ``t_start`` (default: the earlier of the first command
    and the first sample) and flies the commands ``command_wrenches`` (M, 6) ``[τ_B; F_B]``, each
    held from its stamp in ``command_t`` (M,) until the next (zero wrench before the first, the
    last held to the end).  The integration steps over the merged breakpoints of both streams, so
    a sample inside a held interval is that sub-interval integrated exactly (up to the
    integrator).  At uniform stamps ``command_t = sample_t = k h`` this is
    :func:`freeflyer_env.dynamics.simulate` (to rounding of the step lengths).

    ``command_t`` may repeat a stamp (the last command at a stamp holds); ``sample_t`` must be
    increasing and not before ``t_start``.  ValueError naming the argument otherwise.
    """
    model = params if isinstance(params, RigidBodyModel) else RigidBodyModel.from_params(params)
    ct = _increasing(command_t, "command_t", strict=False)
    W = np.asarray(command_wrenches, dtype=float)
    if W.shape != (ct.shape[0], 6):
        raise ValueError(f"command_wrenches: expected shape ({ct.shape[0]}, 6), got {W.shape}")
    st = _increasing(sample_t, "sample_t", strict=True)
    x = np.array(state0, dtype=float)
    if x.shape != (STATE_DIM,):
        raise ValueError(f"state0: expected shape ({STATE_DIM},), got {x.shape}")
    start = min(float(ct[0]), float(st[0])) if t_start is None else float(t_start)
    if not math.isfinite(start) or st[0] < start:
        raise ValueError(
            f"t_start: expected a finite time at or before the first sample {st[0]!r}, got {start!r}"
        )
    events = np.union1d(ct[ct > start], st[st > start])
    # active[m]: the command held over [events[m-1], events[m]) (index into W, -1 = none yet)
    left = np.concatenate([[start], events[:-1]])
    active = np.searchsorted(ct, left, side="right") - 1
    zero = np.zeros(6)
    out = np.empty((st.shape[0], STATE_DIM))
    j = 0
    if st[0] == start:
        out[0] = x
        j = 1
    t_prev = start
    for m, te in enumerate(events):
        i = active[m]
        x = integrate_interval(x, model, W[i] if i >= 0 else zero, te - t_prev)
        t_prev = te
        if j < st.shape[0] and te == st[j]:
            out[j] = x
            j += 1
    return out
