"""Reference trajectories: time law, endpoints, geodesic attitude, and twist consistency with the
pose (finite differences and integration of the kinematics)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from adaptive.dualquat import (
    quat_conjugate,
    quat_from_rotation_vector,
    quat_from_scipy,
    quat_multiply,
    quat_to_rotation_matrix,
    quat_to_scipy,
    rotation_angle_between,
)
from adaptive.trajectory import (
    MIN_JERK_PEAK_ACCEL,
    MIN_JERK_PEAK_RATE,
    MinimumJerkTrajectory,
    ReferenceState,
    WaypointTrajectory,
    as_pose,
    minimum_jerk_duration,
    minimum_jerk_time_law,
)

IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def random_pose(rng: np.random.Generator, scale: float = 2.0) -> np.ndarray:
    q = rng.normal(size=4)
    return np.concatenate([rng.uniform(-scale, scale, 3), q / np.linalg.norm(q)])


def pose_with_rotation(p, rotvec) -> np.ndarray:
    return np.concatenate([p, quat_from_rotation_vector(np.asarray(rotvec, dtype=float))])


def random_trajectories(n: int, seed: int = 0) -> list[MinimumJerkTrajectory]:
    """Random start/goal pairs plus the edge cases: no rotation, a tiny rotation, nearly π."""
    rng = np.random.default_rng(seed)
    out = [MinimumJerkTrajectory(random_pose(rng), random_pose(rng), rng.uniform(1.0, 6.0)) for _ in range(n)]
    start = random_pose(rng)
    q0 = start[3:]
    for rotvec in ([0.0, 0.0, 0.0], [1e-7, -2e-7, 3e-8], [0.0, 3.1, 0.2]):
        goal = np.concatenate(
            [start[:3] + np.array([0.5, -1.0, 0.2]), quat_multiply(q0, quat_from_rotation_vector(rotvec))]
        )
        out.append(MinimumJerkTrajectory(start, goal, 3.0, t_start=1.5))
    return out


# ----------------------------------------------------------------------------------- time law
def test_time_law_boundary_values_and_derivatives():
    assert minimum_jerk_time_law(0.0) == (0.0, 0.0, 0.0)
    assert minimum_jerk_time_law(1.0) == (1.0, 0.0, 0.0)
    assert minimum_jerk_time_law(-0.3) == (0.0, 0.0, 0.0)
    assert minimum_jerk_time_law(1.7) == (1.0, 0.0, 0.0)
    assert minimum_jerk_time_law(0.5)[0] == pytest.approx(0.5, abs=1e-15)  # symmetric law
    h = 1e-6
    for tau in np.linspace(0.01, 0.99, 23):
        _, ds, dds = minimum_jerk_time_law(tau)
        sp, dsp, _ = minimum_jerk_time_law(tau + h)
        sm, dsm, _ = minimum_jerk_time_law(tau - h)
        assert ds == pytest.approx((sp - sm) / (2 * h), abs=1e-8)
        assert dds == pytest.approx((dsp - dsm) / (2 * h), abs=1e-7)
    # the jerk 60 - 360 τ + 360 τ² is the minimum-jerk optimum's quadratic: check at three points
    for tau in (0.1, 0.5, 0.8):
        _, _, ddp = minimum_jerk_time_law(tau + h)
        _, _, ddm = minimum_jerk_time_law(tau - h)
        assert (ddp - ddm) / (2 * h) == pytest.approx(60 - 360 * tau + 360 * tau**2, abs=1e-5)


def test_time_law_peaks_match_the_stated_constants():
    taus = np.linspace(0.0, 1.0, 200001)
    laws = np.array([minimum_jerk_time_law(t) for t in taus])
    assert laws[:, 1].max() == pytest.approx(MIN_JERK_PEAK_RATE, rel=1e-8)
    assert np.abs(laws[:, 2]).max() == pytest.approx(MIN_JERK_PEAK_ACCEL, rel=1e-8)
    assert np.all(np.diff(laws[:, 0]) >= 0.0)


# ----------------------------------------------------------------------------------- endpoints
def test_endpoints_hold_before_and_after():
    rng = np.random.default_rng(1)
    start, goal = random_pose(rng), random_pose(rng)
    traj = MinimumJerkTrajectory(start, goal, 2.5, t_start=1.0)
    assert traj.t_end == pytest.approx(3.5)
    for t in (-5.0, 0.0, 1.0):
        ref = traj(t)
        np.testing.assert_allclose(ref.pose_I, start, atol=1e-15)
        np.testing.assert_array_equal(ref.twist_B, 0.0)
        np.testing.assert_array_equal(ref.twist_dot_B, 0.0)
    for t in (3.5, 4.0, 100.0):
        ref = traj(t)
        np.testing.assert_allclose(ref.pose_I, goal, atol=1e-15)
        np.testing.assert_array_equal(ref.twist_B, 0.0)
        np.testing.assert_array_equal(ref.twist_dot_B, 0.0)
    # continuity at the end: just before t_end the pose is the goal's (up to the quaternion sign)
    near = traj(3.5 - 1e-9)
    np.testing.assert_allclose(near.p_I, goal[:3], atol=1e-9)
    assert rotation_angle_between(near.q_IB, goal[3:]) < 1e-8
    np.testing.assert_allclose(near.twist_B, 0.0, atol=1e-7)


def test_returned_arrays_are_read_only():
    ref = MinimumJerkTrajectory(IDENTITY_POSE, pose_with_rotation([1, 0, 0], [0, 0, 1]), 2.0)(0.7)
    with pytest.raises(ValueError):
        ref.pose_I[0] = 1.0
    with pytest.raises(ValueError):
        ref.twist_B[0] = 1.0


# ----------------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("traj", random_trajectories(6, seed=2))
def test_path_is_a_straight_line_and_the_slerp_geodesic(traj: MinimumJerkTrajectory):
    start, goal = traj.start_pose_I, traj.goal_pose_I
    keys = Rotation.from_quat(quat_to_scipy(np.stack([start[3:], goal[3:]])))
    slerp = Slerp([0.0, 1.0], keys)  # scipy's geodesic interpolation: independent of our quaternion code
    for tau in np.linspace(0.0, 1.0, 9):
        t = traj.t_start + tau * traj.duration
        s = minimum_jerk_time_law(tau)[0]
        ref = traj(t)
        np.testing.assert_allclose(ref.p_I, start[:3] + s * (goal[:3] - start[:3]), atol=1e-12)
        q_scipy = quat_from_scipy(slerp([s]).as_quat()[0])
        assert rotation_angle_between(ref.q_IB, q_scipy) < 1e-8
        assert np.linalg.norm(ref.q_IB) == pytest.approx(1.0, abs=1e-14)


def test_attitude_takes_the_shorter_way_round():
    # A 270° turn about z is the same attitude as -90°: the path must turn by 90°.
    goal = pose_with_rotation([0, 0, 0], [0, 0, 1.5 * np.pi])
    traj = MinimumJerkTrajectory(IDENTITY_POSE, goal, 2.0)
    np.testing.assert_allclose(traj.rotation_vector_B, [0, 0, -0.5 * np.pi], atol=1e-12)
    assert traj(1.0).omega_B[2] < 0.0
    # The goal quaternion's sign does not matter.
    goal_neg = goal.copy()
    goal_neg[3:] *= -1.0
    traj_neg = MinimumJerkTrajectory(IDENTITY_POSE, goal_neg, 2.0)
    for t in (0.3, 1.0, 1.7):
        assert rotation_angle_between(traj(t).q_IB, traj_neg(t).q_IB) < 1e-12
        np.testing.assert_allclose(traj(t).twist_B, traj_neg(t).twist_B, atol=1e-12)


# ----------------------------------------------------------------------------------- twist consistency
@pytest.mark.parametrize("traj", random_trajectories(6, seed=3))
def test_twist_and_its_rate_match_finite_differences_of_the_pose(traj: MinimumJerkTrajectory):
    h = 1e-5
    for tau in (0.05, 0.3, 0.5, 0.77, 0.96):
        t = traj.t_start + tau * traj.duration
        ref, ref_p, ref_m = traj(t), traj(t + h), traj(t - h)
        # ω_B = 2 vec(q* q̇) (body), v_B = Rᵀ ṗ_I
        q_m, q_p = ref_m.q_IB, ref_p.q_IB
        q_p = q_p if q_p @ q_m > 0 else -q_p
        q_dot = (q_p - q_m) / (2 * h)
        omega_fd = 2.0 * quat_multiply(quat_conjugate(ref.q_IB), q_dot)[1:]
        v_fd = quat_to_rotation_matrix(ref.q_IB).T @ (ref_p.p_I - ref_m.p_I) / (2 * h)
        scale = 1.0 + np.abs(ref.twist_B).max()
        np.testing.assert_allclose(ref.omega_B, omega_fd, atol=1e-7 * scale)
        np.testing.assert_allclose(ref.v_B, v_fd, atol=1e-7 * scale)
        twist_dot_fd = (ref_p.twist_B - ref_m.twist_B) / (2 * h)
        np.testing.assert_allclose(
            ref.twist_dot_B, twist_dot_fd, atol=1e-6 * (1.0 + np.abs(twist_dot_fd).max())
        )
        np.testing.assert_allclose(ref.v_I, (ref_p.p_I - ref_m.p_I) / (2 * h), atol=1e-7 * scale)


def _pose_kinematics(x: np.ndarray, twist_B: np.ndarray) -> np.ndarray:
    q, omega, v = x[3:], twist_B[:3], twist_B[3:]
    q_dot = 0.5 * quat_multiply(q, np.concatenate([[0.0], omega]))
    return np.concatenate([quat_to_rotation_matrix(q) @ v, q_dot])


def test_integrating_the_reference_twist_reproduces_the_pose():
    """q̇ = ½ q∘ω̂, ṗ = R v integrated (RK4, the twist sampled from the reference) lands on the goal."""
    start = np.array([0.3, -0.2, 1.0, *quat_from_rotation_vector([0.4, -0.3, 0.2])])
    goal = np.array([-1.7, 2.0, 0.4, *quat_from_rotation_vector([-2.0, 1.5, 0.8])])
    traj = MinimumJerkTrajectory(start, goal, 3.0)
    x = start.copy()
    n = 600
    h = traj.duration / n
    for k in range(n):
        t = k * h
        k1 = _pose_kinematics(x, traj(t).twist_B)
        k2 = _pose_kinematics(x + 0.5 * h * k1, traj(t + 0.5 * h).twist_B)
        k3 = _pose_kinematics(x + 0.5 * h * k2, traj(t + 0.5 * h).twist_B)
        k4 = _pose_kinematics(x + h * k3, traj(t + h).twist_B)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(x[:3], goal[:3], atol=1e-8)
    assert rotation_angle_between(x[3:] / np.linalg.norm(x[3:]), goal[3:]) < 1e-8


# ----------------------------------------------------------------------------------- duration from limits
def test_duration_from_limits_is_tight():
    start = IDENTITY_POSE
    goal = pose_with_rotation([2.0, -1.0, 0.5], [0.0, 1.2, 0.0])
    distance, angle = np.linalg.norm([2.0, -1.0, 0.5]), 1.2
    cases = [
        dict(max_speed=0.1, max_angular_speed=10.0),  # speed-limited
        dict(max_speed=10.0, max_angular_speed=0.05),  # angular-speed-limited
        dict(max_speed=10.0, max_angular_speed=10.0, max_accel=0.01),  # accel-limited
        dict(max_speed=10.0, max_angular_speed=10.0, max_angular_accel=0.002),
    ]
    for limits in cases:
        T = minimum_jerk_duration(start, goal, **limits)
        traj = MinimumJerkTrajectory(start, goal, T)
        # a grid plus the law's analytic peak times (τ = ½ for speed, ½ ∓ √3/6 for acceleration)
        taus = np.r_[np.linspace(0.0, 1.0, 401), 0.5, 0.5 - np.sqrt(3) / 6, 0.5 + np.sqrt(3) / 6]
        refs = [traj(tau * T) for tau in taus]
        omega = np.array([r.omega_B for r in refs])
        v = np.array([r.v_B for r in refs])
        twist_dot = np.array([r.twist_dot_B for r in refs])
        speed = np.linalg.norm(v, axis=1).max()
        ang_speed = np.linalg.norm(omega, axis=1).max()
        # acceleration of B in inertial coordinates is R (v̇ + ω × v): its norm is |v̇ + ω × v|
        accel = np.linalg.norm(twist_dot[:, 3:] + np.cross(omega, v), axis=1).max()
        ang_accel = np.linalg.norm(twist_dot[:, :3], axis=1).max()
        ratios = [speed / limits["max_speed"], ang_speed / limits["max_angular_speed"]]
        if "max_accel" in limits:
            ratios.append(accel / limits["max_accel"])
        if "max_angular_accel" in limits:
            ratios.append(ang_accel / limits["max_angular_accel"])
        assert max(ratios) == pytest.approx(1.0, rel=1e-4)  # one limit is active, none exceeded
    assert distance > 0 and angle > 0
    assert minimum_jerk_duration(start, start, 1.0, 1.0, min_duration=0.5) == 0.5


# ----------------------------------------------------------------------------------- waypoints
def test_waypoints_stop_at_each_pose_and_are_continuous():
    rng = np.random.default_rng(4)
    poses = np.stack([random_pose(rng) for _ in range(4)])
    traj = WaypointTrajectory.from_poses(poses, [1.0, 2.0, 1.5], t_start=0.5)
    assert traj.t_start == 0.5 and traj.t_end == pytest.approx(5.0)
    for t_way, pose in zip([0.5, 1.5, 3.5, 5.0], poses, strict=True):
        ref = traj(t_way)
        np.testing.assert_allclose(ref.p_I, pose[:3], atol=1e-12)
        assert rotation_angle_between(ref.q_IB, pose[3:]) < 1e-9
        np.testing.assert_allclose(ref.twist_B, 0.0, atol=1e-12)
        for eps in (-1e-7, 1e-7):
            near = traj(t_way + eps)
            assert np.linalg.norm(near.p_I - pose[:3]) < 1e-6
            assert np.abs(near.twist_B).max() < 1e-5
    np.testing.assert_allclose(traj(-1.0).pose_I, poses[0], atol=1e-15)
    np.testing.assert_allclose(traj(9.0).pose_I, poses[-1], atol=1e-15)
    # inside a segment it is that segment's minimum-jerk reference
    seg = MinimumJerkTrajectory(poses[1], poses[2], 2.0, t_start=1.5)
    np.testing.assert_allclose(traj(2.2).pose_I, seg(2.2).pose_I, atol=1e-15)
    np.testing.assert_allclose(traj(2.2).twist_dot_B, seg(2.2).twist_dot_B, atol=1e-15)


def test_waypoint_validation():
    a = MinimumJerkTrajectory(IDENTITY_POSE, pose_with_rotation([1, 0, 0], [0, 0, 0]), 1.0)
    gap = MinimumJerkTrajectory(a.goal_pose_I, IDENTITY_POSE, 1.0, t_start=2.0)
    jump = MinimumJerkTrajectory(IDENTITY_POSE, a.goal_pose_I, 1.0, t_start=1.0)
    with pytest.raises(ValueError, match="segments"):
        WaypointTrajectory((a, gap))
    with pytest.raises(ValueError, match="previous goal"):
        WaypointTrajectory((a, jump))
    with pytest.raises(ValueError, match="segments"):
        WaypointTrajectory(())
    with pytest.raises(ValueError, match="poses_I"):
        WaypointTrajectory.from_poses(IDENTITY_POSE[None, :], [])
    with pytest.raises(ValueError, match="durations"):
        WaypointTrajectory.from_poses(np.stack([IDENTITY_POSE] * 3), [1.0])
    with pytest.raises(ValueError, match="duration"):
        WaypointTrajectory.from_poses(np.stack([IDENTITY_POSE] * 3), [1.0, -1.0])


# ----------------------------------------------------------------------------------- validation
def test_bad_input_raises_value_error_naming_the_field():
    good = IDENTITY_POSE
    with pytest.raises(ValueError, match=r"start_pose_I.*shape"):
        MinimumJerkTrajectory(good[:6], good, 1.0)
    with pytest.raises(ValueError, match=r"goal_pose_I.*non-finite"):
        MinimumJerkTrajectory(good, np.r_[np.nan, good[1:]], 1.0)
    with pytest.raises(ValueError, match=r"goal_pose_I.*unit norm"):
        MinimumJerkTrajectory(good, np.r_[good[:3], 1.1, 0, 0, 0], 1.0)
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="duration"):
            MinimumJerkTrajectory(good, good, bad)
    with pytest.raises(ValueError, match="t_start"):
        MinimumJerkTrajectory(good, good, 1.0, t_start=np.nan)
    with pytest.raises(ValueError, match="time_law"):
        MinimumJerkTrajectory(good, good, 1.0, time_law=3.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="t:"):
        MinimumJerkTrajectory(good, good, 1.0)(np.nan)
    with pytest.raises(ValueError, match=r"twist_B.*shape"):
        ReferenceState(good, np.zeros(5))
    with pytest.raises(ValueError, match=r"twist_dot_B.*non-finite"):
        ReferenceState(good, np.zeros(6), np.r_[np.zeros(5), np.inf])
    with pytest.raises(ValueError, match="max_speed"):
        minimum_jerk_duration(good, good, 0.0, 1.0)
    # a quaternion within the tolerance is renormalised
    np.testing.assert_allclose(np.linalg.norm(as_pose(np.r_[good[:3], 1.0005, 0, 0, 0])[3:]), 1.0)
    ref = ReferenceState.hold(np.r_[1.0, 2.0, 3.0, 0.0, 0.9999, 0.0, 0.0])
    assert np.linalg.norm(ref.q_IB) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(ref.twist_B, 0.0)
