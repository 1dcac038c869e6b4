"""ROS 1 / ROS 2 bags as robot logs (docs/contracts.md#robot-logs), read and written with ``rosbags``.

``rosbags`` (pure Python, no ROS install) is the optional extra ``freeflyer[ros]``; it is imported
when a bag is opened, so ``import adaptive`` works without it.  Readable: ROS 1 ``.bag`` files,
ROS 2 bag directories (sqlite3 or MCAP storage) and bare ``.mcap`` / ``.db3`` files.

Only the needed connections are decoded, through the low-level readers and one typestore per
topic: a bag whose other topics carry definitions a reader rejects (Astrobee's ``/gs/*``) still
reads.  Message types are recognised by field, not by name:

* a pose: a ``pose`` field of type ``geometry_msgs/Pose``, or ``pose.pose`` (``ff_msgs/EkfState``,
  ``PoseStamped``, ``PoseWithCovarianceStamped``, ``nav_msgs/Odometry``);
* a wrench: a ``wrench`` field of type ``geometry_msgs/Wrench`` (``ff_msgs/FamCommand``,
  ``WrenchStamped``), body axes;
* a configured inertia: an ``inertia`` field of type ``geometry_msgs/Inertia`` (``InertiaStamped``).

A bag is always an asynchronous log (:class:`~adaptive.logs.RobotLog` with a command stream):
each command holds from its stamp until the next.  Stamps are integer nanoseconds from the
message header (or the record time), made relative to the earlier of the two streams' first stamp
(``t0_ns``).  Defaults: Astrobee's ``/gnc/ekf``, ``/gnc/ctl/command`` and ``/mob/inertia`` with the
torque about the configured CoM (``τ_B = τ_c0 + c0 × F``) whenever the command topic is
``/gnc/ctl/command``; otherwise the bag's only pose topic and only wrench topic, torque about B.
Bad input raises :class:`BagError` (a ``ValueError``) with one line.  Twists ``[ω_B; v_B]`` come
with ``nav_msgs/Odometry`` poses (``twist.twist``, body axes as ROS's odometry convention has it);
other pose types carry none here (``--method fd`` needs them).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.logs import RobotLog, assemble_log
from adaptive.msgs import SHIPPED_DEFINITIONS

FloatArray = NDArray[np.float64]

__all__ = [
    "ASTROBEE_INERTIA_TOPIC",
    "ASTROBEE_POSE_TOPIC",
    "ASTROBEE_WRENCH_TOPIC",
    "BAG_SUFFIXES",
    "TIME_SOURCES",
    "BagError",
    "bag_topics",
    "is_bag",
    "read_bag",
    "torque_about_B",
    "write_bag",
]

ASTROBEE_POSE_TOPIC = "/gnc/ekf"
ASTROBEE_WRENCH_TOPIC = "/gnc/ctl/command"
ASTROBEE_INERTIA_TOPIC = "/mob/inertia"
#: ``"header"``: the message header's stamp; ``"record"``: the time the recorder wrote it.
TIME_SOURCES = ("header", "record")
#: File suffixes read as bags (a directory is read as a ROS 2 bag).
BAG_SUFFIXES = (".bag", ".mcap", ".db3")
INSTALL_HINT = "reading ROS bags needs the optional extra 'ros': pip install 'freeflyer[ros]'"

_POSE_T = "geometry_msgs/msg/Pose"
_WRENCH_T = "geometry_msgs/msg/Wrench"
_INERTIA_T = "geometry_msgs/msg/Inertia"
_TWIST_T = "geometry_msgs/msg/Twist"


class BagError(ValueError):
    """A bag that cannot be used as a robot log; the message is one line."""


def is_bag(path: str | os.PathLike[str]) -> bool:
    """True for a directory (a ROS 2 bag) or a file with a suffix of :data:`BAG_SUFFIXES`."""
    p = Path(path)
    return p.is_dir() or p.suffix.lower() in BAG_SUFFIXES


def torque_about_B(wrenches: ArrayLike, c0: ArrayLike) -> FloatArray:
    """Wrenches ``[τ_c0; F]`` (…, 6) with the torque about the point ``c0`` (body axes, from B) as
    ``[τ_B; F]``: ``τ_B = τ_c0 + c0 × F``."""
    w = np.array(wrenches, dtype=float)
    c = np.asarray(c0, dtype=float)
    w[..., :3] += np.cross(c, w[..., 3:6])
    return w


def _rosbags() -> Any:
    try:
        import rosbags.rosbag1 as rosbag1
        import rosbags.rosbag2 as rosbag2
        import rosbags.typesys as typesys
        from rosbags.interfaces import MessageDefinitionFormat
    except ImportError:
        raise BagError(INSTALL_HINT) from None

    class _NS:
        pass

    ns = _NS()
    ns.rosbag1, ns.rosbag2, ns.typesys, ns.MDF = rosbag1, rosbag2, typesys, MessageDefinitionFormat
    return ns


@dataclass
class _Topic:
    name: str
    msgtype: str
    connections: list[Any]
    count: int


@dataclass
class _Decoder:
    """How to read one topic: its deserialiser and where the payload and header are."""

    kind: str  # "pose", "wrench" or "inertia"
    path: tuple[str, ...]
    has_header: bool
    deserialize: Any
    twist_path: tuple[str, ...] | None = None  # a body twist next to the pose (nav_msgs/Odometry)


def _open(path: Path, rb: Any) -> tuple[Any, bool]:
    name = path.name
    ros1 = path.is_file() and path.suffix.lower() == ".bag"
    try:
        reader = rb.rosbag1.Reader(path) if ros1 else rb.rosbag2.Reader(path)
        reader.open()
    except FileNotFoundError:
        if not path.exists():
            raise
        raise BagError(f"{name}: cannot read the bag (a file it needs is missing)") from None
    except Exception as exc:  # rosbags raises its own error types and plain ones on corrupt files
        raise BagError(f"{name}: cannot read the bag ({_one_line(exc)})") from None
    return reader, ros1


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return (text[:200] + "…") if len(text) > 200 else (text or type(exc).__name__)


def _topics(reader: Any) -> dict[str, _Topic]:
    out: dict[str, _Topic] = {}
    for c in reader.connections:
        t = out.setdefault(c.topic, _Topic(c.topic, c.msgtype, [], 0))
        t.connections.append(c)
        t.count += max(int(c.msgcount), 0)
    return out


def _shipped_types(rb: Any) -> dict[str, Any]:
    typs: dict[str, Any] = {}
    for typename, text in SHIPPED_DEFINITIONS.items():
        typs.update(rb.typesys.get_types_from_msg(text, typename))
    return typs


def _base_types(rb: Any, ros1: bool) -> dict[str, Any]:
    store = rb.typesys.get_typestore(rb.typesys.Stores.ROS1_NOETIC if ros1 else rb.typesys.Stores.ROS2_HUMBLE)
    return {**store.fielddefs, **_shipped_types(rb)}


def _embedded_types(rb: Any, conn: Any) -> dict[str, Any] | None:
    """The types a connection's embedded definition declares, None when it has none."""
    fmt, data = conn.msgdef.format, conn.msgdef.data
    if fmt == rb.MDF.NONE or not data.strip():
        return None
    if fmt == rb.MDF.MSG:
        return dict(rb.typesys.get_types_from_msg(data, conn.msgtype))
    sep = "=" * 80 + "\n"
    typs: dict[str, Any] = {}
    if data.startswith(f"{sep}IDL: "):
        for part in data.split(sep)[1:]:
            typs.update(rb.typesys.get_types_from_idl(part.split("\n", 1)[1]))
    else:
        typs.update(rb.typesys.get_types_from_idl(data))
    return typs


