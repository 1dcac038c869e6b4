"""The simulator's fast integrator against the solve_ivp reference, physics and closed forms."""

from __future__ import annotations

import numpy as np
import pytest

import freeflyer_env.dynamics as dyn
from adaptive.dualquat import (
    quat_from_rotation_vector,
    quat_multiply,
    quat_to_rotation_matrix,
    rotation_angle_between,
)
from adaptive.inertia import InertialParameters, box_inertia_C
from adaptive.robots import ASTROBEE, PAPER_MAIN, PAPER_SET_I
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import (
    BatchRigidBodyModel,
    RigidBodyModel,
    initial_state,
    integrate_interval,
    integrate_interval_batch,
    integrate_interval_reference,
    kinetic_energy,
    simulate,
    simulate_reference,
    spatial_momentum_I,
    substep_count,
)
from freeflyer_env.state import IDX_OMEGA, IDX_P, IDX_Q, IDX_TWIST, IDX_V

DT = 0.05
TOL = 1e-9  # m and rad, the accuracy target against the DOP853 (rtol = atol = 1e-12) reference


def errors(X: np.ndarray, X_ref: np.ndarray) -> tuple[float, float]:
    """Largest position error [m] and attitude error [rad] over a trajectory."""
    pos = float(np.abs(X[:, IDX_P] - X_ref[:, IDX_P]).max())
    att = float(np.max(rotation_angle_between(X[:, IDX_Q], X_ref[:, IDX_Q])))
    return pos, att


def tumbling_body() -> InertialParameters:
    """CoM offset and products of inertia (J_C not diagonal in body axes), all three moments distinct."""
    J_box = box_inertia_C(3.0, [0.4, 0.7, 1.0])
    Rot = quat_to_rotation_matrix(quat_from_rotation_vector([0.3, -0.5, 0.4]))
    return InertialParameters.from_com_inertia(3.0, [0.1, -0.05, 0.2], Rot @ J_box @ Rot.T)


@pytest.fixture(scope="module")
def paper_run() -> tuple[np.ndarray, np.ndarray]:
    """The paper's excitation on PAPER_MAIN for 30 s and its solve_ivp reference (~5 s, computed once)."""
    W = paper_excitation(600, DT, PAPER_MAIN)
    return W, simulate_reference(initial_state(), PAPER_MAIN, W, DT)


# ------------------------------------------------------------------------------------------ accuracy
def test_paper_run_30s_matches_reference(paper_run):
    W, X_ref = paper_run
    X = simulate(initial_state(), PAPER_MAIN, W, DT)
    pos, att = errors(X, X_ref)
    assert pos <= TOL and att <= TOL, (pos, att)
    np.testing.assert_allclose(X[:, IDX_TWIST], X_ref[:, IDX_TWIST], rtol=0, atol=TOL)
    # the run is not trivial: the body moves metres and spins at up to ~2 rad/s
    assert np.abs(X_ref[:, IDX_P]).max() > 5.0 and np.linalg.norm(X_ref[:, IDX_OMEGA], axis=1).max() > 1.0


@pytest.mark.parametrize(
    ("case", "params", "scale", "with_disturbance"),
    [
        ("amplitudes x3", PAPER_MAIN, 3.0, False),
        ("astrobee, body-scaled", ASTROBEE, 1.0, False),
        ("disturbance acceleration", PAPER_MAIN, 1.0, True),
    ],
)
def test_other_runs_10s_match_reference(case, params, scale, with_disturbance):
    n = 200
    W = scale * paper_excitation(n, DT, params)
    t = np.arange(n) * DT
    D = None
    if with_disturbance:
        D = np.array([0.02, -0.01, 0.03, 0.01, 0.005, -0.02]) * np.sin(0.7 * t + 0.3)[:, None]
    x0 = initial_state(q_IB=(0.8, 0.2, -0.4, 0.3), omega_B=(0.1, -0.2, 0.15), v_B=(0.05, 0.0, -0.1))
    X_ref = simulate_reference(x0, params, W, DT, D)
    X = simulate(x0, params, W, DT, D)
    pos, att = errors(X, X_ref)
    assert pos <= TOL and att <= TOL, (case, pos, att)
    if scale > 1.0:  # the substep rule did subdivide this faster run
        turn = np.linalg.norm(X_ref[:, IDX_OMEGA], axis=1).max() * DT
        assert substep_count(turn / DT, 0.0, DT) >= 3


