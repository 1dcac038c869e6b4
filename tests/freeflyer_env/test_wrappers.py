"""Fly, log, estimate: freeflyer_env.timed.simulate_at (states at any stamps) and the
RecordRobotLog wrapper (an episode as the log a robot records, with timing defects), read back by
adaptive.logs / adaptive.bags and estimated by freeflyer-estimate (adaptive.cli.main)."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from adaptive.cli import main as cli_main
from adaptive.inertia import InertialParameters, group_errors
from adaptive.logs import read_log_csv
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation
from freeflyer_env import ENV_IDS
from freeflyer_env.dynamics import RigidBodyModel, initial_state, integrate_interval, simulate
from freeflyer_env.state import pose_from_state, state_from_pose_twist, twist_from_state
from freeflyer_env.timed import simulate_at, state_after
from freeflyer_env.wrappers import MAX_JITTER, RecordRobotLog

H = 0.05
#: Bags need the optional extra 'ros' (rosbags; installed by make test).
needs_ros = pytest.mark.skipif(importlib.util.find_spec("rosbags") is None, reason="needs the 'ros' extra")


def excitation(n: int) -> np.ndarray:
    return paper_excitation(n, H)


# ------------------------------------------------------------------------------ simulate_at
def test_simulate_at_uniform_stamps_equal_simulate() -> None:
    n = 200
    W = excitation(n)
    t = np.arange(n + 1) * H
    x0 = initial_state()
    ref = simulate(x0, PAPER_MAIN, W, H)
    got = simulate_at(PAPER_MAIN, x0, t[:-1], W, t)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_simulate_at_sample_inside_a_held_interval() -> None:
    """A stamp inside a held interval is that sub-interval integrated; before the first command
    the wrench is zero; a sample before the first command is the free flight to it."""
    model = RigidBodyModel.from_params(PAPER_MAIN)
    W = excitation(3)
    x0 = state_from_pose_twist([0.1, 0, 0, 1, 0, 0, 0], [0.02, -0.01, 0.03, 0.01, 0, 0])
    got = simulate_at(model, x0, [0.0, H, 2 * H], W, [0.4 * H, 1.3 * H, 3.0 * H])
    x1 = integrate_interval(x0, model, W[0], H)
    np.testing.assert_allclose(got[0], integrate_interval(x0, model, W[0], 0.4 * H), atol=1e-13)
    np.testing.assert_allclose(got[1], integrate_interval(x1, model, W[1], 0.3 * H), atol=1e-12)
    x2 = integrate_interval(x1, model, W[1], H)
    np.testing.assert_allclose(got[2], integrate_interval(x2, model, W[2], H), atol=1e-12)
    free = simulate_at(model, x0, [H], W[:1], [0.0, 0.5 * H, 2 * H])
    np.testing.assert_array_equal(free[0], x0)
    np.testing.assert_allclose(free[1], integrate_interval(x0, model, np.zeros(6), 0.5 * H), atol=1e-13)
    assert state_after(x0, model, W[0], 0.0) is x0


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([0.0, 0.1], np.zeros((2, 6)), [0.1, 0.1]), "sample_t"),
        (([0.1, 0.0], np.zeros((2, 6)), [0.1]), "command_t"),
        (([0.0], np.zeros((2, 6)), [0.1]), "command_wrenches"),
        (([0.0], np.zeros((1, 6)), [np.nan]), "sample_t"),
        (([], np.zeros((0, 6)), [0.1]), "command_t"),
    ],
)
def test_simulate_at_bad_input(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        simulate_at(PAPER_MAIN, initial_state(), *args)
    with pytest.raises(ValueError, match="t_start"):
        simulate_at(PAPER_MAIN, initial_state(), [0.0], np.zeros((1, 6)), [0.1], t_start=0.2)
    with pytest.raises(ValueError, match="state0"):
        simulate_at(PAPER_MAIN, np.zeros(7), [0.0], np.zeros((1, 6)), [0.1])


# ------------------------------------------------------------------------------ recording
def unit(poses: np.ndarray) -> np.ndarray:
    """Poses with the quaternions renormalised as the log readers do (the files hold them as measured)."""
    out = poses.copy()
    out[:, 3:7] /= np.linalg.norm(poses[:, 3:7], axis=1)[:, None]
    return out


def make_env(**kw) -> gym.Env:
    return gym.make(
        "FreeFlyer-v0", max_position_error=float("inf"), max_episode_steps=kw.pop("steps", 200), **kw
    )


def fly(env: gym.Env, n: int, state: np.ndarray | None = None) -> dict:
    """Run one episode of the paper's excitation; return what the env itself reports."""
    limits = env.unwrapped.actuators.limits
    W = excitation(n)
    obs, info = env.reset(seed=3, options=None if state is None else {"state": state})
    out = {"obs": [obs], "time": [info["time"]], "cmd": [], "applied": [], "true": [info["pose_I"]]}
    out["x0"] = state_from_pose_twist(info["pose_I"], info["twist_B"])
    for k in range(n):
        obs, _, term, trunc, info = env.step(W[k] / limits)
        out["obs"].append(obs)
        out["time"].append(info["time"])
        out["cmd"].append(info["wrench_commanded_B"])
        out["applied"].append(info["wrench_B"])
        out["true"].append(info["pose_I"])
        if term or trunc:
            break
    return {k: np.array(v) if k != "x0" else v for k, v in out.items()}