def _field_type(fielddefs: dict[str, Any], typename: str, field: str) -> str | None:
    """The type name of a message-typed ``field`` of ``typename``, None when absent or not a message."""
    entry = fielddefs.get(typename)
    if entry is None:
        return None
    for fname, (nodetype, details) in entry[1]:
        if fname == field and int(nodetype) == 2:  # Nodetype.NAME
            return str(details)
    return None


def _classify(fielddefs: dict[str, Any], msgtype: str) -> tuple[str, tuple[str, ...]] | None:
    """``(kind, field path)`` of a message type, or None when it carries no pose / wrench / inertia."""
    direct = {_POSE_T: "pose", _WRENCH_T: "wrench", _INERTIA_T: "inertia"}
    if msgtype in direct:
        return direct[msgtype], ()
    for field, kind in (("pose", "pose"), ("wrench", "wrench"), ("inertia", "inertia")):
        ft = _field_type(fielddefs, msgtype, field)
        if ft is None:
            continue
        if ft == {"pose": _POSE_T, "wrench": _WRENCH_T, "inertia": _INERTIA_T}[kind]:
            return kind, (field,)
        if kind == "pose" and _field_type(fielddefs, ft, "pose") == _POSE_T:
            return kind, (field, "pose")
    return None


def _decoder(rb: Any, topic: _Topic, ros1: bool, base: dict[str, Any]) -> _Decoder | None:
    """The topic's decoder (None when its type carries none of the three); BagError when its
    definition cannot be decoded."""
    try:
        typs = _embedded_types(rb, topic.connections[0])
        if typs is None:
            if topic.msgtype not in base:
                raise BagError(
                    f"topic {topic.name} ({topic.msgtype}): the bag has no definition of this type and "
                    "it is not a standard or shipped type"
                )
            typs = base
        store = rb.typesys.get_typestore(rb.typesys.Stores.EMPTY)
        store.register(typs)
        store.get_msgdef(topic.msgtype)  # builds (and so checks) the deserialiser now
        kind = _classify(store.fielddefs, topic.msgtype)
        if kind is None:
            return None
    except BagError:
        raise
    except Exception as exc:
        raise BagError(
            f"topic {topic.name} ({topic.msgtype}): cannot decode its message definition ({_one_line(exc)})"
        ) from None
    has_header = _field_type(store.fielddefs, topic.msgtype, "header") is not None
    deser = store.deserialize_ros1 if ros1 else store.deserialize_cdr
    twist = None
    if kind[0] == "pose":
        tw = _field_type(store.fielddefs, topic.msgtype, "twist")
        if tw is not None and _field_type(store.fielddefs, tw, "twist") == _TWIST_T:
            twist = ("twist", "twist")
    return _Decoder(kind[0], kind[1], has_header, deser, twist)