def test_single_interval_matches_reference_with_everything_on():
    params = tumbling_body()
    x0 = initial_state(
        q_IB=(0.8, 0.2, -0.4, 0.3), p_I=(0.5, -1, 2), omega_B=(1.0, -0.7, 1.5), v_B=(0.3, -0.2, 0.1)
    )
    W = np.array([0.2, -0.1, 0.3, 1.0, -2.0, 0.5])
    d = np.array([0.05, 0.02, -0.03, 0.1, -0.05, 0.02])
    ref = integrate_interval_reference(x0, params, W, 0.2, d)
    np.testing.assert_allclose(
        integrate_interval(x0, RigidBodyModel.from_params(params), W, 0.2, d), ref, atol=1e-12
    )


def test_convergence_order_is_eight(monkeypatch):
    """Error of one 1 s interval of a fast tumble (|ω| ≈ 3.9 rad/s) against a forced number of
    substeps n: the slope of log(error) against log(1/n) is the scheme's order.

    The tight reference is the same scheme with 400 substeps (error ~1e-15), itself checked against
    solve_ivp at rtol = atol = 1e-13 (whose own error, ~1e-13, would hide the smallest errors)."""
    params = tumbling_body()
    x0 = initial_state(
        q_IB=(0.8, 0.2, -0.4, 0.3), p_I=(0.5, -1, 2), omega_B=(2.0, -1.5, 3.0), v_B=(0.3, -0.2, 0.1)
    )
    W = np.array([0.2, -0.1, 0.3, 1.0, -2.0, 0.5])
    model = RigidBodyModel.from_params(params)

    def with_substeps(n: int) -> np.ndarray:
        monkeypatch.setattr(dyn, "substep_count", lambda *_args: n)
        return integrate_interval(x0, model, W, 1.0)

    ref = with_substeps(400)
    ref_ivp = integrate_interval_reference(x0, params, W, 1.0, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(ref, ref_ivp, rtol=0, atol=1e-12)
    ns = np.array([6, 8, 10, 12, 16])  # 0.65 ... 0.25 rad per substep: the asymptotic range
    errs = np.array([np.abs(with_substeps(int(n)) - ref).max() for n in ns])
    assert errs.min() > 1e-13  # 100x above the reference's error (roundoff, ~1e-15)
    slope = np.polyfit(np.log(1.0 / ns), np.log(errs), 1)[0]
    assert abs(slope - dyn.INTEGRATOR_ORDER) <= 0.5, slope


def test_substep_rule_scales_with_the_turn_per_interval():
    assert substep_count(0.0, 0.0, DT) == 1
    assert substep_count(1.0, 0.0, DT) == 1
    n10 = substep_count(10.0, 0.0, DT)
    assert n10 == int(np.ceil(10.0 * DT / dyn.MAX_SUBSTEP_ANGLE))
    assert substep_count(100.0, 0.0, DT) == pytest.approx(10 * n10, abs=1)
    assert substep_count(10.0, 200.0, DT) > n10  # the interval's angular acceleration counts
    with pytest.raises(ValueError, match="omega"):
        substep_count(1e9, 0.0, 1.0)


# ------------------------------------------------------------------------------------------ physics
def point_masses_state_invariants(state: np.ndarray, points_B: np.ndarray, masses: np.ndarray):
    """Kinetic energy, angular momentum about O and linear momentum of point masses rigidly attached
    at ``points_B`` (relative to B, body axes), computed point by point."""
    R = quat_to_rotation_matrix(state[IDX_Q])
    omega, v = state[IDX_OMEGA], state[IDX_V]
    x_I = state[IDX_P] + points_B @ R.T
    xdot_I = (v + np.cross(omega, points_B)) @ R.T
    E = 0.5 * np.sum(masses * np.sum(xdot_I**2, axis=1))
    H = np.sum(masses[:, None] * np.cross(x_I, xdot_I), axis=0)
    P = np.sum(masses[:, None] * xdot_I, axis=0)
    return E, np.r_[H, P]


def test_energy_and_momentum_match_point_masses():
    rng = np.random.default_rng(7)
    points, masses = rng.normal(scale=0.3, size=(6, 3)), rng.uniform(0.2, 2.0, size=6)
    params = InertialParameters(
        masses.sum(),
        (masses[:, None] * points).sum(0) / masses.sum(),
        sum(m * (p @ p * np.eye(3) - np.outer(p, p)) for m, p in zip(masses, points, strict=True)),
    )
    state = initial_state(
        q_IB=(0.7, -0.1, 0.5, 0.2), p_I=(1.0, 2.0, -3.0), omega_B=(0.4, -1.2, 0.9), v_B=(0.3, 0.1, -0.5)
    )
    E, h = point_masses_state_invariants(state, points, masses)
    assert kinetic_energy(state, params) == pytest.approx(E, rel=1e-13)
    np.testing.assert_allclose(spatial_momentum_I(state, params), h, rtol=0, atol=1e-13 * np.abs(h).max())


def test_torque_free_conserves_energy_and_momentum_60s():
    params = tumbling_body()
    omega0 = np.array([0.8, -1.5, 1.1])  # not along a principal axis
    _moments, axes = np.linalg.eigh(params.inertia_C)
    assert np.max(np.abs(np.cross(axes.T, omega0 / np.linalg.norm(omega0))).sum(1)) > 0.3
    x0 = initial_state(q_IB=(0.9, 0.1, -0.3, 0.2), p_I=(1.0, 2.0, 3.0), omega_B=omega0, v_B=(0.1, 0.2, -0.3))
    X = simulate(x0, params, np.zeros((1200, 6)), DT)
    E = np.array([kinetic_energy(x, params) for x in X])
    H = np.array([spatial_momentum_I(x, params) for x in X])
    assert np.abs(E / E[0] - 1.0).max() <= 1e-10
    assert np.abs(H[:, :3] - H[0, :3]).max() <= 1e-10 * np.linalg.norm(H[0, :3])
    assert np.abs(H[:, 3:] - H[0, 3:]).max() <= 1e-10 * np.linalg.norm(H[0, 3:])
    # the motion is a real tumble: ω_B changes direction by a lot
    w = X[:, IDX_OMEGA]
    assert np.min(w @ omega0 / np.linalg.norm(w, axis=1)) < 0.5 * np.linalg.norm(omega0)


def test_axisymmetric_torque_free_closed_form():
    """J_C = diag(J1, J1, J3) and r ≠ 0, no wrench: ω_B precesses about e3 at λ = (J3 − J1)/J1 ω3,
    the attitude is R(t) = Rot(ĥ_I, |H_C|/J1 t) R0 Rot(e3, −λ t), and the CoM moves uniformly."""
    J1, J3, m = 0.4, 0.7, 4.0
    r = np.array([0.1, -0.2, 0.05])
    params = InertialParameters.from_com_inertia(m, r, np.diag([J1, J1, J3]))
    omega0 = np.array([0.6, -0.3, 1.4])
    x0 = initial_state(q_IB=(0.8, 0.2, -0.4, 0.3), p_I=(0.5, -1.0, 2.0), omega_B=omega0, v_B=(0.2, 0.1, -0.1))
    N = 400
    X = simulate(x0, params, np.zeros((N, 6)), DT)
    t = np.arange(N + 1) * DT
    lam = (J3 - J1) / J1 * omega0[2]
    c, s = np.cos(lam * t), np.sin(lam * t)
    omega_exact = np.stack(
        [c * omega0[0] - s * omega0[1], s * omega0[0] + c * omega0[1], np.full_like(t, omega0[2])], 1
    )
    np.testing.assert_allclose(X[:, IDX_OMEGA], omega_exact, rtol=0, atol=1e-11)
    R0 = quat_to_rotation_matrix(x0[IDX_Q])
    H_I = R0 @ (np.diag([J1, J1, J3]) @ omega0)
    rate = np.linalg.norm(H_I) / J1
    q_exact = quat_multiply(
        quat_multiply(quat_from_rotation_vector(np.outer(rate * t, H_I / np.linalg.norm(H_I))), x0[IDX_Q]),
        quat_from_rotation_vector(np.outer(-lam * t, [0.0, 0.0, 1.0])),
    )
    assert np.max(rotation_angle_between(X[:, IDX_Q], q_exact)) <= 1e-10
    c_I = X[:, IDX_P] + np.einsum("nij,j->ni", quat_to_rotation_matrix(X[:, IDX_Q]), r)
    u0 = R0 @ (x0[IDX_V] + np.cross(omega0, r))
    np.testing.assert_allclose(c_I, c_I[0] + np.outer(t, u0), rtol=0, atol=1e-11)


def test_constant_body_force_without_rotation():
    """r = 0, ω = 0, constant body force: p = p0 + R0 (v0 t + ½ F/m t²), attitude unchanged."""
    params = InertialParameters(2.5, np.zeros(3), np.diag([0.2, 0.3, 0.4]))
    x0 = initial_state(q_IB=(0.8, 0.2, -0.4, 0.3), p_I=(0.5, -1.0, 2.0), v_B=(0.2, -0.1, 0.3))
    F = np.array([0.7, -1.1, 0.4])
    N = 200
    X = simulate(x0, params, np.tile(np.r_[0.0, 0.0, 0.0, F], (N, 1)), DT)
    t = np.arange(N + 1) * DT
    R0 = quat_to_rotation_matrix(x0[IDX_Q])
    p_exact = x0[4:7] + (np.outer(t, x0[IDX_V]) + 0.5 * np.outer(t**2, F / params.mass)) @ R0.T
    np.testing.assert_allclose(X[:, IDX_P], p_exact, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(X[:, IDX_V], x0[IDX_V] + np.outer(t, F / params.mass), rtol=0, atol=1e-13)
    np.testing.assert_allclose(X[:, IDX_Q], np.tile(x0[IDX_Q], (N + 1, 1)), atol=1e-15)
    np.testing.assert_allclose(X[:, IDX_OMEGA], 0.0, atol=0.0)


def test_quaternion_stays_unit(paper_run, monkeypatch):
    W, _ = paper_run
    X = simulate(initial_state(), PAPER_MAIN, 3.0 * W, DT)
    assert np.abs(np.linalg.norm(X[:, IDX_Q], axis=1) - 1.0).max() <= 4e-16
    # renormalised at the end of the interval even when the RK error in |q| is large (few substeps)
    monkeypatch.setattr(dyn, "substep_count", lambda *_args: 2)
    x0 = initial_state(q_IB=(0.8, 0.2, -0.4, 0.3), omega_B=(2.0, -1.5, 3.0))
    x1 = integrate_interval(x0, RigidBodyModel.from_params(tumbling_body()), np.ones(6), 1.0)
    assert abs(np.linalg.norm(x1[:4]) - 1.0) <= 4e-16


# ------------------------------------------------------------------------------------------ batch
def test_batch_matches_scalar_path():
    rng = np.random.default_rng(11)
    bodies = [PAPER_MAIN, ASTROBEE, PAPER_SET_I, tumbling_body()] * 3
    X0 = np.array(
        [
            initial_state(rng.normal(size=4), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
            for _ in bodies
        ]
    )
    W, D = rng.normal(size=(len(bodies), 6)), 0.1 * rng.normal(size=(len(bodies), 6))
    out = integrate_interval_batch(X0, BatchRigidBodyModel.from_params(bodies), W, DT, D)
    single = np.array(
        [
            integrate_interval(x, RigidBodyModel.from_params(p), w, DT, d)
            for x, p, w, d in zip(X0, bodies, W, D, strict=True)
        ]
    )
    np.testing.assert_allclose(out, single, rtol=0, atol=1e-12)
    shared = integrate_interval_batch(X0, RigidBodyModel.from_params(PAPER_MAIN), W, DT)
    np.testing.assert_allclose(
        shared[1], integrate_interval(X0[1], RigidBodyModel(PAPER_MAIN), W[1], DT), atol=1e-12
    )


# ------------------------------------------------------------------------------------------ tableau
def test_dop853_tableau_consistency():
    A = np.zeros((12, 12))
    for i, row in enumerate(dyn._DOP853_A):
        for j, a in row:
            A[i, j] = a
    b = np.zeros(12)
    for j, w in dyn._DOP853_B:
        b[j] = w
    c = np.array(dyn._DOP853_C)
    np.testing.assert_allclose(A.sum(1), c, atol=1e-14)
    for k in range(1, 9):  # bushy-tree quadrature conditions  Σ b c^(k-1) = 1/k
        assert b @ c ** (k - 1) == pytest.approx(1.0 / k, abs=1e-13), k
    # D(1), used for the CoM quadrature weights b̄ = bᵀA = b (1 − c)
    np.testing.assert_allclose(b @ A, b * (1.0 - c), atol=1e-13)
    coeffs = pytest.importorskip("scipy.integrate._ivp.dop853_coefficients")
    np.testing.assert_array_equal(A, coeffs.A[:12, :12])
    np.testing.assert_array_equal(b, coeffs.B)


# ------------------------------------------------------------------------------------------ validation
@pytest.fixture
def model() -> RigidBodyModel:
    return RigidBodyModel.from_params(PAPER_MAIN)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"state": np.zeros(12)}, "state"),
        ({"state": np.r_[initial_state()[:12], np.nan]}, "state"),
        ({"state": np.r_[2.0, 0.0, 0.0, 0.0, np.zeros(9)]}, "unit quaternion"),
        ({"wrench_B": np.r_[0.0, 0.0, np.nan, 0.0, 0.0, 0.0]}, "wrench_B"),
        ({"wrench_B": np.r_[0.0, 0.0, 0.0, np.inf, 0.0, 0.0]}, "wrench_B"),
        ({"wrench_B": [[1.0] * 6]}, "wrench_B"),
        ({"accel_disturbance_B": [0.0, -np.inf, 0.0, 0.0, 0.0, 0.0]}, "accel_disturbance_B"),
        ({"dt": 0.0}, "dt"),
        ({"dt": np.nan}, "dt"),
        ({"state": initial_state(omega_B=(1e9, 0.0, 0.0))}, "omega"),
    ],
)
def test_bad_input_raises(model, kwargs, match):
    args = {"state": initial_state(), "wrench_B": np.ones(6), "dt": DT, "accel_disturbance_B": None} | kwargs
    with pytest.raises(ValueError, match=match):
        integrate_interval(args["state"], model, args["wrench_B"], args["dt"], args["accel_disturbance_B"])


