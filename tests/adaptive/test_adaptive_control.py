"""adaptive.adaptive_control: the estimator → controller agent, the identification manoeuvre and the
docking plan (checked against finite differences, the plan's own limits and a simulated plant)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from adaptive.adaptive_control import (
    AdaptiveTrackingAgent,
    make_estimator,
)
from adaptive.control import SE3TrackingController
from adaptive.dualquat import (
    quat_conjugate,
    quat_from_rotation_vector,
    quat_multiply,
    quat_to_rotation_matrix,
    quat_to_rotation_vector,
)
from adaptive.estimator import EstimateResult, OnlineEstimator, Status
from adaptive.inertia import InertialParameters, attach_payload
from adaptive.robots import PAPER_MAIN
from adaptive.trajectory import ExcitationManoeuvre, MinimumJerkTrajectory, SequencedTrajectory
from freeflyer_env.docking_plan import plan_docking_trajectory
from freeflyer_env.dynamics import RigidBodyModel, integrate_interval
from freeflyer_env.payload import Payload, grasp_twist_B

Q0 = quat_from_rotation_vector([0.3, -0.5, 0.9])
CENTER = np.concatenate([[1.0, -2.0, 0.5], Q0])


def fd_twist(traj, t, h=1e-5):
    """Body twist from central differences of the pose (independent of the trajectory's formulas)."""
    a, b, c = traj(t - h), traj(t), traj(t + h)
    omega = quat_to_rotation_vector(quat_multiply(quat_conjugate(a.pose_I[3:]), c.pose_I[3:])) / (2 * h)
    v_B = quat_to_rotation_matrix(b.pose_I[3:]).T @ (c.pose_I[:3] - a.pose_I[:3]) / (2 * h)
    return np.concatenate([omega, v_B]), (c.twist_B - a.twist_B) / (2 * h)


@pytest.mark.parametrize("t", [0.3, 1.7, 2.5, 3.9])
def test_excitation_manoeuvre_twist_and_rate_match_finite_differences(t):
    ex = ExcitationManoeuvre(CENTER, 0.0, 4.0, amplitude_rad=0.4, amplitude_m=0.3)
    ref = ex(t)
    twist_fd, twist_dot_fd = fd_twist(ex, t)
    np.testing.assert_allclose(ref.twist_B, twist_fd, atol=1e-8)
    np.testing.assert_allclose(ref.twist_dot_B, twist_dot_fd, atol=1e-5)
    assert np.linalg.norm(ref.twist_B[:3]) > 1e-3  # it actually moves


def test_excitation_manoeuvre_rests_at_both_ends_and_turns_about_every_axis():
    ex = ExcitationManoeuvre(CENTER, 2.0, 4.0)
    for t in (2.0, 6.0, 1.0, 7.0):
        ref = ex(t)
        np.testing.assert_array_equal(ref.pose_I, CENTER)
        np.testing.assert_array_equal(ref.twist_B, np.zeros(6))
    for t in (2.0 + 1e-4, 6.0 - 1e-4):  # continuous: pose, twist and twist rate -> rest values
        ref = ex(t)
        np.testing.assert_allclose(ref.pose_I, CENTER, atol=1e-9)
        np.testing.assert_allclose(ref.twist_B, 0.0, atol=1e-6)
        np.testing.assert_allclose(ref.twist_dot_B, 0.0, atol=1e-3)
    omegas = np.array([ex(t).twist_B[:3] for t in np.linspace(2.05, 5.95, 80)])
    assert np.linalg.svd(omegas, compute_uv=False)[-1] > 0.1 * np.linalg.svd(omegas, compute_uv=False)[0]


def test_excitation_and_sequence_validation():
    with pytest.raises(ValueError, match="rotation_cycles"):
        ExcitationManoeuvre(CENTER, 0.0, 4.0, rotation_cycles=(0.5, 0.7, 1.0))
    with pytest.raises(ValueError, match="duration"):
        ExcitationManoeuvre(CENTER, 0.0, 0.0)
    with pytest.raises(ValueError, match="amplitude_rad"):
        ExcitationManoeuvre(CENTER, 0.0, 1.0, amplitude_rad=-0.1)
    a = MinimumJerkTrajectory(CENTER, CENTER, 1.0, t_start=0.0)
    b = MinimumJerkTrajectory(CENTER, CENTER, 1.0, t_start=1.5)
    with pytest.raises(ValueError, match="pieces"):
        SequencedTrajectory((a, b))
    with pytest.raises(ValueError, match="pieces"):
        SequencedTrajectory(())


def test_docking_plan_passes_its_waypoints_within_its_limits():
    start = np.concatenate([[2.0, 0.8, -0.5], quat_from_rotation_vector([1.0, 2.0, -0.5])])
    port = np.concatenate([[0.0, 0.0, 0.0], quat_from_rotation_vector([0.0, 0.0, 0.4])])
    pickup = np.array([1.0, 0.2, -0.1])
    plan = plan_docking_trajectory(start, pickup, port, max_speed=0.2, max_accel=0.04)
    traj = plan.trajectory
    n = -quat_to_rotation_matrix(port[3:])[:, 0]
    np.testing.assert_allclose(traj(0.0).pose_I, start, atol=1e-12)
    at_pick = traj(plan.t_pickup)
    np.testing.assert_allclose(at_pick.pose_I[:3], pickup, atol=1e-9)
    np.testing.assert_allclose(at_pick.twist_B, 0.0, atol=1e-9)
    at_standoff = traj(plan.t_standoff)
    np.testing.assert_allclose(at_standoff.pose_I[:3], port[:3] + 0.25 * n, atol=1e-9)
    assert abs(at_standoff.pose_I[3:] @ port[3:]) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(traj(plan.t_end + 5.0).pose_I, port, atol=1e-12)
    assert plan.t_pickup < plan.t_excitation[0] < plan.t_excitation[1] < plan.t_standoff < plan.t_end
    # speed and inertial acceleration of B within the limits; the final approach is along -n
    ts = np.arange(0.0, plan.t_end, 0.01)
    p = np.array([traj(t).pose_I[:3] for t in ts])
    v = np.diff(p, axis=0) / 0.01
    a = np.diff(v, axis=0) / 0.01
    assert np.max(np.linalg.norm(v, axis=1)) <= 0.2 * 1.001
    moving = (ts[1:-1] < plan.t_excitation[0]) | (ts[1:-1] > plan.t_excitation[1])  # min-jerk phases
    assert np.max(np.linalg.norm(a[moving], axis=1)) <= 0.04 * 1.01
    final = p[ts > plan.t_standoff] - port[:3]
    lateral = final - np.outer(final @ n, n)
    assert np.max(np.linalg.norm(lateral, axis=1)) < 1e-9
    # continuous: no jumps between consecutive samples at 0.01 s
    assert np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) < 0.2 * 0.01 * 1.01