def bag_topics(path: str | os.PathLike[str]) -> list[tuple[str, str, int]]:
    """``(topic, message type, message count)`` of every topic of a bag, sorted by topic."""
    rb = _rosbags()
    reader, _ = _open(Path(path), rb)
    try:
        return sorted((t.name, t.msgtype, t.count) for t in _topics(reader).values())
    finally:
        reader.close()


def _listing(topics: dict[str, _Topic]) -> str:
    return (
        ", ".join(f"{t.name} ({t.msgtype})" for t in sorted(topics.values(), key=lambda x: x.name)) or "none"
    )


def _choose(
    name: str, topics: dict[str, _Topic], decoders: dict[str, _Decoder | None], kind: str, flag: str
) -> str:
    cands = sorted(t for t, d in decoders.items() if d is not None and d.kind == kind)
    if len(cands) == 1:
        return cands[0]
    what = "no" if not cands else f"{len(cands)}"
    listed = ", ".join(cands) if cands else _listing(topics)
    raise BagError(
        f"{name}: {what} {kind} topics ({listed}); choose one with {flag}"
        if cands
        else f"{name}: no {kind}-carrying topic; the bag has {listed}"
    )


def _get(msg: Any, path: tuple[str, ...]) -> Any:
    for field in path:
        msg = getattr(msg, field)
    return msg