def test_uniform_csv_equals_the_envs_trajectory(tmp_path: Path) -> None:
    """Noise free, no defects: the synchronous CSV read back is the env's observed poses and
    twists, its commanded wrenches and its times, bit for bit (the last pose has no command)."""
    rec = RecordRobotLog(make_env(), tmp_path / "ep.csv", twist=True)
    ref = fly(rec, 200)
    log = read_log_csv(tmp_path / "ep.csv")
    assert rec.written == [str(tmp_path / "ep.csv")] and log.synchronous
    np.testing.assert_array_equal(log.t, ref["time"][:-1])
    np.testing.assert_array_equal(log.poses, unit(ref["obs"][:-1, 0:7]))
    np.testing.assert_array_equal(log.twists, ref["obs"][:-1, 7:13])
    np.testing.assert_array_equal(log.wrenches, ref["cmd"])
    assert log.h == H and log.uniform and log.gaps == ()


@needs_ros
def test_uniform_merged_csv_and_bags_equal_the_envs_trajectory(tmp_path: Path) -> None:
    """Asynchronous formats keep the last pose; bags have integer-ns stamps (1 ns) and the ROS 1
    bag carries Astrobee's torque about the configured CoM, which the reader turns back into τ_B."""
    from adaptive.bags import read_bag

    env = make_env()
    a = RecordRobotLog(env, tmp_path / "ep.csv", fmt="merged-csv")
    b = RecordRobotLog(a, tmp_path / "ep.bag", fmt="ros1")
    c = RecordRobotLog(b, tmp_path / "ep2", fmt="ros2", bag_options={"t0_ns": 1_700_000_000_123_456_789})
    ref = fly(c, 200)
    logs = [read_log_csv(tmp_path / "ep.csv"), read_bag(tmp_path / "ep.bag"), read_bag(tmp_path / "ep2")]
    for i, log in enumerate(logs):
        assert not log.synchronous and log.gaps == ()
        tol = 0.0 if i == 0 else 1e-9
        np.testing.assert_allclose(log.t, ref["time"], rtol=0, atol=tol)
        np.testing.assert_allclose(log.command_t, ref["time"][:-1], rtol=0, atol=tol)
        np.testing.assert_allclose(log.poses, ref["obs"][:, 0:7], rtol=0, atol=1e-15)
        np.testing.assert_allclose(log.command_wrenches, ref["cmd"], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(logs[0].poses, unit(ref["obs"][:, 0:7]))
    assert logs[2].t0_ns == 1_700_000_000_123_456_789


def test_jitter_drop_outage_stamps_and_exact_poses(tmp_path: Path) -> None:
    """With jitter, drop and an outage the log has moved stamps (within ±MAX_JITTER steps, std
    near the requested one), lost samples and a gap over the outage; every pose is the true pose
    at its stamp (simulate_at from the env's start under its applied wrenches)."""
    n = 400
    rec = RecordRobotLog(
        make_env(steps=n),
        tmp_path / "j.csv",
        fmt="merged-csv",
        jitter=0.1,
        drop=0.05,
        outages=[(8.0, 9.0)],
        seed=1,
    )
    ref = fly(rec, n)
    log = read_log_csv(tmp_path / "j.csv")
    assert rec.log is not None  # the stamps and gaps the wrapper injected
    np.testing.assert_array_equal(log.t, rec.log.t)
    assert log.gaps == rec.log.gaps
    nominal = np.round(log.t / H)
    dev = log.t / H - nominal
    assert np.all(np.abs(dev) <= MAX_JITTER + 1e-9) and 0.07 < np.std(dev) < 0.13
    assert len(np.unique(nominal)) == len(nominal)
    assert 0.9 * 0.95 * (n - 20) < log.n_samples < 0.95 * (n - 20) * 1.1 + 2
    assert not np.any((log.t > 8.0) & (log.t < 9.0))
    assert any(a <= 8.0 and b >= 9.0 for a, b in log.gaps)
    truth = simulate_at(PAPER_MAIN, ref["x0"], ref["time"][:-1], ref["applied"], log.t, t_start=0.0)
    np.testing.assert_allclose(pose_from_state(truth)[:, :3], log.poses[:, :3], rtol=0, atol=1e-10)
    q_err = np.abs(np.abs(np.sum(pose_from_state(truth)[:, 3:] * log.poses[:, 3:], axis=1)) - 1.0)
    assert q_err.max() < 1e-12
    np.testing.assert_array_equal(log.command_wrenches, ref["cmd"])


def test_defects_are_reproducible_from_the_seed(tmp_path: Path) -> None:
    stamps = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        rec = RecordRobotLog(
            make_env(steps=100), tmp_path / f"{name}.csv", fmt="merged-csv", jitter=0.1, drop=0.1, seed=seed
        )
        fly(rec, 100)
        assert rec.log is not None
        stamps.append(rec.log.t)
    np.testing.assert_array_equal(stamps[0], stamps[1])
    assert stamps[0].shape != stamps[2].shape or not np.array_equal(stamps[0], stamps[2])


@needs_ros
def test_latency_offsets_the_pose_stream(tmp_path: Path) -> None:
    """latency: each pose is taken that long after its control boundary and stamped there, so the
    pose stream is the uniform grid shifted by the latency (poses exact at those instants)."""
    from adaptive.bags import read_bag

    rec = RecordRobotLog(make_env(), tmp_path / "l", fmt="ros2", latency=0.5 * H)
    ref = fly(rec, 200)
    log = read_bag(tmp_path / "l")
    stamps = (log.t0_ns + np.round(log.t * 1e9)).astype(np.int64)
    np.testing.assert_array_equal(stamps, 25_000_000 + 50_000_000 * np.arange(200))
    truth = simulate_at(PAPER_MAIN, ref["x0"], ref["time"][:-1], ref["applied"], (stamps * 1e-9), t_start=0.0)
    np.testing.assert_allclose(pose_from_state(truth)[:, :3], log.poses[:, :3], rtol=0, atol=1e-10)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_env_records_its_measured_pose(tmp_path: Path, env_id: str) -> None:
    """All the package's envs share the observation's first 13 entries (measured pose, twist) and
    the action mapping, so the wrapper records any of them (here: 20 steps, no defects)."""
    rec = RecordRobotLog(gym.make(env_id), tmp_path / "a.csv", fmt="merged-csv", twist=True)
    obs0, _ = rec.reset(seed=0)
    obs = [obs0]
    cmds = []
    for _ in range(20):
        o, _, term, trunc, info = rec.step(np.full(6, 0.2))
        obs.append(o)
        cmds.append(info["wrench_commanded_B"])
        if term or trunc:
            break
    rec.close()
    log = read_log_csv(tmp_path / "a.csv")
    O = np.array(obs)
    np.testing.assert_array_equal(log.poses, unit(O[:, 0:7]))
    np.testing.assert_array_equal(log.twists, O[:, 7:13])
    np.testing.assert_array_equal(log.command_wrenches, np.array(cmds))


def test_synchronous_drop_is_missing_rows(tmp_path: Path) -> None:
    rec = RecordRobotLog(make_env(), tmp_path / "m.csv", drop=0.05, seed=0)
    fly(rec, 200)
    log = read_log_csv(tmp_path / "m.csv")
    assert log.synchronous and len(log.gaps) > 0 and abs(log.h - H) < 1e-12  # the median step
    steps = np.diff(log.t) / H
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)


