"""Payload grasp / release events and momentum-conserving attachment (pure functions).

A :class:`Payload` is a rigid body described *as it will sit in the gripper*: its mass [kg], the
position ``com_B`` of its centre of mass in the robot's body frame B [m], its rotational inertia
``inertia_C`` about its own CoM in body axes [kg m²], an optional box ``size`` (edge lengths [m],
used for rendering and, when no inertia is given, for a solid-box inertia) and, for a grasp, its
velocity *before* the grasp in inertial coordinates (at rest by default).

Composition is the parallel-axis theorem on π (:func:`adaptive.inertia.attach_payload` /
:func:`~adaptive.inertia.detach_payload`): an inconsistent composite, or a release of a payload
that is not held, raises ``ValueError``.

Momentum.  The grasp and the release are instantaneous impacts inside the robot–payload system, so
total linear momentum and total angular momentum about any fixed inertial point are conserved.
Because the reference point B does not jump, this is the same as conserving the spatial momentum
about B in body coordinates, ``h_B = M V = [L_B; p_B]``:

* grasp:   ``M_after V_after = M_before V_before + h_payload,B``
* release: ``M_after V_after = M_before V_before − h_payload,B`` where the payload leaves with the
  rigid-body velocity of its attachment plus an optional separation velocity.  With zero separation
  velocity ``h_payload,B = M_payload V_before`` and the twist is unchanged (returned exactly).

Events in a simulation happen at control-step boundaries ``t_n = n · control_dt``: an event
scheduled at time ``t`` takes effect at the first boundary not earlier than ``t`` (``n =
ceil(t / control_dt − 1e-9)``, :func:`event_step_index`), i.e. right after the integration of the
interval that contains ``t``, and is reported in that step's ``info["event"]``.  Events at
``t = 0`` take effect at ``reset``.  Two events may not resolve to the same boundary.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_to_rotation_matrix
from adaptive.inertia import InertialParameters, attach_payload, box_inertia_C, detach_payload

FloatArray = NDArray[np.float64]

__all__ = [
    "EVENT_TIME_TOLERANCE",
    "EventRecord",
    "EventSchedule",
    "Payload",
    "PayloadEvent",
    "RandomPayloads",
    "coerce_payload_spec",
    "equivalent_box_size",
    "event_step_index",
    "grasp",
    "grasp_twist_B",
    "payload_momentum_B",
    "release",
    "release_twist_B",
    "resolve_schedule",
    "spatial_momentum_B",
]

#: Relative tolerance [in control steps] used when rounding an event time up to a step boundary.
EVENT_TIME_TOLERANCE = 1e-9


def _vec3(value: ArrayLike, name: str) -> FloatArray:
    arr = np.array(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected a 3-vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    arr.setflags(write=False)
    return arr


def _zero3() -> FloatArray:
    z = np.zeros(3)
    z.setflags(write=False)
    return z


@dataclass(frozen=True, eq=False)
class Payload:
    """A rigid payload as held by the robot (all in the robot's body frame B when grasped).

    Attributes:
        mass: payload mass [kg], > 0.
        com_B: position of the payload's CoM relative to B, body coordinates [m] (3,).
        inertia_C: rotational inertia about the payload's own CoM, body axes [kg m²] (3, 3);
            ``None`` with ``size`` given means a solid box of that size.
        size: box edge lengths along the body axes [m] (3,), for rendering; ``None`` → the
            equivalent box of ``inertia_C``.
        velocity_I: velocity of the payload's CoM before the grasp, inertial coords [m/s].
        angular_velocity_I: its angular velocity before the grasp, inertial coords [rad/s].
        name: a label for ``info["event"]`` and plots.
    """

    mass: float
    com_B: FloatArray
    inertia_C: FloatArray | None = None
    size: FloatArray | None = None
    velocity_I: FloatArray = field(default_factory=_zero3)
    angular_velocity_I: FloatArray = field(default_factory=_zero3)
    name: str = "payload"
    params: InertialParameters = field(init=False, repr=False)

    def __post_init__(self) -> None:
        mass = float(np.asarray(self.mass, dtype=float))
        if not (math.isfinite(mass) and mass > 0.0):
            raise ValueError(f"payload.mass: expected a finite mass > 0 kg, got {self.mass!r}")
        com = _vec3(self.com_B, "payload.com_B")
        size = None
        if self.size is not None:
            size = _vec3(self.size, "payload.size")
            if np.any(size <= 0.0):
                raise ValueError(f"payload.size: expected positive edge lengths [m], got {size}")
        if self.inertia_C is None:
            if size is None:
                raise ValueError("payload.inertia_C: give inertia_C (3x3, kg m^2) or a box size (3,)")
            J_C = box_inertia_C(mass, size)
        else:
            J_C = np.array(self.inertia_C, dtype=float)
            if J_C.shape == (3,):
                J_C = np.diag(J_C)
            if J_C.shape != (3, 3) or not np.all(np.isfinite(J_C)):
                raise ValueError(
                    f"payload.inertia_C: expected a finite 3x3 matrix or 3 principal moments, got {J_C.shape}"
                )
        J_C.setflags(write=False)
        try:
            params = InertialParameters.from_com_inertia(mass, com, J_C)
        except ValueError as exc:
            raise ValueError(f"payload.{exc}") from None
        params.require_consistent(f"payload {self.name!r}")
        if size is None:
            size = equivalent_box_size(J_C, mass)
            size.setflags(write=False)
        object.__setattr__(self, "mass", mass)
        object.__setattr__(self, "com_B", com)
        object.__setattr__(self, "inertia_C", J_C)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "velocity_I", _vec3(self.velocity_I, "payload.velocity_I"))
        object.__setattr__(
            self, "angular_velocity_I", _vec3(self.angular_velocity_I, "payload.angular_velocity_I")
        )
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "params", params)

    @classmethod
    def box(
        cls,
        mass: float,
        size: ArrayLike,
        com_B: ArrayLike,
        velocity_I: ArrayLike = (0.0, 0.0, 0.0),
        angular_velocity_I: ArrayLike = (0.0, 0.0, 0.0),
        name: str = "payload",
    ) -> Payload:
        """A solid cuboid of edge lengths ``size`` [m], axes aligned with the body axes."""
        return cls(mass, com_B, None, size, velocity_I, angular_velocity_I, name)

    @classmethod
    def coerce(cls, value: Any, name: str = "payload") -> Payload:
        """A :class:`Payload`, or a mapping of its constructor arguments."""
        if isinstance(value, Payload):
            return value
        if isinstance(value, Mapping):
            allowed = {"mass", "com_B", "inertia_C", "size", "velocity_I", "angular_velocity_I", "name"}
            unknown = set(value) - allowed
            if unknown:
                raise ValueError(f"{name}: unknown keys {sorted(unknown)}; allowed {sorted(allowed)}")
            if "mass" not in value or "com_B" not in value:
                raise ValueError(f"{name}: a payload mapping needs 'mass' and 'com_B'")
            return cls(**value)
        raise ValueError(f"{name}: expected a Payload or a mapping, got {type(value).__name__}")

    def same_as(self, other: Payload) -> bool:
        """Value equality (identity, or all fields equal)."""
        if self is other:
            return True
        return (
            self.mass == other.mass
            and self.name == other.name
            and np.array_equal(self.com_B, other.com_B)
            and np.array_equal(self.inertia_C, other.inertia_C)
            and np.array_equal(self.size, other.size)
            and np.array_equal(self.velocity_I, other.velocity_I)
            and np.array_equal(self.angular_velocity_I, other.angular_velocity_I)
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly description."""
        return {
            "name": self.name,
            "mass": self.mass,
            "com_B": self.com_B.tolist(),
            "inertia_C": np.asarray(self.inertia_C).tolist(),
            "size": np.asarray(self.size).tolist(),
        }


def equivalent_box_size(inertia_C: ArrayLike, mass: float) -> FloatArray:
    """Edge lengths [m] of the solid box with the diagonal moments of ``inertia_C`` (for drawing).

    From ``Jxx = m (b² + c²) / 12`` etc.: ``a² = 6 (Jyy + Jzz − Jxx) / m``; clamped at 1 % of the
    largest edge for degenerate (rod- or plate-like) inertias.
    """
    d = np.diag(np.asarray(inertia_C, dtype=float))
    sq = 6.0 * (d.sum() - 2.0 * d) / mass
    edges = np.sqrt(np.maximum(sq, 0.0))
    return np.maximum(edges, 0.01 * max(float(edges.max()), 1e-3))


@dataclass(frozen=True, eq=False)
class PayloadEvent:
    """One schedule item: grasp ``payload`` or release a held payload at ``time`` [s].

    ``payload`` is required for a grasp; for a release ``None`` means the most recently grasped
    payload still held.  ``separation_velocity_B`` [m/s] / ``separation_angular_velocity_B``
    [rad/s] (release only, body coordinates) are the payload's CoM velocity and angular velocity
    relative to the rigid-body motion of its attachment just before the release.
    """

    time: float
    kind: Literal["grasp", "release"]
    payload: Payload | None = None
    separation_velocity_B: FloatArray = field(default_factory=_zero3)
    separation_angular_velocity_B: FloatArray = field(default_factory=_zero3)

    def __post_init__(self) -> None:
        t = float(np.asarray(self.time, dtype=float))
        if not (math.isfinite(t) and t >= 0.0):
            raise ValueError(f"event.time: expected a finite time >= 0 s, got {self.time!r}")
        if self.kind not in ("grasp", "release"):
            raise ValueError(f"event.kind: expected 'grasp' or 'release', got {self.kind!r}")
        payload = None if self.payload is None else Payload.coerce(self.payload, "event.payload")
        if self.kind == "grasp" and payload is None:
            raise ValueError("event.payload: a grasp needs a Payload")
        sep_v = _vec3(self.separation_velocity_B, "event.separation_velocity_B")
        sep_w = _vec3(self.separation_angular_velocity_B, "event.separation_angular_velocity_B")
        if self.kind == "grasp" and (np.any(sep_v) or np.any(sep_w)):
            raise ValueError("event.separation_velocity_B: only a release has a separation velocity")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "payload", payload)
        object.__setattr__(self, "separation_velocity_B", sep_v)
        object.__setattr__(self, "separation_angular_velocity_B", sep_w)

    @classmethod
    def coerce(cls, value: Any, name: str = "event") -> PayloadEvent:
        """A :class:`PayloadEvent`, or a mapping ``{"time", "kind", "payload", ...}``."""
        if isinstance(value, PayloadEvent):
            return value
        if isinstance(value, Mapping):
            try:
                return cls(**value)
            except TypeError as exc:
                raise ValueError(f"{name}: {exc}") from None
        raise ValueError(f"{name}: expected a PayloadEvent or a mapping, got {type(value).__name__}")

    def describe(self, payload: Payload, time_applied: float) -> EventRecord:
        """The ``info["event"]`` record of this event once applied to ``payload``."""
        return EventRecord(
            kind=self.kind,
            time=time_applied,
            scheduled_time=self.time,
            payload=payload.name,
            mass=payload.mass,
            com_B=payload.com_B,
        )


