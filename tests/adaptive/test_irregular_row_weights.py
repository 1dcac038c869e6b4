"""The residual-variance weights of the variable-step DQVI rows (docs/irregular.md#row-weights)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters, group_errors
from adaptive.irregular import dqvi_regressor_irregular
from adaptive.robots import PAPER_MAIN
from adaptive.row_weights import (
    EQUAL_STEPS_DELTA,
    RowVarianceModel,
    batch_row_weights,
    fit_row_variance,
    row_weight,
    step_difference,
)
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state
from freeflyer_env.state import pose_from_state
from freeflyer_env.timed import simulate_at

H = 0.05


def test_the_weight_is_one_at_equal_steps_and_invariant_to_the_time_unit() -> None:
    for lam in (0.0, 1.0, 1e3, 1e8):
        assert row_weight(0.05, 0.05, 0.05, lam) == 1.0
        assert row_weight(0.04, 0.04, 0.05, lam) == 1.0
        assert row_weight(0.05, 0.05 * (1 + 0.5 * EQUAL_STEPS_DELTA), 0.05, lam) == 1.0  # rounding
    rng = np.random.default_rng(0)
    for _ in range(100):
        h0, h1, h = 0.05 * (1.0 + 0.3 * rng.standard_normal(3).clip(-2, 2))
        lam = 10.0 ** rng.uniform(-2, 6)
        w = row_weight(h0, h1, h, lam)
        for scale in (1e-3, 7.0, 1e4):  # all steps in another unit
            assert row_weight(scale * h0, scale * h1, scale * h, lam) == pytest.approx(w, rel=1e-14)
        assert 0.0 < w <= 1.0
        assert w == pytest.approx(1.0 / np.sqrt(1.0 + lam * step_difference(h0, h1, h) ** 2), rel=1e-15)
    # longer against shorter: the weight falls with |h1 − h0| and is symmetric in it
    ws = [row_weight(0.05, 0.05 + d, 0.05, 1e3) for d in (0.001, 0.01, 0.05)]
    assert ws[0] > ws[1] > ws[2]
    assert row_weight(0.06, 0.05, 0.05, 1e3) == pytest.approx(row_weight(0.05, 0.06, 0.05, 1e3), rel=1e-14)


def test_bad_inputs_raise_value_errors_naming_the_argument() -> None:
    with pytest.raises(ValueError, match="h0, h1, h"):
        row_weight(0.0, 0.05, 0.05, 1.0)
    with pytest.raises(ValueError, match="lam"):
        row_weight(0.05, 0.05, 0.05, float("nan"))
    with pytest.raises(ValueError, match="delta2, r2"):
        fit_row_variance([0.1, 0.2], [1.0])
    with pytest.raises(ValueError, match="delta2, r2"):
        fit_row_variance([0.1, -0.2], [1.0, 1.0])
    with pytest.raises(ValueError, match="dof"):
        fit_row_variance([0.1, 0.2], [1.0, 1.0], dof=0)
    with pytest.raises(ValueError, match="H, T, delta"):
        batch_row_weights(np.zeros((3, 6, 10)), np.zeros((3, 6)), np.zeros(2))
    with pytest.raises(ValueError, match="stride, capacity, min_blocks"):
        RowVarianceModel(stride=0)


@pytest.mark.parametrize("lam", [0.0, 30.0, 2000.0])
def test_the_likelihood_fit_recovers_the_variance_model(lam: float) -> None:
    """Squared norms of 6-component Gaussian residuals with variance σ² (1 + λ δ²) per component,
    δ of 10 % jitter with 2 % long steps: λ within 25 % (and no slope found where there is none)."""
    rng = np.random.default_rng(1)
    k = 4000
    delta = 0.14 * rng.standard_normal(k)
    delta[rng.random(k) < 0.02] = 1.0
    var = 2e-6 * (1.0 + lam * delta**2)
    r2 = np.sum(rng.standard_normal((k, 6)) ** 2, axis=1) * var
    sigma_u2, lam_hat = fit_row_variance(delta**2, r2)
    if lam == 0.0:
        assert lam_hat * np.mean(delta**2) < 0.02
    else:
        assert lam_hat == pytest.approx(lam, rel=0.25)
    assert sigma_u2 == pytest.approx(2e-6, rel=0.15)
    assert fit_row_variance(np.zeros(10), np.ones(10)) == (pytest.approx(1.0 / 6.0), 0.0)  # no spread


def _jittered_lossy_log(seed: int) -> tuple:
    """Commands on the grid, poses half a step later with 10 % jitter, 2 % of them lost."""
    rng = np.random.default_rng(seed)
    n = 601
    command_t = np.arange(n) * H
    W = paper_excitation(n, H)
    pose_t = (np.arange(n) + 0.5 + np.clip(rng.normal(0.0, 0.1, n), -0.3, 0.3)) * H
    keep = rng.random(n) >= 0.02
    keep[0] = keep[-1] = True
    pose_t = pose_t[keep]
    P = pose_from_state(simulate_at(PAPER_MAIN, initial_state(), command_t, W, pose_t, t_start=0.0))
    return pose_t, P, command_t, W


def _ls_errors(H_rows: np.ndarray, T_rows: np.ndarray, w: np.ndarray) -> np.ndarray:
    A = (H_rows * w[:, None, None]).reshape(-1, 10)
    b = (T_rows * w[:, None]).reshape(-1)
    e = group_errors(InertialParameters.from_pi(np.linalg.lstsq(A, b, rcond=None)[0]), PAPER_MAIN)
    return np.array([e["inertia"], e["com"], e["mass"]])


def test_weighted_rows_on_a_jittered_lossy_log_keep_the_uniform_accuracy() -> None:
    """Batch: the weighted variable-step DQVI rows of jittered, lossy logs within 1.5× of the
    uniform log's DQVI error in every group (median of 5 seeds); λ is of one order on every seed."""
    t = np.arange(601) * H
    W = paper_excitation(601, H)
    P = pose_from_state(simulate_at(PAPER_MAIN, initial_state(), t, W, t))
    ref = dqvi_regressor_irregular(t, P, None, W)
    uniform = _ls_errors(ref.H, ref.T, np.ones(len(ref.nodes)))
    errs, lams = [], []
    for seed in range(5):
        pose_t, P, command_t, W = _jittered_lossy_log(seed)
        rows = dqvi_regressor_irregular(pose_t, P, command_t, W, max_step=3 * H)
        dt = np.diff(pose_t)
        w, lam = batch_row_weights(rows.H, rows.T, (dt[rows.nodes] - dt[rows.nodes - 1]) / H)
        errs.append(_ls_errors(rows.H, rows.T, w))
        lams.append(lam)
    assert np.all(np.median(errs, axis=0) <= 1.5 * uniform), (np.median(errs, axis=0), uniform)
    assert 10.0 < min(lams) and max(lams) < 30.0 * min(lams)