def _stamp(msg: Any, record_ns: int, time: str) -> int:
    if time == "record":
        return int(record_ns)
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _resolve_topics(
    name: str,
    rb: Any,
    topics: dict[str, _Topic],
    ros1: bool,
    pose_topic: str | None,
    wrench_topic: str | None,
    inertia_topic: str | None,
    torque_about: str | Sequence[float] | None,
) -> tuple[dict[str, _Decoder], str, str, str | None, str | Sequence[float]]:
    base = _base_types(rb, ros1)
    if pose_topic is None and ASTROBEE_POSE_TOPIC in topics:
        pose_topic = ASTROBEE_POSE_TOPIC
    if wrench_topic is None and ASTROBEE_WRENCH_TOPIC in topics:
        wrench_topic = ASTROBEE_WRENCH_TOPIC
    decoders: dict[str, _Decoder | None] = {}

    def decode(topic: str, flag: str) -> _Decoder | None:
        if topic not in topics:
            raise BagError(f"{name}: {flag} {topic}: no such topic; the bag has {_listing(topics)}")
        if topic not in decoders:
            try:
                decoders[topic] = _decoder(rb, topics[topic], ros1, base)
            except BagError as exc:
                raise BagError(f"{name}: {exc}") from None
        return decoders[topic]

    if pose_topic is None or wrench_topic is None:
        for t in topics:  # discovery: topics that cannot be decoded are not candidates
            try:
                decode(t, "")
            except BagError:
                decoders[t] = None
        pose_topic = pose_topic or _choose(name, topics, decoders, "pose", "--pose-topic")
        wrench_topic = wrench_topic or _choose(name, topics, decoders, "wrench", "--wrench-topic")
    if torque_about is None:  # Astrobee's command is about the configured CoM
        torque_about = "configured-com" if wrench_topic == ASTROBEE_WRENCH_TOPIC else "B"
    if inertia_topic is None and torque_about == "configured-com" and ASTROBEE_INERTIA_TOPIC in topics:
        inertia_topic = ASTROBEE_INERTIA_TOPIC
    needed = {pose_topic: ("pose", "--pose-topic"), wrench_topic: ("wrench", "--wrench-topic")}
    if torque_about == "configured-com":
        if inertia_topic is None:
            raise BagError(
                f"{name}: the torque about the configured CoM needs an inertia topic "
                f"(geometry_msgs/InertiaStamped, default {ASTROBEE_INERTIA_TOPIC}), which the bag does not "
                "have; pass --inertia-topic, or --torque-about B or x,y,z"
            )
        needed[inertia_topic] = ("inertia", "--inertia-topic")
    out: dict[str, _Decoder] = {}
    for topic, (kind, flag) in needed.items():
        dec = decode(topic, flag)
        if dec is None or dec.kind != kind:
            raise BagError(
                f"{name}: {flag} {topic} ({topics[topic].msgtype}) carries no {kind} field; expected "
                + {
                    "pose": "a 'pose' or 'pose.pose' field of type geometry_msgs/Pose",
                    "wrench": "a 'wrench' field of type geometry_msgs/Wrench",
                    "inertia": "an 'inertia' field of type geometry_msgs/Inertia",
                }[kind]
            )
        out[topic] = dec
    return (
        out,
        pose_topic,
        wrench_topic,
        inertia_topic if torque_about == "configured-com" else None,
        torque_about,
    )


def read_bag(
    path: str | os.PathLike[str],
    *,
    pose_topic: str | None = None,
    wrench_topic: str | None = None,
    inertia_topic: str | None = None,
    torque_about: str | Sequence[float] | None = None,
    time: str = "header",
) -> RobotLog:
    """Read a bag as an asynchronous :class:`~adaptive.logs.RobotLog` (rules in the module docstring).

    ``torque_about``: None (the default rule), ``"B"``, ``"configured-com"`` (the CoM of the inertia
    topic's message in effect at each command) or a point ``(x, y, z)`` [m] in body axes from B.
    ``time``: ``"header"`` or ``"record"``.  A missing path raises ``FileNotFoundError``.
    """
    if time not in TIME_SOURCES:
        raise BagError(f"time: expected one of {', '.join(TIME_SOURCES)}, got {time!r}")
    if not (torque_about is None or torque_about in ("B", "configured-com")):
        try:
            c = np.asarray(torque_about, dtype=float)
        except (TypeError, ValueError):
            c = np.empty(0)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise BagError(f"torque_about: expected B, configured-com or a point x,y,z, got {torque_about!r}")
    p = Path(path)
    name = p.name
    rb = _rosbags()
    if not p.exists():
        raise FileNotFoundError(os.fspath(p))
    reader, ros1 = _open(p, rb)
    try:
        topics = _topics(reader)
        decoders, pose_topic, wrench_topic, inertia_topic, torque_about = _resolve_topics(
            name, rb, topics, ros1, pose_topic, wrench_topic, inertia_topic, torque_about
        )
        for topic, dec in decoders.items():
            if time == "header" and not dec.has_header:
                raise BagError(f"{name}: topic {topic} has no header stamp; use --time record")
        streams: dict[str, tuple[list[int], list[list[float]]]] = {t: ([], []) for t in decoders}
        conns = [c for t in decoders for c in topics[t].connections]
        counts = dict.fromkeys(decoders, 0)
        try:
            for conn, record_ns, raw in reader.messages(connections=conns):
                dec = decoders[conn.topic]
                counts[conn.topic] += 1
                try:
                    msg = dec.deserialize(raw, conn.msgtype)
                    value = _values(_get(msg, dec.path), dec.kind)
                    if dec.twist_path is not None:
                        tw = _get(msg, dec.twist_path)
                        a, v = tw.angular, tw.linear
                        value += [a.x, a.y, a.z, v.x, v.y, v.z]
                    stamp = _stamp(msg, record_ns, time)
                except Exception as exc:
                    raise BagError(
                        f"{name}: topic {conn.topic}: cannot decode message {counts[conn.topic]} "
                        f"({_one_line(exc)})"
                    ) from None
                streams[conn.topic][0].append(stamp)
                streams[conn.topic][1].append(value)
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{name}: cannot read the bag ({_one_line(exc)})") from None
    finally:
        reader.close()
    return _build_log(p, streams, pose_topic, wrench_topic, inertia_topic, torque_about)


