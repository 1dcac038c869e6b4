"""The simulator's state layout, in one place (see docs/conventions.md#state-layouts).

The simulator (:mod:`freeflyer_env.dynamics`) integrates the 13-vector

    ``[q_IB (w, x, y, z), p_I [m], ω_B [rad/s], v_B [m/s]]``

(attitude first: the integrator's kernel works on it in that order), while every boundary of the
project (observations, ``info["pose_I"]``, logs, the estimator, the controller) uses the pose
``[p_I, q_IB]`` (7,) and the twist ``[ω_B; v_B]`` (6,).  The index constants and the conversions
below are the only code that knows the simulator's ordering; everything else converts through them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.logs import RobotLog, log_from_samples

FloatArray = NDArray[np.float64]

__all__ = [
    "IDX_OMEGA",
    "IDX_P",
    "IDX_Q",
    "IDX_TWIST",
    "IDX_V",
    "POSE_FROM_STATE",
    "STATE_DIM",
    "log_from_states",
    "pose_from_state",
    "state_from_pose_twist",
    "twist_from_state",
]

#: Length of the simulator's state vector.
STATE_DIM = 13
#: Attitude ``q_IB`` (w, x, y, z) in the state.
IDX_Q = slice(0, 4)
#: Position ``p_I`` of B in the state.
IDX_P = slice(4, 7)
#: Body angular velocity ``ω_B`` in the state.
IDX_OMEGA = slice(7, 10)
#: Body velocity ``v_B`` of B in the state.
IDX_V = slice(10, 13)
#: The twist ``[ω_B; v_B]`` in the state (contiguous).
IDX_TWIST = slice(7, 13)
#: ``state[..., POSE_FROM_STATE]`` is the pose ``[p_I, q_IB]`` (a gather: it returns a new array).
POSE_FROM_STATE = np.array([4, 5, 6, 0, 1, 2, 3])
POSE_FROM_STATE.setflags(write=False)


def pose_from_state(state: ArrayLike) -> FloatArray:
    """The pose ``[p_I, q_IB]`` (…, 7) of simulator states (…, 13), as a new array."""
    return np.asarray(state, dtype=float)[..., POSE_FROM_STATE]


def twist_from_state(state: ArrayLike) -> FloatArray:
    """The body twist ``[ω_B; v_B]`` (…, 6) of simulator states (…, 13) (a view when possible)."""
    return np.asarray(state, dtype=float)[..., IDX_TWIST]


def state_from_pose_twist(pose_I: ArrayLike, twist_B: ArrayLike | None = None) -> FloatArray:
    """The simulator state (…, 13) of poses ``[p_I, q_IB]`` (…, 7) and twists ``[ω_B; v_B]`` (…, 6)
    (zero twist if None); no normalisation or validation."""
    pose = np.asarray(pose_I, dtype=float)
    out = np.zeros((*pose.shape[:-1], STATE_DIM))
    out[..., IDX_Q] = pose[..., 3:7]
    out[..., IDX_P] = pose[..., 0:3]
    if twist_B is not None:
        out[..., IDX_TWIST] = twist_B
    return out


def log_from_states(
    states: ArrayLike, wrenches_B: ArrayLike, h: float, t0: float = 0.0, with_twist: bool = True
) -> RobotLog:
    """A :class:`~adaptive.logs.RobotLog` of simulator output.

    ``states`` (N+1, 13) at ``t_k = t0 + k h`` (as returned by ``freeflyer_env.dynamics.simulate``)
    and the held wrenches ``wrenches_B`` (N, 6).  The log has N samples: sample k pairs the state
    at ``t_k`` with the wrench held over ``[t_k, t_{k+1})``; the last state (which has no commanded
    wrench) is dropped.
    """
    X = np.asarray(states, dtype=float)
    W = np.asarray(wrenches_B, dtype=float)
    if X.ndim != 2 or X.shape[1] != STATE_DIM:
        raise ValueError(f"states: expected shape (N+1, 13), got {X.shape}")
    if W.shape != (X.shape[0] - 1, 6):
        raise ValueError(f"wrenches_B: expected shape ({X.shape[0] - 1}, 6), got {W.shape}")
    n = W.shape[0]
    twists = twist_from_state(X[:n]) if with_twist else None
    return log_from_samples(pose_from_state(X[:n]), W, h, t0=t0, twists=twists)