class SpyEstimator(OnlineEstimator):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls = []

    def update(self, t, pose, wrench_B, twist_B=None):
        self.calls.append(
            (t, np.array(pose), np.array(wrench_B), None if twist_B is None else np.array(twist_B))
        )
        return super().update(t, pose, wrench_B, twist_B)


@pytest.mark.parametrize("method", ["dqvi4", "fd"])
def test_agent_feeds_the_commanded_wrench_and_measured_pose(method):
    traj = MinimumJerkTrajectory(CENTER, CENTER, 1.0)
    ctrl = SE3TrackingController(PAPER_MAIN)
    est = SpyEstimator(method, 0.05, prior=PAPER_MAIN)
    agent = AdaptiveTrackingAgent(ctrl, traj, est)
    pose = CENTER.copy()
    pose[:3] += [0.01, -0.02, 0.0]
    twist = np.array([0.01, 0.0, -0.02, 0.03, 0.0, 0.01])
    w = agent.act(0.0, pose, twist)
    np.testing.assert_array_equal(w, ctrl.compute(pose, twist, traj(0.0)))
    t, pose_seen, wrench_seen, twist_seen = est.calls[0]
    assert t == 0.0
    np.testing.assert_array_equal(pose_seen, pose)
    np.testing.assert_array_equal(wrench_seen, w)
    if method == "fd":
        np.testing.assert_array_equal(twist_seen, twist)
    else:
        assert twist_seen is None


