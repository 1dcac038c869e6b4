"""OnlineEstimator: accuracy on simulator data against the spec's numbers, streaming vs batch,
excitation and step-rejection behaviour, physical consistency of every estimate, validation.

Ground truth comes from ``freeflyer_env.dynamics.simulate`` (its own integrator of the continuous
Newton–Euler equations); the batch rows from :mod:`adaptive.regressors` are an independent
implementation of the same formulas (the estimator evaluates its rows by a different route).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from adaptive.dualquat import quat_from_rotation_vector, quat_multiply, quat_to_rotation_matrix, skew
from adaptive.estimator import (
    EstimateResult,
    OnlineEstimator,
    RejectedStepWarning,
    Status,
    dqvi_half_blocks,
    estimate_from_log,
)
from adaptive.inertia import InertialParameters, group_errors
from adaptive.information import cramer_rao_bound, predicted_group_errors
from adaptive.logs import RobotLog
from adaptive.regressors import dqvi4_regressor, dqvi_regressor, fd_regressor
from adaptive.results import DuplicateSampleWarning
from adaptive.rigid_body import G_matrix
from adaptive.robots import PAPER_MAIN, PAPER_SET_III
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.dynamics import initial_state, simulate
from freeflyer_env.state import log_from_states

H = 0.05


def _log(states: np.ndarray, wrenches: np.ndarray, h: float = H, with_twist: bool = True) -> RobotLog:
    return log_from_states(states, wrenches, h, with_twist=with_twist)


def _sim_log(params, duration, h=H, seed=None, body_scaled=True, with_twist=True) -> RobotLog:
    """paper excitation (docs/experiments.md#excitation); with ``seed``, the paper noise
    (docs/experiments.md#noise-model): wrench noise std 1e-3/√h on the measured wrench
    and a held disturbance acceleration of std 1e-5/√h (unmeasured)."""
    n = round(duration / h)
    W = paper_excitation(n, h, params, body_scaled=body_scaled)
    if seed is None:
        return _log(simulate(initial_state(), params, W, h), W, h, with_twist)
    rng = np.random.default_rng(seed)
    D = rng.normal(0.0, paper_noise(h).acceleration, (n, 6))
    X = simulate(initial_state(), params, W, h, D)
    return _log(X, W + rng.normal(0.0, paper_noise(h).wrench, W.shape), h, with_twist)


@pytest.fixture(scope="module")
def main_log() -> RobotLog:
    return _sim_log(PAPER_MAIN, 30.0)


def _inconsistent_truth() -> InertialParameters:
    # J_C = diag(0.5, 0.5, 1.5) violates the triangle inequality (0.5 + 0.5 < 1.5) but M ≻ 0,
    # so the body can be simulated; the LS fit converges to an inconsistent π.
    return InertialParameters.from_com_inertia(5.0, np.array([0.05, 0.1, 0.05]), np.diag([0.5, 0.5, 1.5]))


# ----------------------------------------------------------------------------- accuracy
@pytest.mark.parametrize(
    ("method", "expected"),
    [
        # docs/dqvi.md#checks (noise-free batch LS, 30 s, h = 0.05) and docs/richardson.md#checks
        ("dqvi", {"inertia": 9.2e-4, "com": 1.4e-3, "mass": 3.7e-4}),
        ("dqvi4", {"inertia": 2.9e-6, "com": 5.8e-6, "mass": 1.3e-6}),
        ("fd", {"inertia": 1.8e-3, "com": 3.2e-2, "mass": 2.4e-3}),
    ],
)
def test_noise_free_main_set_matches_spec(main_log, method, expected):
    run = estimate_from_log(main_log, method)
    final = run.final
    assert final.status is Status.CONVERGED and final.from_data
    assert final.physically_consistent
    errors = group_errors(final.params, PAPER_MAIN)
    for group, value in expected.items():
        assert errors[group] == pytest.approx(value, rel=0.10), (group, errors)
    if method == "dqvi4":
        assert max(errors.values()) <= 1e-5  # issue 3 target


#: Seeds of the noisy-data tests: 0 … 15, fixed in advance (not chosen for the outcome).
NOISE_SEEDS = range(16)


def _group_errors_of_pi(pi: np.ndarray, truth: InertialParameters) -> np.ndarray:
    """group errors (docs/experiments.md#error-metrics) (inertia, CoM, mass) of many π at once (rows of
    ``pi``), as group_errors."""
    j_true = truth.pi[:6]
    inertia = np.linalg.norm(pi[:, :6] - j_true, axis=1) / np.linalg.norm(j_true)
    com = np.linalg.norm(pi[:, 6:9] / pi[:, 9:10] - truth.com_B, axis=1) / np.linalg.norm(truth.com_B)
    mass = np.abs(pi[:, 9] - truth.mass) / truth.mass
    return np.stack([inertia, com, mass], axis=1)


def test_dqvi4_with_paper_noise_is_at_its_noise_floor():
    """paper noise (docs/experiments.md#noise-model), main set, 30 s, 16 fixed seeds: the DQVI4 errors are
    what the estimator's own
    standard errors predict, inertia and mass meet issue 3's 3e-4, and the CoM median matches the
    noise-limited prediction, which is above 3e-4 for this excitation and noise.

    The issue's "DQVI4 ≤ 3e-4 for the CoM" is not achievable on these data: OLS is efficient on
    these rows (GLS is no better), the rows attain the Cramér–Rao bound of the data
    (test_estimator_attains_the_cramer_rao_bound), and the predicted median CoM error is ≈ 3.7e-4
    (≈ 36 % of seeds ≤ 3e-4; measured over 40 seeds: median 3.76e-4, 32 %).  Bounds, each the
    central 99.9 % of its distribution when the standard errors are right (Monte Carlo from the
    fits' covariance, 20,000 sets of 16): rms of the 160 normalised errors in [0.80, 1.22]
    (without the correlated-noise factor of standard_errors it would be ≈ 1.30 × larger); median
    of 16 group errors / its prediction in [0.64, 1.55] (inertia), [0.58, 1.64] (CoM) and
    [0.32, 2.1] (mass: a half-normal's median of 16 is noisier).
    """
    truth = PAPER_MAIN
    results = [estimate_from_log(_sim_log(truth, 30.0, seed=s)).final for s in NOISE_SEEDS]
    for res in results:
        assert res.status is Status.CONVERGED and res.from_data and not res.constraint_active
    groups = ("inertia", "com", "mass")
    errors = np.array([[group_errors(r.params, truth)[g] for g in groups] for r in results])
    # 1. normalised errors against the estimator's own standard errors
    z = np.array([(r.pi - truth.pi) / r.standard_errors for r in results])
    rms = float(np.sqrt(np.mean(z**2)))
    assert 0.80 <= rms <= 1.22, (rms, z)
    assert np.abs(z).max() < 5.0, z
    # 2. the noise-limited prediction of the group errors, from the fits' own covariance
    covs = []
    for r in results:
        R_inv = np.linalg.inv(r.R)
        covs.append(r.noise_inflation**2 * r.rss / (r.n_rows - 10) * R_inv @ R_inv.T)
    draws = np.random.default_rng(0).multivariate_normal(truth.pi, np.mean(covs, axis=0), 20_000)
    predicted = np.median(_group_errors_of_pi(draws, truth), axis=0)
    observed = np.median(errors, axis=0)
    ratio_bounds = ((0.64, 1.55), (0.58, 1.64), (0.32, 2.1))
    for i, (low, high) in enumerate(ratio_bounds):
        assert low * predicted[i] <= observed[i] <= high * predicted[i], (groups[i], observed, predicted)
    # 3. issue 3's target: met by the inertia and the mass ...
    assert observed[0] <= 3e-4 and observed[2] <= 3e-4, observed
    # ... while the CoM's noise floor itself is above it (if a change of excitation, noise or
    # duration moves it below 3e-4, the CoM target becomes testable: revisit this test)
    assert predicted[1] > 3e-4, predicted


# ----------------------------------------------------------------------------- streaming = batch
@pytest.mark.parametrize("method", ["dqvi", "dqvi4", "fd"])
def test_streaming_rows_equal_batch_regressors(main_log, method):
    log = main_log
    n = 200
    est = OnlineEstimator(method, H, keep_rows=True, consistency=False)
    for k in range(n):
        est.update(log.t[k], log.poses[k], log.wrenches[k], log.twists[k])
    if method == "dqvi":
        batch = dqvi_regressor(log.poses[:n], log.wrenches[:n], H)
    elif method == "dqvi4":
        batch = dqvi4_regressor(log.poses[:n], log.wrenches[:n], H)
    else:
        batch = fd_regressor(log.twists[:n], log.wrenches[:n], H, "forward")
    assert len(est.rows) == len(batch.nodes)
    node_t = np.array([r[0] for r in est.rows])
    np.testing.assert_allclose(node_t, log.t[batch.nodes], rtol=0, atol=1e-9)
    H_s = np.array([r[1] for r in est.rows])
    T_s = np.array([r[2] for r in est.rows])
    scale = np.abs(batch.H).max()
    np.testing.assert_allclose(H_s, batch.H, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(T_s, batch.T, rtol=0, atol=1e-13)
    # the recursive fit equals batch least squares on the batch rows
    pi_batch = np.linalg.lstsq(batch.H.reshape(-1, 10), batch.T.reshape(-1), rcond=None)[0]
    pi_stream = est.estimate.pi
    np.testing.assert_allclose(pi_stream, pi_batch, rtol=1e-9, atol=1e-12)


def test_dqvi_half_blocks_reproduce_spec_blocks():
    """H_k = U(f_k) − V(f_{k−1}) reproduces A_k … E_k of docs/dqvi.md#regressor-rows written out directly."""
    rng = np.random.default_rng(0)
    p0, g0, p1, g1 = (rng.normal(scale=0.3, size=3) for _ in range(4))
    c0, c1 = math.sqrt(1 - p0 @ p0), math.sqrt(1 - p1 @ p1)
    s0, s1 = -p0 @ g0 / c0, -p1 @ g1 / c1
    I3 = np.eye(3)
    X0 = c0 * I3 - skew(p0)
    Y1 = c1 * I3 + skew(p1)
    P0, Q1 = s0 * I3 - skew(g0), s1 * I3 + skew(g1)
    A = Y1 @ G_matrix(p1) - X0 @ G_matrix(p0)
    B = Q1 @ skew(p1) - Y1 @ skew(g1) - P0 @ skew(p0) + X0 @ skew(g0)
    C = s1 * g1 - s0 * g0
    D = Y1 @ skew(p1) - X0 @ skew(p0)
    E = Y1 @ g1 - X0 @ g0
    expected = np.zeros((6, 10))
    expected[:3, :6], expected[:3, 6:9], expected[:3, 9] = A, B, C
    expected[3:, 6:9], expected[3:, 9] = D, E
    U1, _ = dqvi_half_blocks(p1, g1, c1, s1)
    _, V0 = dqvi_half_blocks(p0, g0, c0, s0)
    np.testing.assert_allclose(U1 - V0, expected, rtol=0, atol=1e-14)


def test_forgetting_equals_weighted_batch_least_squares(main_log):
    lam = 0.97
    est = OnlineEstimator("dqvi", H, forgetting=lam, keep_rows=True, consistency=False)
    for k in range(300):
        est.update(main_log.t[k], main_log.poses[k], main_log.wrenches[k])
    K = len(est.rows)
    w = np.sqrt(lam ** np.arange(K - 1, -1, -1))
    Hs = np.concatenate([wi * r[1] for wi, r in zip(w, est.rows, strict=True)])
    Ts = np.concatenate([wi * r[2] for wi, r in zip(w, est.rows, strict=True)])
    pi_ref, res, *_ = np.linalg.lstsq(Hs, Ts, rcond=None)
    np.testing.assert_allclose(est.estimate.pi, pi_ref, rtol=1e-9, atol=1e-12)
    assert est.estimate.rss == pytest.approx(float(res[0]), rel=1e-6)


# ----------------------------------------------------------------------------- excitation
def test_robot_at_rest_is_insufficient_excitation_and_keeps_prior():
    n = 100
    W = np.zeros((n, 6))
    X = simulate(initial_state(), PAPER_MAIN, W, H)
    log = _log(X, W)
    prior = InertialParameters(4.0, np.zeros(3), np.diag([1.0, 1.5, 2.0]))
    run = estimate_from_log(log, "dqvi4", prior=prior)
    statuses = {r.status for r in run.trace}
    assert statuses <= {Status.WARMING_UP, Status.INSUFFICIENT_EXCITATION}
    assert run.final.status is Status.INSUFFICIENT_EXCITATION
    for r in run.trace:
        np.testing.assert_array_equal(r.pi, prior.pi)
        assert not r.from_data
    # without a prior there is no estimate at all, never a number from the fit
    run = estimate_from_log(log, "dqvi")
    assert run.final.status is Status.INSUFFICIENT_EXCITATION
    assert all(r.pi is None and r.params is None for r in run.trace)


def test_translation_without_rotation_is_insufficient_excitation():
    """Set (iii) has r = 0: forces alone never rotate it, so the inertia is unobservable."""
    n = 200
    W = paper_excitation(n, H, PAPER_SET_III)
    W[:, :3] = 0.0
    X = simulate(initial_state(), PAPER_SET_III, W, H)
    assert np.abs(X[:, 7:10]).max() < 1e-12
    run = estimate_from_log(_log(X, W), "dqvi4")
    assert run.final.status is Status.INSUFFICIENT_EXCITATION
    assert all(r.pi is None for r in run.trace)


def test_rest_then_excitation_keeps_prior_then_converges():
    n_rest, n_move = 40, 400
    W = np.vstack([np.zeros((n_rest, 6)), paper_excitation(n_move, H, PAPER_MAIN)])
    X = simulate(initial_state(), PAPER_MAIN, W, H)
    prior = InertialParameters(4.0, np.zeros(3), np.diag([1.0, 1.5, 2.0]))
    run = estimate_from_log(_log(X, W), "dqvi4", prior=prior)
    for r in run.trace[:n_rest]:
        assert r.status in (Status.WARMING_UP, Status.INSUFFICIENT_EXCITATION)
        np.testing.assert_array_equal(r.pi, prior.pi)
    assert run.final.status is Status.CONVERGED
    assert max(group_errors(run.final.params, PAPER_MAIN).values()) < 1e-4


# ----------------------------------------------------------------------------- step rejection
def _spin_log(omega_h: float, n: int = 40, with_twist: bool = True) -> RobotLog:
    body = InertialParameters(5.0, np.zeros(3), np.diag([1.0, 1.0, 1.0]))
    W = np.zeros((n, 6))
    X = simulate(initial_state(omega_B=(0.0, 0.0, omega_h / H)), body, W, H)
    return _log(X, W, with_twist=with_twist)


def test_aliased_spin_is_rejected_with_twists():
    """|ω| h = 2π − 0.2: the poses show a harmless 0.2 rad per step (aliasing); the twist test
    rejects every step, with a warning, and no row is formed."""
    log = _spin_log(2 * math.pi - 0.2)
    est = OnlineEstimator("dqvi", H)
    with pytest.warns(RejectedStepWarning, match="aliased"):
        for k in range(log.n_samples):
            res = est.update(log.t[k], log.poses[k], log.wrenches[k], log.twists[k])
    assert est.n_rows == 0
    assert len(est.rejected_steps) == log.n_samples - 1
    assert all(s.angle_rad == pytest.approx(0.2, abs=1e-9) for s in est.rejected_steps)
    assert res.status is Status.REJECTED_STEP and res.pi is None
    assert res.warnings and "aliased" in res.warnings[0]


def test_large_rotation_per_sample_is_rejected_from_poses_alone():
    log = _spin_log(0.8, with_twist=False)
    est = OnlineEstimator("dqvi4", H)
    with pytest.warns(RejectedStepWarning, match="rotation per sample 0.8"):
        for k in range(log.n_samples):
            est.update(log.t[k], log.poses[k], log.wrenches[k])
    assert est.n_rows == 0 and len(est.rejected_steps) == log.n_samples - 1


def test_one_warning_per_run_of_rejected_steps():
    log = _spin_log(0.8, n=20, with_twist=False)
    est = OnlineEstimator("dqvi", H)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for k in range(log.n_samples):
            est.update(log.t[k], log.poses[k], log.wrenches[k])
    assert sum(issubclass(w.category, RejectedStepWarning) for w in caught) == 1
    assert len(est.rejected_steps) == 19


def test_fast_spin_up_of_small_body_rejects_steps_and_stays_consistent():
    """docs/table1.md: set (iii) under the unscaled excitation spins up beyond |ω|h = π."""
    log = _sim_log(PAPER_SET_III, 30.0, body_scaled=False)
    assert (np.linalg.norm(log.twists[:, :3], axis=1) * H).max() > math.pi
    run = estimate_from_log(log, "dqvi")
    assert run.rejected_steps and run.warnings
    assert all("rejected" in w for w in run.warnings)
    assert any(r.status is Status.REJECTED_STEP for r in run.trace)
    # every step kept in the fit rotates less than the threshold at both ends
    limit = OnlineEstimator().max_step_rotation_rad
    rejected_t = {round(s.t_start / H) for s in run.rejected_steps}
    omega_h = np.linalg.norm(log.twists[:, :3], axis=1) * H
    for k in range(log.n_samples - 1):
        if k not in rejected_t:
            assert max(omega_h[k], omega_h[k + 1]) <= limit
    assert all(r.pi is None or r.physically_consistent for r in run.trace)


# ----------------------------------------------------------------------------- consistency
def test_inconsistent_truth_gives_consistent_estimates_equal_to_cvxpy():
    cp = pytest.importorskip("cvxpy")
    truth = _inconsistent_truth()
    assert not truth.is_physically_consistent()
    log = _sim_log(truth, 6.0, seed=1)
    est = OnlineEstimator("dqvi", H, keep_rows=True)
    active = 0
    for k in range(log.n_samples):
        r = est.update(log.t[k], log.poses[k], log.wrenches[k])
        assert r.pi is None or r.physically_consistent
        active += r.constraint_active
    assert active > 0.9 * log.n_samples
    final = est.estimate
    assert final.status is Status.CONVERGED and final.constraint_active
    assert final.lambda_min_P == pytest.approx(est.eps, abs=5e-8)
    # independent reference: cvxpy/SCS on the stacked rows, min ‖Hπ − T‖ s.t. P(π) ⪰ εI
    Hs = np.concatenate([r[1] for r in est.rows])
    Ts = np.concatenate([r[2] for r in est.rows])
    x = cp.Variable(10)
    jxx, jyy, jzz, jxy, jxz, jyz, hx, hy, hz, m = (x[i] for i in range(10))
    half = 0.5 * (jxx + jyy + jzz)
    P = cp.bmat(
        [
            [half - jxx, -jxy, -jxz, hx],
            [-jxy, half - jyy, -jyz, hy],
            [-jxz, -jyz, half - jzz, hz],
            [hx, hy, hz, m],
        ]
    )
    prob = cp.Problem(cp.Minimize(cp.norm(Hs @ x - Ts)), [0.5 * (P + P.T) >> est.eps * np.eye(4)])
    prob.solve(solver="SCS", eps=1e-10, max_iters=200000)
    ours = float(np.linalg.norm(Hs @ final.pi - Ts))
    assert ours == pytest.approx(prob.value, rel=1e-7)
    np.testing.assert_allclose(final.pi, x.value, rtol=1e-4, atol=1e-4 * np.abs(x.value).max())


@st.composite
def _random_body(draw):
    """Bodies whose inertia about the CoM may violate the triangle inequalities (M ≻ 0 still)."""
    a = draw(st.floats(0.05, 2.0))
    b = draw(st.floats(0.05, 2.0))
    c = draw(st.floats(0.05, 1.5 * (a + b)))
    rotvec = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)))
    R = quat_to_rotation_matrix(quat_from_rotation_vector(rotvec))
    J_C = R @ np.diag([a, b, c]) @ R.T
    com = np.array(draw(st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3)))
    mass = draw(st.floats(0.5, 20.0))
    return InertialParameters.from_com_inertia(mass, com, J_C)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    body=_random_body(),
    method=st.sampled_from(["dqvi", "dqvi4", "fd"]),
    noise=st.sampled_from([0.0, 1e-3, 1e-1]),
    seed=st.integers(0, 2**16),
)
def test_every_estimate_is_physically_consistent(body, method, noise, seed):
    n = 80
    rng = np.random.default_rng(seed)
    W = paper_excitation(n, H, body) * rng.uniform(0.2, 3.0)
    X = simulate(initial_state(), body, W, H)
    log = _log(X, W + rng.normal(0.0, noise, W.shape))
    run = estimate_from_log(log, method)
    for r in run.trace:
        if r.pi is not None:
            assert r.physically_consistent, r
            assert r.params.is_physically_consistent()


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**16), step=st.floats(1e-3, 0.3))
def test_every_estimate_is_consistent_on_random_non_physical_data(seed, step):
    """Random-walk poses and random wrenches: the rows are garbage, the estimates still consistent."""
    rng = np.random.default_rng(seed)
    n = 60
    p = np.cumsum(rng.normal(scale=step, size=(n, 3)), axis=0)
    q = np.empty((n, 4))
    q[0] = [1.0, 0.0, 0.0, 0.0]
    for k in range(1, n):
        q[k] = quat_multiply(q[k - 1], quat_from_rotation_vector(rng.normal(scale=step, size=3)))
    poses = np.hstack([p, q / np.linalg.norm(q, axis=1, keepdims=True)])
    est = OnlineEstimator("dqvi", H)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RejectedStepWarning)
        for k in range(n):
            r = est.update(k * H, poses[k], rng.normal(size=6))
            assert r.pi is None or r.physically_consistent