def test_accepts_sequences_and_rejects_a_non_model(model):
    x0, w = initial_state(omega_B=(0.1, 0.2, -0.3)), np.arange(6.0) - 2.5
    np.testing.assert_array_equal(
        integrate_interval(list(x0), model, tuple(w), DT), integrate_interval(x0, model, w, DT)
    )
    with pytest.raises(ValueError, match="RigidBodyModel"):
        integrate_interval(x0, PAPER_MAIN, w, DT)


def test_bad_batch_input_and_bad_params_raise(model):
    X = np.tile(initial_state(), (3, 1))
    with pytest.raises(ValueError, match="wrenches_B"):
        integrate_interval_batch(X, model, np.zeros((2, 6)), DT)
    with pytest.raises(ValueError, match="wrenches_B"):
        integrate_interval_batch(X, model, np.full((3, 6), np.nan), DT)
    with pytest.raises(ValueError, match="models"):
        integrate_interval_batch(X, BatchRigidBodyModel([PAPER_MAIN] * 2), np.zeros((3, 6)), DT)
    with pytest.raises(ValueError, match="states"):
        integrate_interval_batch(X[:, :12], model, np.zeros((3, 6)), DT)
    with pytest.raises(ValueError, match="mass"):
        RigidBodyModel.from_params(InertialParameters(-1.0, np.zeros(3), np.eye(3)))
    with pytest.raises(ValueError, match="wrenches_B"):
        simulate(initial_state(), PAPER_MAIN, np.zeros(6), DT)


def test_model_keeps_params_and_principal_moments():
    m = RigidBodyModel.from_params(PAPER_MAIN)
    assert m.params is PAPER_MAIN
    np.testing.assert_allclose(m.principal_moments_C, np.linalg.eigvalsh(PAPER_MAIN.inertia_C), rtol=1e-14)
