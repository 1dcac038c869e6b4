"""Reference-trajectory instruments (adaptive.instrumental) and the better-than-the-model test
(adaptive.results): docs/docking.md#reference-instruments, docs/docking.md#better-than-the-model-in-force."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adaptive.adaptive_control import AdaptiveTrackingAgent
from adaptive.control import SE3TrackingController
from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters
from adaptive.instrumental import (
    ReferenceInstruments,
    bartlett_long_run,
    iv_fit,
    reference_mass_columns,
)
from adaptive.regressors import dqvi4_regressor
from adaptive.results import EstimateResult, Status, better_model_threshold, residual_reduction
from adaptive.trajectory import ExcitationManoeuvre

CENTER = np.array([0.1, -0.2, 0.3, 1.0, 0.0, 0.0, 0.0])


def test_bartlett_long_run_is_the_newey_west_sum_with_the_fixed_b_correction():
    rng = np.random.default_rng(0)
    s = rng.standard_normal((40, 3))
    for L in (0, 3, 17):
        direct = s.T @ s
        for lag in range(1, L + 1):
            G = s[lag:].T @ s[:-lag]
            direct += (1.0 - lag / (L + 1.0)) * (G + G.T)
        b = L / len(s)
        np.testing.assert_allclose(bartlett_long_run(s, L), direct / (1.0 - b + b * b / 3.0), rtol=1e-12)


def test_reference_columns_are_the_limit_of_the_dqvi4_rows_of_the_same_motion():
    """The instrument's [m c, m] columns equal the estimator's DQVI4 rows of that motion as h -> 0
    (same wrench convention and frame), to the stencil's fourth-order error."""
    ex = ExcitationManoeuvre(CENTER, 0.0, 4.0, amplitude_rad=0.4, amplitude_m=0.3)
    h = 0.005
    ts = np.arange(0.5, 3.5, h)
    refs = [ex(t) for t in ts]
    rows = dqvi4_regressor(np.array([r.pose_I for r in refs]), np.zeros((len(ts), 6)), h)
    X = np.array([[*refs[k].twist_B, *refs[k].twist_dot_B] for k in rows.nodes])
    Z = reference_mass_columns(X[:, :3], X[:, 3:6], X[:, 6:9], X[:, 9:12])
    scale = np.abs(rows.H[:, :, 6:]).max()
    assert np.abs(rows.H[:, :, 6:] - Z).max() < 1e-4 * scale


def _eiv_blocks(rng: np.random.Generator, n: int, noise: float):
    """Blocks whose regressor carries noise correlated with the right-hand side (errors in
    variables): least squares is biased; the noise-free regressor is the instrument."""
    theta = np.array([0.3, -0.2, 0.1, 5.0])
    Z = rng.standard_normal((n, 6, 4))
    u = noise * rng.standard_normal((n, 6, 4))
    H = Z + u
    T = np.einsum("nij,j->ni", Z, theta) + 0.05 * rng.standard_normal((n, 6))  # from the true motion
    return theta, Z, H, T


def test_iv_removes_the_errors_in_variables_bias_and_its_sandwich_is_honest():
    rng = np.random.default_rng(1)
    z_scores, ls_err, iv_err = [], [], []
    for _ in range(200):
        theta, Z, H, T = _eiv_blocks(rng, 120, 0.5)
        fit = iv_fit(Z, H, T, bandwidth=4)
        assert fit is not None and fit.first_stage_f > 10.0
        ls = np.linalg.lstsq(H.reshape(-1, 4), T.reshape(-1), rcond=None)[0]
        ls_err.append(ls[3] / theta[3] - 1.0)
        iv_err.append(fit.pi[3] / theta[3] - 1.0)
        z_scores.append((fit.pi[3] - theta[3]) / fit.standard_errors[3])
    assert np.mean(ls_err) < -0.15  # attenuation 1/(1 + 0.25)
    assert abs(np.mean(iv_err)) < 0.01
    assert 0.8 < np.std(z_scores) < 1.25  # the sandwich's standard errors are the spread's


def test_a_weak_instrument_fails_the_first_stage_test():
    rng = np.random.default_rng(2)
    _, Z, H, T = _eiv_blocks(rng, 200, 0.5)
    weak = rng.standard_normal(Z.shape)  # unrelated to the regressor
    fit = iv_fit(weak, H, T, bandwidth=4)
    assert fit is None or fit.first_stage_f < 10.0
    assert iv_fit(Z, H, T, bandwidth=4).first_stage_f > 100.0
    assert iv_fit(Z[:3], H[:3], T[:3], bandwidth=4) is None  # fewer blocks than the bandwidth