class EventRecord(Mapping[str, Any]):
    """Read-only mapping describing an applied event (``info["event"]``): ``kind`` ("grasp" or
    "release"), ``time`` (the step boundary at which it took effect) [s], ``scheduled_time`` [s],
    ``payload`` (its name), ``mass`` [kg] and ``com_B`` [m].

    Deliberately not a ``dict``: gymnasium's vector envs merge ``dict`` infos key by key, which
    fails when one sub-env reports ``None`` and another an event; a non-dict mapping is kept as one
    object per sub-env.  ``dict(record)`` gives a plain dict.
    """

    __slots__ = ("_data",)

    def __init__(self, **data: Any) -> None:
        self._data = data

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __reduce__(self) -> tuple[Any, ...]:
        return (_event_record_from_dict, (self._data,))

    def __repr__(self) -> str:
        return f"EventRecord({self._data!r})"


def _event_record_from_dict(data: dict[str, Any]) -> EventRecord:
    return EventRecord(**data)


def grasp(time: float, payload: Payload) -> PayloadEvent:
    """Schedule a grasp of ``payload`` at ``time`` [s]."""
    return PayloadEvent(time, "grasp", payload)


def release(
    time: float,
    payload: Payload | None = None,
    separation_velocity_B: ArrayLike = (0.0, 0.0, 0.0),
    separation_angular_velocity_B: ArrayLike = (0.0, 0.0, 0.0),
) -> PayloadEvent:
    """Schedule a release at ``time`` [s] (``payload=None``: the last one grasped)."""
    return PayloadEvent(time, "release", payload, separation_velocity_B, separation_angular_velocity_B)


