"""Smooth reference trajectories on SE(3) for the tracking controller.

A reference is sampled as a :class:`ReferenceState` at time ``t``: the pose ``[p_I, q_IB]`` (7,),
the body twist ``[ω; v]`` (6,) of the *reference* body (``v`` the velocity of its point B, both in
the reference's body coordinates) and the time derivative of those body coordinates (6,), i.e.
exactly the quantities ``(q, p, V, V̇)`` of a rigid-body state (docs/conventions.md#state-layouts).

:class:`MinimumJerkTrajectory` moves rest-to-rest from a start to a goal pose over a duration
``T`` with one scalar time law ``s(t)`` (default the quintic minimum-jerk law
``s = 10τ³ − 15τ⁴ + 6τ⁵``, ``τ = (t − t_start)/T``) shared by

* position: a straight line, ``p(t) = p_0 + s (p_1 − p_0)``;
* attitude: the geodesic (constant body axis, shortest way round),
  ``q(t) = q_0 ∘ exp(½ s θ)`` with ``θ`` the rotation vector of ``q_0* ∘ q_1``.

Its twist follows in closed form: ``ω_B = ṡ θ``, ``ω̇_B = s̈ θ`` (the axis is fixed in the body),
``v_B = Rᵀ ṗ_I`` and ``v̇_B = Rᵀ p̈_I − ω_B × v_B``.  Before ``t_start`` it holds the start pose
and after ``t_start + T`` the goal pose, with zero twist.  :class:`WaypointTrajectory` chains
such segments (the body stops at every waypoint), :class:`SequencedTrajectory` chains any pieces
with ``t_start`` / ``t_end``, and :class:`ExcitationManoeuvre` is a small rest-to-rest multi-axis
wiggle about a pose (an identification manoeuvre).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import (
    QUAT_NORM_TOL,
    quat_conjugate,
    quat_multiply,
    quat_to_rotation_matrix,
    quat_to_rotation_vector,
)

FloatArray = NDArray[np.float64]
TimeLaw = Callable[[float], tuple[float, float, float]]
#: A reference trajectory: ``t [s] -> ReferenceState``.
Trajectory = Callable[[float], "ReferenceState"]

__all__ = [
    "QUAT_NORM_TOL",
    "ExcitationManoeuvre",
    "MinimumJerkTrajectory",
    "ReferenceState",
    "SequencedTrajectory",
    "Trajectory",
    "WaypointTrajectory",
    "as_pose",
    "as_twist",
    "minimum_jerk_duration",
    "minimum_jerk_time_law",
]

#: Peak of ``ds/dτ`` and of ``|d²s/dτ²|`` for the quintic minimum-jerk law (at τ = ½ and
#: τ = ½ ∓ √3/6): 15/8 and 10/√3.
MIN_JERK_PEAK_RATE = 15.0 / 8.0
MIN_JERK_PEAK_ACCEL = 10.0 / np.sqrt(3.0)


def as_pose(pose_I: ArrayLike, name: str = "pose_I") -> FloatArray:
    """Validate ``[p_I (3), q_IB (4)]`` and return a copy with the quaternion renormalised.

    Raises ValueError for a wrong shape, non-finite entries or a quaternion whose norm is off by
    more than :data:`QUAT_NORM_TOL`.
    """
    arr = np.array(pose_I, dtype=float)
    if arr.shape != (7,):
        raise ValueError(f"{name}: expected pose [px, py, pz, qw, qx, qy, qz] of shape (7,), got {arr.shape}")
    if not math.isfinite(float(arr @ arr)):  # one reduction; a NaN or inf anywhere makes it non-finite
        raise ValueError(f"{name}: contains non-finite (or overflowing) values: {arr}")
    q = arr[3:]
    n = math.sqrt(float(q @ q))
    if abs(n - 1.0) > QUAT_NORM_TOL:
        raise ValueError(
            f"{name}: quaternion [qw, qx, qy, qz] must have unit norm (within {QUAT_NORM_TOL:g}), "
            f"got norm {n:.6g}"
        )
    q /= n
    return arr


def as_twist(twist_B: ArrayLike, name: str = "twist_B") -> FloatArray:
    """Validate a body twist ``[ω (rad/s); v (m/s)]`` (or its derivative) of shape (6,); copy."""
    arr = np.array(twist_B, dtype=float)
    if arr.shape != (6,):
        raise ValueError(f"{name}: expected [wx, wy, wz, vx, vy, vz] of shape (6,), got {arr.shape}")
    if not math.isfinite(float(arr @ arr)):
        raise ValueError(f"{name}: contains non-finite (or overflowing) values: {arr}")
    return arr


def _positive(value: float, name: str) -> float:
    x = float(value)
    if not (np.isfinite(x) and x > 0.0):
        raise ValueError(f"{name}: expected a finite positive number, got {value!r}")
    return x


@dataclass(frozen=True, eq=False)
class ReferenceState:
    """A reference sample: pose ``[p_I, q_IB]`` (7,), body twist ``[ω_B; v_B]`` (6,) of the
    reference body (``v_B`` the velocity of its point B) and its time derivative (6,).

    Arrays are validated (quaternion renormalised) and stored read-only.
    """

    pose_I: FloatArray
    twist_B: FloatArray = field(default_factory=lambda: np.zeros(6))
    twist_dot_B: FloatArray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self) -> None:
        pose = as_pose(self.pose_I, "pose_I")
        twist = as_twist(self.twist_B, "twist_B")
        twist_dot = as_twist(self.twist_dot_B, "twist_dot_B")
        for arr in (pose, twist, twist_dot):
            arr.setflags(write=False)
        object.__setattr__(self, "pose_I", pose)
        object.__setattr__(self, "twist_B", twist)
        object.__setattr__(self, "twist_dot_B", twist_dot)

    @classmethod
    def _trusted(cls, pose_I: FloatArray, twist_B: FloatArray, twist_dot_B: FloatArray) -> ReferenceState:
        """Construct without validation from arrays this module computed (hot path)."""
        obj = object.__new__(cls)
        for name, arr in (("pose_I", pose_I), ("twist_B", twist_B), ("twist_dot_B", twist_dot_B)):
            arr.setflags(write=False)
            object.__setattr__(obj, name, arr)
        return obj

    @classmethod
    def hold(cls, pose_I: ArrayLike) -> ReferenceState:
        """A stationary reference at ``pose_I`` (zero twist and twist rate)."""
        return cls(np.asarray(pose_I, dtype=float))

    @property
    def p_I(self) -> FloatArray:
        """Position of the reference's point B [m], inertial coordinates."""
        return self.pose_I[:3]

    @property
    def q_IB(self) -> FloatArray:
        """Reference attitude, scalar first, body → inertial."""
        return self.pose_I[3:]

    @property
    def omega_B(self) -> FloatArray:
        """Reference angular velocity [rad/s], reference body coordinates."""
        return self.twist_B[:3]

    @property
    def v_B(self) -> FloatArray:
        """Velocity of the reference's point B [m/s], reference body coordinates."""
        return self.twist_B[3:]

    @property
    def v_I(self) -> FloatArray:
        """Velocity of the reference's point B [m/s], inertial coordinates (``R v_B``)."""
        return quat_to_rotation_matrix(self.q_IB) @ self.v_B

    def __repr__(self) -> str:
        fmt = {"precision": 4, "suppress_small": True}
        return (
            f"ReferenceState(pose_I={np.array2string(self.pose_I, **fmt)}, "
            f"twist_B={np.array2string(self.twist_B, **fmt)}, "
            f"twist_dot_B={np.array2string(self.twist_dot_B, **fmt)})"
        )


