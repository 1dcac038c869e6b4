"""adaptive.information: Fisher information and the Cramér–Rao bound of wrench-noise data.

The bound's claim (information ``Y_kᵀ Y_k / σ²`` per held-wrench sample) is checked here against
Monte Carlo least squares on regressor rows built independently (accelerations by differencing
the simulator's own integrator, not the library's formula), and in test_estimator.py by the
estimator attaining it (and never beating it).
"""

from __future__ import annotations

import numpy as np
import pytest

from adaptive.inertia import InertialParameters, group_errors
from adaptive.information import cramer_rao_bound, fisher_information, predicted_group_errors
from adaptive.rigid_body import newton_euler_regressor
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.dynamics import RigidBodyModel, initial_state, integrate_interval, simulate

H = 0.05
SIGMA = paper_noise(H).wrench  # the paper's wrench noise per sample (docs/experiments.md#noise-model)


@pytest.fixture(scope="module")
def motion():
    n = 200  # 10 s of the paper excitation (docs/experiments.md#excitation)
    W = paper_excitation(n, H, PAPER_MAIN)
    X = simulate(initial_state(), PAPER_MAIN, W, H)
    return X, W


def _rows_by_differencing(X: np.ndarray, W: np.ndarray, dt: float = 1e-6) -> np.ndarray:
    """Y_k at the start of each interval with V̇ from a forward difference of the integrator
    over dt (error O(dt) ≈ 1e-6 relative): independent of the library's acceleration formula."""
    model = RigidBodyModel.from_params(PAPER_MAIN)
    rows = []
    for k in range(len(W)):
        V0 = X[k, 7:13]
        V1 = integrate_interval(X[k], model, W[k], dt)[7:13]
        Vd = (V1 - V0) / dt
        rows.append(newton_euler_regressor(V0[:3], V0[3:], Vd[:3], Vd[3:]))
    return np.array(rows)


def test_bound_is_the_covariance_of_least_squares_on_exact_rows(motion):
    """Monte Carlo: LS on the exact rows with 400 draws of the paper wrench noise has the bound's
    covariance (diagonal ratios: each within ±30 %, their mean within ±10 %; the sampling error of
    a variance from 400 draws is ≈ 7 %)."""
    X, W = motion
    Y = _rows_by_differencing(X, W)
    np.testing.assert_allclose(np.einsum("kij,j->ki", Y, PAPER_MAIN.pi), W, atol=1e-4)  # Y π = W
    Yf = Y.reshape(-1, 10)
    rng = np.random.default_rng(7)
    est = np.array(
        [
            np.linalg.lstsq(Yf, (W + rng.normal(0.0, SIGMA, W.shape)).ravel(), rcond=None)[0]
            for _ in range(400)
        ]
    )
    empirical = np.cov(est.T)
    bound = cramer_rao_bound(PAPER_MAIN, X[:, 7:13], W, SIGMA)
    ratio = np.diag(empirical) / np.diag(bound)
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio
    assert abs(ratio.mean() - 1.0) < 0.1, ratio
    # and the library's rows agree with the differenced ones
    info_fd = Yf.T @ Yf / SIGMA**2
    np.testing.assert_allclose(fisher_information(PAPER_MAIN, X[:, 7:13], W, SIGMA), info_fd, rtol=1e-4)


def test_bound_scales_with_noise_and_data(motion):
    X, W = motion
    V = X[:-1, 7:13]
    base = cramer_rao_bound(PAPER_MAIN, V, W, SIGMA)
    np.testing.assert_allclose(cramer_rao_bound(PAPER_MAIN, V, W, 2 * SIGMA), 4 * base, rtol=1e-10)
    twice = cramer_rao_bound(PAPER_MAIN, np.vstack([V, V]), np.vstack([W, W]), SIGMA)
    np.testing.assert_allclose(twice, base / 2, rtol=1e-10)
    # a log of N + 1 twist samples is accepted (the last one is unused)
    np.testing.assert_array_equal(cramer_rao_bound(PAPER_MAIN, X[:, 7:13], W, SIGMA), base)


def test_a_motion_that_does_not_determine_pi_is_an_error():
    rest = np.zeros((50, 6))
    with pytest.raises(ValueError, match="does not excite every parameter"):
        cramer_rao_bound(PAPER_MAIN, rest, rest, SIGMA)
    # pure translation under a force: rotational parameters undetermined
    W = np.zeros((50, 6))
    W[:, 3] = 1.0
    V = np.zeros((50, 6))
    V[:, 3] = np.arange(50) * H / PAPER_MAIN.mass
    with pytest.raises(ValueError, match="does not"):
        cramer_rao_bound(PAPER_MAIN, V, W, SIGMA)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"wrenches_B": np.zeros((10, 5))}, "wrenches_B: expected an array of shape"),
        ({"twists_B": np.zeros((12, 6))}, "twists_B: expected 10 or 11 rows"),
        ({"twists_B": np.full((10, 6), np.nan)}, "twists_B: expected finite"),
        ({"wrench_noise_std": 0.0}, "wrench_noise_std: expected a positive number"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match):
    args = {
        "params": PAPER_MAIN,
        "twists_B": np.ones((10, 6)),
        "wrenches_B": np.ones((10, 6)),
        "wrench_noise_std": 1.0,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        fisher_information(**args)


def test_predicted_group_errors_are_medians_of_group_errors():
    cov = np.diag(np.full(10, 1e-4))
    got = predicted_group_errors(PAPER_MAIN, cov, n_draws=301, seed=3)
    draws = np.random.default_rng(3).multivariate_normal(PAPER_MAIN.pi, cov, 301)
    errors = [group_errors(InertialParameters.from_pi(d), PAPER_MAIN) for d in draws]
    for group in ("inertia", "com", "mass"):
        assert got[group] == pytest.approx(float(np.median([e[group] for e in errors])), rel=1e-9)