def test_no_consistency_returns_the_ls_fit():
    log = _sim_log(_inconsistent_truth(), 6.0)
    run = estimate_from_log(log, "dqvi", consistency=False)
    assert run.final.status is Status.CONVERGED
    assert not run.final.physically_consistent  # the fit converges to the inconsistent truth
    assert group_errors(run.final.params, _inconsistent_truth())["mass"] < 1e-2


# ----------------------------------------------------------------------------- API and validation
def test_initial_state_and_prior():
    est = OnlineEstimator()
    res = est.estimate
    assert isinstance(res, EstimateResult)
    assert res.status is Status.WARMING_UP and res.pi is None and res.t is None
    est = OnlineEstimator(prior=PAPER_MAIN)
    np.testing.assert_array_equal(est.estimate.pi, PAPER_MAIN.pi)
    assert est.estimate.params == PAPER_MAIN
    with pytest.raises(ValueError, match="prior: not physically consistent"):
        OnlineEstimator(prior=_inconsistent_truth())
    OnlineEstimator(prior=_inconsistent_truth(), consistency=False)  # allowed without the constraint


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"method": "dqvi2"}, "method: expected one of"),
        ({"h": 0.0}, "h: expected a positive"),
        ({"h": float("nan")}, "h: expected a positive"),
        ({"forgetting": 0.0}, "forgetting"),
        ({"forgetting": 1.5}, "forgetting"),
        ({"smooth": "bogus"}, "smooth"),
        ({"smooth": 4}, "odd window"),
        ({"smooth": True}, "smooth"),
        ({"max_step_rotation_rad": 2.0}, "max_step_rotation_rad"),
        ({"min_rows": 5}, "min_rows"),
        ({"detect_changes": "yes"}, "detect_changes"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OnlineEstimator(**kwargs)


def test_formerly_reserved_options():
    assert OnlineEstimator(detect_changes=True).detect_changes
    assert OnlineEstimator(smooth=11).smoothing_delay == 5
    assert OnlineEstimator(smooth="none").smooth == "none"


def test_smooth_auto_equals_none_on_exact_poses(main_log):
    short = RobotLog(main_log.t[:100], main_log.poses[:100], main_log.wrenches[:100], None, H)
    a = estimate_from_log(short, smooth="auto").final
    b = estimate_from_log(short, smooth="none").final
    np.testing.assert_array_equal(a.pi, b.pi)


def test_bad_samples_raise_and_leave_the_state_unchanged(main_log):
    log = main_log
    est = OnlineEstimator("dqvi", H)
    for k in range(10):
        est.update(log.t[k], log.poses[k], log.wrenches[k])
    before = est.estimate
    t_next = log.t[10]
    bad_q = log.poses[10].copy()
    bad_q[3:] *= 1.01
    nan_w = log.wrenches[10].copy()
    nan_w[2] = np.nan
    cases = [
        ((t_next, log.poses[10][:6], log.wrenches[10]), r"pose: expected shape \(7,\)"),
        ((t_next, log.poses[10], log.wrenches[10][:5]), r"wrench_B: expected shape \(6,\)"),
        ((t_next, log.poses[10], nan_w), "wrench_B: expected finite"),
        ((t_next, bad_q, log.wrenches[10]), "quaternion q_IB = pose"),
        ((log.t[8], log.poses[10], log.wrenches[10]), "t: time went backwards"),
        ((float("inf"), log.poses[10], log.wrenches[10]), "t: expected a finite time"),
    ]
    for args, match in cases:
        with pytest.raises(ValueError, match=match):
            est.update(*args)
        assert est.n_samples == 10 and est.estimate is before
    with pytest.raises(ValueError, match=r"twist_B: expected shape \(6,\)"):
        est.update(t_next, log.poses[10], log.wrenches[10], np.zeros(3))
    # a repeated stamp is not an error: the first sample is kept (docs/contracts.md#robot-logs)
    with pytest.warns(DuplicateSampleWarning, match="the first is kept"):
        assert est.update(log.t[9], log.poses[10], log.wrenches[10]) is before
    assert est.n_samples == 10 and est.n_conflicting == 1
    est.update(t_next, log.poses[10], log.wrenches[10])  # the stream continues
    assert est.n_samples == 11
    fd = OnlineEstimator("fd", H)
    with pytest.raises(ValueError, match="method 'fd' needs the body twist"):
        fd.update(0.0, log.poses[0], log.wrenches[0])


def test_quaternion_within_tolerance_is_renormalised(main_log):
    log = main_log
    a, b = OnlineEstimator("dqvi", H), OnlineEstimator("dqvi", H)
    for k in range(60):
        pose = log.poses[k].copy()
        pose[3:] *= 1.0 + 5e-4 * (-1) ** k
        a.update(log.t[k], log.poses[k], log.wrenches[k])
        b.update(log.t[k], pose, log.wrenches[k])
    np.testing.assert_allclose(a.estimate.pi, b.estimate.pi, rtol=1e-10)


def test_estimate_from_log_trace_and_fd_without_twists(main_log):
    short = RobotLog(main_log.t[:50], main_log.poses[:50], main_log.wrenches[:50], None, H)
    run = estimate_from_log(short, "dqvi4")
    assert len(run.trace) == 50 and run.final is run.trace[-1]
    np.testing.assert_allclose([r.t for r in run.trace], short.t)
    assert [r.n_samples for r in run.trace] == list(range(1, 51))
    with pytest.raises(ValueError, match="method 'fd' needs the twist columns"):
        estimate_from_log(short, "fd")
    d = run.final.to_dict()
    assert d["status"] == "converged" and d["physically_consistent"] is True
    assert set(d["estimate"]) == {"mass", "com_B", "inertia_B", "pi"}


def test_caller_buffers_may_be_reused(main_log):
    """A control loop that overwrites one preallocated array per sample gets the same estimates."""
    log = main_log
    a, b = OnlineEstimator("dqvi4", H), OnlineEstimator("dqvi4", H)
    pose_buf, wrench_buf, twist_buf = np.empty(7), np.empty(6), np.empty(6)
    for k in range(80):
        a.update(log.t[k], log.poses[k].copy(), log.wrenches[k].copy(), log.twists[k].copy())
        pose_buf[:], wrench_buf[:], twist_buf[:] = log.poses[k], log.wrenches[k], log.twists[k]
        b.update(log.t[k], pose_buf, wrench_buf, twist_buf)
    np.testing.assert_array_equal(a.estimate.pi, b.estimate.pi)


def test_reset_keeps_the_last_estimate_until_new_data_determine_pi(main_log):
    log = main_log
    est = OnlineEstimator("dqvi", H)
    for k in range(100):
        est.update(log.t[k], log.poses[k], log.wrenches[k])
    good = est.estimate.pi.copy()
    est.reset()
    assert est.n_rows == 0 and est.estimate.status is Status.WARMING_UP
    np.testing.assert_array_equal(est.estimate.pi, good)
    res = est.update(log.t[200], log.poses[200], log.wrenches[200])  # a new stream may start anywhere
    np.testing.assert_array_equal(res.pi, good)
    assert not res.from_data
    for k in range(201, 260):
        res = est.update(log.t[k], log.poses[k], log.wrenches[k])
    assert res.status is Status.CONVERGED and res.from_data
    est.reset(keep_estimate=False)
    assert est.estimate.pi is None


# ----------------------------------------------------------------------------- uncertainty
def _node_wrench_noise_correlation(method: str, n_nodes: int) -> np.ndarray:
    """Correlation over nodes of one component of the rows' wrench noise: white wrench noise per
    sample filtered by the node-wrench weights of docs/dqvi.md#regressor-rows /
    docs/richardson.md#richardson-rows (independent of the
    estimator's code)."""
    w = {"dqvi": np.array([1.0, 1.0]) / 2.0, "dqvi4": np.array([-1.0, 13.0, 13.0, -1.0]) / 24.0}[method]
    acf = np.array([w[: len(w) - m] @ w[m:] for m in range(len(w))])
    col = np.zeros(n_nodes)
    col[: len(acf)] = acf / acf[0]
    return scipy.linalg.toeplitz(col)


@pytest.mark.parametrize("method", ["dqvi4", "dqvi"])
def test_standard_errors_equal_the_sandwich_covariance_and_ols_is_efficient(method):
    """standard_errors = the OLS covariance of the kept rows for their correlated noise,
    ``σ̂² (HᵀH)⁻¹ (Σ_c H_cᵀ V H_c) (HᵀH)⁻¹`` (V: the node wrench's filter of white wrench noise;
    σ̂² = rss/(n − 10) estimates the rows' marginal variance), within 1 %; and GLS with that V has
    the same covariance within 1 % (the regressors are slow): OLS is already efficient here."""
    log = _sim_log(PAPER_MAIN, 10.0, seed=4)
    est = OnlineEstimator(method, H, keep_rows=True)
    for k in range(log.n_samples):
        res = est.update(log.t[k], log.poses[k], log.wrenches[k])
    Hs = np.stack([r[1] for r in est.rows])  # (nodes, 6, 10)
    Ts = np.stack([r[2] for r in est.rows])
    Hf, Tf = Hs.reshape(-1, 10), Ts.reshape(-1)
    _, rss, *_ = np.linalg.lstsq(Hf, Tf, rcond=None)
    sigma2 = float(rss[0]) / (len(Tf) - 10)
    A = np.linalg.inv(Hf.T @ Hf)
    V = _node_wrench_noise_correlation(method, len(Hs))
    sandwich = sigma2 * A @ sum(Hs[:, c].T @ V @ Hs[:, c] for c in range(6)) @ A
    np.testing.assert_allclose(res.standard_errors, np.sqrt(np.diag(sandwich)), rtol=0.01)
    assert res.relative_std["mass"] == pytest.approx(np.sqrt(sandwich[9, 9]) / res.pi[9], rel=0.01)
    # the white-row formula alone is low by ≈ 1.30 (DQVI4) / 1.41 (DQVI) on every component
    white = np.sqrt(sigma2 * np.diag(A))
    assert np.all(np.sqrt(np.diag(sandwich)) / white > {"dqvi4": 1.28, "dqvi": 1.39}[method])
    gls = sigma2 * np.linalg.inv(sum(Hs[:, c].T @ np.linalg.solve(V, Hs[:, c]) for c in range(6)))
    np.testing.assert_allclose(np.sqrt(np.diag(gls)), np.sqrt(np.diag(sandwich)), rtol=0.01)


@pytest.mark.parametrize("method", ["dqvi4", "dqvi"])
def test_estimator_attains_the_cramer_rao_bound(method):
    """The exact covariance of the estimator's fit for white wrench noise (the sandwich of its kept
    rows with the node wrench's filter, docs/dqvi.md#regressor-rows, docs/richardson.md#richardson-rows)
    equals the Cramér–Rao bound of
    the data (adaptive.information: from the Newton–Euler regressor of the true motion, checked in
    test_information.py), within
    1 % on every parameter (measured 0.03–0.6 %): no estimator from these poses and wrenches can
    do better.  On the paper main set for 30 s the bound's median CoM error is 3.66e-4 at the paper
    wrench noise: issue 3's "≤ 3e-4" for the CoM is below what these data determine (it takes
    ≈ 45 s of this excitation), while inertia (1.6e-4) and mass (8e-5) are well inside it."""
    truth, h, n = PAPER_MAIN, H, 600
    sigma = paper_noise(h).wrench  # paper wrench noise per sample
    W = paper_excitation(n, h, truth)
    X = simulate(initial_state(), truth, W, h)
    log = _log(X, W)
    crb = cramer_rao_bound(truth, X[:, 7:13], W, sigma)
    est = OnlineEstimator(method, h, keep_rows=True)
    for k in range(log.n_samples):
        est.update(log.t[k], log.poses[k], log.wrenches[k])
    Hs = np.stack([r[1] for r in est.rows])
    Hf = Hs.reshape(-1, 10)
    A = np.linalg.inv(Hf.T @ Hf)
    w = {"dqvi": np.array([1.0, 1.0]) / 2.0, "dqvi4": np.array([-1.0, 13.0, 13.0, -1.0]) / 24.0}[method]
    V = _node_wrench_noise_correlation(method, len(Hs)) * float(w @ w)
    cov = sigma**2 * A @ sum(Hs[:, c].T @ V @ Hs[:, c] for c in range(6)) @ A
    ratio = np.sqrt(np.diag(cov) / np.diag(crb))
    assert np.all(ratio >= 0.999) and np.all(ratio <= 1.01), ratio
    median = predicted_group_errors(truth, crb, n_draws=40_000)
    assert median["com"] > 3e-4 and median["inertia"] < 3e-4 and median["mass"] < 3e-4, median


def test_max_relative_std_gate_keeps_the_prior_until_the_fit_is_precise():
    prior = InertialParameters(6.0, np.zeros(3), np.diag([1.8, 2.4, 3.6]))
    log = _sim_log(PAPER_MAIN, 15.0, seed=5)
    gated = estimate_from_log(log, "dqvi4", prior=prior, max_relative_std=0.01)
    plain = estimate_from_log(log, "dqvi4", prior=prior)

    def first(run):
        return next(k for k, r in enumerate(run.trace) if r.status is Status.CONVERGED)

    assert first(gated) > first(plain)
    for r in gated.trace[: first(gated)]:
        np.testing.assert_array_equal(r.pi, prior.pi)
    for r in gated.trace[first(gated) :]:
        assert max(r.relative_std["inertia"], r.relative_std["mass"]) <= 0.01
        assert max(group_errors(r.params, PAPER_MAIN).values()) < 0.05
    with pytest.raises(ValueError, match="max_relative_std"):
        OnlineEstimator(max_relative_std=0.0)