def test_agent_validation():
    traj = MinimumJerkTrajectory(CENTER, CENTER, 1.0)
    ctrl = SE3TrackingController(PAPER_MAIN)
    with pytest.raises(ValueError, match="controller"):
        AdaptiveTrackingAgent("pd", traj)
    with pytest.raises(ValueError, match="trajectory"):
        AdaptiveTrackingAgent(ctrl, 3.0)
    with pytest.raises(ValueError, match="estimator"):
        AdaptiveTrackingAgent(ctrl, traj, estimator="dqvi4")
    with pytest.raises(ValueError, match="min_excitation_rcond"):
        AdaptiveTrackingAgent(ctrl, traj, min_excitation_rcond=1.5)
    with pytest.raises(ValueError, match="max_residual_rms"):
        AdaptiveTrackingAgent(ctrl, traj, max_residual_rms=0.0)
    with pytest.raises(ValueError, match="max_relative_std"):
        AdaptiveTrackingAgent(ctrl, traj, max_relative_std=-1.0)
    with pytest.raises(ValueError, match="partial_adoption"):
        AdaptiveTrackingAgent(ctrl, traj, partial_adoption="yes")
    with pytest.raises(ValueError, match="partial_max_relative_std"):
        AdaptiveTrackingAgent(ctrl, traj, partial_max_relative_std=0.0)


def test_make_estimator_builds_change_detection_or_explicit_forgetting():
    choice = make_estimator("dqvi4", 0.05, PAPER_MAIN)
    assert choice.description == "change detection" and choice.estimator.detect_changes
    assert choice.estimator.forgetting == 1.0 and choice.max_residual_rms is None
    off = make_estimator("fd", 0.05, PAPER_MAIN, detect_changes=False, forgetting=0.9)
    assert off.estimator.forgetting == 0.9 and off.estimator.method == "fd"
    assert not off.estimator.detect_changes and off.max_residual_rms == 1e-3
    assert "forgetting" in off.description