# ---------------------------------------------------------------------------------------- momentum
def spatial_momentum_B(params: InertialParameters, twist_B: ArrayLike) -> FloatArray:
    """``[L_B; p_B] = M V``: angular momentum about B and linear momentum, body coords (6,)."""
    return params.spatial_inertia() @ np.asarray(twist_B, dtype=float)


def payload_momentum_B(
    payload: Payload, q_IB: ArrayLike, velocity_I: ArrayLike, angular_velocity_I: ArrayLike
) -> FloatArray:
    """Spatial momentum about B, body coords, of ``payload`` at its grasp pose moving freely with
    CoM velocity ``velocity_I`` [m/s] and angular velocity ``angular_velocity_I`` [rad/s].

    ``p = m Rᵀ v_I``, ``L_B = c × p + J_C Rᵀ ω_I`` (``c`` = ``payload.com_B``).
    """
    R = quat_to_rotation_matrix(np.asarray(q_IB, dtype=float))
    p_B = payload.mass * (R.T @ np.asarray(velocity_I, dtype=float))
    L_B = np.cross(payload.com_B, p_B) + payload.inertia_C @ (R.T @ np.asarray(angular_velocity_I, float))
    return np.concatenate([L_B, p_B])


def grasp_twist_B(
    params: InertialParameters, twist_B: ArrayLike, q_IB: ArrayLike, payload: Payload
) -> tuple[InertialParameters, FloatArray]:
    """Parameters and body twist ``[ω; v]`` right after grasping ``payload`` (moving with its own
    ``velocity_I`` / ``angular_velocity_I``) such that total momentum is conserved.

    Raises ValueError if the composite is not physically consistent.
    """
    composite = attach_payload(params, payload.params)
    h = spatial_momentum_B(params, twist_B) + payload_momentum_B(
        payload, q_IB, payload.velocity_I, payload.angular_velocity_I
    )
    return composite, np.linalg.solve(composite.spatial_inertia(), h)


