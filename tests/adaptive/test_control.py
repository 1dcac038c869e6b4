"""SE(3) tracking controller: wrench against hand-written rigid-body physics, designed error
dynamics checked on the true plant, closed-loop tracking (freeflyer_env.dynamics.integrate_interval,
ZOH at 0.05 s) with the true and with a wrong model, random robots, saturation, validation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_discrete_lyapunov
from scipy.spatial.transform import Rotation

from adaptive.control import (
    MAX_INERTIA_RATIO,
    MAX_MASS_RATIO,
    MAX_OMEGA_DT,
    SE3TrackingController,
    TrackingGains,
    robust_frequency,
    robust_tracking_gains,
    saturate_wrench,
    tracking_error,
    zoh_error_matrix,
)
from adaptive.dualquat import (
    quat_conjugate,
    quat_from_rotation_vector,
    quat_multiply,
    quat_to_rotation_matrix,
    quat_to_rotation_vector,
    rotation_angle_between,
)
from adaptive.inertia import InertialParameters, attach_payload, box_inertia_C
from adaptive.rigid_body import newton_euler_wrench
from adaptive.robots import PAPER_MAIN, PAPER_SET_I
from adaptive.trajectory import MinimumJerkTrajectory, ReferenceState
from freeflyer_env.dynamics import RigidBodyModel, integrate_interval, state_derivative

DT = 0.05


# ----------------------------------------------------------------------------------- helpers
def pose_of(state: np.ndarray) -> np.ndarray:
    """[p_I, q_IB] of a simulator state [q, p, ω, v]."""
    return np.concatenate([state[4:7], state[0:4]])


def state_of(pose: np.ndarray, twist: np.ndarray) -> np.ndarray:
    return np.concatenate([pose[3:], pose[:3], twist])


def random_robot(rng: np.random.Generator, max_com: float = 0.3) -> InertialParameters:
    """Consistent random body: a box of random size and mass, rotated arbitrarily, CoM offset."""
    mass = rng.uniform(2.0, 20.0)
    J_box = box_inertia_C(mass, rng.uniform(0.2, 0.8, 3))
    Q = Rotation.random(random_state=rng).as_matrix()
    com = rng.normal(size=3)
    com *= rng.uniform(0.0, max_com) / np.linalg.norm(com)
    return InertialParameters.from_com_inertia(mass, com, Q @ J_box @ Q.T)


def random_pose(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    q = rng.normal(size=4)
    return np.concatenate([rng.uniform(-scale, scale, 3), q / np.linalg.norm(q)])


def errors_by_hand(pose, twist, ref: ReferenceState):
    """Position error (inertial), attitude rotation vector, body angular-velocity error and the
    inertial velocity error of B, written with rotation matrices (independent of the controller)."""
    R = quat_to_rotation_matrix(pose[3:])
    R_ref = quat_to_rotation_matrix(ref.q_IB)
    phi = quat_to_rotation_vector(quat_multiply(quat_conjugate(ref.q_IB), pose[3:]))
    e_omega_B = twist[:3] - R.T @ R_ref @ ref.twist_B[:3]
    e_vel_I = R @ twist[3:] - R_ref @ ref.twist_B[3:]
    return pose[:3] - ref.p_I, phi, e_omega_B, e_vel_I


def wrench_by_hand(params: InertialParameters, twist, twist_dot) -> np.ndarray:
    """Newton–Euler from the CoM: F = m a_C, τ_B = J_C ω̇ + ω × J_C ω + r × F, with the body
    coordinates of the CoM's inertial acceleration a_C = v̇ + ω×v + ω̇×r + ω×(ω×r)."""
    m, r, J_C = params.mass, params.com_B, params.inertia_C
    w, v, wd, vd = twist[:3], twist[3:], twist_dot[:3], twist_dot[3:]
    a_C = vd + np.cross(w, v) + np.cross(wd, r) + np.cross(w, np.cross(w, r))
    F = m * a_C
    tau_B = J_C @ wd + np.cross(w, J_C @ w) + np.cross(r, F)
    return np.concatenate([tau_B, F])


def run_closed_loop(truth, controller, reference, x0, n_steps, dt=DT):
    """ZOH closed loop with the simulator; returns times, states (n+1, 13), wrenches (n, 6)."""
    model = RigidBodyModel.from_params(truth)
    states = np.empty((n_steps + 1, 13))
    wrenches = np.empty((n_steps, 6))
    states[0] = x0
    for k in range(n_steps):
        x = states[k]
        wrenches[k] = controller.compute(pose_of(x), x[7:13], reference(k * dt))
        states[k + 1] = integrate_interval(x, model, wrenches[k], dt)
    return dt * np.arange(n_steps + 1), states, wrenches


def tracking_history(states, reference, dt=DT):
    """|p − p_ref| [m] and the attitude error angle [rad] at every sample."""
    refs = [reference(k * dt) for k in range(len(states))]
    pos = np.array([np.linalg.norm(x[4:7] - r.p_I) for x, r in zip(states, refs, strict=True)])
    att = np.array([rotation_angle_between(x[0:4], r.q_IB) for x, r in zip(states, refs, strict=True)])
    return pos, att


def demanding_trajectory(t_start: float = 0.0) -> MinimumJerkTrajectory:
    """2.3 m and 160° about a skew axis in 4 s (peak 1.1 m/s and 1.3 rad/s)."""
    start = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    axis = np.array([1.0, 2.0, -1.0]) / np.sqrt(6.0)
    goal = np.concatenate([[2.0, -1.0, 0.5], quat_from_rotation_vector(np.deg2rad(160.0) * axis)])
    return MinimumJerkTrajectory(start, goal, 4.0, t_start=t_start)


def perturbed_start(traj, dp, rotvec, twist_error) -> np.ndarray:
    ref = traj(0.0)
    pose = np.concatenate([ref.p_I + dp, quat_multiply(ref.q_IB, quat_from_rotation_vector(rotvec))])
    return state_of(pose, ref.twist_B + np.asarray(twist_error))


