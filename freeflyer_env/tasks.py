"""Pure cores of the envs' tasks: reward terms, capture, outcomes and the checks the envs share.

The env classes (:mod:`freeflyer_env.envs`) are stateful shells: they hold the state, draw the
randomness and call these functions with plain Python floats (they run every step, so they take
unpacked scalars rather than arrays).  States are in the simulator's layout
(:mod:`freeflyer_env.state`), poses ``[p_I, q_IB]``.

Shared by every env:

* :func:`require_finite` — the non-finite state check;
* :func:`attitude_angle` — the angle θ ∈ [0, π] of the rotation between two unit quaternions from
  their dot product, ``θ = 2 acos(min(|q_a · q_b|, 1))``;
* :func:`is_lost` — the termination test (too far from the reference, or tumbling).

Per task: :func:`clip_action` (the action mapping of every env) and :func:`hold_reward_terms`
(``FreeFlyer-v0``), :func:`is_captured` and
:func:`docking_outcome` (``FreeFlyerDocking-v0``), :func:`excitation_penalties`
(``FreeFlyerExcitation-v0``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_from_rotation_vector, quat_multiply
from freeflyer_env.dynamics import initial_state
from freeflyer_env.state import IDX_OMEGA, IDX_P, IDX_TWIST, IDX_V, POSE_FROM_STATE

FloatArray = NDArray[np.float64]

__all__ = [
    "DOCKING_OUTCOMES",
    "ExcitationPenalties",
    "HoldWeights",
    "attitude_angle",
    "clip_action",
    "docking_outcome",
    "excitation_penalties",
    "hold_reward_terms",
    "is_captured",
    "is_lost",
    "point_distance",
    "port_errors",
    "require_finite",
    "sample_start_state",
    "step_info",
]

#: The outcomes of a docking episode (``info["outcome"]``; ``""`` while running).
DOCKING_OUTCOMES: tuple[str, ...] = ("", "docked", "collision", "left_workspace", "tumbling")


# ============================================================================ shared checks
def require_finite(total: float, state: FloatArray, t: float) -> None:
    """Raise ``RuntimeError`` if ``total`` is not finite.

    ``total`` is any sum that involves every entry of ``state`` (e.g. its squared norm, or the
    squared errors the reward computes anyway), so it is NaN or infinite when an entry is.
    """
    if not math.isfinite(total):
        raise RuntimeError(f"simulation state became non-finite at t = {t:g} s: {state}")


def attitude_angle(dot: float) -> float:
    """Angle [rad] in [0, π] of the rotation between unit quaternions ``q_a``, ``q_b`` from their
    dot product ``q_a · q_b`` (``q`` and ``−q`` give the same angle)."""
    return 2.0 * math.acos(min(abs(dot), 1.0))


def is_lost(distance_sq: float, omega_sq: float, max_distance_sq: float, max_omega_sq: float) -> bool:
    """The robot left the workspace (``|p − p_ref|² > max²``) or is tumbling (``|ω|² > max²``)."""
    return distance_sq > max_distance_sq or omega_sq > max_omega_sq


# ============================================================================ FreeFlyer-v0
def clip_action(action: ArrayLike, scale: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Validate and clip a normalised action; return ``(clipped action, wrench = action · scale)``.

    ``action`` must be 6 finite numbers (``ValueError`` otherwise); values outside [-1, 1] are
    clipped, not an error.  The returned action may be the caller's array when no clipping was
    needed (never written to).
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action: expected 6 numbers (normalised wrench [tau; F]), got {action!r}") from None
    if a.shape != (6,):
        raise ValueError(f"action: expected shape (6,) (normalised wrench [tau; F]), got {a.shape}")
    values = a.tolist()  # cheap checks on Python floats (this is on the hot path)
    if not all(map(math.isfinite, values)):
        raise ValueError(f"action: contains non-finite values {values}")
    if max(values) > 1.0 or min(values) < -1.0:
        a = a.clip(-1.0, 1.0)
    return a, a * scale


class HoldWeights(NamedTuple):
    """Reward weights of ``FreeFlyer-v0`` (see :func:`hold_reward_terms`)."""

    position: float
    attitude: float
    velocity: float
    action: float
    termination_penalty: float


def hold_reward_terms(
    state: FloatArray,
    reference: tuple[float, ...],
    action: tuple[float, ...] | list[float],
    weights: HoldWeights,
    max_position_sq: float,
    max_omega_sq: float,
    t: float,
) -> tuple[dict[str, float], bool]:
    """Reward terms and termination of ``FreeFlyer-v0`` after a step (true state, hold a pose).

    ``reference`` is the pose ``[p_I, q_IB]`` as 7 floats, ``action`` the clipped normalised
    action (6 floats).  Terms: ``-w_p |p − p_ref|``, ``-w_θ θ``, ``-w_v (|ω|² + |v|²)``,
    ``-w_a |a|²`` and ``-penalty`` on the terminating step (:func:`is_lost`).
    """
    qw, qx, qy, qz, px, py, pz, wx, wy, wz, vx, vy, vz = state.tolist()
    rx, ry, rz, rw, rqx, rqy, rqz = reference
    a0, a1, a2, a3, a4, a5 = action
    w_position, w_attitude, w_velocity, w_action, penalty = weights
    dx, dy, dz = px - rx, py - ry, pz - rz
    pos_sq = dx * dx + dy * dy + dz * dz
    omega_sq = wx * wx + wy * wy + wz * wz
    vel_sq = omega_sq + vx * vx + vy * vy + vz * vz
    dot = qw * rw + qx * rqx + qy * rqy + qz * rqz
    require_finite(pos_sq + vel_sq + abs(dot), state, t)
    terminated = is_lost(pos_sq, omega_sq, max_position_sq, max_omega_sq)
    terms = {
        "reward_position": -w_position * math.sqrt(pos_sq),
        "reward_attitude": -w_attitude * attitude_angle(dot),
        "reward_velocity": -w_velocity * vel_sq,
        "reward_action": -w_action * (a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3 + a4 * a4 + a5 * a5),
        "reward_termination": -penalty if terminated else 0.0,
    }
    return terms, terminated


def step_info(
    state: FloatArray,
    pi: FloatArray,
    event: Mapping[str, Any] | None,
    terms: Mapping[str, float],
    wrench_B: FloatArray,
    wrench_commanded_B: FloatArray,
    t: float,
) -> dict[str, Any]:
    """The ``info`` every env returns (docs/contracts.md#environments): the true pose, twist and
    applied wrench, the true π, the event of this step, the commanded wrench, the time and the
    reward terms."""
    info = {
        "pose_I": state[POSE_FROM_STATE],
        "twist_B": state[IDX_TWIST].copy(),
        "wrench_B": wrench_B,
        "params": pi.copy(),
        "event": event,
        "wrench_commanded_B": wrench_commanded_B,
        "time": t,
    }
    info.update(terms)
    return info


def sample_start_state(
    rng: np.random.Generator,
    reference: FloatArray,
    position_range: float,
    attitude_range: float,
    angular_velocity_range: float,
    linear_velocity_range: float,
) -> FloatArray:
    """A random start state around the pose ``reference`` ``[p_I, q_IB]`` (draw order fixed):
    position ``p_ref + U(±position_range)`` per axis, attitude ``q_ref ∘ exp(½ δθ)`` with
    ``δθ ~ U(±attitude_range)`` per body axis, ``ω_B``, ``v_B`` uniform in ``±`` their ranges."""
    p = reference[:3] + rng.uniform(-position_range, position_range, 3)
    dtheta = rng.uniform(-attitude_range, attitude_range, 3)
    q = quat_multiply(reference[3:], quat_from_rotation_vector(dtheta))
    w = rng.uniform(-angular_velocity_range, angular_velocity_range, 3)
    v = rng.uniform(-linear_velocity_range, linear_velocity_range, 3)
    return initial_state(q, p, w, v)


# ============================================================================ FreeFlyerDocking-v0
def is_captured(
    state: FloatArray,
    pickup_I: FloatArray,
    capture_radius: float,
    capture_speed: float,
    capture_angular_speed: float,
) -> bool:
    """The gripper closes: B within ``capture_radius`` of the pick-up point, ``|v_B| ≤
    capture_speed`` and ``|ω_B| ≤ capture_angular_speed`` (true state)."""
    d = state[IDX_P] - pickup_I
    v = state[IDX_V]
    w = state[IDX_OMEGA]
    return (
        float(d @ d) <= capture_radius**2
        and float(v @ v) <= capture_speed**2
        and float(w @ w) <= capture_angular_speed**2
    )


def port_errors(
    state: FloatArray, port: tuple[float, ...], normal: tuple[float, float, float]
) -> tuple[float, float, float, float]:
    """(position error |p − p_port| [m], attitude error [rad], speed |v_B| [m/s], axial distance
    n·(p − p_port) [m]) of a state w.r.t. the port pose ``[p_I, q_IB]`` (7 floats) with outward
    normal ``n``."""
    qw, qx, qy, qz, px, py, pz, _, _, _, vx, vy, vz = state.tolist()
    rx, ry, rz, rw, rqx, rqy, rqz = port
    nx, ny, nz = normal
    dx, dy, dz = px - rx, py - ry, pz - rz
    return (
        math.sqrt(dx * dx + dy * dy + dz * dz),
        attitude_angle(qw * rw + qx * rqx + qy * rqy + qz * rqz),
        math.sqrt(vx * vx + vy * vy + vz * vz),
        nx * dx + ny * dy + nz * dz,
    )


def point_distance(state: FloatArray, point_I: tuple[float, float, float]) -> float:
    """Distance [m] of B (of a state) from a point."""
    px, py, pz = state[IDX_P].tolist()
    kx, ky, kz = point_I
    return math.sqrt((px - kx) ** 2 + (py - ky) ** 2 + (pz - kz) ** 2)


def docking_outcome(
    *,
    holding: bool,
    position_error: float,
    attitude_error: float,
    speed: float,
    axial: float,
    omega_sq: float,
    dock_position_tolerance: float,
    dock_attitude_tolerance: float,
    max_dock_speed: float,
    contact_radius: float,
    collision_speed: float,
    workspace_radius: float,
    max_omega_sq: float,
) -> str:
    """The outcome of a docking step (one of :data:`DOCKING_OUTCOMES`; ``""``: still running).

    ``"docked"``: holding the payload, within the position [m] and attitude [rad] tolerances of
    the port and slower than ``max_dock_speed``; ``"collision"``: within ``contact_radius`` of the
    port faster than ``collision_speed``, or more than ``contact_radius`` behind the port plane
    (``axial`` < −contact_radius, the distance along the port's outward normal);
    ``"left_workspace"``: farther than ``workspace_radius``; ``"tumbling"``: ``|ω|² > max_omega_sq``.
    """
    if (
        holding
        and position_error <= dock_position_tolerance
        and attitude_error <= dock_attitude_tolerance
        and speed <= max_dock_speed
    ):
        return "docked"
    if (position_error <= contact_radius and speed > collision_speed) or axial < -contact_radius:
        return "collision"
    if position_error > workspace_radius:
        return "left_workspace"
    if omega_sq > max_omega_sq:
        return "tumbling"
    return ""


# ============================================================================ FreeFlyerExcitation-v0
class ExcitationPenalties(NamedTuple):
    """Per-step penalty terms of ``FreeFlyerExcitation-v0`` (see :func:`excitation_penalties`)."""

    workspace: float
    speed: float
    outside: bool
    over_speed: bool


def excitation_penalties(
    offset_I: FloatArray,
    omega_norm: float,
    speed: float,
    *,
    half_width: float,
    margin: float,
    workspace_weight: float,
    max_angular_speed: float,
    max_linear_speed: float,
    speed_weight: float,
) -> ExcitationPenalties:
    """Bounded workspace and speed penalties (both ≤ 0).

    Workspace: ``−workspace_weight · min(1, d / margin)``, ``d`` the distance of ``offset_I``
    (position minus reference [m]) outside the box ``|offset_i| ≤ half_width``.  Speed:
    ``−speed_weight · (min(1, ω_excess) + min(1, v_excess))`` with ``ω_excess = max(0, |ω| −
    ω_max)/ω_max`` and ``v_excess`` likewise.
    """
    out = np.maximum(np.abs(offset_I) - half_width, 0.0)
    d_out = float(np.sqrt(out @ out))
    over_w = max(0.0, omega_norm - max_angular_speed) / max_angular_speed
    over_v = max(0.0, speed - max_linear_speed) / max_linear_speed
    return ExcitationPenalties(
        -workspace_weight * min(1.0, d_out / margin),
        -speed_weight * (min(1.0, over_w) + min(1.0, over_v)),
        d_out > 0.0,
        over_w > 0.0 or over_v > 0.0,
    )