def test_online_weights_follow_the_model() -> None:
    """Online: after the model's first fit each variable-step DQVI row is the unweighted row times
    sqrt((1 + λ mean δ²)/(1 + λ δ²)) with the λ of that moment; before it, times 1."""
    pose_t, P, command_t, W = _jittered_lossy_log(0)
    # the outlier screen may hold a suspect pose back one sample, which would shift the rows against
    # the pose that completes them; it never changes a row (tests/adaptive/test_outliers.py)
    est = OnlineEstimator("dqvi", H, smooth="none", consistency="none", keep_rows=True, outliers="off")
    model = est._stencil.row_variance
    assert isinstance(model, RowVarianceModel)
    expected = []  # (weight model of each new row)
    events = sorted([(c, 0, i) for i, c in enumerate(command_t)] + [(s, 1, i) for i, s in enumerate(pose_t)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for s, kind, i in events:
            if kind == 0:
                est.add_command(s, W[i])
                continue
            n_before, lam, mean_variance = len(est.rows), model.lam, model.mean_variance
            est.add_pose(s, P[i])
            if len(est.rows) > n_before:
                h0, h1 = pose_t[i - 1] - pose_t[i - 2], pose_t[i] - pose_t[i - 1]
                d2 = step_difference(h0, h1, H) ** 2
                expected.append(np.sqrt(mean_variance / (1.0 + lam * d2)))
    ref = dqvi_regressor_irregular(pose_t, P, command_t, W, max_step=3 * H)
    Hs = np.array([r[1] for r in est.rows])
    assert len(Hs) == len(ref.nodes) == len(expected)
    w = np.array(expected)
    assert np.max(np.abs(Hs - w[:, None, None] * ref.H)) <= 1e-12 * np.max(np.abs(ref.H))
    assert model.lam > 0.0 and np.ptp(w) > 0.5 and np.all(w > 0.0)