#: A robot with a large payload grasped off-centre: 5 kg + 4 kg at 0.4 m, tilted box.
PAYLOAD = InertialParameters.from_com_inertia(
    4.0,
    np.array([0.4, -0.25, 0.1]),
    Rotation.from_rotvec([0.3, 0.2, -0.5]).as_matrix()
    @ box_inertia_C(4.0, [0.4, 0.3, 0.2])
    @ Rotation.from_rotvec([0.3, 0.2, -0.5]).as_matrix().T,
)
LOADED = attach_payload(PAPER_MAIN, PAYLOAD)


# ----------------------------------------------------------------------------------- direct checks
@pytest.mark.parametrize("seed", range(5))
def test_wrench_with_reference_equal_to_state_is_inverse_dynamics(seed):
    """No error: the wrench is M V̇_ref + bias(V), written by hand from the CoM's motion."""
    rng = np.random.default_rng(seed)
    params = random_robot(rng)
    pose, twist, twist_dot = random_pose(rng), rng.normal(size=6), rng.normal(size=6)
    ctl = SE3TrackingController(params, TrackingGains(2.0, 0.7, 3.0, 0.9))
    terms = ctl.compute_terms(pose, twist, ReferenceState(pose, twist, twist_dot))
    expected = wrench_by_hand(params, twist, twist_dot)
    np.testing.assert_allclose(terms.wrench_B, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(terms.feedback_B, 0.0, atol=1e-12)
    np.testing.assert_allclose(
        expected, newton_euler_wrench(params, twist, twist_dot), rtol=1e-12, atol=1e-12
    )
    assert not terms.saturated


@pytest.mark.parametrize("seed", range(5))
def test_zero_gains_give_inverse_dynamics_of_the_transported_reference_acceleration(seed):
    """Zero gains, reference ≠ state: the wrench is inverse dynamics (at the measured twist) of the
    body acceleration whose angular part keeps ω − R_eᵀω_ref constant in the body and whose linear
    part gives B the reference's inertial acceleration."""
    rng = np.random.default_rng(10 + seed)
    params = random_robot(rng)
    pose, twist = random_pose(rng), rng.normal(size=6)
    ref = ReferenceState(random_pose(rng), rng.normal(size=6), rng.normal(size=6))
    W = SE3TrackingController(params, TrackingGains.zero()).compute(pose, twist, ref)
    R, R_ref = quat_to_rotation_matrix(pose[3:]), quat_to_rotation_matrix(ref.q_IB)
    w, v = twist[:3], twist[3:]
    w_r, v_r, wd_r, vd_r = ref.twist_B[:3], ref.twist_B[3:], ref.twist_dot_B[:3], ref.twist_dot_B[3:]
    # inertial acceleration of the reference's B and the angular acceleration, inertial frame
    acc_ref_I = R_ref @ (vd_r + np.cross(w_r, v_r))
    # ω_B(t) − R(t)ᵀ R_ref(t) ω_ref(t) constant  ⇔  ω̇ = Rᵀ R_ref ω̇_ref − ω × Rᵀ R_ref ω_ref
    wd = R.T @ R_ref @ wd_r - np.cross(w, R.T @ R_ref @ w_r)
    # R (v̇ + ω × v) = acc_ref_I
    vd = R.T @ acc_ref_I - np.cross(w, v)
    np.testing.assert_allclose(W, wrench_by_hand(params, twist, np.r_[wd, vd]), rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("seed", range(4))
def test_true_plant_follows_the_designed_error_dynamics(seed):
    """With the true model the plant's error rates are exactly the gains' second-order dynamics:
    d/dt e_ω = −k_R φ − d_R e_ω (body) and ë_p = −k_p e_p − d_p ė_p (inertial), checked by central
    differences along the true state derivative (state_derivative) and the reference trajectory."""
    rng = np.random.default_rng(20 + seed)
    params = random_robot(rng)
    traj = MinimumJerkTrajectory(random_pose(rng), random_pose(rng), 3.0)
    t = 1.3
    ref = traj(t)
    pose = np.concatenate([ref.p_I + rng.normal(scale=0.2, size=3), random_pose(rng)[3:]])
    twist = ref.twist_B + rng.normal(scale=0.3, size=6)
    gains = TrackingGains(*rng.uniform([0.3, 0.5, 0.3, 0.5], [2.0, 1.5, 2.0, 1.5]))
    W = SE3TrackingController(params, gains).compute(pose, twist, ref)
    x = state_of(pose, twist)
    x_dot = state_derivative(x, params, W)
    h = 1e-5

    def errors_at(sign):
        xs = x + sign * h * x_dot
        xs[:4] /= np.linalg.norm(xs[:4])
        return errors_by_hand(pose_of(xs), xs[7:13], traj(t + sign * h))

    e_p, phi, e_w, e_vel = errors_by_hand(pose, twist, ref)
    _, _, e_w_plus, e_vel_plus = errors_at(+1)
    _, _, e_w_minus, e_vel_minus = errors_at(-1)
    e_w_dot = (e_w_plus - e_w_minus) / (2 * h)
    e_acc = (e_vel_plus - e_vel_minus) / (2 * h)
    np.testing.assert_allclose(e_w_dot, -gains.kp_attitude * phi - gains.kd_attitude * e_w, atol=2e-6)
    np.testing.assert_allclose(e_acc, -gains.kp_position * e_p - gains.kd_position * e_vel, atol=2e-6)
    # the gains in physical units
    assert gains.kp_position == pytest.approx(gains.natural_frequency_position**2)
    assert gains.kd_attitude == pytest.approx(2 * gains.damping_attitude * gains.natural_frequency_attitude)


def test_tracking_error_and_terms_are_consistent():
    rng = np.random.default_rng(3)
    pose, twist = random_pose(rng), rng.normal(size=6)
    ref = ReferenceState(random_pose(rng), rng.normal(size=6), rng.normal(size=6))
    ctl = SE3TrackingController(LOADED)
    terms = ctl.compute_terms(pose, twist, ref)
    np.testing.assert_array_equal(ctl.compute(pose, twist, ref), terms.wrench_B)
    np.testing.assert_allclose(terms.feedforward_B + terms.feedback_B, terms.unsaturated_wrench_B, atol=1e-14)
    err = tracking_error(pose, twist, ref)
    e_p, phi, e_w, e_vel = errors_by_hand(pose, twist, ref)
    R = quat_to_rotation_matrix(pose[3:])
    np.testing.assert_allclose(err.position_I, e_p, atol=1e-14)
    np.testing.assert_allclose(err.attitude_B, phi, atol=1e-12)
    np.testing.assert_allclose(err.omega_B, e_w, atol=1e-12)
    np.testing.assert_allclose(err.v_B, R.T @ e_vel, atol=1e-12)
    np.testing.assert_allclose(terms.error.attitude_B, phi, atol=1e-12)
    assert err.attitude_angle == pytest.approx(rotation_angle_between(pose[3:], ref.q_IB), abs=1e-12)
    # the reference quaternion's sign is irrelevant
    ref_neg = ReferenceState(np.r_[ref.p_I, -ref.q_IB], ref.twist_B, ref.twist_dot_B)
    np.testing.assert_allclose(ctl.compute(pose, twist, ref_neg), terms.wrench_B, rtol=1e-12, atol=1e-12)


def test_attitude_feedback_takes_the_short_way_near_pi():
    """179° and 181° about z from the reference: the restoring torque turns the short way (opposite
    signs), the error angle never exceeds π, and a tiny error gives the linear rotation vector."""
    robot = InertialParameters.from_com_inertia(6.0, np.zeros(3), np.diag([0.2, 0.2, 0.3]))
    ctl = SE3TrackingController(robot)
    ref = ReferenceState.hold([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    torques_z = []
    for deg in (179.0, 181.0):
        pose = np.r_[0.0, 0.0, 0.0, quat_from_rotation_vector([0.0, 0.0, np.deg2rad(deg)])]
        terms = ctl.compute_terms(pose, np.zeros(6), ref)
        assert terms.error.attitude_angle == pytest.approx(np.deg2rad(179.0), abs=1e-9)
        torques_z.append(terms.wrench_B[2])
        # J_zz k_R φ about z exactly (principal axes, CoM at B, no rates)
        np.testing.assert_allclose(
            terms.wrench_B, [0, 0, -0.3 * terms.error.attitude_B[2], 0, 0, 0], atol=1e-12
        )
    assert torques_z[0] < 0.0 < torques_z[1]
    small = np.array([1e-9, -2e-9, 5e-10])
    terms = ctl.compute_terms(np.r_[0.0, 0.0, 0.0, quat_from_rotation_vector(small)], np.zeros(6), ref)
    np.testing.assert_allclose(terms.error.attitude_B, small, rtol=1e-9, atol=1e-20)


# ----------------------------------------------------------------------------------- closed loop
def test_tracks_a_demanding_trajectory_with_the_true_model():
    """Loaded robot (CoM offset 0.2 m, products of inertia), 2.3 m and 160° in 4 s, initial errors
    of 10 cm, 10° and 0.1 rad/s, 0.05 m/s: the error converges to ~0 and what remains during the
    motion is the zero-order hold's, halving with the control interval."""
    traj = demanding_trajectory()
    x0 = perturbed_start(
        traj, [0.06, -0.08, 0.0], np.deg2rad(10.0) * np.array([0.0, 0.6, 0.8]), [0.1, 0, 0, 0, 0.05, 0]
    )
    ctl = SE3TrackingController(LOADED)
    _, states, _ = run_closed_loop(LOADED, ctl, traj, x0, 300)
    pos, att = tracking_history(states, traj)
    assert pos[0] == pytest.approx(0.1) and att[0] == pytest.approx(np.deg2rad(10.0))
    assert pos[-1] < 1e-4 and att[-1] < 1e-4  # 15 s
    assert pos[100:].max() < 0.02 and att[100:].max() < 0.02  # after the initial error has died out
    # the residual is the ZOH discretisation: it halves with the interval (first order in dt)
    x0_exact = state_of(traj(0.0).pose_I, np.zeros(6))
    peaks = []
    for dt in (DT, DT / 2):
        n = round(5.0 / dt)
        _, s, _ = run_closed_loop(LOADED, ctl, traj, x0_exact, n, dt)
        p, a = tracking_history(s, traj, dt)
        peaks.append((p.max(), a.max()))
    (p1, a1), (p2, a2) = peaks
    assert p1 < 0.02 and a1 < 0.02
    assert 1.7 < p1 / p2 < 2.3 and 1.7 < a1 / a2 < 2.3


def test_pure_translation_with_wrong_mass_matches_the_predicted_error():
    """A body with its CoM at B translating without rotation, model mass 60 % of the truth. Along
    the line, with the force F_k = m̂ (a_ref(t_k) − k_p e_k − d_p ė_k) held over each interval,
    m (a_ref(t) + ë) = F_k predicts the error e(t) (integrated here, in one dimension)."""
    truth = InertialParameters.from_com_inertia(8.0, np.zeros(3), np.diag([0.3, 0.4, 0.5]))
    model = InertialParameters.from_com_inertia(0.6 * truth.mass, np.zeros(3), truth.inertia_C)
    start = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    goal = np.array([1.5, 1.0, -0.5, 1.0, 0.0, 0.0, 0.0])
    T = 5.0
    traj = MinimumJerkTrajectory(start, goal, T)
    gains = TrackingGains()
    n = 160
    ctl = SE3TrackingController(model, gains)
    _, states, _ = run_closed_loop(truth, ctl, traj, state_of(start, np.zeros(6)), n)
    direction = (goal[:3] - start[:3]) / np.linalg.norm(goal[:3] - start[:3])
    length = np.linalg.norm(goal[:3] - start[:3])

    def a_ref(t):
        tau = min(max(t / T, 0.0), 1.0)
        return length * (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2

    pred = np.zeros((n + 1, 2))  # [e, ė] along the line
    for k in range(n):
        e, e_dot = pred[k]
        force = model.mass * (a_ref(k * DT) - gains.kp_position * e - gains.kd_position * e_dot)
        sol = solve_ivp(
            lambda t, y, f=force: [y[1], f / truth.mass - a_ref(t)],
            (k * DT, (k + 1) * DT),
            pred[k],
            rtol=1e-12,
            atol=1e-14,
        )
        pred[k + 1] = sol.y[:, -1]
    refs = [traj(k * DT) for k in range(n + 1)]
    e_sim = np.array([(x[4:7] - r.p_I) @ direction for x, r in zip(states, refs, strict=True)])
    off_line = [
        np.linalg.norm(x[4:7] - r.p_I - e * direction) for x, r, e in zip(states, refs, e_sim, strict=True)
    ]
    peak = np.abs(pred[:, 0]).max()
    assert peak > 0.1  # the effect is large (14 cm on a 1.9 m move) ...
    np.testing.assert_allclose(e_sim, pred[:, 0], atol=1e-6 * peak)  # ... and as predicted
    assert max(off_line) < 1e-9
    assert np.abs(states[:, 7:10]).max() < 1e-9  # no rotation


def test_model_mismatch_gives_a_measurably_worse_tracking_error():
    """After a grasp the nominal (pre-grasp) model misses 4 kg at 0.48 m: the RMS tracking error on
    the demanding trajectory is far above the true model's."""
    traj = demanding_trajectory()
    x0 = state_of(traj(0.0).pose_I, np.zeros(6))
    rms = {}
    for name, model in (("true", LOADED), ("nominal", PAPER_MAIN)):
        _, states, _ = run_closed_loop(LOADED, SE3TrackingController(model), traj, x0, 140)
        pos, att = tracking_history(states, traj)
        rms[name] = (np.sqrt(np.mean(pos**2)), np.sqrt(np.mean(att**2)))
    (p_true, a_true), (p_nom, a_nom) = rms["true"], rms["nominal"]
    assert p_true < 0.01 and a_true < 0.01
    assert p_nom > 0.05 and a_nom > 0.05
    assert p_nom > 5 * p_true and a_nom > 5 * a_true
    # swapping the model in (as the estimator would) restores the true-model wrench
    ctl = SE3TrackingController(PAPER_MAIN)
    ctl.set_model(LOADED)
    assert ctl.model == LOADED
    ref = traj(1.0)
    np.testing.assert_array_equal(
        ctl.compute(pose_of(x0), x0[7:13], ref),
        SE3TrackingController(LOADED).compute(pose_of(x0), x0[7:13], ref),
    )


def zoh_second_order_response(gains_kp: float, gains_kd: float, dt: float, n: int) -> np.ndarray:
    """e_k of ë = u_k = −k_p e_k − k_d ė_k held over each interval (exact double-integrator ZOH
    recursion), from e = 1, ė = 0; the continuous limit is (1 + ω_n t) e^{−ω_n t} for ζ = 1."""
    e, e_dot = 1.0, 0.0
    out = [e]
    for _ in range(n):
        u = -gains_kp * e - gains_kd * e_dot
        e, e_dot = e + dt * e_dot + 0.5 * dt * dt * u, e_dot + dt * u
        out.append(e)
    return np.array(out)


@pytest.mark.parametrize("robot", [PAPER_MAIN, PAPER_SET_I], ids=["5kg", "10kg"])
def test_one_default_gain_set_gives_the_same_response_for_5_and_10_kg(robot):
    """Hold a pose from a 0.3 m offset (and then also a 90° offset): the errors follow the default
    gains' critically damped response (ω_n = 1 rad/s) whatever the mass and inertia, and B moves
    along a straight line although the attitude is turning."""
    gains = TrackingGains()
    goal = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    hold = ReferenceState.hold(goal)
    e0_p, e0_phi = np.array([0.1, -0.2, 0.2]), np.deg2rad(90.0) * np.array([0.0, 0.0, 1.0])
    direction = e0_p / np.linalg.norm(e0_p)
    n = 200
    ts = DT * np.arange(n + 1)
    zoh = zoh_second_order_response(gains.kp_position, gains.kd_position, DT, n)
    continuous = (1.0 + ts) * np.exp(-ts)
    assert np.abs(zoh - continuous).max() < 0.01  # the hold's effect at ω_n Δt = 0.05
    # translation only: exactly the ZOH double integrator (no rotation, so the body force is fixed in I)
    x0 = state_of(np.r_[e0_p, goal[3:]], np.zeros(6))
    _, states, _ = run_closed_loop(robot, SE3TrackingController(robot, gains), lambda t: hold, x0, n)
    np.testing.assert_allclose(states[:, 4:7], np.outer(zoh, e0_p), atol=1e-12)
    # translation and a 90° turn: the attitude follows the same law; the body-fixed force turns by
    # ω Δt ≤ 0.03 rad within an interval, which shifts the position response by < 0.2 %
    x0 = state_of(np.r_[e0_p, quat_from_rotation_vector(e0_phi)], np.zeros(6))
    _, states, _ = run_closed_loop(robot, SE3TrackingController(robot, gains), lambda t: hold, x0, n)
    att = np.array([rotation_angle_between(x[:4], goal[3:]) for x in states]) / np.linalg.norm(e0_phi)
    pos = np.linalg.norm(states[:, 4:7], axis=1) / np.linalg.norm(e0_p)
    np.testing.assert_allclose(att, zoh, atol=1e-4)
    np.testing.assert_allclose(pos, zoh, atol=2e-3)
    off_line = states[:, 4:7] - np.outer(states[:, 4:7] @ direction, direction)
    assert np.abs(off_line).max() < 1e-3 * np.linalg.norm(e0_p)


def test_closed_loop_is_stable_over_random_robots_and_initial_errors():
    rng = np.random.default_rng(42)
    for _ in range(10):
        robot = random_robot(rng)
        traj = MinimumJerkTrajectory(random_pose(rng), random_pose(rng), rng.uniform(3.0, 6.0))
        rotvec = rng.normal(size=3)
        rotvec *= rng.uniform(0.0, np.deg2rad(150.0)) / np.linalg.norm(rotvec)
        x0 = perturbed_start(traj, rng.uniform(-0.5, 0.5, 3), rotvec, rng.normal(scale=[0.3] * 3 + [0.2] * 3))
        _, states, wrenches = run_closed_loop(robot, SE3TrackingController(robot), traj, x0, 240)
        pos, att = tracking_history(states, traj)
        assert np.all(np.isfinite(wrenches))
        assert pos[-1] < 1e-3 * max(pos[0], 0.1) + 1e-5 and att[-1] < 1e-3 * max(att[0], 0.1) + 1e-5
        # errors decay: each 2 s window's peak is below the previous one's (after the first second)
        win = 40
        peaks_p = [pos[k : k + win].max() for k in range(20, 240 - win, win)]
        peaks_a = [att[k : k + win].max() for k in range(20, 240 - win, win)]
        assert all(b < a for a, b in itertools.pairwise(peaks_p))
        assert all(b < a for a, b in itertools.pairwise(peaks_a))


# ----------------------------------------------------------------------------------- saturation
def test_saturation_modes():
    lim = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    W = np.array([0.5, -8.0, 1.0, 2.0, -1.0, 12.0])
    scaled = saturate_wrench(W, lim, "scale")
    np.testing.assert_allclose(scaled, W / 4.0)  # the worst axis (τy: 8/2) sets the factor
    np.testing.assert_allclose(saturate_wrench(W, lim, "clip"), [0.5, -2.0, 1.0, 2.0, -1.0, 6.0])
    inside = np.array([0.5, -1.0, 1.0, 2.0, -1.0, 5.0])
    np.testing.assert_array_equal(saturate_wrench(inside, lim, "scale"), inside)
    np.testing.assert_array_equal(saturate_wrench(inside, lim, "clip"), inside)
    with pytest.raises(ValueError, match="saturation"):
        saturate_wrench(W, lim, "squash")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="limit_B"):
        saturate_wrench(W, -lim)


@pytest.mark.parametrize("mode", ["scale", "clip"])
def test_controller_respects_limits_and_still_converges(mode):
    """Tight limits (≈ 0.06 m/s² and 0.1 rad/s²): every commanded wrench is within them and a 0.5 m,
    60° set-point error still converges."""
    robot = LOADED
    torque_limit, force_limit = np.array([0.15, 0.2, 0.15]), 0.5
    ctl = SE3TrackingController(
        robot, torque_limit_B=torque_limit, force_limit_B=force_limit, saturation=mode
    )
    np.testing.assert_array_equal(ctl.wrench_limit_B, np.r_[torque_limit, [force_limit] * 3])
    goal = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    hold = MinimumJerkTrajectory(goal, goal, 1.0)
    x0 = state_of(
        np.r_[0.3, -0.4, 0.0, quat_from_rotation_vector(np.deg2rad(60.0) * np.array([0.6, 0.0, 0.8]))],
        np.zeros(6),
    )
    _, states, wrenches = run_closed_loop(robot, ctl, hold, x0, 600)
    assert np.all(np.abs(wrenches) <= ctl.wrench_limit_B * (1 + 1e-12))
    assert np.any(np.isclose(np.abs(wrenches), ctl.wrench_limit_B))  # the limits were active
    pos, att = tracking_history(states, hold)
    assert pos[-1] < 5e-3 and att[-1] < 5e-3
    terms = ctl.compute_terms(pose_of(x0), x0[7:13], hold(0.0))
    assert terms.saturated
    if mode == "scale":  # direction kept
        ratio = terms.wrench_B / terms.unsaturated_wrench_B
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
        assert 0.0 < ratio[0] < 1.0


# ----------------------------------------------------------------------------------- validation
def test_bad_input_raises_value_error():
    ref = ReferenceState.hold([0, 0, 0, 1, 0, 0, 0])
    pose, twist = np.array([0, 0, 0, 1.0, 0, 0, 0]), np.zeros(6)
    ctl = SE3TrackingController(PAPER_MAIN)
    with pytest.raises(ValueError, match="pose_I"):
        ctl.compute(pose[:6], twist, ref)
    with pytest.raises(ValueError, match="pose_I"):
        ctl.compute(np.r_[pose[:3], 2.0, 0, 0, 0], twist, ref)
    with pytest.raises(ValueError, match="pose_I"):
        ctl.compute(np.r_[np.nan, pose[1:]], twist, ref)
    with pytest.raises(ValueError, match="twist_B"):
        ctl.compute(pose, np.r_[twist[:5], np.inf], ref)
    with pytest.raises(ValueError, match="twist_B"):
        ctl.compute(pose, twist[:3], ref)
    with pytest.raises(ValueError, match="ref"):
        ctl.compute(pose, twist, (pose, twist, twist))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="model"):
        SE3TrackingController(InertialParameters(-1.0, np.zeros(3), np.eye(3)))
    with pytest.raises(ValueError, match="model"):
        SE3TrackingController(InertialParameters(1.0, np.zeros(3), np.diag([1.0, 1.0, 5.0])))  # triangle
    with pytest.raises(ValueError, match="model"):
        SE3TrackingController("robot")
    with pytest.raises(ValueError, match="model"):
        ctl.set_model(np.zeros(10))
    with pytest.raises(ValueError, match="natural_frequency_position"):
        TrackingGains(natural_frequency_position=-1.0)
    with pytest.raises(ValueError, match="damping_attitude"):
        TrackingGains(damping_attitude=np.nan)
    with pytest.raises(ValueError, match="gains"):
        SE3TrackingController(PAPER_MAIN, gains=(1.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="force_limit_B"):
        SE3TrackingController(PAPER_MAIN, force_limit_B=0.0)
    with pytest.raises(ValueError, match="torque_limit_B"):
        SE3TrackingController(PAPER_MAIN, torque_limit_B=[1.0, 2.0])
    with pytest.raises(ValueError, match="saturation"):
        SE3TrackingController(PAPER_MAIN, saturation="none")  # type: ignore[arg-type]
    # a mapping and a pi vector are accepted as models
    as_map = SE3TrackingController(
        {"mass": 5.0, "com_B": [0.05, 0.1, 0.05], "inertia_B": PAPER_MAIN.inertia_B}
    )
    assert as_map.model == SE3TrackingController(PAPER_MAIN.pi).model == PAPER_MAIN
    # a quaternion within the log tolerance is accepted (renormalised)
    np.testing.assert_allclose(ctl.compute(np.r_[pose[:3], 1.0004, 0, 0, 0], twist, ref), 0.0, atol=1e-15)
    # the default controller is unlimited
    assert np.all(np.isinf(ctl.wrench_limit_B))


def test_set_model_pi_is_the_cheap_equal_of_set_model():
    """The adaptive loop's swap: the same wrenches as ``set_model`` (to round-off of ``m r / m``),
    the model built only when read, a version counter, and the same validation."""
    loaded = attach_payload(
        PAPER_MAIN,
        InertialParameters.from_com_inertia(3.0, [0.2, -0.1, 0.3], box_inertia_C(3.0, [0.2, 0.2, 0.3])),
    )
    slow, fast = SE3TrackingController(PAPER_MAIN), SE3TrackingController(PAPER_MAIN)
    assert fast.model_version == 0
    slow.set_model(loaded)
    fast.set_model_pi(loaded.pi)
    assert fast.model_version == 1 and fast._model is None  # not built yet
    rng = np.random.default_rng(3)
    for _ in range(5):
        pose = np.concatenate([rng.normal(size=3), quat_from_rotation_vector(rng.normal(size=3))])
        twist = rng.normal(size=6) * 0.1
        ref = ReferenceState(
            np.concatenate([rng.normal(size=3), quat_from_rotation_vector(rng.normal(size=3))])
        )
        np.testing.assert_allclose(
            fast.compute(pose, twist, ref), slow.compute(pose, twist, ref), rtol=1e-13, atol=1e-15
        )
    mass, com = fast.model_mass_com()
    assert mass == loaded.mass and np.allclose(com, loaded.com_B, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(fast.model.pi, loaded.pi, rtol=1e-14)
    np.testing.assert_array_equal(fast.model_pi, loaded.pi)
    for bad, match in (
        ([1.0] * 9, "shape"),
        (np.full(10, np.nan), "non-finite"),
        (np.zeros(10), "consistent"),
    ):
        with pytest.raises(ValueError, match=match):
            fast.set_model_pi(bad)
    assert fast.model_version == 1  # a rejected swap keeps the model


# ----------------------------------------------------------------------------------- integral action
PID = TrackingGains(1.0, 1.0, 1.0, 1.0, integral_rate_position=1.0, integral_rate_attitude=1.0)
#: The benchmark's laws at Δt = 0.05 s (docs/control.md#the-benchmarks-laws): the robust gains for
#: its --noise pose sensor (1 mm, 0.1°) and noise-free, with and without integral action.
BENCH_LAWS = {
    "pd": TrackingGains(),
    "robust": robust_tracking_gains(0.1, 0.05, 0.08, 1e-3, np.radians(0.1), DT),
    "robust-noise-free": robust_tracking_gains(0.1, 0.05, 0.08, 0.0, 0.0, DT),
    "robust-pid": robust_tracking_gains(0.1, 0.05, 0.08, 1e-3, np.radians(0.1), DT, integral_fraction=0.25),
}


def zoh_response(A: np.ndarray, x0: np.ndarray, n: int) -> np.ndarray:
    """e_k of the sampled loop x_{k+1} = A x_k (:func:`zoh_error_matrix`), k = 0..n."""
    out, x = [x0[0]], x0.copy()
    for _ in range(n):
        x = A @ x
        out.append(x[0])
    return np.array(out)


def test_integral_gains_place_the_extra_pole_and_a_zero_rate_is_the_pd_law():
    """``(s + λ)(s² + 2ζω_n s + ω_n²) = s³ + k_d s² + k_p s + k_i``; with λ = 0 the gains are the PD
    law's to the bit and the controller computes the same wrenches, with no state."""
    g = TrackingGains(1.3, 0.8, 0.7, 1.1, 0.6, 0.4)
    for w, z, lam, kp, kd, ki in (
        (1.3, 0.8, 0.6, g.kp_position, g.kd_position, g.ki_position),
        (0.7, 1.1, 0.4, g.kp_attitude, g.kd_attitude, g.ki_attitude),
    ):
        np.testing.assert_allclose(
            np.polymul([1.0, lam], [1.0, 2 * z * w, w * w]), [1.0, kd, kp, ki], rtol=1e-15
        )
    assert g.has_integral and not TrackingGains().has_integral
    pd = TrackingGains(1.7, 0.9, 0.6, 1.2)
    assert pd.kp_position == 1.7**2 and pd.kd_position == 2.0 * 0.9 * 1.7 and pd.ki_position == 0.0
    assert pd.kp_attitude == 0.6**2 and pd.kd_attitude == 2.0 * 1.2 * 0.6 and pd.ki_attitude == 0.0
    rng = np.random.default_rng(5)
    plain, timed = SE3TrackingController(LOADED, pd), SE3TrackingController(LOADED, pd, control_dt=DT)
    for _ in range(5):
        pose = np.concatenate([rng.normal(size=3), quat_from_rotation_vector(rng.normal(size=3))])
        ref = ReferenceState(
            np.concatenate([rng.normal(size=3), quat_from_rotation_vector(rng.normal(size=3))])
        )
        twist = rng.normal(size=6)
        np.testing.assert_array_equal(timed.compute(pose, twist, ref), plain.compute(pose, twist, ref))
    assert all(not v.any() for v in timed.integral_state)


@pytest.mark.parametrize("law", sorted(BENCH_LAWS))
def test_sampled_loop_is_stable_for_the_benchmarks_laws_over_model_mass_errors(law):
    """docs/control.md#stability-with-zero-order-hold: at Δt = 0.05 s with the wrench held, every
    law's one-axis error loop is stable for a model from 0.3 times the truth's (the pre-grasp
    model of a payload 1.5× the robot's is 0.4) to the largest declared over-estimate (mass 3×,
    inertia 10×); the PD loops' limit is exactly the Jury condition ``μ k_d Δt < 2`` (for the
    robust laws at least twice the declared ratio);
    with the true model the response from a unit offset is within 2 % of the continuous design's."""
    g = BENCH_LAWS[law]
    for kp, kd, ki, mu_max in (
        (g.kp_position, g.kd_position, g.ki_position, MAX_MASS_RATIO),
        (g.kp_attitude, g.kd_attitude, g.ki_attitude, MAX_INERTIA_RATIO),
    ):
        if ki == 0.0:  # the Jury bound of the PD loop, μ k_d Δt = 2, is the stability limit
            limit = 2.0 / (kd * DT)
            assert max(abs(np.linalg.eigvals(zoh_error_matrix(kp, kd, ki, DT, 0.99 * limit)))) < 1.0
            assert max(abs(np.linalg.eigvals(zoh_error_matrix(kp, kd, ki, DT, 1.01 * limit)))) > 1.0
            assert law == "pd" or limit >= 2 * mu_max * (1 - 1e-12)
        for mu in np.geomspace(0.3, mu_max if law != "pd" else 3.0, 11):
            rho = max(abs(np.linalg.eigvals(zoh_error_matrix(kp, kd, ki, DT, mu))))
            assert rho < 1.0 - 1e-3, (law, mu, rho)
        A = zoh_error_matrix(kp, kd, ki, DT)
        x0 = np.zeros(A.shape[0])
        x0[0] = 1.0
        sampled = zoh_response(A, x0, 400)
        # the continuous loop ẋ = F x, x = [e, ė, ∫e]
        F = np.array([[0.0, 1.0, 0.0], [-kp, -kd, -ki], [1.0, 0.0, 0.0]])[: A.shape[0], : A.shape[0]]
        step = expm(F * DT)
        continuous = zoh_response(step, x0, 400)
        assert np.abs(sampled - continuous).max() < 0.02, law


@pytest.mark.parametrize("mass_ratio", [1.0, 0.5, 2.0])
@pytest.mark.parametrize(
    "gains", [TrackingGains(), PID, TrackingGains(2.0, 1.0, 2.0, 1.0, 0.5, 0.5)], ids=["pd", "pid", "pid-2"]
)
def test_translation_from_an_offset_is_the_sampled_loop_of_the_analysis(gains, mass_ratio):
    """A body with its CoM at B holding a pose from a 0.3 m offset, the model's mass ``mass_ratio``
    times the truth's: the simulated error is exactly ``A^k x_0`` of :func:`zoh_error_matrix`
    (the analysis of docs/control.md#stability-with-zero-order-hold is the code's loop)."""
    truth = InertialParameters.from_com_inertia(8.0, np.zeros(3), np.diag([0.3, 0.4, 0.5]))
    model = InertialParameters.from_com_inertia(mass_ratio * 8.0, np.zeros(3), truth.inertia_C)
    goal = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    hold = ReferenceState.hold(goal)
    e0 = np.array([0.1, -0.2, 0.2])
    ctl = SE3TrackingController(model, gains, control_dt=DT)
    n = 200
    _, states, _ = run_closed_loop(truth, ctl, lambda t: hold, state_of(np.r_[e0, goal[3:]], np.zeros(6)), n)
    A = zoh_error_matrix(gains.kp_position, gains.kd_position, gains.ki_position, DT, mass_ratio)
    x0 = np.zeros(A.shape[0])
    x0[0] = 1.0
    np.testing.assert_allclose(states[:, 4:7], np.outer(zoh_response(A, x0, n), e0), atol=1e-12)
    integral = DT * states[:n, 4:7].sum(axis=0) if gains.has_integral else np.zeros(3)
    np.testing.assert_allclose(ctl.integral_state[0], integral, atol=1e-12)


def test_robust_gain_holds_a_model_errors_tracking_error_to_the_noise():
    """docs/control.md#choosing-the-gain: uncapped, ``δ a_max / ω_n² = σ``; the caps are
    ``ω_n Δt = MAX_OMEGA_DT`` (also for noise-free sensors) and ``1 / (2 μ_max Δt)``, shared with λ
    for the PID option; the benchmark's attitude loop keeps 1 rad/s (inertia up to 10× the truth's)."""
    w = robust_frequency(0.1, 0.05, 4e-3, DT)
    assert 0.1 * 0.05 / w**2 == pytest.approx(4e-3, rel=1e-12) and w * DT < MAX_OMEGA_DT
    assert robust_frequency(0.1, 0.05, 1e-3, DT) == MAX_OMEGA_DT / DT  # sqrt(5) capped at 2 rad/s
    assert robust_frequency(0.1, 0.05, 0.0, 0.1) == pytest.approx(1.0)
    assert robust_frequency(0.1, 0.05, 1e-3, DT, max_model_ratio=10.0) == pytest.approx(1.0)
    g = robust_tracking_gains(0.1, 0.05, 0.08, 1e-3, np.radians(0.1), DT)
    assert (g.natural_frequency_position, g.natural_frequency_attitude) == (2.0, pytest.approx(1.0))
    assert not g.has_integral and MAX_MASS_RATIO * g.kd_position * DT < 1.0
    assert MAX_INERTIA_RATIO * g.kd_attitude * DT == pytest.approx(1.0)  # half the stability limit 2
    loose = robust_tracking_gains(0.1, 0.05, 0.08, 4e-3, 8e-3, DT, max_inertia_ratio=1.0)
    assert loose.natural_frequency_attitude == pytest.approx(np.sqrt(0.1 * 0.08 / 8e-3))
    pid = robust_tracking_gains(0.1, 0.05, 0.08, 0.0, 0.0, DT, integral_fraction=0.25)
    assert pid.integral_rate_position == 0.25 * pid.natural_frequency_position
    assert (pid.natural_frequency_position + pid.integral_rate_position) * DT == pytest.approx(MAX_OMEGA_DT)
    for kwargs, match in (
        ({"relative_model_error": 0.0}, "relative_model_error"),
        ({"max_accel": -1.0}, "max_accel"),
        ({"noise_std": np.nan}, "noise_std"),
        ({"control_dt": 0.0}, "control_dt"),
        ({"max_model_ratio": 0.0}, "max_model_ratio"),
    ):
        args = {"relative_model_error": 0.1, "max_accel": 0.05, "noise_std": 1e-3, "control_dt": DT, **kwargs}
        with pytest.raises(ValueError, match=match):
            robust_frequency(**args)


def noisy_hold(gains, n, seed, sigma_p=1e-3, sigma_v=2e-3):
    """Hold a pose with the true model and white pose / twist sensor noise: the true position
    errors (n, 3) [m] after the first 200 steps."""
    robot = InertialParameters.from_com_inertia(8.0, np.zeros(3), np.diag([0.3, 0.4, 0.5]))
    model = RigidBodyModel.from_params(robot)
    ctl = SE3TrackingController(robot, gains, control_dt=DT)
    hold = ReferenceState.hold(np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    rng = np.random.default_rng(seed)
    x = state_of(hold.pose_I, np.zeros(6))
    out = []
    for k in range(n + 200):
        pose = pose_of(x)
        pose[:3] += rng.normal(scale=sigma_p, size=3)
        twist = x[7:13] + np.r_[np.zeros(3), rng.normal(scale=sigma_v, size=3)]
        x = integrate_interval(x, model, ctl.compute(pose, twist, hold), DT)
        if k >= 200:
            out.append(x[4:7].copy())
    return np.array(out)


def predicted_noise_std(gains, sigma_p=1e-3, sigma_v=2e-3):
    """The true position error's stationary std per axis of the sampled loop (zoh_error_matrix)
    driven by white pose and velocity noise: the discrete Lyapunov equation."""
    A = zoh_error_matrix(gains.kp_position, gains.kd_position, gains.ki_position, DT)
    B = np.array([0.5 * DT * DT, DT, 0.0])[: A.shape[0]]
    G = -np.outer(B, [gains.kp_position, gains.kd_position])  # inputs: pose and velocity noise
    P = solve_discrete_lyapunov(A, G @ np.diag([sigma_p**2, sigma_v**2]) @ G.T)
    return float(np.sqrt(P[0, 0]))


@pytest.mark.parametrize("law", ["pd", "robust", "robust-pid"])
def test_true_model_error_under_sensor_noise_is_the_predicted_one(law):
    """With the true model the sensor noise alone drives the error: its std is the sampled loop's
    Lyapunov prediction (within 10 %: 3 axes × 2000 steps, correlation time ≈ 1 s), and the
    robust law's is no larger than the original law's (0.36 against 0.46 mm predicted)."""
    gains = BENCH_LAWS[law]
    err = noisy_hold(gains, 2000, seed=11)
    predicted = predicted_noise_std(gains)
    assert np.std(err) == pytest.approx(predicted, rel=0.10)
    assert predicted <= predicted_noise_std(BENCH_LAWS["pd"]) * (1 + 1e-12)


def test_robust_law_cuts_the_wrong_mass_tracking_error():
    """A 60 %-mass model on a docking-like transfer (1.9 m in 15 s, peak 0.049 m/s², the plan's
    limit): the error is the low-frequency ``δ a_ref / (μ k_p)`` of docs/control.md#choosing-the-gain,
    so the robust gains (k_p = 4 /s²) cut it about 4× from the original law's, integral action cuts
    it further, and all decay once the reference stops; with the true model no law is worse than
    the original law (ZOH's residual)."""
    truth = InertialParameters.from_com_inertia(8.0, np.zeros(3), np.diag([0.3, 0.4, 0.5]))
    wrong = InertialParameters.from_com_inertia(0.6 * truth.mass, np.zeros(3), truth.inertia_C)
    start = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    traj = MinimumJerkTrajectory(start, np.array([1.5, 1.0, -0.5, 1.0, 0.0, 0.0, 0.0]), 15.0)
    rms, final = {}, {}
    for law in ("pd", "robust", "robust-pid"):
        for name, model in (("wrong", wrong), ("true", truth)):
            ctl = SE3TrackingController(model, BENCH_LAWS[law], control_dt=DT)
            _, states, _ = run_closed_loop(truth, ctl, traj, state_of(start, np.zeros(6)), 600)
            pos, _ = tracking_history(states, traj)
            rms[law, name] = np.sqrt(np.mean(pos[:300] ** 2))  # while the reference moves
            final[law, name] = pos[-1]
    assert rms["pd", "wrong"] > 0.01  # the original law: centimetres
    assert rms["robust", "wrong"] < 0.35 * rms["pd", "wrong"]
    assert rms["robust-pid", "wrong"] < rms["robust", "wrong"]
    for law in ("pd", "robust", "robust-pid"):
        assert final[law, "wrong"] < 1e-2 * rms["pd", "wrong"]  # bounded, and it decays at rest
        assert rms[law, "true"] <= rms["pd", "true"] * (1 + 1e-9)


def test_integral_state_anti_windup_swap_and_reset():
    """The integrals advance by ``e Δt`` per call, not while the wrench is saturated, survive a
    model swap and are cleared by ``reset_integral``; integral gains need ``control_dt``."""
    hold = ReferenceState.hold(np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    pose = np.array([0.2, -0.1, 0.05, 1.0, 0.0, 0.0, 0.0])
    tight = SE3TrackingController(LOADED, PID, force_limit_B=0.01, control_dt=DT)
    assert tight.compute_terms(pose, np.zeros(6), hold).saturated
    assert not tight.integral_state[0].any()  # saturated: frozen
    free = SE3TrackingController(LOADED, PID, control_dt=DT)
    first = free.compute(pose, np.zeros(6), hold)
    np.testing.assert_allclose(free.integral_state[0], DT * pose[:3], rtol=1e-15)
    second = free.compute(pose, np.zeros(6), hold)  # the integral now adds −k_i ∫e
    np.testing.assert_allclose(
        second[3:] - first[3:], -LOADED.mass * PID.ki_position * DT * pose[:3], rtol=1e-12
    )
    free.set_model_pi(PAPER_MAIN.pi)
    np.testing.assert_allclose(free.integral_state[0], 2 * DT * pose[:3], rtol=1e-15)
    free.reset_integral()
    assert not free.integral_state[0].any() and not free.integral_state[1].any()
    with pytest.raises(ValueError, match="control_dt"):
        SE3TrackingController(LOADED, PID)
    with pytest.raises(ValueError, match="control_dt"):
        SE3TrackingController(LOADED, control_dt=-0.05)
    with pytest.raises(ValueError, match="integral_rate_position"):
        TrackingGains(integral_rate_position=-1.0)