def minimum_jerk_time_law(tau: float) -> tuple[float, float, float]:
    """Quintic minimum-jerk law on normalised time ``τ ∈ [0, 1]`` (clamped outside):
    ``(s, ds/dτ, d²s/dτ²)`` with ``s = 10τ³ − 15τ⁴ + 6τ⁵`` (rest to rest, zero acceleration at
    both ends)."""
    t = float(tau)
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = t * t
    t3 = t2 * t
    s = t3 * (10.0 - 15.0 * t + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * t + t2)
    dds = 60.0 * t * (1.0 - 3.0 * t + 2.0 * t2)
    return s, ds, dds


def minimum_jerk_duration(
    start_pose_I: ArrayLike,
    goal_pose_I: ArrayLike,
    max_speed: float,
    max_angular_speed: float,
    max_accel: float | None = None,
    max_angular_accel: float | None = None,
    min_duration: float = 1e-3,
) -> float:
    """Shortest duration [s] of a :class:`MinimumJerkTrajectory` from ``start_pose_I`` to
    ``goal_pose_I`` whose peak speed of B [m/s], peak angular speed [rad/s] and (if given) peak
    linear acceleration of B in the inertial frame [m/s²] and peak angular acceleration [rad/s²]
    stay within the limits (minimum-jerk peaks: ``15/8 Δ/T`` and ``10/√3 Δ/T²``)."""
    p0 = as_pose(start_pose_I, "start_pose_I")
    p1 = as_pose(goal_pose_I, "goal_pose_I")
    distance = float(np.linalg.norm(p1[:3] - p0[:3]))
    angle = float(np.linalg.norm(quat_to_rotation_vector(quat_multiply(quat_conjugate(p0[3:]), p1[3:]))))
    T = _positive(min_duration, "min_duration")
    T = max(T, MIN_JERK_PEAK_RATE * distance / _positive(max_speed, "max_speed"))
    T = max(T, MIN_JERK_PEAK_RATE * angle / _positive(max_angular_speed, "max_angular_speed"))
    if max_accel is not None:
        T = max(T, np.sqrt(MIN_JERK_PEAK_ACCEL * distance / _positive(max_accel, "max_accel")))
    if max_angular_accel is not None:
        T = max(T, np.sqrt(MIN_JERK_PEAK_ACCEL * angle / _positive(max_angular_accel, "max_angular_accel")))
    return float(T)