def _values(payload: Any, kind: str) -> list[float]:
    if kind == "pose":
        pos, q = payload.position, payload.orientation
        return [pos.x, pos.y, pos.z, q.w, q.x, q.y, q.z]
    if kind == "wrench":
        tq, f = payload.torque, payload.force
        return [tq.x, tq.y, tq.z, f.x, f.y, f.z]
    c = payload.com
    return [payload.m, c.x, c.y, c.z]


def _build_log(
    p: Path,
    streams: dict[str, tuple[list[int], list[list[float]]]],
    pose_topic: str,
    wrench_topic: str,
    inertia_topic: str | None,
    torque_about: str | Sequence[float],
) -> RobotLog:
    name = p.name
    for topic in (pose_topic, wrench_topic):
        if not streams[topic][0]:
            raise BagError(f"{name}: topic {topic} has no messages")
    pose_ns = np.array(streams[pose_topic][0], dtype=np.int64)
    cmd_ns = np.array(streams[wrench_topic][0], dtype=np.int64)
    origin = int(min(pose_ns.min(), cmd_ns.min()))
    t = (pose_ns - origin) / 1e9
    tc = (cmd_ns - origin) / 1e9
    wrenches = np.array(streams[wrench_topic][1], dtype=float)
    notes: list[str] = []
    if inertia_topic is not None:
        in_ns = np.array(streams[inertia_topic][0], dtype=np.int64)
        if in_ns.size == 0:
            raise BagError(f"{name}: --inertia-topic {inertia_topic} has no messages")
        order = np.argsort(in_ns, kind="stable")
        com = np.array(streams[inertia_topic][1], dtype=float)[order, 1:4]
        idx = np.maximum(np.searchsorted(in_ns[order], cmd_ns, side="right") - 1, 0)
        if len({tuple(c) for c in com}) > 1:
            notes.append(
                f"the configured CoM on {inertia_topic} changed during the bag; each command uses "
                "the one in effect at its stamp"
            )
        wrenches = torque_about_B(wrenches, com[idx])
    elif not isinstance(torque_about, str):
        wrenches = torque_about_B(wrenches, torque_about)

    def where(topic: str) -> Callable[[int], str]:
        return lambda i: f"{name}: topic {topic}, message {i + 1}"

    pose_values = np.array(streams[pose_topic][1], dtype=float)
    try:
        return assemble_log(
            t,
            pose_values[:, :7],
            pose_values[:, 7:13] if pose_values.shape[1] == 13 else None,
            None,
            command_t=tc,
            command_wrenches=wrenches,
            source=os.fspath(p),
            t0=origin / 1e9,
            t0_ns=origin,
            where=where(pose_topic),
            command_where=where(wrench_topic),
            warnings=notes,
        )
    except ValueError as exc:
        raise BagError(str(exc)) from None


_NUMERIC = ("int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32", "float64")
#: ROS primitive → numpy scalar type (arrays of these are numpy arrays in rosbags' messages).
_NUMPY_BASE: dict[str, Any] = {
    **{name: np.dtype(name).type for name in _NUMERIC},
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
}