def test_agent_keeps_its_prior_while_the_auto_smoother_warms_up():
    """Noisy poses, default ``smooth="auto"``: for its first 10 s the estimator returns the prior
    without data (``warming_up``); the agent must fly on its initial model meanwhile."""
    choice = make_estimator("dqvi4", 0.05, PAPER_MAIN)
    agent = AdaptiveTrackingAgent(
        SE3TrackingController(PAPER_MAIN), docking_like_trajectory(), choice.estimator
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        masses, errors, _ = fly(agent, t_grasp=20.0, duration=9.5, pose_noise=1e-3)
    assert agent.last_estimate is not None and agent.last_estimate.status is Status.WARMING_UP
    assert not agent.last_estimate.from_data
    assert np.all(masses == PAPER_MAIN.mass) and agent.n_model_updates == 0
    assert math.isfinite(errors.max())


# ---------------------------------------------------------------------------------------- closed loop
PAYLOAD = Payload.box(4.0, [0.3, 0.2, 0.25], [0.25, -0.3, 0.1], name="test payload")


def fly(agent, t_grasp=2.8, duration=8.0, h=0.05, pose_noise=0.0):
    """The plant (the env's integrator, not the estimator's model): PAPER_MAIN, grasping PAYLOAD
    (at rest) at ``t_grasp`` with momentum conservation; the agent never hears of it.  Optional
    white pose noise: ``pose_noise`` [m] on the position, ``pose_noise`` [rad] per attitude axis."""
    rng = np.random.default_rng(5)
    params = PAPER_MAIN
    model = RigidBodyModel.from_params(params)
    x = np.concatenate([[1.0, 0, 0, 0], [0.0, 0, 0], np.zeros(6)])
    x[0:4] = Q0
    masses, errors = [], []
    for k in range(round(duration / h)):
        t = k * h
        pose = np.concatenate([x[4:7], x[0:4]])
        if pose_noise > 0.0:
            pose[:3] += pose_noise * rng.standard_normal(3)
            pose[3:] = quat_multiply(pose[3:], quat_from_rotation_vector(pose_noise * rng.standard_normal(3)))
        w = agent.act(t, pose, x[7:13])
        masses.append(agent.controller.model.mass)
        errors.append(np.linalg.norm(pose[:3] - agent.last_reference.pose_I[:3]))
        x = integrate_interval(x, model, w, h)
        if abs((k + 1) * h - t_grasp) < 1e-9:
            params, twist = grasp_twist_B(params, x[7:13], x[0:4], PAYLOAD)
            x[7:13] = twist
            model = RigidBodyModel.from_params(params)
    return np.array(masses), np.array(errors), params


def docking_like_trajectory():
    """0.3 m in 3 s (the grasp at 2.8 s, still moving), hold, a 4 s identification manoeuvre."""
    start = np.concatenate([[0.0, 0, 0], Q0])
    goal = np.concatenate([[0.3, 0.1, 0], Q0])
    return SequencedTrajectory(
        (
            MinimumJerkTrajectory(start, goal, 3.0, t_start=0.0),
            MinimumJerkTrajectory(goal, goal, 0.5, t_start=3.0),
            ExcitationManoeuvre(goal, 3.5, 4.0),
        )
    )


def test_adaptive_agent_converges_to_the_new_body_and_only_adopts_consistent_fits():
    choice = make_estimator("dqvi4", 0.05, PAPER_MAIN, detect_changes=False)
    agent = AdaptiveTrackingAgent(
        SE3TrackingController(PAPER_MAIN), docking_like_trajectory(), choice.estimator, max_residual_rms=1e-3
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        masses, _, truth = fly(agent)
    m0, m1 = PAPER_MAIN.mass, truth.mass
    assert masses[0] == m0
    assert masses[-1] == pytest.approx(m1, rel=1e-3)
    final = agent.controller.model
    np.testing.assert_allclose(final.com_B, truth.com_B, atol=1e-3)
    np.testing.assert_allclose(final.inertia_B, truth.inertia_B, atol=2e-2 * np.max(truth.inertia_B))
    # every model the controller used was (close to) one of the two true bodies
    near_old = np.abs(masses - m0) <= 0.01 * m0
    near_new = np.abs(masses - m1) <= 0.01 * m1
    assert np.all(near_old | near_new)
    assert agent.n_model_updates >= 1


@pytest.mark.parametrize("gate", ["none", "precision only"])
def test_without_the_fit_gates_forgetting_adopts_a_fit_of_neither_body(gate):
    """Why the gates exist (while the estimator has no change detection): the rows straddling the
    grasp's momentum jump make fits that are neither the old nor the new body; either gate (the
    residual's, or the precision's, whose standard errors the straddling residual inflates) keeps
    them out."""
    choice = make_estimator("dqvi4", 0.05, PAPER_MAIN, detect_changes=False)
    agent = AdaptiveTrackingAgent(
        SE3TrackingController(PAPER_MAIN),
        docking_like_trajectory(),
        choice.estimator,
        max_relative_std=None if gate == "none" else 0.05,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        masses, _, truth = fly(agent)
    m0, m1 = PAPER_MAIN.mass, truth.mass
    far = (np.abs(masses - m0) > 0.05 * m0) & (np.abs(masses - m1) > 0.05 * m1)
    assert far.any() == (gate == "none")
    if gate != "none":
        assert masses[-1] == pytest.approx(m1, rel=1e-3)


@pytest.mark.parametrize("max_relative_std", [None, 0.05])
def test_precision_gate_keeps_noisy_raw_fits_out_of_the_controller(max_relative_std):
    """0.2 mm / 0.2 mrad pose noise, no smoothing (``smooth="none"``): raw DQVI4 fits are far off
    (docs/smoothing.md#error-model).
    Without the precision test the controller adopts them; with it (the default) it keeps models
    near the true bodies (here: its prior).

    The noise level is where this premise holds: at 1 mm the estimator's own mass-significance
    rule already calls every raw fit ``insufficient_excitation`` (the LS mass is within a few
    standard errors of the margin), so no fit reaches the agent and the gate is not exercised.
    At 0.2 mm some raw fits pass the estimator's rule with a wrong mass (0.04-1.6 kg for 5 kg);
    only the agent's gate keeps them out of the controller."""
    choice = make_estimator(
        "dqvi4", 0.05, PAPER_MAIN, detect_changes=False, residual_gate=None, smooth="none"
    )
    agent = AdaptiveTrackingAgent(
        SE3TrackingController(PAPER_MAIN),
        docking_like_trajectory(),
        choice.estimator,
        max_relative_std=max_relative_std,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        masses, _, truth = fly(agent, pose_noise=2e-4)
    m0, m1 = PAPER_MAIN.mass, truth.mass
    near = (np.abs(masses - m0) <= 0.05 * m0) | (np.abs(masses - m1) <= 0.05 * m1)
    if max_relative_std is None:
        assert not near.all()
    else:
        assert near.all()


def test_fixed_model_agent_keeps_its_model():
    agent = AdaptiveTrackingAgent(SE3TrackingController(PAPER_MAIN), docking_like_trajectory())
    masses, errors, truth = fly(agent, duration=4.0)
    assert np.all(masses == PAPER_MAIN.mass) and not agent.adaptive
    assert math.isfinite(errors.max())
    agent.set_model(InertialParameters.from_pi(truth.pi))
    assert agent.controller.model.mass == pytest.approx(truth.mass)


# ---------------------------------------------------------------------------------------- partial adoption
class ScriptedEstimator(OnlineEstimator):
    """Returns one crafted CONVERGED fit with chosen standard errors: ``R = diag(1/se)`` and
    ``rss = n_rows − 10`` make ``standard_errors == se`` (σ̂ = 1, no noise inflation)."""

    def __init__(self, pi, se):
        super().__init__("dqvi4", 0.05, prior=PAPER_MAIN, detect_changes=True)
        self.pi_fit, self.se = np.asarray(pi, float), np.asarray(se, float)

    def update(self, t, pose, wrench_B, twist_B=None):
        n_rows = 600
        return EstimateResult(
            t=t, pi=self.pi_fit.copy(), status=Status.CONVERGED, n_samples=100, n_rows=n_rows,
            rss=float(n_rows - 10), excitation_rcond=1.0, constraint_active=False, from_data=True,
            R=np.diag(1.0 / self.se),
        )  # fmt: skip


def _scripted_fit(inertia_rel_se, mass_rel_se, com_se_m):
    """The true grasped body (PAPER_MAIN + PAYLOAD) with its J_C 30 % off, and the fit's standard
    errors: relative on ‖J₆‖ and m, absolute [m] on ‖m r‖/m."""
    truth = attach_payload(PAPER_MAIN, PAYLOAD.params)
    fit = InertialParameters.from_com_inertia(truth.mass, truth.com_B, 1.3 * truth.inertia_C)
    pi = fit.pi
    se = np.concatenate(
        [
            np.full(6, inertia_rel_se * np.linalg.norm(pi[:6]) / math.sqrt(6.0)),
            np.full(3, com_se_m * fit.mass / math.sqrt(3.0)),
            [mass_rel_se * fit.mass],
        ]
    )
    return truth, fit, se


def test_partial_adoption_takes_mass_and_com_with_the_priors_inertia_about_the_com():
    """Imprecise inertia (20 %), precise mass (0.5 %) and CoM (5 mm): the controller gets m̂ and r̂
    with the prior's J_C moved to B by the parallel-axis theorem (computed here independently)."""
    truth, fit, se = _scripted_fit(0.20, 0.005, 0.005)
    est = ScriptedEstimator(fit.pi, se)
    rel = est.update(0.0, CENTER, np.zeros(6)).relative_std
    assert rel["inertia"] == pytest.approx(0.20) and rel["mass"] == pytest.approx(0.005)
    agent = AdaptiveTrackingAgent(SE3TrackingController(PAPER_MAIN), docking_like_trajectory(), est)
    agent.act(0.0, CENTER, np.zeros(6))
    model = agent.controller.model
    assert agent.n_model_updates == 1 and agent.n_partial_updates == 1
    assert model.mass == pytest.approx(truth.mass, rel=1e-12)
    np.testing.assert_allclose(model.com_B, truth.com_B, atol=1e-12)
    r, m = truth.com_B, truth.mass
    r0, m0 = PAPER_MAIN.com_B, PAPER_MAIN.mass
    J_C_prior = PAPER_MAIN.inertia_B - m0 * (r0 @ r0 * np.eye(3) - np.outer(r0, r0))
    expected_J_B = J_C_prior + m * (r @ r * np.eye(3) - np.outer(r, r))
    np.testing.assert_allclose(model.inertia_B, expected_J_B, rtol=1e-12, atol=1e-12)
    assert model.is_physically_consistent()
    # a second identical fit changes nothing (the composed model is already in place)
    agent.act(0.05, CENTER, np.zeros(6))
    assert agent.n_model_updates == 1


@pytest.mark.parametrize(
    ("case", "errors"),
    [("all precise", (0.01, 0.005, 0.005)), ("option off", (0.20, 0.005, 0.005)),
     ("mass imprecise", (0.20, 0.10, 0.005)), ("com imprecise", (0.20, 0.005, 0.08)),
     ("above the partial tolerance", (0.20, 0.03, 0.005))],
)  # fmt: skip
def test_partial_adoption_only_when_the_inertia_alone_fails(case, errors):
    _, fit, se = _scripted_fit(*errors)
    agent = AdaptiveTrackingAgent(
        SE3TrackingController(PAPER_MAIN),
        docking_like_trajectory(),
        ScriptedEstimator(fit.pi, se),
        partial_adoption=case != "option off",
        partial_max_relative_std=0.02,
    )
    agent.act(0.0, CENTER, np.zeros(6))
    model = agent.controller.model
    if case == "all precise":  # the whole estimate, its own inertia included
        np.testing.assert_allclose(model.pi, fit.pi, rtol=1e-12)
        assert agent.n_partial_updates == 0
    else:
        assert agent.n_model_updates == 0 and model == PAPER_MAIN


def test_partial_adoption_default_is_dqvi4_with_change_detection_only():
    """FD fits on noisy twists and forgetting fits across a change have biased, precise-looking
    mass (see the class docstring): partial adoption is off for them unless asked for."""

    def agent(method, detect, **kw):
        est = OnlineEstimator(method, 0.05, prior=PAPER_MAIN, detect_changes=detect)
        return AdaptiveTrackingAgent(SE3TrackingController(PAPER_MAIN), docking_like_trajectory(), est, **kw)

    assert agent("dqvi4", True).partial_adoption
    assert not agent("fd", True).partial_adoption
    assert not agent("dqvi4", False).partial_adoption
    assert agent("fd", True, partial_adoption=True).partial_adoption
    assert not agent("dqvi4", True, partial_adoption=False).partial_adoption


# ---------------------------------------------------------------------------------------- added body
from adaptive.adaptive_control import (  # noqa: E402
    ADDED_MASS_Z,
    added_body_pi,
    point_mass_inertia6,
    shifted_inertia_pi,
)
from adaptive.inertia import is_pd_pseudo_inertia  # noqa: E402


def test_added_body_is_exact_for_a_point_mass_payload_and_the_least_inertia_otherwise():
    m, r = 4.0, np.array([0.25, -0.3, 0.1])
    point = PAPER_MAIN.pi + np.array([*point_mass_inertia6(m * r, m), *(m * r), m])
    np.testing.assert_allclose(
        added_body_pi(PAPER_MAIN.pi, point[9], point[6:9]), point, rtol=1e-12, atol=1e-14
    )
    J_own = np.diag([0.02, 0.03, 0.04])
    loaded = attach_payload(PAPER_MAIN, InertialParameters.from_com_inertia(m, r, J_own))
    guess = added_body_pi(PAPER_MAIN.pi, loaded.mass, loaded.first_moment_B)
    assert is_pd_pseudo_inertia(guess.tolist())
    # the guess misses exactly the payload's own inertia about its CoM (positive semidefinite)
    np.testing.assert_allclose(
        loaded.inertia_B - InertialParameters.from_pi(guess).inertia_B, J_own, atol=1e-12
    )
    with pytest.raises(ValueError, match="mass"):
        added_body_pi(PAPER_MAIN.pi, PAPER_MAIN.mass * 0.9, PAPER_MAIN.first_moment_B)


def test_shifted_inertia_keeps_the_inertia_about_the_com():
    out = InertialParameters.from_pi(shifted_inertia_pi(PAPER_MAIN.pi, 7.5, [0.3, 0.1, -0.2]))
    np.testing.assert_allclose(out.inertia_C, PAPER_MAIN.inertia_C, atol=1e-12)
    assert out.mass == 7.5 and np.allclose(out.first_moment_B, [0.3, 0.1, -0.2])
    c, m = np.array([0.3, -0.2, 0.5]), 2.0
    r = c / m
    J = m * (r @ r * np.eye(3) - np.outer(r, r))
    np.testing.assert_allclose(
        point_mass_inertia6(c, m), [J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]]
    )


def test_after_a_change_partial_adoption_adds_the_payload_as_a_point_mass():
    """Noisy poses (1 mm / 1 mrad), the default agent: once mass and CoM pass the gate after the
    grasp, the controller's inertia is the body before the grasp plus the estimated payload as a
    point mass (:func:`added_body_pi` of its model at the change)."""
    choice = make_estimator("dqvi4", 0.05, PAPER_MAIN)
    start = np.concatenate([[0.0, 0, 0], Q0])
    goal = np.concatenate([[0.3, 0.1, 0], Q0])
    trajectory = SequencedTrajectory(
        (
            MinimumJerkTrajectory(start, goal, 3.0, t_start=0.0),
            ExcitationManoeuvre(goal, 3.0, 8.0, 0.05, 0.03),
            MinimumJerkTrajectory(goal, goal, 1.5, t_start=11.0),
            ExcitationManoeuvre(goal, 12.5, 8.0, 0.05, 0.03),
        )
    )
    agent = AdaptiveTrackingAgent(SE3TrackingController(PAPER_MAIN), trajectory, choice.estimator)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, _, truth = fly(agent, t_grasp=12.0, duration=22.0, pose_noise=1e-3)
    base = agent._base_pi  # the model when the estimator last reported a change
    assert agent.n_partial_updates >= 1 and base is not None
    assert [c.test for c in choice.estimator.changes] and base[9] < 0.5 * (PAPER_MAIN.mass + truth.mass)
    model = agent.controller.model_pi
    assert model[9] > base[9]  # heavier: the payload's mass is seen
    np.testing.assert_allclose(model, added_body_pi(base, model[9], model[6:9]), rtol=1e-12, atol=1e-12)


def test_lazy_agent_reads_the_consistent_estimate_only_to_adopt_it():
    """``consistency="lazy"``: the agent adopts the same models as with the SDP at every update
    (1e-9 relative) on data whose least-squares fit is inconsistent, with far fewer solves."""
    truth = InertialParameters.from_com_inertia(5.0, [0.0, 0.0, 0.0], np.diag([0.05, 0.05, 0.3]))
    models = {}
    solves = {}
    for mode in ("always", "lazy"):
        est = OnlineEstimator(
            "dqvi4", 0.05, prior=PAPER_MAIN, consistency=mode, smooth="none", detect_changes=True
        )
        agent = AdaptiveTrackingAgent(
            SE3TrackingController(PAPER_MAIN),
            docking_like_trajectory(),
            est,
            partial_adoption=False,
            min_change_std=None,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fly(agent, pose_noise=0.0)
        models[mode] = agent.controller.model_pi
        solves[mode] = est.solver_stats.n_solves
    np.testing.assert_allclose(models["lazy"], models["always"], rtol=1e-9)
    assert solves["lazy"] <= solves["always"]
    del truth


def test_identified_is_the_full_precision_gate():
    for tol in (0.05, 0.1):
        choice = make_estimator("dqvi4", 0.05, PAPER_MAIN)
        agent = AdaptiveTrackingAgent(
            SE3TrackingController(PAPER_MAIN),
            docking_like_trajectory(),
            choice.estimator,
            max_relative_std=tol,
        )
        assert not agent.identified()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fly(agent)
        rel = agent.last_estimate.relative_std
        assert agent.identified() == (max(rel.values()) <= tol)
    assert agent.identified()  # noise-free: within 10 % after 4 s of the manoeuvre
    with pytest.raises(ValueError, match="min_change_std"):
        AdaptiveTrackingAgent(
            SE3TrackingController(PAPER_MAIN), docking_like_trajectory(), min_change_std=-1.0
        )
    assert not AdaptiveTrackingAgent(
        SE3TrackingController(PAPER_MAIN), docking_like_trajectory()
    ).identified()


def test_excitation_manoeuvre_sample_equals_its_calls():
    m = ExcitationManoeuvre(CENTER, 1.0, 6.0, 0.07, 0.03)
    times = np.concatenate([[0.0, 1.0], np.linspace(1.0, 7.0, 97), [7.0, 9.0]])
    poses, twists, rates = m.sample(times)
    for k, t in enumerate(times):
        ref = m(t)
        np.testing.assert_allclose(poses[k], ref.pose_I, atol=1e-13)
        np.testing.assert_allclose(twists[k], ref.twist_B, atol=1e-13)
        np.testing.assert_allclose(rates[k], ref.twist_dot_B, atol=1e-10)
    with pytest.raises(ValueError, match="times"):
        m.sample([np.nan])


def test_a_notified_grasp_refuses_lighter_estimates():
    est = OnlineEstimator("dqvi4", 0.05, prior=PAPER_MAIN, smooth="none")
    agent = AdaptiveTrackingAgent(SE3TrackingController(PAPER_MAIN), docking_like_trajectory(), est)
    agent.act(0.0, CENTER, np.zeros(6))
    with pytest.raises(ValueError, match="kind"):
        agent.notify_change(None, "lift")
    agent.notify_change(None, "grasp")

    def precise(pi):
        return EstimateResult(
            1.0, pi, Status.CONVERGED, 100, 600, 1e-12, 0.5, False, True, (), np.eye(10) * 1e6
        )

    lighter = PAPER_MAIN.pi * 0.9
    agent._maybe_swap(precise(lighter))
    assert agent.n_model_updates == 0  # a grasp cannot make the body lighter
    heavier = attach_payload(
        PAPER_MAIN, InertialParameters.from_com_inertia(2.0, [0.2, 0, 0], np.eye(3) * 0.01)
    ).pi
    agent._maybe_swap(precise(heavier))
    assert agent.n_model_updates == 1
    np.testing.assert_allclose(agent.controller.model_pi, heavier)
    agent.notify_change(None, "release")  # now only lighter ones
    agent._maybe_swap(precise(heavier * 1.1))
    assert agent.n_model_updates == 1


def test_added_body_only_when_the_added_mass_is_determined():
    """Partial adoption composes the payload as a point mass only when the added mass
    ``Δm = m̂ − m_base`` is significantly positive (``Δm > z · se(m̂)``, z = ADDED_MASS_Z); a
    ``Δm`` within its noise (e.g. a base made lighter by an earlier biased adoption) would put the
    point mass at ``r_p = Δc/Δm`` metres away with an inertia many times the body's, so the current
    model's inertia about its CoM is shifted instead (docs/docking.md#adoption)."""
    agent = AdaptiveTrackingAgent(SE3TrackingController(PAPER_MAIN), docking_like_trajectory())
    base = PAPER_MAIN.pi.copy()
    agent._base_pi = base
    dm, dc = 0.4, np.array([0.3, -0.2, 0.1])  # r_p = Δc/Δm ≈ 0.94 m
    pi = [0.0] * 6 + [*(base[6:9] + dc), base[9] + dm]
    determined = agent._composed_pi(pi, mass_se=0.9 * dm / ADDED_MASS_Z)
    np.testing.assert_allclose(determined, added_body_pi(base, pi[9], pi[6:9]), rtol=1e-12, atol=1e-12)
    undetermined = agent._composed_pi(pi, mass_se=1.1 * dm / ADDED_MASS_Z)
    np.testing.assert_allclose(
        undetermined, shifted_inertia_pi(agent.controller.model_pi, pi[9], pi[6:9]), rtol=1e-12, atol=1e-12
    )
    # the added point mass's inertia about B has trace 2 Δm |r_p|² = 2 |Δc|²/Δm: unbounded as Δm → 0
    added_trace = float(np.sum(determined[:3]) - np.sum(base[:3]))
    assert added_trace == pytest.approx(2.0 * float(dc @ dc) / dm, rel=1e-12)
    assert is_pd_pseudo_inertia(undetermined.tolist())