@dataclass(frozen=True, eq=False)
class MinimumJerkTrajectory:
    """Rest-to-rest move from ``start_pose_I`` to ``goal_pose_I`` (each ``[p_I, q_IB]``, (7,))
    over ``duration`` [s] starting at ``t_start`` [s]; call it with a time to get a
    :class:`ReferenceState`.

    ``time_law(τ) -> (s, ds/dτ, d²s/dτ²)`` maps normalised time to the path parameter; it must
    satisfy ``s(0) = 0``, ``s(1) = 1`` with zero rate at both ends (default:
    :func:`minimum_jerk_time_law`).  The attitude takes the shorter way round (rotation angle
    ≤ π).
    """

    start_pose_I: FloatArray
    goal_pose_I: FloatArray
    duration: float
    t_start: float = 0.0
    time_law: TimeLaw = minimum_jerk_time_law

    def __post_init__(self) -> None:
        p0 = as_pose(self.start_pose_I, "start_pose_I")
        p1 = as_pose(self.goal_pose_I, "goal_pose_I")
        T = _positive(self.duration, "duration")
        t0 = float(self.t_start)
        if not np.isfinite(t0):
            raise ValueError(f"t_start: expected a finite time [s], got {self.t_start!r}")
        if not callable(self.time_law):
            raise ValueError("time_law: expected a callable tau -> (s, ds/dtau, d2s/dtau2)")
        delta_p = p1[:3] - p0[:3]
        theta_B = quat_to_rotation_vector(quat_multiply(quat_conjugate(p0[3:]), p1[3:]))
        for arr in (p0, p1, delta_p, theta_B):
            arr.setflags(write=False)
        object.__setattr__(self, "start_pose_I", p0)
        object.__setattr__(self, "goal_pose_I", p1)
        object.__setattr__(self, "duration", T)
        object.__setattr__(self, "t_start", t0)
        object.__setattr__(self, "_delta_p_I", delta_p)
        object.__setattr__(self, "_theta_B", theta_B)
        # floats for the per-sample evaluation: the rotation angle and unit axis of θ
        angle = float(np.linalg.norm(theta_B))
        axis = (theta_B / angle).tolist() if angle > 0.0 else [0.0, 0.0, 0.0]
        object.__setattr__(
            self, "_floats", (p0[:3].tolist(), delta_p.tolist(), theta_B.tolist(), angle, axis)
        )

    @property
    def t_end(self) -> float:
        """Time [s] at which the goal is reached (and held afterwards)."""
        return self.t_start + self.duration

    @property
    def rotation_vector_B(self) -> FloatArray:
        """Total rotation ``θ`` (axis × angle [rad], start body coordinates), ``|θ| ≤ π``."""
        return self._theta_B  # type: ignore[attr-defined]

    def __call__(self, t: float) -> ReferenceState:
        """The reference at time ``t`` [s]."""
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t: expected a finite time [s], got {t!r}")
        if t >= self.t_end:
            return ReferenceState._trusted(self.goal_pose_I, np.zeros(6), np.zeros(6))
        T = self.duration
        s, ds, dds = self.time_law((t - self.t_start) / T)
        s_dot, s_ddot = ds / T, dds / (T * T)
        (p0x, p0y, p0z), (dx, dy, dz), (tx, ty, tz), angle, (nx, ny, nz) = self._floats  # type: ignore[attr-defined]
        # q = q0 ∘ exp(½ s θ) (Python floats: ~4x faster than the numpy helpers on 4-vectors)
        half = 0.5 * s * angle
        c, sn = math.cos(half), math.sin(half)
        b0, b1, b2, b3 = c, sn * nx, sn * ny, sn * nz
        a0, a1, a2, a3 = self.start_pose_I[3:].tolist()
        w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
        x = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
        y = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
        z = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
        # u = R(q)ᵀ Δp: the displacement in the current reference body frame
        ux = (w * w + x * x - y * y - z * z) * dx + 2.0 * (x * y + w * z) * dy + 2.0 * (x * z - w * y) * dz
        uy = 2.0 * (x * y - w * z) * dx + (w * w - x * x + y * y - z * z) * dy + 2.0 * (y * z + w * x) * dz
        uz = 2.0 * (x * z + w * y) * dx + 2.0 * (y * z - w * x) * dy + (w * w - x * x - y * y + z * z) * dz
        # ω = ṡ θ, v = ṡ u, ω̇ = s̈ θ, v̇ = s̈ u − ω × v = s̈ u − ṡ² θ × u
        k = s_dot * s_dot
        pose = np.array([p0x + s * dx, p0y + s * dy, p0z + s * dz, w, x, y, z])
        twist = np.array([s_dot * tx, s_dot * ty, s_dot * tz, s_dot * ux, s_dot * uy, s_dot * uz])
        twist_dot = np.array(
            [
                s_ddot * tx,
                s_ddot * ty,
                s_ddot * tz,
                s_ddot * ux - k * (ty * uz - tz * uy),
                s_ddot * uy - k * (tz * ux - tx * uz),
                s_ddot * uz - k * (tx * uy - ty * ux),
            ]
        )
        return ReferenceState._trusted(pose, twist, twist_dot)