def release_twist_B(
    params: InertialParameters,
    twist_B: ArrayLike,
    payload: Payload,
    separation_velocity_B: ArrayLike = (0.0, 0.0, 0.0),
    separation_angular_velocity_B: ArrayLike = (0.0, 0.0, 0.0),
) -> tuple[InertialParameters, FloatArray, FloatArray, FloatArray]:
    """Release ``payload`` from the composite ``params`` moving with body twist ``twist_B``.

    The payload leaves with its attachment's rigid-body velocity plus the separation velocity (body
    coords).  Returns ``(params_after, twist_after_B, payload_velocity_B, payload_angular_velocity_B)``
    (the payload's CoM velocity and angular velocity right after the release, body coordinates).
    With zero separation velocity the twist is returned unchanged (exactly).  Raises ValueError if
    the remainder is not physically consistent (the payload was not part of ``params``).
    """
    V = np.asarray(twist_B, dtype=float)
    remaining = detach_payload(params, payload.params)
    sep_v = np.asarray(separation_velocity_B, dtype=float)
    sep_w = np.asarray(separation_angular_velocity_B, dtype=float)
    omega, v = V[:3], V[3:]
    omega_P = omega + sep_w
    v_P = v + np.cross(omega, payload.com_B) + sep_v
    if not (np.any(sep_v) or np.any(sep_w)):
        return remaining, V.copy(), v_P, omega_P
    p_P = payload.mass * v_P
    h_P = np.concatenate([np.cross(payload.com_B, p_P) + payload.inertia_C @ omega_P, p_P])
    h = spatial_momentum_B(params, V) - h_P
    return remaining, np.linalg.solve(remaining.spatial_inertia(), h), v_P, omega_P


