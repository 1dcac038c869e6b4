"""The estimator's public API for callers that hold it: the information matrix, the lazy consistent
estimate, the SDP solver choice and its counters, and the change detector's statistics."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from adaptive.estimator import OnlineEstimator, Status
from adaptive.inertia import InertialParameters
from adaptive.logs import RobotLog
from adaptive.robots import PAPER_MAIN
from adaptive.sdp import ConsistentLeastSquares
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.dynamics import initial_state, simulate
from freeflyer_env.state import log_from_states

H = 0.05
#: inertia about the CoM violating the triangle inequality: the LS fit is inconsistent
INCONSISTENT = InertialParameters.from_com_inertia(5.0, np.array([0.05, 0.1, 0.05]), np.diag([0.5, 0.5, 1.5]))
SCALE = np.array([0.5] * 6 + [0.1] * 3 + [1.0])


def _log(params: InertialParameters, n: int = 300, seed: int = 0) -> RobotLog:
    rng = np.random.default_rng(seed)
    W = paper_excitation(n, H, params)
    D = rng.normal(0.0, paper_noise(H).acceleration, (n, 6))
    X = simulate(initial_state(), params, W, H, D)
    return log_from_states(X, W + rng.normal(0.0, paper_noise(H).wrench, W.shape), H)


def _stream(est: OnlineEstimator, log: RobotLog, n: int | None = None) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return [est.update(log.t[k], log.poses[k], log.wrenches[k]) for k in range(n or log.n_samples)]


@pytest.fixture(scope="module")
def main_log() -> RobotLog:
    return _log(PAPER_MAIN)


@pytest.fixture(scope="module")
def bad_log() -> RobotLog:
    return _log(INCONSISTENT)


def test_information_matrix_is_the_gram_matrix_of_the_fitted_rows(main_log):
    est = OnlineEstimator("dqvi4", H, keep_rows=True, smooth="none")
    np.testing.assert_array_equal(est.information_matrix(), np.zeros((10, 10)))
    np.testing.assert_array_equal(est.information_singular_values(SCALE), np.zeros(10))
    _stream(est, main_log, 120)
    H_all = np.concatenate([r[1] for r in est.rows])
    gram = H_all.T @ H_all
    np.testing.assert_allclose(est.information_matrix(), gram, rtol=1e-9, atol=1e-9 * np.abs(gram).max())
    S = np.diag(SCALE)
    np.testing.assert_allclose(est.information_matrix(SCALE), S @ est.information_matrix() @ S, rtol=1e-12)
    sv = est.information_singular_values(SCALE)
    assert np.all(np.diff(sv) <= 0.0)
    np.testing.assert_allclose(sv**2, np.linalg.eigvalsh(est.information_matrix(SCALE))[::-1], rtol=1e-8)


def test_information_scale_validation():
    est = OnlineEstimator("dqvi4", H)
    with pytest.raises(ValueError, match="scale: expected 10 finite"):
        est.information_matrix(np.ones(3))
    with pytest.raises(ValueError, match="scale: expected 10 finite"):
        est.information_singular_values([np.nan] * 10)


def test_lazy_updates_equal_the_unconstrained_fit_and_never_solve(bad_log):
    lazy = OnlineEstimator("dqvi4", H, consistency="lazy", smooth="none")
    free = OnlineEstimator("dqvi4", H, consistency=False, smooth="none")
    for a, b in zip(_stream(lazy, bad_log), _stream(free, bad_log), strict=True):
        assert a.status is b.status and a.from_data == b.from_data
        if a.pi is not None:
            np.testing.assert_array_equal(a.pi, b.pi)
        if a.from_data:
            assert a.ls_consistent is False  # the body is inconsistent: the LS fit fails the test
    assert lazy.solver_stats.n_solves == 0 and not free.estimate.physically_consistent


def test_lazy_consistent_estimate_is_the_sdp_of_the_fit_and_cached(bad_log):
    lazy = OnlineEstimator("dqvi4", H, consistency="lazy", smooth="none")
    always = OnlineEstimator("dqvi4", H, consistency="always", smooth="none")
    _stream(lazy, bad_log)
    res = _stream(always, bad_log)[-1]
    out = lazy.consistent_estimate()
    assert out.physically_consistent and out.from_data and out.constraint_active
    assert out.status is Status.CONVERGED
    np.testing.assert_allclose(out.pi, res.pi, rtol=1e-7, atol=1e-9)
    assert lazy.consistent_estimate() is out and lazy.solver_stats.n_solves == 1  # cached
    # the estimate a caller holding the fit's factor gets from ConsistentLeastSquares directly
    R = np.linalg.cholesky(lazy.information_matrix()).T
    z = np.linalg.solve(R.T, lazy.information_matrix() @ lazy.estimate.pi)
    direct = ConsistentLeastSquares().solve(R, z)
    np.testing.assert_allclose(out.pi, direct.pi, rtol=1e-5, atol=1e-7)


def test_lazy_consistent_estimate_before_data_and_when_ls_passes(main_log):
    est = OnlineEstimator("dqvi4", H, consistency="lazy", prior=PAPER_MAIN, smooth="none")
    early = est.consistent_estimate()
    assert not early.from_data
    np.testing.assert_array_equal(early.pi, PAPER_MAIN.pi)
    res = _stream(est, main_log)[-1]
    assert res.ls_consistent is True
    assert est.consistent_estimate() is res and est.solver_stats.n_solves == 0
    other = InertialParameters.from_com_inertia(3.0, np.zeros(3), np.diag([0.2, 0.3, 0.4]))
    est.reset(keep_estimate=False)
    np.testing.assert_array_equal(est.consistent_estimate(prior=other).pi, other.pi)


def test_sdp_solver_option_and_counters(bad_log):
    counts = {}
    pis = {}
    for solver in ("auto", "clarabel"):
        est = OnlineEstimator("dqvi4", H, sdp_solver=solver, smooth="none")
        res = _stream(est, bad_log, 150)
        stats = est.solver_stats
        assert stats.n_solves == sum(r.constraint_active for r in res) > 0
        assert stats.time_s > 0.0
        counts[solver] = stats.solved_by
        pis[solver] = res[-1].pi
        assert all(r.pi is None or r.physically_consistent for r in res)
    assert "active_set" in counts["auto"] and "active_set" not in counts["clarabel"]
    np.testing.assert_allclose(pis["auto"], pis["clarabel"], rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"consistency": "sometimes"}, "consistency: expected"),
        ({"consistency": 1}, "consistency: expected"),
        ({"sdp_solver": "scs"}, "sdp_solver: expected"),
    ],
)
def test_option_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OnlineEstimator("dqvi4", H, **kwargs)


def test_detector_statistics(main_log):
    assert OnlineEstimator("dqvi4", H).detector_statistics is None
    est = OnlineEstimator("dqvi4", H, detect_changes=True, smooth="none")
    assert est.detector_statistics.last_statistic is None
    _stream(est, main_log)
    stats = est.detector_statistics
    assert stats.n_tested > 0 and stats.n_failed == 0 and stats.run == ()
    assert 0.0 < stats.max_passing_statistic < stats.threshold
    assert stats.last_statistic is not None and stats.last_statistic <= stats.max_passing_statistic


def test_auto_smoothing_is_the_one_rule_of_auto_smoothing_window():
    """``smooth="auto"`` decides with :func:`adaptive.smoothing.auto_smoothing_window`'s rule on its
    first ``auto_smooth_samples(h)`` samples (with a prior: its |r| sets the CoM bias weight)."""
    from adaptive.dualquat import quat_from_rotation_vector, quat_multiply
    from adaptive.estimator import auto_smooth_samples
    from adaptive.smoothing import auto_smoothing_window

    log = _log(PAPER_MAIN, 260, seed=3)
    rng = np.random.default_rng(5)
    poses = log.poses.copy()
    poses[:, :3] += rng.normal(0.0, 1e-3, (len(poses), 3))
    for k in range(len(poses)):
        poses[k, 3:] = quat_multiply(poses[k, 3:], quat_from_rotation_vector(rng.normal(0.0, 1.7e-3, 3)))
    n = auto_smooth_samples(H)
    com = float(np.linalg.norm(PAPER_MAIN.com_B))
    for method in ("dqvi4", "dqvi"):
        est = OnlineEstimator(method, H, prior=PAPER_MAIN)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for k in range(n):
                est.update(log.t[k], poses[k], log.wrenches[k])
        expected = auto_smoothing_window(poses[:n], H, method, com_offset_m=com)
        assert expected is not None and est.smoothing_window == expected
    exact = OnlineEstimator("dqvi4", H, prior=PAPER_MAIN)
    _stream(exact, log, 20)
    assert exact.smoothing_window is None and auto_smoothing_window(log.poses[:n], H, "dqvi4") is None


def test_results_are_never_changed_after_they_are_returned(main_log):
    """Through the auto decision (a replay) and change detection, every returned result keeps the
    fields it had when returned (the estimator builds new results instead of amending old ones)."""
    from adaptive.dualquat import quat_from_rotation_vector, quat_multiply

    rng = np.random.default_rng(9)
    poses = main_log.poses.copy()
    poses[:, :3] += rng.normal(0.0, 1e-3, (len(poses), 3))
    for k in range(len(poses)):
        poses[k, 3:] = quat_multiply(poses[k, 3:], quat_from_rotation_vector(rng.normal(0.0, 1.7e-3, 3)))
    est = OnlineEstimator("dqvi4", H, detect_changes=True)
    seen = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(main_log.n_samples):
            r = est.update(main_log.t[k], poses[k], main_log.wrenches[k])
            if k == 100:
                est.declare_change()
            seen.append((r, (r.t, r.status, r.warnings, r.change, None if r.pi is None else r.pi.copy())))
    assert est.smoothing_window is not None and est.changes  # the decision and the change happened
    for r, (t, status, warns, change, pi) in seen:
        assert (r.t, r.status, r.warnings, r.change) == (t, status, warns, change)
        assert (pi is None and r.pi is None) or np.array_equal(r.pi, pi)
    assert [r.t for r, _ in seen] == list(main_log.t)  # each result carries its input time