def _default(store: Any, typename: str) -> Any:
    """A message of ``typename`` with every field zero / empty."""
    _, fields = store.fielddefs[typename]
    kwargs: dict[str, Any] = {}
    for fname, (nodetype, details) in fields:
        kwargs[fname] = _default_field(store, int(nodetype), details)
    return store.types[typename](**kwargs)


def _default_field(store: Any, nodetype: int, details: Any) -> Any:
    if nodetype == 1:  # BASE
        base = details[0]
        return "" if base == "string" else (False if base == "bool" else _NUMPY_BASE[base](0).item())
    if nodetype == 2:  # NAME
        return _default(store, details)
    (sub_type, sub_details), length = details
    n = length if nodetype == 3 else 0  # ARRAY of fixed length, SEQUENCE empty
    if int(sub_type) == 1 and sub_details[0] in _NUMPY_BASE:
        return np.zeros(n, dtype=_NUMPY_BASE[sub_details[0]])
    return [_default_field(store, int(sub_type), sub_details) for _ in range(n)]


#: Message types :func:`write_bag` can write, with the path of the payload in them.
POSE_TYPES = {
    "ff_msgs/msg/EkfState": ("pose",),
    "geometry_msgs/msg/PoseStamped": ("pose",),
    "geometry_msgs/msg/PoseWithCovarianceStamped": ("pose", "pose"),
    "nav_msgs/msg/Odometry": ("pose", "pose"),
}
WRENCH_TYPES = {"ff_msgs/msg/FamCommand": ("wrench",), "geometry_msgs/msg/WrenchStamped": ("wrench",)}
#: ``storage`` of :func:`write_bag`.
STORAGES = ("ros1", "sqlite3", "mcap")


def _stamped(store: Any, typename: str, path: tuple[str, ...], ns: int, payload: Any) -> Any:
    msg = _default(store, typename)
    msg.header.stamp = store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    obj = msg
    for field in path[:-1]:
        obj = getattr(obj, field)
    setattr(obj, path[-1], payload)
    return msg