# ---------------------------------------------------------------------------------------- schedules
def event_step_index(time: float, control_dt: float) -> int:
    """Index ``n`` of the control-step boundary ``n · control_dt`` at which an event at ``time``
    takes effect: the first boundary not earlier than ``time`` (up to 1e-9 of a step)."""
    return max(0, math.ceil(time / control_dt - EVENT_TIME_TOLERANCE))


@dataclass(frozen=True)
class RandomPayloads:
    """Ranges of ``payloads="random"``: one box payload grasped, maybe released later.

    Drawn at every ``reset`` from the env's ``np_random`` (uniform unless stated):

    * ``grasp_time_s``: grasp time [s], default U(1, 6).
    * ``mass_fraction``: payload mass / robot mass, default U(0.1, 1.0).
    * ``offset_m``: distance |com_B| of the payload CoM from B [m], default U(0.2, 0.6), direction
      uniform on the sphere.
    * ``size_m``: each box edge [m], default U(0.1, 0.5) (inertia: solid box).
    * ``release_probability``: chance of a release in the episode, default 0.5, at
      ``grasp time + U(release_delay_s)``, default U(2, 8) s, with zero separation velocity.

    The payload is at rest in I before the grasp.
    """

    grasp_time_s: tuple[float, float] = (1.0, 6.0)
    mass_fraction: tuple[float, float] = (0.1, 1.0)
    offset_m: tuple[float, float] = (0.2, 0.6)
    size_m: tuple[float, float] = (0.1, 0.5)
    release_probability: float = 0.5
    release_delay_s: tuple[float, float] = (2.0, 8.0)

    def __post_init__(self) -> None:
        for name in ("grasp_time_s", "mass_fraction", "offset_m", "size_m", "release_delay_s"):
            lo_hi = tuple(float(x) for x in getattr(self, name))
            lo_ok = lo_hi[0] > 0.0 or (name == "grasp_time_s" and lo_hi[0] >= 0.0) or name == "offset_m"
            if len(lo_hi) != 2 or not all(map(math.isfinite, lo_hi)) or lo_hi[0] > lo_hi[1] or not lo_ok:
                raise ValueError(f"payloads.{name}: expected a range (low, high) with 0 < low <= high")
            object.__setattr__(self, name, lo_hi)
        if not 0.0 <= self.release_probability <= 1.0:
            raise ValueError("payloads.release_probability: expected a probability in [0, 1]")

    def sample(self, rng: np.random.Generator, robot: InertialParameters) -> tuple[PayloadEvent, ...]:
        """Draw one schedule (the order of the draws is fixed, so a seed fixes the schedule)."""
        t_grasp = rng.uniform(*self.grasp_time_s)
        mass = robot.mass * rng.uniform(*self.mass_fraction)
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        com_B = rng.uniform(*self.offset_m) * direction
        size = rng.uniform(*self.size_m, size=3)
        release_draw = rng.uniform()
        delay = rng.uniform(*self.release_delay_s)
        payload = Payload.box(mass, size, com_B, name="random payload")
        events = [grasp(t_grasp, payload)]
        if release_draw < self.release_probability:
            events.append(release(t_grasp + delay, payload))
        return tuple(events)