@dataclass(frozen=True, eq=False)
class WaypointTrajectory:
    """Rest-to-rest minimum-jerk segments through ``poses_I`` (N ≥ 2, each ``[p_I, q_IB]``),
    segment ``i`` lasting ``durations[i]`` [s], starting at ``t_start``; the body stops at each
    waypoint.  Holds the first pose before ``t_start`` and the last one after :attr:`t_end`."""

    segments: tuple[MinimumJerkTrajectory, ...]

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        if not segs or not all(isinstance(s, MinimumJerkTrajectory) for s in segs):
            raise ValueError("segments: expected a non-empty sequence of MinimumJerkTrajectory")
        for a, b in itertools.pairwise(segs):
            if not np.isclose(a.t_end, b.t_start, rtol=0.0, atol=1e-9):
                raise ValueError(
                    f"segments: segment starting at t={b.t_start:g} s does not start at t={a.t_end:g} s"
                )
            if not np.allclose(a.goal_pose_I[:3], b.start_pose_I[:3], atol=1e-9) or not np.isclose(
                abs(a.goal_pose_I[3:] @ b.start_pose_I[3:]), 1.0, atol=1e-9
            ):
                raise ValueError(
                    f"segments: segment starting at t={b.t_start:g} s does not start at the previous goal"
                )
        object.__setattr__(self, "segments", segs)

    @classmethod
    def from_poses(
        cls, poses_I: Sequence[ArrayLike] | ArrayLike, durations: ArrayLike, t_start: float = 0.0
    ) -> WaypointTrajectory:
        """Build from waypoints ``poses_I`` (N, 7) and segment durations (N − 1,) [s]."""
        poses = np.asarray(poses_I, dtype=float)
        if poses.ndim != 2 or poses.shape[0] < 2 or poses.shape[1] != 7:
            raise ValueError(f"poses_I: expected N >= 2 poses of shape (N, 7), got {poses.shape}")
        T = np.asarray(durations, dtype=float).reshape(-1)
        if T.shape != (poses.shape[0] - 1,):
            raise ValueError(f"durations: expected shape ({poses.shape[0] - 1},), got {T.shape}")
        segs = []
        t = float(t_start)
        for i in range(len(T)):
            segs.append(MinimumJerkTrajectory(poses[i], poses[i + 1], T[i], t_start=t))
            t = segs[-1].t_end
        return cls(tuple(segs))

    @property
    def t_start(self) -> float:
        return self.segments[0].t_start

    @property
    def t_end(self) -> float:
        return self.segments[-1].t_end

    def __call__(self, t: float) -> ReferenceState:
        """The reference at time ``t`` [s]."""
        t = float(t)
        for seg in self.segments[:-1]:
            if t < seg.t_end:
                return seg(t)
        return self.segments[-1](t)