def test_iv_fit_rejects_bad_shapes_and_bandwidths():
    Z = np.zeros((10, 6, 4))
    with pytest.raises(ValueError, match="Z, H, T"):
        iv_fit(Z, Z, np.zeros((10, 5)), 2)
    with pytest.raises(ValueError, match="bandwidth"):
        iv_fit(Z, Z, np.zeros((10, 6)), -1)
    with pytest.raises(ValueError, match="h"):
        ReferenceInstruments(0.0)
    with pytest.raises(ValueError, match="refit_every"):
        ReferenceInstruments(0.05, 0)


def test_residual_reduction_is_the_rss_difference_of_the_fits_rows():
    rng = np.random.default_rng(3)
    Hs = rng.standard_normal((60, 10))
    Ts = Hs @ rng.standard_normal(10) + 0.1 * rng.standard_normal(60)
    pi, *_ = np.linalg.lstsq(Hs, Ts, rcond=None)
    _, R = np.linalg.qr(Hs)
    rss = float(np.sum((Hs @ pi - Ts) ** 2))
    result = EstimateResult(
        t=1.0, pi=pi, status=Status.CONVERGED, n_samples=10, n_rows=60, rss=rss,
        excitation_rcond=1.0, constraint_active=False, from_data=True, R=R, noise_inflation=1.3,
    )  # fmt: skip
    a, b = pi + 0.1 * rng.standard_normal(10), pi + 0.01 * rng.standard_normal(10)
    s2 = 1.3**2 * rss / 50

    def S(x):
        return float(np.sum((Hs @ x - Ts) ** 2))

    assert residual_reduction(result, a, b) == pytest.approx((S(a) - S(b)) / s2, rel=1e-9)
    sdp = EstimateResult(**{**result.__dict__, "constraint_active": True})
    assert math.isnan(residual_reduction(sdp, a, b))
    assert better_model_threshold(1e-3) == pytest.approx(29.588, abs=1e-3)  # chi2_10(0.999)
    with pytest.raises(ValueError, match="level"):
        better_model_threshold(0.0)


def test_agent_options_of_the_new_adoption_tests_are_validated():
    robot = InertialParameters.from_com_inertia(5.0, [0.0, 0.0, 0.0], np.diag([0.2, 0.3, 0.4]))
    ctrl = SE3TrackingController(robot)
    ex = ExcitationManoeuvre(CENTER, 0.0, 4.0)
    est = OnlineEstimator("dqvi4", 0.05, prior=robot, detect_changes=True)
    with pytest.raises(ValueError, match="better_than_model"):
        AdaptiveTrackingAgent(ctrl, ex, est, better_than_model=1.5)
    with pytest.raises(ValueError, match="reference_instruments"):
        AdaptiveTrackingAgent(ctrl, ex, est, reference_instruments=True)
    with pytest.raises(ValueError, match="min_change_std"):
        AdaptiveTrackingAgent(ctrl, ex, est, min_change_std=-1.0)
    kept = OnlineEstimator("dqvi4", 0.05, prior=robot, detect_changes=True, keep_rows=True)
    agent = AdaptiveTrackingAgent(ctrl, ex, kept, reference_instruments=True, better_than_model=1e-3)
    assert agent.better_than_model == 1e-3 and agent.n_iv_updates == 0


def test_an_evaluation_that_finds_nothing_to_adopt_restarts_the_skip_count():
    """The gate is skipped for REEVALUATE_EVERY samples after *every* evaluation, also one that
    ends because the estimate equals the model (before: such an evaluation did not restart the
    count, so once the model was adopted the gate ran at every sample)."""
    from adaptive.adaptive_control import REEVALUATE_EVERY

    robot = InertialParameters.from_com_inertia(5.0, [0.0, 0.0, 0.0], np.diag([0.2, 0.3, 0.4]))
    ctrl = SE3TrackingController(robot)
    est = OnlineEstimator("dqvi4", 0.05, prior=robot, detect_changes=True)
    agent = AdaptiveTrackingAgent(ctrl, ExcitationManoeuvre(CENTER, 0.0, 4.0), est)
    result = EstimateResult(
        t=1.0, pi=np.array(ctrl.model_pi), status=Status.CONVERGED, n_samples=100, n_rows=600,
        rss=1.0, excitation_rcond=0.5, constraint_active=False, from_data=True, R=100.0 * np.eye(10),
    )  # fmt: skip
    agent._maybe_swap(result)  # equal to the model: nothing to adopt
    skipped = [agent._unchanged(result) for _ in range(REEVALUATE_EVERY + 1)]
    assert skipped == [True] * REEVALUATE_EVERY + [False]
    assert agent.n_model_updates == 0
