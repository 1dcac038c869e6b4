"""ROS 1 / ROS 2 bags as robot logs (docs/contracts.md#robot-logs): round trips through the rosbags
writers, message types recognised by field, Astrobee defaults, the torque about a configured CoM,
and every bad-input rule."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from adaptive.bags import (
    ASTROBEE_INERTIA_TOPIC,
    ASTROBEE_POSE_TOPIC,
    ASTROBEE_WRENCH_TOPIC,
    BagError,
    bag_topics,
    is_bag,
    read_bag,
    torque_about_B,
    write_bag,
)
from adaptive.logs import RobotLog, validate_log_arrays
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state, simulate
from freeflyer_env.state import log_from_states

H = 0.05
T0_NS = 1_700_000_000_123_456_789
COM = np.array([0.012, -0.02, 0.031])


@pytest.fixture(scope="module")
def sim_log() -> RobotLog:
    n = 60
    W = paper_excitation(n, H, PAPER_MAIN)
    return log_from_states(simulate(initial_state(), PAPER_MAIN, W, H), W, H)


def _bag_path(tmp_path: Path, storage: str, name: str = "run") -> Path:
    return tmp_path / (f"{name}.bag" if storage == "ros1" else f"{name}_{storage}")


def _assert_same_motion(bag: RobotLog, log: RobotLog) -> None:
    assert not bag.synchronous
    np.testing.assert_allclose(bag.t, log.t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(bag.poses, log.poses, rtol=0, atol=1e-15)
    assert bag.command_t is not None and bag.command_wrenches is not None
    ref_t = log.t if log.command_t is None else log.command_t
    ref_w = log.wrenches if log.command_wrenches is None else log.command_wrenches
    np.testing.assert_allclose(bag.command_t, ref_t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(bag.command_wrenches, ref_w, rtol=0, atol=1e-14)


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_astrobee_bag_round_trip_with_the_torque_about_the_configured_com(tmp_path, sim_log, storage):
    path = _bag_path(tmp_path, storage)
    write_bag(path, sim_log, storage=storage, t0_ns=T0_NS, configured_com=COM, mass=9.6)
    assert is_bag(path)
    assert [t for t, _, _ in bag_topics(path)] == sorted(
        [ASTROBEE_POSE_TOPIC, ASTROBEE_WRENCH_TOPIC, ASTROBEE_INERTIA_TOPIC]
    )
    bag = read_bag(path)  # defaults: the Astrobee topics, torque about the configured CoM
    _assert_same_motion(bag, sim_log)
    # the Astrobee command topic alone sets the torque default (here with the pose topic given)
    _assert_same_motion(read_bag(path, pose_topic=ASTROBEE_POSE_TOPIC), sim_log)
    assert bag.t0_ns == T0_NS and bag.t0 == T0_NS / 1e9
    assert bag.h == pytest.approx(H, rel=1e-12) and bag.uniform and bag.gaps == ()
    # the torque as logged (about c0) is not the torque about B
    raw = read_bag(path, torque_about="B")
    assert np.abs(raw.command_wrenches[:, :3] - sim_log.wrenches[:, :3]).max() > 1e-3
    np.testing.assert_allclose(torque_about_B(raw.command_wrenches, COM), bag.command_wrenches, atol=1e-15)
    np.testing.assert_allclose(read_bag(path, torque_about=tuple(COM)).command_wrenches, bag.command_wrenches)
    if storage != "ros1":  # the storage file alone (a bare .mcap / .db3) reads the same
        (bare,) = path.glob("*.mcap" if storage == "mcap" else "*.db3")
        assert is_bag(bare)
        _assert_same_motion(read_bag(bare), sim_log)


@pytest.mark.parametrize(
    "pose_type",
    [
        "geometry_msgs/msg/PoseStamped",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "nav_msgs/msg/Odometry",
        "ff_msgs/msg/EkfState",
    ],
)
@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_generic_bag_topics_found_by_field(tmp_path, sim_log, pose_type, storage):
    path = _bag_path(tmp_path, storage)
    write_bag(
        path,
        sim_log,
        storage=storage,
        pose_topic="/robot/pose",
        pose_type=pose_type,
        wrench_topic="/robot/wrench",
        wrench_type="geometry_msgs/msg/WrenchStamped",
        t0_ns=T0_NS,
    )
    bag = read_bag(path)  # the only pose topic and the only wrench topic; torque about B
    _assert_same_motion(bag, sim_log)


def test_ros2_bag_without_definitions_uses_the_shipped_ff_msgs(tmp_path, sim_log):
    path = tmp_path / "old_ros2"
    write_bag(path, sim_log, storage="sqlite3", embed_definitions=False, configured_com=COM)
    _assert_same_motion(read_bag(path), sim_log)


def _add_broken_topic(path: Path, storage: str) -> None:
    """Rewrite a bag with an extra topic whose embedded definition no parser accepts."""
    import rosbags.rosbag1 as rosbag1
    import rosbags.rosbag2 as rosbag2

    broken = "int32 count\nfloat64[ values\n"  # an unterminated array bound: the parser rejects it
    src = path.with_name(path.name + "_src")
    path.rename(src)
    if storage == "ros1":
        with rosbag1.Reader(src) as reader, rosbag1.Writer(path) as writer:
            conns = {
                c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
                for c in reader.connections
            }
            bad = writer.add_connection(
                "/gs/data", "ff_msgs/msg/GuestScienceData", msgdef=broken, md5sum="0" * 32
            )
            first = True
            for conn, ns, raw in reader.messages():
                writer.write(conns[conn.id], ns, raw)
                if first:
                    writer.write(bad, ns, b"\x01\x02\x03")
                    first = False
        return
    plugin = rosbag2.StoragePlugin.MCAP if storage == "mcap" else rosbag2.StoragePlugin.SQLITE3
    with rosbag2.Reader(src) as reader, rosbag2.Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {
            c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest)
            for c in reader.connections
        }
        bad = writer.add_connection(
            "/gs/data", "ff_msgs/msg/GuestScienceData", msgdef=broken, rihs01="RIHS01_00"
        )
        first = True
        for conn, ns, raw in reader.messages():
            writer.write(conns[conn.id], ns, raw)
            if first:
                writer.write(bad, ns, b"\x01\x02\x03")
                first = False


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_a_broken_topic_that_is_not_needed_is_ignored(tmp_path, sim_log, storage):
    path = _bag_path(tmp_path, storage)
    write_bag(path, sim_log, storage=storage, configured_com=COM)
    _add_broken_topic(path, storage)
    assert "/gs/data" in [t for t, _, _ in bag_topics(path)]
    _assert_same_motion(read_bag(path), sim_log)
    # ... also when the topics are discovered by field (the broken one is no candidate)
    _assert_same_motion(read_bag(path, torque_about=tuple(COM)), sim_log)
    # ... but a needed topic with a broken definition is one line naming it
    with pytest.raises(BagError, match=r"topic /gs/data \(ff_msgs/msg/GuestScienceData\): cannot decode its"):
        read_bag(path, pose_topic="/gs/data", wrench_topic=ASTROBEE_WRENCH_TOPIC, torque_about="B")


def test_generic_discovery_skips_a_broken_topic(tmp_path, sim_log):
    path = tmp_path / "generic.bag"
    write_bag(
        path,
        sim_log,
        pose_topic="/pose",
        pose_type="geometry_msgs/msg/PoseStamped",
        wrench_topic="/wrench",
        wrench_type="geometry_msgs/msg/WrenchStamped",
    )
    _add_broken_topic(path, "ros1")
    _assert_same_motion(read_bag(path), sim_log)


def _async_log(sim_log: RobotLog, seed: int = 0) -> RobotLog:
    """The simulated motion with 10 % jittered pose stamps and commands half a step later."""
    rng = np.random.default_rng(seed)
    t = sim_log.t + rng.uniform(-0.1, 0.1, sim_log.n_samples) * H
    return validate_log_arrays(
        t, sim_log.poses, None, command_t=sim_log.t + H / 2, command_wrenches=sim_log.wrenches
    )


@pytest.mark.parametrize("storage", ["ros1", "sqlite3"])
def test_asynchronous_jittered_streams_round_trip(tmp_path, sim_log, storage):
    alog = _async_log(sim_log)
    path = _bag_path(tmp_path, storage)
    write_bag(path, alog, storage=storage, t0_ns=T0_NS, configured_com=COM)
    bag = read_bag(path)
    # the origin is the earlier stream's first stamp: here the first pose
    np.testing.assert_allclose(bag.t + (bag.t0_ns - T0_NS) / 1e9, alog.t, atol=1e-9)
    np.testing.assert_allclose(bag.command_t + (bag.t0_ns - T0_NS) / 1e9, alog.command_t, atol=1e-9)
    assert not bag.uniform and bag.h == pytest.approx(float(np.median(np.diff(bag.t))))
    np.testing.assert_allclose(bag.command_wrenches, alog.command_wrenches, rtol=0, atol=1e-14)
    assert np.isnan(bag.wrenches[0]).all() == (bag.t[0] < bag.command_t[0])


def test_record_time_and_header_time(tmp_path, sim_log):
    path = tmp_path / "late.bag"
    write_bag(path, sim_log, t0_ns=T0_NS, record_delay_ns=3_000_000)
    header, record = read_bag(path, torque_about="B"), read_bag(path, torque_about="B", time="record")
    assert record.t0_ns - header.t0_ns == 3_000_000
    np.testing.assert_allclose(record.t, header.t, atol=1e-15)
    with pytest.raises(BagError, match="time: expected one of header, record"):
        read_bag(path, time="wall")


def test_time_going_backwards_and_duplicates(tmp_path, sim_log):
    t = np.r_[sim_log.t[:10], sim_log.t[9], sim_log.t[10:]]  # one duplicated message on each stream
    idx = np.r_[np.arange(10), 9, np.arange(10, sim_log.n_samples)]
    dup = RobotLog(t, sim_log.poses[idx], sim_log.wrenches[idx], None, H)
    path = tmp_path / "dup.bag"
    write_bag(path, dup, configured_com=COM)
    bag = read_bag(path)
    assert bag.n_samples == sim_log.n_samples
    assert "dropped 1 exact duplicate pose sample(s)" in bag.warnings
    assert "dropped 1 exact duplicate command(s)" in bag.warnings
    # header stamps out of order (messages 3 and 4 of the pose topic swapped), record times in order
    ts = _typestore()
    out = tmp_path / "back.bag"
    k = 0

    def swap(conn, msg):
        nonlocal k
        if conn.topic == ASTROBEE_POSE_TOPIC:
            k += 1
            if k == 4:  # t = 0.15 s -> 0.05 s, before message 3 (0.10 s); the bag's clock starts at 0
                msg.header.stamp.nanosec -= 2 * round(H * 1e9)
        return msg

    _rewrite(path, out, ts, swap)
    with pytest.raises(BagError, match=r"topic /gnc/ekf, message 4, column 't': time goes backwards"):
        read_bag(out)


def _rewrite(src: Path, out: Path, ts, change) -> None:
    """Copy a ROS 1 bag, passing every message through ``change(conn, msg)``."""
    import rosbags.rosbag1 as rosbag1

    with rosbag1.Reader(src) as reader, rosbag1.Writer(out) as writer:
        conns = {
            c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            for c in reader.connections
        }
        for conn, ns, raw in reader.messages():
            msg = change(conn, ts.deserialize_ros1(raw, conn.msgtype))
            writer.write(conns[conn.id], ns, ts.serialize_ros1(msg, conn.msgtype))


def test_bad_bags_are_one_line_errors(tmp_path, sim_log):
    path = tmp_path / "run.bag"
    write_bag(path, sim_log, configured_com=COM)
    with pytest.raises(BagError, match=r"--pose-topic /nope: no such topic; the bag has /gnc/ctl/command \("):
        read_bag(path, pose_topic="/nope", wrench_topic=ASTROBEE_WRENCH_TOPIC)
    with pytest.raises(BagError, match=r"--wrench-topic /gnc/ekf \(ff_msgs/msg/EkfState\) carries no wrench"):
        read_bag(path, pose_topic=ASTROBEE_POSE_TOPIC, wrench_topic=ASTROBEE_POSE_TOPIC)
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 50)
    with pytest.raises(BagError, match=r"garbage\.bag: cannot read the bag"):
        read_bag(garbage)
    with pytest.raises(FileNotFoundError):
        read_bag(tmp_path / "missing.bag")
    no_com = tmp_path / "no_com.bag"
    write_bag(no_com, sim_log)
    with pytest.raises(BagError, match="needs an inertia topic"):
        read_bag(no_com)
    assert read_bag(no_com, torque_about="B").n_samples == sim_log.n_samples
    with pytest.raises(BagError, match="torque_about: expected B, configured-com or a point"):
        read_bag(no_com, torque_about="about-c")


def test_ambiguous_or_missing_streams_list_the_candidates(tmp_path, sim_log):
    a = tmp_path / "a.bag"
    write_bag(
        a,
        sim_log,
        pose_topic="/p",
        pose_type="geometry_msgs/msg/PoseStamped",
        wrench_topic="/w",
        wrench_type="geometry_msgs/msg/WrenchStamped",
    )
    _add_extra_pose_topic(a)
    with pytest.raises(BagError, match=r"2 pose topics \(/p, /p2\); choose one with --pose-topic"):
        read_bag(a)
    assert read_bag(a, pose_topic="/p2").n_samples == sim_log.n_samples
    with pytest.raises(BagError, match=r"no pose-carrying topic; the bag has /w \(geometry_msgs"):
        _only_wrench(tmp_path, sim_log)


def _add_extra_pose_topic(path: Path) -> None:
    import rosbags.rosbag1 as rosbag1

    src = path.with_name("src_" + path.name)
    path.rename(src)
    with rosbag1.Reader(src) as reader, rosbag1.Writer(path) as writer:
        conns = {
            c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            for c in reader.connections
        }
        pose = next(c for c in reader.connections if c.topic == "/p")
        extra = writer.add_connection("/p2", pose.msgtype, msgdef=pose.msgdef.data, md5sum=pose.digest)
        for conn, ns, raw in reader.messages():
            writer.write(conns[conn.id], ns, raw)
            if conn.topic == "/p":
                writer.write(extra, ns, raw)


def _only_wrench(tmp_path: Path, sim_log: RobotLog) -> None:
    """A bag with a wrench topic and no pose topic."""
    import rosbags.rosbag1 as rosbag1

    src = tmp_path / "full.bag"
    write_bag(
        src,
        sim_log,
        pose_topic="/p",
        pose_type="geometry_msgs/msg/PoseStamped",
        wrench_topic="/w",
        wrench_type="geometry_msgs/msg/WrenchStamped",
    )
    path = tmp_path / "only_w.bag"
    with rosbag1.Reader(src) as reader, rosbag1.Writer(path) as writer:
        w = next(c for c in reader.connections if c.topic == "/w")
        conn = writer.add_connection("/w", w.msgtype, msgdef=w.msgdef.data, md5sum=w.digest)
        for _, ns, raw in reader.messages(connections=[w]):
            writer.write(conn, ns, raw)
    read_bag(path)


def test_streams_that_do_not_overlap(tmp_path, sim_log):
    path = tmp_path / "late.bag"
    log = RobotLog(sim_log.t, sim_log.poses, sim_log.wrenches, None, H)
    write_bag(path, log, configured_com=COM, t0_ns=T0_NS)
    # shift the command stream by rewriting the bag with a later clock for it
    import rosbags.rosbag1 as rosbag1

    out = tmp_path / "shifted.bag"
    ts = _typestore()
    with rosbag1.Reader(path) as reader, rosbag1.Writer(out) as writer:
        conns = {
            c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            for c in reader.connections
        }
        for conn, ns, raw in reader.messages():
            if conn.topic == ASTROBEE_WRENCH_TOPIC:
                msg = ts.deserialize_ros1(raw, conn.msgtype)
                msg.header.stamp.sec += 3600
                raw = ts.serialize_ros1(msg, conn.msgtype)
            writer.write(conns[conn.id], ns, raw)
    with pytest.raises(BagError, match="streams do not overlap in time"):
        read_bag(out)


def _typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from adaptive.msgs import SHIPPED_DEFINITIONS

    ts = get_typestore(Stores.ROS1_NOETIC)
    for name, text in SHIPPED_DEFINITIONS.items():
        ts.register(get_types_from_msg(text, name))
    return ts


def test_missing_extra_is_a_clear_error(tmp_path, sim_log, monkeypatch):
    path = tmp_path / "run.bag"
    write_bag(path, sim_log, configured_com=COM)
    for mod in [m for m in sys.modules if m == "rosbags" or m.startswith("rosbags.")]:
        monkeypatch.setitem(sys.modules, mod, None)
    monkeypatch.setitem(sys.modules, "rosbags", None)
    with pytest.raises(BagError, match=r"pip install 'freeflyer\[ros\]'"):
        read_bag(path)


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_the_same_asynchronous_log_as_csv_and_as_bag(tmp_path, sim_log, storage):
    from adaptive.logs import read_log_csv, write_async_log_csv

    alog = _async_log(sim_log, seed=3)
    keep = np.ones(alog.n_samples, dtype=bool)
    keep[[7, 8, 9, 30]] = False  # lost poses: one 4 h outage and one single loss
    alog = validate_log_arrays(
        alog.t[keep], alog.poses[keep], None, command_t=alog.command_t, command_wrenches=alog.command_wrenches
    )
    csv_path, bag_path = tmp_path / "a.csv", _bag_path(tmp_path, storage)
    write_async_log_csv(csv_path, alog.t, alog.poses, alog.command_t, alog.command_wrenches)
    write_bag(
        bag_path,
        alog,
        storage=storage,
        pose_topic="/p",
        pose_type="nav_msgs/msg/Odometry",
        wrench_topic="/w",
        wrench_type="geometry_msgs/msg/WrenchStamped",
        t0_ns=T0_NS,
    )
    a, b = read_log_csv(csv_path), read_bag(bag_path)
    np.testing.assert_allclose(b.t, a.t, rtol=0, atol=1e-9)  # the bag's stamps are integer ns
    np.testing.assert_allclose(b.command_t, a.command_t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.poses, a.poses, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(b.command_wrenches, a.command_wrenches)
    assert len(a.gaps) == len(b.gaps) == 1 and a.gaps[0] == pytest.approx(b.gaps[0], abs=1e-9)


def test_undecodable_messages_and_unknown_types(tmp_path, sim_log):
    import rosbags.rosbag1 as rosbag1
    import rosbags.rosbag2 as rosbag2

    path = tmp_path / "run.bag"
    write_bag(path, sim_log, configured_com=COM)
    out = tmp_path / "cut.bag"
    with rosbag1.Reader(path) as reader, rosbag1.Writer(out) as writer:
        conns = {
            c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            for c in reader.connections
        }
        for conn, ns, raw in reader.messages():
            writer.write(conns[conn.id], ns, raw[:20] if conn.topic == ASTROBEE_POSE_TOPIC else raw)
    with pytest.raises(BagError, match=r"cut\.bag: topic /gnc/ekf: cannot decode message 1"):
        read_bag(out)
    # a ROS 2 bag without definitions of a type that is neither standard nor shipped
    odd = tmp_path / "odd_ros2"
    with rosbag2.Writer(odd, version=9) as writer:
        c = writer.add_connection("/pose", "my_msgs/msg/Odd", msgdef="", rihs01="RIHS01_00")
        writer.write(c, 1, b"\x00\x01\x00\x00")
        w = writer.add_connection("/w", "my_msgs/msg/Odd", msgdef="", rihs01="RIHS01_00")
        writer.write(w, 2, b"\x00\x01\x00\x00")
    with pytest.raises(
        BagError, match=r"topic /pose \(my_msgs/msg/Odd\): the bag has no definition of this type"
    ):
        read_bag(odd, pose_topic="/pose", wrench_topic="/w")
    with pytest.raises(BagError, match="no pose-carrying topic; the bag has /pose"):
        read_bag(odd)


def test_odometry_twists_round_trip(tmp_path, sim_log):
    path = tmp_path / "odom_mcap"
    write_bag(
        path,
        sim_log,
        storage="mcap",
        pose_topic="/odom",
        pose_type="nav_msgs/msg/Odometry",
        wrench_topic="/w",
        wrench_type="geometry_msgs/msg/WrenchStamped",
    )
    bag = read_bag(path)
    np.testing.assert_array_equal(bag.twists, sim_log.twists)
    _assert_same_motion(bag, sim_log)
    path2 = tmp_path / "pose.bag"
    write_bag(
        path2,
        sim_log,
        pose_topic="/p",
        pose_type="geometry_msgs/msg/PoseStamped",
        wrench_topic="/w",
        wrench_type="geometry_msgs/msg/WrenchStamped",
    )
    assert read_bag(path2).twists is None