@dataclass(frozen=True, eq=False)
class SequencedTrajectory:
    """Pieces ``t -> ReferenceState`` back to back; each piece has ``t_start`` and ``t_end`` [s].

    Before the first piece the first one is evaluated (it holds its start), after the last one the
    last (it holds its goal).
    """

    pieces: tuple[Trajectory, ...]

    def __post_init__(self) -> None:
        pieces = tuple(self.pieces)
        if not pieces:
            raise ValueError("pieces: expected at least one trajectory piece")
        for a, b in itertools.pairwise(pieces):
            if abs(a.t_end - b.t_start) > 1e-9:  # type: ignore[attr-defined]
                raise ValueError(
                    f"pieces: a piece ends at {a.t_end:g} s but the next starts at {b.t_start:g} s"
                )  # type: ignore[attr-defined]
        object.__setattr__(self, "pieces", pieces)
        object.__setattr__(self, "_ends", [p.t_end for p in pieces[:-1]])  # type: ignore[attr-defined]

    @property
    def t_start(self) -> float:
        return self.pieces[0].t_start  # type: ignore[attr-defined]

    @property
    def t_end(self) -> float:
        return self.pieces[-1].t_end  # type: ignore[attr-defined]

    def __call__(self, t: float) -> ReferenceState:
        for end, piece in zip(self._ends, self.pieces, strict=False):  # type: ignore[attr-defined]
            if t < end:
                return piece(t)
        return self.pieces[-1](t)