def coerce_payload_spec(value: Any, name: str = "payloads") -> RandomPayloads | tuple[PayloadEvent, ...]:
    """``None`` / ``[]`` → no events; ``"random"`` → :class:`RandomPayloads` defaults; a
    :class:`RandomPayloads`; or a sequence of events (or event mappings), sorted by time."""
    if value is None:
        return ()
    if isinstance(value, str):
        if value == "random":
            return RandomPayloads()
        raise ValueError(f"{name}: expected 'random', a RandomPayloads or a list of events, got {value!r}")
    if isinstance(value, RandomPayloads):
        return value
    if isinstance(value, PayloadEvent | Mapping) or not isinstance(value, Sequence):
        raise ValueError(f"{name}: expected a list of PayloadEvent, got {type(value).__name__}")
    events = [PayloadEvent.coerce(e, f"{name}[{i}]") for i, e in enumerate(value)]
    return tuple(sorted(events, key=lambda e: e.time))


def resolve_schedule(
    events: Sequence[PayloadEvent], robot: InertialParameters, control_dt: float, name: str = "payloads"
) -> tuple[tuple[int, PayloadEvent, Payload], ...]:
    """Check a time-sorted schedule against ``robot`` and the step length; return
    ``(step_index, event, payload)`` triples with each release's payload resolved.

    Raises ValueError (naming ``name``) for two events at one step boundary, a release with nothing
    (or not that payload) held, or a physically inconsistent composition.
    """
    held: list[Payload] = []
    params = robot
    out = []
    last_step = -1
    for i, ev in enumerate(events):
        step = event_step_index(ev.time, control_dt)
        if step == last_step:
            raise ValueError(
                f"{name}[{i}]: two events at the same control-step boundary t = {step * control_dt:g} s "
                f"(control_dt = {control_dt:g} s); space them at least one step apart"
            )
        last_step = step
        if ev.kind == "grasp":
            payload = ev.payload
            assert payload is not None
            try:
                params = attach_payload(params, payload.params)
            except ValueError as exc:
                raise ValueError(f"{name}[{i}]: {exc}") from None
            held.append(payload)
        else:
            if not held:
                raise ValueError(f"{name}[{i}]: release at t = {ev.time:g} s but no payload is held")
            if ev.payload is None:
                idx = len(held) - 1
            else:
                matches = [j for j, p in enumerate(held) if p.same_as(ev.payload)]
                if not matches:
                    raise ValueError(f"{name}[{i}]: release of payload {ev.payload.name!r} that is not held")
                idx = matches[-1]
            payload = held.pop(idx)
            try:
                params = detach_payload(params, payload.params)
            except ValueError as exc:
                raise ValueError(f"{name}[{i}]: {exc}") from None
        out.append((step, ev, payload))
    return tuple(out)


class EventSchedule:
    """An episode's resolved events (:func:`resolve_schedule`) and which one is due next.

    ``next_step`` is the control-step index at whose end the next event takes effect (-1 when
    none is left); :meth:`pop` returns that event and its payload and moves on.
    """

    __slots__ = ("entries", "index", "next_step")

    def __init__(self, entries: Sequence[tuple[int, PayloadEvent, Payload]] = ()) -> None:
        self.entries = tuple(entries)
        self.index = 0
        self.next_step = self.entries[0][0] if self.entries else -1

    @classmethod
    def for_episode(
        cls,
        spec: RandomPayloads | Sequence[PayloadEvent],
        rng: np.random.Generator,
        robot: InertialParameters,
        control_dt: float,
    ) -> EventSchedule:
        """The schedule of one episode: ``spec``'s events (drawn from ``rng`` if it is a
        :class:`RandomPayloads`), resolved against ``robot`` (:func:`resolve_schedule`)."""
        events = spec.sample(rng, robot) if isinstance(spec, RandomPayloads) else spec
        return cls(resolve_schedule(events, robot, control_dt, "payloads"))

    def pop(self) -> tuple[PayloadEvent, Payload]:
        """The due event and its payload; the schedule moves to the next one."""
        _, event, payload = self.entries[self.index]
        self.index += 1
        self.next_step = self.entries[self.index][0] if self.index < len(self.entries) else -1
        return event, payload