def write_bag(
    path: str | os.PathLike[str],
    log: RobotLog,
    *,
    storage: str = "ros1",
    pose_topic: str = ASTROBEE_POSE_TOPIC,
    pose_type: str = "ff_msgs/msg/EkfState",
    wrench_topic: str = ASTROBEE_WRENCH_TOPIC,
    wrench_type: str = "ff_msgs/msg/FamCommand",
    configured_com: ArrayLike | None = None,
    mass: float = 1.0,
    inertia_topic: str = ASTROBEE_INERTIA_TOPIC,
    embed_definitions: bool = True,
    t0_ns: int | None = None,
    record_delay_ns: int = 0,
) -> None:
    """Write a log as a bag with the streams a robot records (pose and command topics).

    ``storage``: ``"ros1"`` (a ``.bag`` file), ``"sqlite3"`` or ``"mcap"`` (ROS 2 bag directories).
    Pose times are ``log.t``, command times ``log.command_t`` (a synchronous log: ``log.t``), each
    shifted by ``t0_ns`` (default ``log.t0_ns``) and rounded to integer nanoseconds; the record
    time is the header stamp plus ``record_delay_ns``.  With ``configured_com`` (x, y, z) [m] the
    torque is written about that point, as Astrobee's force allocation does (``τ_c0 = τ_B − c0 × F``),
    and one ``geometry_msgs/InertiaStamped`` (``mass``, the CoM) is written on ``inertia_topic``.
    ``embed_definitions=False`` writes a ROS 2 bag without message definitions (as before Iron).
    ``log.twists`` are written into ``nav_msgs/Odometry`` poses (``twist.twist``).
    """
    if storage not in STORAGES:
        raise ValueError(f"storage: expected one of {', '.join(STORAGES)}, got {storage!r}")
    if pose_type not in POSE_TYPES:
        raise ValueError(f"pose_type: expected one of {', '.join(POSE_TYPES)}, got {pose_type!r}")
    if wrench_type not in WRENCH_TYPES:
        raise ValueError(f"wrench_type: expected one of {', '.join(WRENCH_TYPES)}, got {wrench_type!r}")
    rb = _rosbags()
    ros1 = storage == "ros1"
    store = rb.typesys.get_typestore(rb.typesys.Stores.ROS1_NOETIC if ros1 else rb.typesys.Stores.ROS2_HUMBLE)
    store.register(_shipped_types(rb))
    T = store.types
    base_ns = log.t0_ns if t0_ns is None else int(t0_ns)
    cmd_t = log.t if log.command_t is None else log.command_t
    cmd_w = log.wrenches if log.command_wrenches is None else log.command_wrenches
    if configured_com is not None:
        c0 = np.asarray(configured_com, dtype=float)
        cmd_w = np.array(cmd_w, dtype=float)
        cmd_w[:, :3] -= np.cross(c0, cmd_w[:, 3:6])
    records: list[tuple[int, int, str, Any]] = []  # (record ns, order, topic, message)

    def vec(x: ArrayLike) -> Any:
        x = np.asarray(x, dtype=float)
        return T["geometry_msgs/msg/Vector3"](x=float(x[0]), y=float(x[1]), z=float(x[2]))

    for k, tk in enumerate(log.t):
        p = log.poses[k]
        pose = T[_POSE_T](
            position=T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=float(p[4]), y=float(p[5]), z=float(p[6]), w=float(p[3])
            ),
        )
        ns = base_ns + round(float(tk) * 1e9)
        msg = _stamped(store, pose_type, POSE_TYPES[pose_type], ns, pose)
        if log.twists is not None and pose_type == "nav_msgs/msg/Odometry":
            msg.twist.twist = T["geometry_msgs/msg/Twist"](
                linear=vec(log.twists[k, 3:]), angular=vec(log.twists[k, :3])
            )
        records.append((ns + record_delay_ns, 1, pose_topic, msg))
    for k, tk in enumerate(cmd_t):
        w = cmd_w[k]
        wrench = T[_WRENCH_T](torque=vec(w[:3]), force=vec(w[3:]))
        ns = base_ns + round(float(tk) * 1e9)
        records.append(
            (
                ns + record_delay_ns,
                2,
                wrench_topic,
                _stamped(store, wrench_type, WRENCH_TYPES[wrench_type], ns, wrench),
            )
        )
    types = {pose_topic: pose_type, wrench_topic: wrench_type}
    if configured_com is not None:
        inertia = _default(store, _INERTIA_T)
        inertia.m, inertia.com = float(mass), vec(configured_com)
        first = min(r[0] for r in records)
        records.append(
            (
                first,
                0,
                inertia_topic,
                _stamped(store, "geometry_msgs/msg/InertiaStamped", ("inertia",), first, inertia),
            )
        )
        types[inertia_topic] = "geometry_msgs/msg/InertiaStamped"
    if min(r[0] for r in records) < 0:
        raise ValueError(
            f"t0_ns: the stamps t0_ns + t must be non-negative nanoseconds, got t0_ns = {base_ns} with "
            f"t from {float(min(log.t[0], cmd_t[0]))!r} s"
        )
    records.sort(key=lambda r: (r[0], r[1]))
    _write_records(rb, Path(path), storage, store, types, records, embed_definitions)


def _write_records(
    rb: Any,
    path: Path,
    storage: str,
    store: Any,
    types: dict[str, str],
    records: list[tuple[int, int, str, Any]],
    embed: bool,
) -> None:
    if storage == "ros1":
        writer = rb.rosbag1.Writer(path)
        writer.open()
        conns = {t: writer.add_connection(t, typ, typestore=store) for t, typ in types.items()}
        for ns, _, topic, msg in records:
            writer.write(conns[topic], ns, store.serialize_ros1(msg, types[topic]))
        writer.close()
        return
    plugin = rb.rosbag2.StoragePlugin.MCAP if storage == "mcap" else rb.rosbag2.StoragePlugin.SQLITE3
    writer = rb.rosbag2.Writer(path, version=9, storage_plugin=plugin)
    writer.open()
    conns = {}
    for t, typ in types.items():
        if embed:
            conns[t] = writer.add_connection(t, typ, typestore=store)
        else:
            conns[t] = writer.add_connection(t, typ, msgdef="", rihs01=store.hash_rihs01(typ))
    for ns, _, topic, msg in records:
        writer.write(conns[topic], ns, store.serialize_cdr(msg, types[topic]))
    writer.close()