def _cross3(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _right_jacobian_times(phi: Sequence[float], x: Sequence[float]) -> tuple[float, float, float]:
    """``J_r(φ) x`` of SO(3): ``x − (1 − cos θ)/θ² φ × x + (θ − sin θ)/θ³ φ × (φ × x)``."""
    th = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if th < 1e-4:
        a, b = 0.5 - th * th / 24.0, 1.0 / 6.0 - th * th / 120.0
    else:
        a, b = (1.0 - math.cos(th)) / th**2, (th - math.sin(th)) / th**3
    c = _cross3(phi, x)
    d = _cross3(phi, c)
    return (x[0] - a * c[0] + b * d[0], x[1] - a * c[1] + b * d[1], x[2] - a * c[2] + b * d[2])


@dataclass(frozen=True, eq=False)
class ExcitationManoeuvre:
    """A small smooth multi-axis wiggle about ``center_pose_I`` (rest to rest) for identification.

    Over ``[t_start, t_start + duration]`` with ``τ = (t − t_start)/duration`` and the envelope
    ``e(τ) = sin²(πτ)``: attitude ``q = q_c ∘ exp(δθ)`` with ``δθ_i = amplitude_rad · e(τ) ·
    sin(2π k_i τ)`` (body axes of ``q_c``, ``k = rotation_cycles``), position
    ``p = p_c + δp`` with ``δp_i = amplitude_m · e(τ) · sin(2π m_i τ)`` (inertial axes,
    ``m = translation_cycles``).  Cycles are multiples of ½ so that position, velocity and
    acceleration are zero at both ends.  Different frequencies on every axis make the angular
    velocity turn in all directions, which determines the whole inertia within one manoeuvre.

    Twist: ``ω = J_r(δθ) δθ̇`` (exact), ``v_B = Rᵀ ṗ``; twist rate: ``v̇_B = Rᵀ p̈ − ω × v_B`` and
    ``ω̇`` by a central difference of the exact ``ω`` (step 1e-4 s, error ~1e-9 relative).
    """

    center_pose_I: FloatArray
    t_start: float
    duration: float
    amplitude_rad: float = 0.02
    amplitude_m: float = 0.01
    rotation_cycles: tuple[float, float, float] = (0.5, 1.0, 1.5)
    translation_cycles: tuple[float, float, float] = (1.0, 1.5, 0.5)
    _R_c: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        pose = as_pose(self.center_pose_I, "center_pose_I")
        pose.setflags(write=False)
        object.__setattr__(self, "center_pose_I", pose)
        if not (math.isfinite(float(self.duration)) and float(self.duration) > 0.0):
            raise ValueError(f"duration: expected a positive time [s], got {self.duration!r}")
        for name in ("amplitude_rad", "amplitude_m"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: expected a finite amplitude >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        for name in ("rotation_cycles", "translation_cycles"):
            cycles = tuple(float(c) for c in getattr(self, name))
            if len(cycles) != 3 or any(abs(2.0 * c - round(2.0 * c)) > 1e-12 or c <= 0.0 for c in cycles):
                raise ValueError(f"{name}: expected 3 positive multiples of 1/2, got {cycles!r}")
            object.__setattr__(self, name, cycles)
        object.__setattr__(self, "duration", float(self.duration))
        object.__setattr__(self, "t_start", float(self.t_start))

    @property
    def t_end(self) -> float:
        return self.t_start + self.duration

    def _offsets(
        self, t: float, amplitude: float, cycles: Sequence[float]
    ) -> tuple[list[float], list[float], list[float]]:
        """(f, ḟ, f̈) per axis of ``amplitude · e(τ) · sin(2π k τ)`` (time derivatives)."""
        T = self.duration
        tau = (t - self.t_start) / T
        two_pi_tau = 2.0 * math.pi * tau
        e = math.sin(math.pi * tau) ** 2
        de = math.pi * math.sin(two_pi_tau)
        dde = 2.0 * math.pi**2 * math.cos(two_pi_tau)
        f, df, ddf = [], [], []
        for k in cycles:
            w = 2.0 * math.pi * k
            sg, cg = math.sin(w * tau), math.cos(w * tau)
            f.append(amplitude * e * sg)
            df.append(amplitude * (de * sg + e * w * cg) / T)
            ddf.append(amplitude * (dde * sg + 2.0 * de * w * cg - e * w * w * sg) / (T * T))
        return f, df, ddf

    def _omega(self, t: float) -> tuple[float, float, float]:
        """Body angular velocity ``J_r(δθ) δθ̇`` at time ``t`` (zero outside the manoeuvre)."""
        if not self.t_start < t < self.t_end:
            return (0.0, 0.0, 0.0)
        th, dth, _ = self._offsets(t, self.amplitude_rad, self.rotation_cycles)
        return _right_jacobian_times(th, dth)

    def _offsets_array(
        self, t: FloatArray, amplitude: float, cycles: Sequence[float]
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`_offsets` at the times ``t`` (N,): (f, ḟ, f̈), each (N, 3)."""
        T = self.duration
        tau = (t - self.t_start) / T
        e = np.sin(np.pi * tau) ** 2
        de = np.pi * np.sin(2.0 * np.pi * tau)
        dde = 2.0 * np.pi**2 * np.cos(2.0 * np.pi * tau)
        w = 2.0 * np.pi * np.asarray(cycles)
        sg, cg = np.sin(np.outer(tau, w)), np.cos(np.outer(tau, w))
        e, de, dde = e[:, None], de[:, None], dde[:, None]
        f = amplitude * e * sg
        df = amplitude * (de * sg + e * w * cg) / T
        ddf = amplitude * (dde * sg + 2.0 * de * w * cg - e * w * w * sg) / (T * T)
        return f, df, ddf

    def _omega_array(self, t: FloatArray) -> FloatArray:
        """:meth:`_omega` at the times ``t`` (N,) → (N, 3)."""
        th, dth, _ = self._offsets_array(t, self.amplitude_rad, self.rotation_cycles)
        angle = np.linalg.norm(th, axis=1)
        small = angle < 1e-4
        safe = np.where(small, 1.0, angle)
        a = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
        b = np.where(small, 1.0 / 6.0 - angle**2 / 120.0, (safe - np.sin(safe)) / safe**3)
        c = np.cross(th, dth)
        out = dth - a[:, None] * c + b[:, None] * np.cross(th, c)
        inside = (t > self.t_start) & (t < self.t_end)
        return np.where(inside[:, None], out, 0.0)

    def sample(self, times: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The reference at the times ``times`` (N,) [s], vectorised: poses (N, 7), body twists
        (N, 6) and twist rates (N, 6), equal to :meth:`__call__` at each time (to round-off).
        For designing the manoeuvre (:func:`adaptive.information.design_excitation`)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ValueError("times: expected finite times [s]")
        inside = (t > self.t_start) & (t < self.t_end)
        th, _, _ = self._offsets_array(t, self.amplitude_rad, self.rotation_cycles)
        omega = self._omega_array(t)
        eps = 1e-4
        t_lo, t_hi = np.maximum(t - eps, self.t_start), np.minimum(t + eps, self.t_end)
        span = np.where(inside, t_hi - t_lo, 1.0)
        omega_dot = (self._omega_array(t_hi) - self._omega_array(t_lo)) / span[:, None]
        angle = np.linalg.norm(th, axis=1)
        k = np.where(angle > 0.0, np.sin(0.5 * angle) / np.where(angle > 0.0, angle, 1.0), 0.5)
        b = np.concatenate([np.cos(0.5 * angle)[:, None], k[:, None] * th], axis=1)
        a0, a1, a2, a3 = self.center_pose_I[3:].tolist()
        b0, b1, b2, b3 = b.T
        q = np.stack(
            [
                a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
            ],
            axis=1,
        )
        dp, dp_dot, dp_ddot = self._offsets_array(t, self.amplitude_m, self.translation_cycles)
        w, x, y, z = q.T
        R = np.stack(
            [
                w * w + x * x - y * y - z * z, 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
                2.0 * (x * y + w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z - w * x),
                2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z,
            ],
            axis=1,
        ).reshape(-1, 3, 3)  # fmt: skip
        v_B = np.einsum("nji,nj->ni", R, dp_dot)
        v_dot_B = np.einsum("nji,nj->ni", R, dp_ddot) - np.cross(omega, v_B)
        poses = np.concatenate([self.center_pose_I[:3] + dp, q], axis=1)
        twists = np.concatenate([omega, v_B], axis=1)
        twist_dots = np.concatenate([omega_dot, v_dot_B], axis=1)
        poses[~inside] = self.center_pose_I
        twists[~inside] = 0.0
        twist_dots[~inside] = 0.0
        return poses, twists, twist_dots

    def __call__(self, t: float) -> ReferenceState:
        t = float(t)
        if not self.t_start < t < self.t_end:
            return ReferenceState._trusted(self.center_pose_I, np.zeros(6), np.zeros(6))
        th, dth, _ = self._offsets(t, self.amplitude_rad, self.rotation_cycles)
        omega = _right_jacobian_times(th, dth)
        eps = 1e-4
        t_lo, t_hi = max(t - eps, self.t_start), min(t + eps, self.t_end)
        w_hi, w_lo = self._omega(t_hi), self._omega(t_lo)
        omega_dot = [(a - b) / (t_hi - t_lo) for a, b in zip(w_hi, w_lo, strict=True)]
        # q = q_c ∘ exp(½ δθ)
        angle = math.sqrt(th[0] * th[0] + th[1] * th[1] + th[2] * th[2])
        b0, k = math.cos(0.5 * angle), (math.sin(0.5 * angle) / angle if angle > 0.0 else 0.5)
        b1, b2, b3 = k * th[0], k * th[1], k * th[2]
        a0, a1, a2, a3 = self.center_pose_I[3:].tolist()
        q = (
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        )
        dp, dp_dot, dp_ddot = self._offsets(t, self.amplitude_m, self.translation_cycles)
        R = quat_to_rotation_matrix(np.array(q))
        v_B = (R.T @ np.array(dp_dot)).tolist()
        wxv = _cross3(omega, v_B)
        v_dot_B = (R.T @ np.array(dp_ddot)).tolist()
        pose = np.array([*(c + d for c, d in zip(self.center_pose_I[:3].tolist(), dp, strict=True)), *q])
        twist = np.array([*omega, *v_B])
        twist_dot = np.array([*omega_dot, *(a - b for a, b in zip(v_dot_B, wxv, strict=True))])
        return ReferenceState._trusted(pose, twist, twist_dot)