def test_sensor_noise_is_carried_to_jittered_samples(tmp_path: Path) -> None:
    """A jittered sample carries the measurement error of the observation it replaces: its pose
    minus the true pose at its stamp is the nominal observation's error (position in I, attitude in
    body axes)."""
    from adaptive.dualquat import quat_conjugate, quat_multiply

    env = make_env(position_noise_std=1e-3, attitude_noise_std=1e-3, angular_velocity_noise_std=1e-3)
    rec = RecordRobotLog(env, tmp_path / "n.csv", fmt="merged-csv", jitter=0.1, twist=True, seed=2)
    ref = fly(rec, 200)
    log = rec.log
    assert log is not None
    k = np.round(log.t / H).astype(int)
    truth = simulate_at(PAPER_MAIN, ref["x0"], ref["time"][:-1], ref["applied"], log.t, t_start=0.0)
    dp_log = log.poses[:, :3] - pose_from_state(truth)[:, :3]
    dp_obs = ref["obs"][k, :3] - ref["true"][k, :3]
    np.testing.assert_allclose(dp_log, dp_obs, rtol=0, atol=1e-10)
    for i in (3, 50, 150):
        dq_log = quat_multiply(quat_conjugate(pose_from_state(truth[i])[3:]), log.poses[i, 3:])
        dq_obs = quat_multiply(quat_conjugate(ref["true"][k[i], 3:]), ref["obs"][k[i], 3:7])
        np.testing.assert_allclose(dq_log * np.sign(dq_log[0]), dq_obs * np.sign(dq_obs[0]), atol=1e-10)
    assert np.std(log.twists[:, :3] - twist_from_state(truth)[:, :3]) > 5e-4


