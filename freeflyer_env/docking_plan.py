"""The reference of a ``FreeFlyerDocking-v0`` episode, planned from its first observation.

:func:`plan_docking_trajectory` builds the reference from the start pose, the pick-up point and
the port pose: start → pick-up point (stop), a short hold for the capture, a small multi-axis
*identification manoeuvre* around the pick-up pose (so that the data determine all ten
parameters of the new body before it accelerates), the transfer to a stand-off point in front of
the port, and a slow straight final approach.  The pieces are those of :mod:`adaptive.trajectory`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_conjugate, quat_multiply, quat_to_rotation_matrix, quat_to_rotation_vector
from adaptive.inertia import InertialParameters
from adaptive.information import ExcitationDesign, design_excitation
from adaptive.trajectory import (
    ExcitationManoeuvre,
    MinimumJerkTrajectory,
    SequencedTrajectory,
    Trajectory,
    as_pose,
    minimum_jerk_duration,
)

FloatArray = NDArray[np.float64]

__all__ = ["DockingPlan", "design_identification_stage", "plan_docking_trajectory"]


@dataclass(frozen=True)
class DockingPlan:
    """The reference for one docking episode and its phase times [s]."""

    trajectory: SequencedTrajectory
    t_pickup: float
    """End of the approach to the pick-up point (the capture happens around here)."""
    t_excitation: tuple[float, float]
    """Start and end of the identification manoeuvre (equal if disabled)."""
    t_standoff: float
    """Arrival at the stand-off point in front of the port."""
    t_end: float
    """Arrival at the port."""
    excitation_stages: tuple[tuple[float, float, float], ...] = ()
    """The identification stages after the first manoeuvre, ``(duration_s, amplitude_rad,
    amplitude_m)`` each (``plan_docking_trajectory(excitation_stages=...)``)."""

    @property
    def pickup_pose_I(self) -> FloatArray:
        """The pose ``[p_I, q_IB]`` the plan holds for the capture (and wiggles about)."""
        return self.trajectory(self.t_pickup).pose_I.copy()


def _stage(stage: Sequence[float], i: int) -> tuple[float, float, float]:
    """One entry of ``excitation_stages`` as ``(duration [s] > 0, amplitude [rad] >= 0, amplitude
    [m] >= 0)``; ValueError naming the entry otherwise."""
    try:
        duration, amplitude_rad, amplitude_m = (float(x) for x in stage)
    except (TypeError, ValueError):
        raise ValueError(
            f"excitation_stages[{i}]: expected (duration_s, amplitude_rad, amplitude_m), got {stage!r}"
        ) from None
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"excitation_stages[{i}]: expected a positive duration [s], got {duration!r}")
    for name, value in (("amplitude_rad", amplitude_rad), ("amplitude_m", amplitude_m)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"excitation_stages[{i}]: expected {name} >= 0, got {value!r}")
    return duration, amplitude_rad, amplitude_m


def plan_docking_trajectory(
    start_pose_I: ArrayLike,
    pickup_position_I: ArrayLike,
    port_pose_I: ArrayLike,
    *,
    approach_normal_I: ArrayLike | None = None,
    max_speed: float = 0.25,
    max_angular_speed: float = 0.3,
    max_accel: float = 0.05,
    max_angular_accel: float = 0.08,
    hold_s: float = 1.0,
    excitation_s: float = 4.0,
    excitation_amplitude_rad: float = 0.02,
    excitation_amplitude_m: float = 0.01,
    excitation_stages: Sequence[tuple[float, float, float]] = (),
    standoff_m: float = 0.25,
    final_approach_s: float = 10.0,
    t_start: float = 0.0,
) -> DockingPlan:
    """Reference for ``FreeFlyerDocking-v0`` (poses ``[p_I, q_IB]``, positions [m]).

    Phases: (1) minimum-jerk from ``start_pose_I`` to the pick-up point, turning half-way to the
    port attitude (the duration meets the speed and acceleration limits, minimum-jerk peaks);
    (2) hold ``hold_s`` (the capture); (3) an :class:`ExcitationManoeuvre` of ``excitation_s``
    (0 disables) about the pick-up pose, then one per entry ``(duration_s, amplitude_rad,
    amplitude_m)`` of ``excitation_stages`` (e.g. the designed identification cycles of
    :func:`adaptive.information.design_excitation`); (4) minimum-jerk to the stand-off point
    ``p_port + standoff_m · n`` with the port attitude (``n`` the port's outward normal, default
    ``−R(q_port) e_x`` as in ``FreeFlyerDocking-v0``); (5) straight in along ``−n`` over
    ``final_approach_s`` (a minimum-jerk law: about 3 cm/s at 2 cm and 2 cm/s at 1 cm from
    the port with the defaults), then hold the port pose.

    The speed and acceleration limits bound the minimum-jerk phases; the identification
    manoeuvre's are set by its amplitudes (defaults: peaks 0.046 rad/s, 0.14 rad/s², 2.3 cm/s,
    0.07 m/s²).
    """
    start = as_pose(start_pose_I, "start_pose_I")
    port = as_pose(port_pose_I, "port_pose_I")
    pickup = np.array(pickup_position_I, dtype=float)
    if pickup.shape != (3,) or not np.all(np.isfinite(pickup)):
        raise ValueError(f"pickup_position_I: expected a finite 3-vector [m], got {pickup_position_I!r}")
    if approach_normal_I is None:
        n = -quat_to_rotation_matrix(port[3:])[:, 0]
    else:
        n = np.array(approach_normal_I, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0.0:
            raise ValueError(f"approach_normal_I: expected a non-zero 3-vector, got {approach_normal_I!r}")
        n = n / np.linalg.norm(n)
    for name, value in (("hold_s", hold_s), ("excitation_s", excitation_s), ("standoff_m", standoff_m)):
        if not (math.isfinite(float(value)) and float(value) >= 0.0):
            raise ValueError(f"{name}: expected a finite value >= 0, got {value!r}")
    if not (math.isfinite(float(final_approach_s)) and float(final_approach_s) > 0.0):
        raise ValueError(f"final_approach_s: expected a positive duration [s], got {final_approach_s!r}")
    limits = (max_speed, max_angular_speed, max_accel, max_angular_accel)

    # half-way attitude: q_mid = q_start ∘ exp(½ θ), θ the rotation from start to port
    theta = quat_to_rotation_vector(quat_multiply(quat_conjugate(start[3:]), port[3:]))
    half = 0.5 * theta
    angle = float(np.linalg.norm(half))
    dq = np.array([1.0, 0, 0, 0])
    if angle > 0.0:
        dq = np.concatenate([[math.cos(0.5 * angle)], math.sin(0.5 * angle) * half / angle])
    q_mid = quat_multiply(start[3:], dq)
    pick_pose = np.concatenate([pickup, q_mid / np.linalg.norm(q_mid)])
    standoff_pose = np.concatenate([port[:3] + standoff_m * n, port[3:]])

    pieces: list[Trajectory] = []
    t = float(t_start)
    T1 = minimum_jerk_duration(start, pick_pose, *limits)
    pieces.append(MinimumJerkTrajectory(start, pick_pose, T1, t_start=t))
    t_pickup = t + T1
    t = t_pickup
    if hold_s > 0.0:
        pieces.append(MinimumJerkTrajectory(pick_pose, pick_pose, hold_s, t_start=t))
        t += hold_s
    t_exc0 = t
    if excitation_s > 0.0:
        pieces.append(
            ExcitationManoeuvre(pick_pose, t, excitation_s, excitation_amplitude_rad, excitation_amplitude_m)
        )
        t += excitation_s
    for i, stage in enumerate(excitation_stages):
        duration, amplitude_rad, amplitude_m = _stage(stage, i)
        pieces.append(ExcitationManoeuvre(pick_pose, t, duration, amplitude_rad, amplitude_m))
        t += duration
    t_exc1 = t
    T4 = minimum_jerk_duration(pick_pose, standoff_pose, *limits)
    pieces.append(MinimumJerkTrajectory(pick_pose, standoff_pose, T4, t_start=t))
    t += T4
    t_standoff = t
    pieces.append(MinimumJerkTrajectory(standoff_pose, port, float(final_approach_s), t_start=t))
    t += float(final_approach_s)
    stages = tuple(_stage(stage, i) for i, stage in enumerate(excitation_stages))
    return DockingPlan(SequencedTrajectory(tuple(pieces)), t_pickup, (t_exc0, t_exc1), t_standoff, t, stages)


def design_identification_stage(
    pickup_pose_I: ArrayLike,
    design_body: InertialParameters,
    wrench_limit_B: ArrayLike,
    *,
    duration_s: float = 8.0,
    max_amplitude_rad: float = 0.2,
    max_amplitude_m: float = 0.05,
    max_speed: float = 0.25,
    max_angular_speed: float = 0.3,
    max_accel: float = 0.05,
    max_angular_accel: float = 0.08,
    limit_fraction: float = 0.5,
    dt: float = 0.05,
) -> tuple[tuple[float, float, float], ExcitationDesign]:
    """One identification stage for ``excitation_stages``: an :class:`ExcitationManoeuvre` of
    ``duration_s`` about the pick-up pose whose amplitudes are D-optimal for ``design_body``
    (:func:`adaptive.information.design_excitation`, sampled every ``dt``) within

    * the plan's own speed and acceleration limits (the defaults of
      :func:`plan_docking_trajectory`: the manoeuvre is no more violent than the transfer);
    * ``limit_fraction`` of the actuator limits ``wrench_limit_B`` (6,) for ``design_body``;
    * a bounded displacement: ``max_amplitude_m`` per axis and ``max_amplitude_rad`` per body axis
      about the pick-up pose (the pick-up point is at least the env's ``min_pickup_standoff``,
      0.5 m, in front of the wall).

    Returns ``((duration_s, amplitude_rad, amplitude_m), design)``."""
    pose = as_pose(pickup_pose_I, "pickup_pose_I")
    times = np.arange(0.0, float(duration_s), float(dt))

    def sample(amplitude_rad: float, amplitude_m: float) -> tuple[FloatArray, FloatArray]:
        manoeuvre = ExcitationManoeuvre(pose, 0.0, duration_s, amplitude_rad, amplitude_m)
        _, twists, twist_dots = manoeuvre.sample(times)
        return twists, twist_dots

    design = design_excitation(
        design_body,
        sample,
        wrench_limit_B,
        max_amplitude_rad=max_amplitude_rad,
        max_amplitude_m=max_amplitude_m,
        max_angular_speed=max_angular_speed,
        max_angular_accel=max_angular_accel,
        max_speed=max_speed,
        max_accel=max_accel,
        limit_fraction=limit_fraction,
    )
    return (float(duration_s), design.amplitude_rad, design.amplitude_m), design
