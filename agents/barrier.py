"""A box barrier that does not fight the excitation: a safety filter on the applied action that is
exactly zero in the interior and brakes only when the robot's stopping distance reaches the wall
(see docs/sweeps.md#the-box-barrier).

The fixed hold of :func:`agents.residual.hold_wrench` (a PD to the box centre) acts at every step
and removes part of the design's own motion.  The barrier instead acts on an inertial axis ``i``
only when the robot, moving towards a wall of the box ``|p_I,i − p_ref,i| ≤ W``, could no longer
stop inside it one control period later.  The box constrains the body origin B, but a force moves
the centre of mass C (``m a_C = F`` wherever it is applied), while B circles C when the robot
turns (``p_B = p_C − R r``, ``r = com_B``).  So the test is on C, estimated from the nominal
``r₀``: ``p̂_C = p_B + R r₀`` and ``v̂_C = R (v_B + ω × r₀)``, in the box shrunk by
``ρ = |r₀| + 2δ`` (B within ``|r| ≤ |r₀| + δ`` of C, and C within δ of its estimate; δ the env's
``com_offset_m``), with the speed raised by ``|ω| δ`` (the estimate's velocity error):

    D(max(0, ±v̂_C,i) + |ω| δ)  ≥  W − ρ ∓ p̂_C,i      (the wall at ±W)
    D(v) = (v + a_push Δt)² / (2 a_brake) + v Δt + a_push Δt² / 2

with every constant derived from the env's public limits, not tuned:

* ``a_brake = F / (√3 m_max)``: the deceleration the barrier can command on every inertial axis at
  once (an inertial force with components ``±F/√3`` has norm ``F`` and so lies in the body-frame
  force box ``±F`` whatever the attitude), for the heaviest robot the env draws,
  ``m_max = m₀ · mass_scale[1]``;
* ``a_push = √3 F / m_min``: the largest inertial acceleration any action can give during the
  period before the barrier reacts (the body box's half-diagonal), ``m_min = m₀ · mass_scale[0]``;
* ``Δt`` the control period, ``W`` the env's ``workspace_half_width``, ``F`` its smallest force
  limit.

When an axis triggers (C outside the shrunk box triggers too: its room is negative) the action's
force is taken to the inertial frame, every component is clipped to ``±F/√3``, the triggered components
are set to the full braking force ``∓F/√3`` away from the wall at ±W (away from the nearer one
if both trigger) and the result is mapped back to the body frame.  On every other step the force is untouched.

The torque is untouched below the env's penalised spin ``max_angular_speed`` ω₀; above it the
spin is damped as in :func:`agents.residual.hold_wrench` (``−J₀ (|ω| − ω₀)/1 s · ω/|ω|``), so it
too is zero wherever the env does not penalise.

* :class:`BarrierConstants` — one episode's constants from a reset ``FreeFlyerExcitation-v0``;
* :func:`stopping_distance`, :func:`box_barrier_action` — the pure maps (one robot);
* :func:`batch_box_barrier_action` — the same map for the rows of a vector env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_to_rotation_matrix
from adaptive.validation import finite_nonnegative

FloatArray = NDArray[np.float64]

__all__ = [
    "BarrierConstants",
    "batch_box_barrier_action",
    "box_barrier_action",
    "check_nonnegative",
    "saturation_bound",
    "stopping_distance",
]

SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class BarrierConstants:
    """One episode's barrier constants (SI units; see the module docstring).

    ``reference_p_I`` (3,) the box centre [m], ``half_width`` W [m], ``limits`` (6,) the actuator
    limits ``[τ; F]`` [Nm, N], ``brake_accel`` and ``push_accel`` [m/s²], ``dt`` [s], ``inertia``
    ``tr J₀/3`` [kg m²], ``spin_threshold`` ω₀ [rad/s], ``com_B`` (3,) the nominal CoM offset r₀
    [m] and ``com_uncertainty`` δ [m] (the largest ``|r − r₀|``)."""

    reference_p_I: FloatArray
    half_width: float
    limits: FloatArray
    brake_accel: float
    push_accel: float
    dt: float
    inertia: float
    spin_threshold: float
    com_B: FloatArray
    com_uncertainty: float
    #: The largest normalised command per axis the filter gives (6,): 1 (the limits), or the
    #: :func:`saturation_bound` of a saturation margin.
    bound: FloatArray = field(default_factory=lambda: np.ones(6))

    @classmethod
    def from_env(cls, env: Any, saturation_margin_sigmas: float = 0.0) -> BarrierConstants:
        """The constants of a reset ``FreeFlyerExcitation-v0`` (public properties only: ``nominal``,
        ``mass_scale``, ``actuators.limits``, ``reference``, ``workspace_half_width``,
        ``control_dt``, ``max_angular_speed``, ``com_offset_m``; ``actuators.noise_std`` for a
        ``saturation_margin_sigmas`` k > 0, which bounds the filter's torques and brake forces by
        :func:`saturation_bound` as well)."""
        nom = env.nominal
        m_lo, m_hi = (float(x) for x in env.mass_scale)
        limits = np.asarray(env.actuators.limits, dtype=np.float64)
        force = float(limits[3:].min())
        mass = float(nom.mass)
        if not (force > 0.0 and mass > 0.0 and m_lo > 0.0 and m_hi >= m_lo):
            raise ValueError(
                f"env: expected positive force limits, nominal mass and mass_scale, got "
                f"{limits[3:]}, {mass}, {env.mass_scale}"
            )
        return cls(
            reference_p_I=np.asarray(env.reference[:3], dtype=np.float64).copy(),
            half_width=float(env.workspace_half_width),
            limits=limits,
            brake_accel=force / (SQRT3 * mass * m_hi),
            push_accel=SQRT3 * force / (mass * m_lo),
            dt=float(env.control_dt),
            inertia=float(np.trace(nom.inertia_B)) / 3.0,
            spin_threshold=float(env.max_angular_speed),
            com_B=np.asarray(nom.com_B, dtype=np.float64).copy(),
            com_uncertainty=float(env.com_offset_m) if getattr(env, "randomize", True) else 0.0,
            bound=(
                saturation_bound(limits, env.actuators.noise_std, saturation_margin_sigmas)
                if saturation_margin_sigmas > 0.0
                else np.ones(6)
            ),
        )


def check_nonnegative(value: float, name: str, unit: str | None = None) -> float:
    """``value`` as a finite float ≥ 0 (``adaptive.validation.finite_nonnegative``)."""
    return finite_nonnegative(value, name, unit)


def saturation_bound(limits: ArrayLike, noise_std: ArrayLike, sigmas: float) -> FloatArray:
    """The largest normalised command per axis that keeps ``sigmas`` actuation-noise standard
    deviations below the limit: ``u = 1 − sigmas · σ / limit`` (6,), ``[τ; F]``.

    The env applies ``clip(command + noise, −limit, limit)`` (:mod:`freeflyer_env.sensors`): at a
    command on the limit the applied wrench is biased inwards by ``σ/√(2π)`` on average, while the
    estimator regresses on the command, so a saturated excitation biases the estimate (see
    docs/sweeps.md#the-saturation-margin-and-the-louder-designs).  Below ``u`` the clip almost
    never acts (3 σ: 0.13 %)."""
    k = check_nonnegative(sigmas, "saturation_margin_sigmas")
    lim = np.asarray(limits, dtype=np.float64)
    std = np.asarray(noise_std, dtype=np.float64)
    if lim.shape != (6,) or std.shape != (6,) or not np.all(lim > 0.0) or not np.all(std >= 0.0):
        raise ValueError(
            f"limits, noise_std: expected (6,) positive limits and non-negative stds, got {lim}, {std}"
        )
    u = 1.0 - k * std / lim
    if not np.all(u > 0.0):
        raise ValueError(f"saturation_margin_sigmas: {k} noise stds exceed the limits (bound {u})")
    return u


def stopping_distance(speed: ArrayLike, brake_accel: float, push_accel: float, dt: float) -> FloatArray:
    """``(|v| + a_push Δt)²/(2 a_brake) + |v| Δt + a_push Δt²/2`` [m]: the distance a robot moving at
    ``speed`` [m/s] may still cover if the barrier reacts one control period ``dt`` later, having
    been pushed at ``push_accel`` meanwhile, and then brakes at ``brake_accel`` [m/s²]."""
    v = np.abs(np.asarray(speed, dtype=np.float64))
    late = v + push_accel * dt
    return late * late / (2.0 * brake_accel) + v * dt + 0.5 * push_accel * dt * dt


def _brake_directions(
    p: FloatArray, v: FloatArray, speed_error: FloatArray, half_width: FloatArray, c: BarrierConstants | Any
) -> FloatArray:
    """Per row and inertial axis: −1/+1 the braking direction where the barrier acts, else 0
    (``p``, ``v`` the CoM estimate's position and velocity, ``speed_error`` the bound on the
    velocity's error, ``half_width`` the shrunk box)."""

    def reaches(speed_toward: FloatArray, room: FloatArray) -> FloatArray:
        return stopping_distance(speed_toward, c.brake_accel, c.push_accel, c.dt) >= room

    up = reaches(np.maximum(v, 0.0) + speed_error, half_width - p)  # the wall at +W
    down = reaches(np.maximum(-v, 0.0) + speed_error, half_width + p)  # the wall at −W
    both = np.where(p != 0.0, -np.sign(p), -np.sign(v))
    return np.where(up & down, both, np.where(up, -1.0, np.where(down, 1.0, 0.0)))


def box_barrier_action(action: ArrayLike, obs: ArrayLike, c: BarrierConstants) -> FloatArray:
    """The normalised action (6,) after the barrier, from the action ``[τ; F]/limits`` and the
    env's observation ``obs`` (measured ``p_I``, ``q_IB``, ``ω_B``, ``v_B`` in entries 0–12).

    Returns ``action`` itself (as float64) wherever the barrier does not act."""
    a = np.asarray(action, dtype=np.float64)
    o = np.asarray(obs, dtype=np.float64)
    if a.shape != (6,) or o.ndim != 1 or o.shape[0] < 13:
        raise ValueError(f"action, obs: expected shapes (6,) and (>=13,), got {a.shape} and {o.shape}")
    out = a.copy()
    w = o[7:10]
    speed = float(np.linalg.norm(w))
    excess = speed - c.spin_threshold
    if excess > 0.0:
        torque = a[:3] * c.limits[:3] - c.inertia * excess * w / speed
        out[:3] = np.clip(torque / c.limits[:3], -c.bound[:3], c.bound[:3])
    R = quat_to_rotation_matrix(o[3:7])
    r0 = c.com_B
    p = o[0:3] - c.reference_p_I + R @ r0
    v = R @ (o[10:13] + np.cross(w, r0))
    delta = c.com_uncertainty
    shrunk = c.half_width - float(np.linalg.norm(r0)) - 2.0 * delta
    brake = _brake_directions(p, v, speed * delta, shrunk, c)
    if brake.any():
        cap = float(c.limits[3:].min()) / SQRT3
        f_I = np.clip(R @ (a[3:] * c.limits[3:]), -cap, cap)
        f_I = np.where(brake != 0.0, brake * cap, f_I)
        out[3:] = np.clip((R.T @ f_I) / c.limits[3:], -c.bound[3:], c.bound[3:])
    return out


def batch_box_barrier_action(
    actions: ArrayLike,
    obs: ArrayLike,
    reference_p_I: FloatArray,
    half_width: float,
    limits: FloatArray,
    brake_accel: FloatArray,
    push_accel: FloatArray,
    dt: float,
    inertia: FloatArray,
    spin_threshold: float,
    com_B: FloatArray,
    com_uncertainty: float,
    bound: FloatArray | None = None,
) -> FloatArray:
    """:func:`box_barrier_action` of every row: ``actions`` (n, 6), ``obs`` (n, ≥ 13), per-row
    ``reference_p_I`` (n, 3), ``limits`` (n, 6), ``brake_accel``, ``push_accel``, ``inertia`` (n,),
    ``com_B`` (n, 3), ``bound`` (n, 6) (default 1); equal to the single map up to the rounding of
    its 3-vector products."""
    u = np.ones_like(limits) if bound is None else bound
    a = np.asarray(actions, dtype=np.float64)
    o = np.asarray(obs, dtype=np.float64)
    out = a.copy()
    w = o[:, 7:10]
    speed = np.sqrt(np.einsum("ni,ni->n", w, w))
    excess = speed - spin_threshold
    spinning = excess > 0.0
    if spinning.any():
        safe = np.where(spinning, speed, 1.0)[:, None]
        torque = a[:, :3] * limits[:, :3] - (inertia * excess)[:, None] * w / safe
        tau = np.clip(torque / limits[:, :3], -u[:, :3], u[:, :3])
        out[:, :3] = np.where(spinning[:, None], tau, a[:, :3])
    R = quat_to_rotation_matrix(o[:, 3:7])
    r0 = np.asarray(com_B, dtype=np.float64)
    p = o[:, 0:3] - reference_p_I + np.einsum("nij,nj->ni", R, r0)
    v = np.einsum("nij,nj->ni", R, o[:, 10:13] + np.cross(w, r0))
    delta = float(com_uncertainty)
    shrunk = (half_width - np.sqrt(np.einsum("ni,ni->n", r0, r0)) - 2.0 * delta)[:, None]
    consts = _Rows(brake_accel[:, None], push_accel[:, None], dt)
    brake = _brake_directions(p, v, (speed * delta)[:, None], shrunk, consts)
    rows = brake.any(axis=1)
    if rows.any():
        cap = (limits[:, 3:].min(axis=1) / SQRT3)[:, None]
        f_I = np.clip(np.einsum("nij,nj->ni", R, a[:, 3:] * limits[:, 3:]), -cap, cap)
        f_I = np.where(brake != 0.0, brake * cap, f_I)
        f_B = np.clip(np.einsum("nji,nj->ni", R, f_I) / limits[:, 3:], -u[:, 3:], u[:, 3:])
        out[:, 3:] = np.where(rows[:, None], f_B, a[:, 3:])
    return out


@dataclass(frozen=True)
class _Rows:
    """The constants :func:`_brake_directions` reads, as broadcastable per-row arrays."""

    brake_accel: FloatArray
    push_accel: FloatArray
    dt: float