@needs_ros
def test_episodes_and_files(tmp_path: Path) -> None:
    """'{episode}' numbers the files; a reset mid-episode writes the unfinished one; close() writes
    the last; an existing bag is not overwritten."""
    rec = RecordRobotLog(make_env(), tmp_path / "e{episode}.csv")
    rec.reset(seed=0)
    for _ in range(10):
        rec.step(np.zeros(6))
    rec.reset(seed=1)
    for _ in range(5):
        rec.step(np.zeros(6))
    rec.close()
    assert rec.written == [str(tmp_path / "e0.csv"), str(tmp_path / "e1.csv")]
    assert read_log_csv(tmp_path / "e1.csv").n_samples == 5
    bag = RecordRobotLog(make_env(), tmp_path / "x.bag", fmt="ros1")
    (tmp_path / "x.bag").write_bytes(b"")
    bag.reset(seed=0)
    bag.step(np.zeros(6))
    with pytest.raises(FileExistsError, match="episode"):
        bag.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fmt": "json"}, "fmt"),
        ({"jitter": -0.1}, "jitter"),
        ({"jitter": float("nan")}, "jitter"),
        ({"drop": 1.0}, "drop"),
        ({"latency": "x"}, "latency"),
        ({"fmt": "csv", "jitter": 0.1}, "fmt"),
        ({"fmt": "csv", "latency": 0.01}, "fmt"),
        ({"fmt": "ros1", "twist": True}, "twist"),
        ({"fmt": "csv", "bag_options": {"storage": "mcap"}}, "bag_options"),
        ({"fmt": "merged-csv", "outages": [(2.0, 1.0)]}, "outages"),
        ({"fmt": "merged-csv", "outages": [3.0]}, "outages"),
    ],
)
def test_bad_arguments(tmp_path: Path, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RecordRobotLog(make_env(), tmp_path / "x.csv", **kwargs)


def test_jitter_needs_an_env_without_process_disturbance(tmp_path: Path) -> None:
    env = make_env(linear_accel_disturbance_std=1e-4)
    RecordRobotLog(env, tmp_path / "ok.csv")  # no jitter: the boundary states are the env's own
    with pytest.raises(ValueError, match="disturbance"):
        RecordRobotLog(env, tmp_path / "x.csv", fmt="merged-csv", jitter=0.1)
    with pytest.raises(ValueError, match="env"):
        RecordRobotLog(gym.make("CartPole-v1"), tmp_path / "x.csv")


# ------------------------------------------------------------------------------ fly, log, estimate
def estimate_errors(path: Path, *extra: str) -> tuple[np.ndarray, dict]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli_main([str(path), "--json", *extra]) == 0
    out = json.loads(buf.getvalue())
    g = group_errors(InertialParameters.from_pi(out["estimate"]["pi"]), PAPER_MAIN)
    return np.array([g["inertia"], g["com"], g["mass"]]), out


@needs_ros
def test_round_trip_fly_log_estimate(tmp_path: Path) -> None:
    """One 30 s episode of the paper's excitation, recorded at once as a uniform CSV, a jittered
    ROS 2 bag with lost poses and an outage, and a ROS 1 bag with the poses half a step late and
    the torque about the configured CoM.  The tolerance comes from the uniform log: the CLI's
    default on each defective log is within 1.5x of the uniform log's DQVI error per group (the
    issue's goal), and the uniform CSV's estimate is the robot to the DQVI4 accuracy."""
    n = 600
    env = make_env(steps=n)
    a = RecordRobotLog(env, tmp_path / "u.csv")
    b = RecordRobotLog(a, tmp_path / "j", fmt="ros2", jitter=0.1, drop=0.02, outages=[(12.0, 12.5)], seed=0)
    c = RecordRobotLog(b, tmp_path / "l.bag", fmt="ros1", latency=0.5 * H)
    fly(c, n, state=initial_state())
    e_dqvi, _ = estimate_errors(tmp_path / "u.csv", "--method", "dqvi")
    e_u, out_u = estimate_errors(tmp_path / "u.csv")
    assert out_u["method"] == "dqvi4" and np.all(e_u < 1e-4), e_u
    for path in (tmp_path / "j", tmp_path / "l.bag"):
        e, out = estimate_errors(path)
        assert out["status"] == "converged" and np.all(e <= 1.5 * e_dqvi), (path.name, e, e_dqvi)
    _, out_j = estimate_errors(tmp_path / "j")
    assert any(g[0] <= 12.0 and g[1] >= 12.5 for g in out_j["gaps"])
