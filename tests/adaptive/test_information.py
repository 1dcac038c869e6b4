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


# ---------------------------------------------------------------------------- designs from the bound
from adaptive.information import (  # noqa: E402
    bound_relative_std,
    design_excitation,
    inverse_dynamics,
    reference_information,
)
from adaptive.rigid_body import newton_euler_wrench  # noqa: E402
from adaptive.trajectory import ExcitationManoeuvre  # noqa: E402

POSE0 = np.array([0.5, -0.2, 1.0, 0.9, 0.1, -0.3, 0.3]) / np.array(
    [1, 1, 1, *[np.linalg.norm([0.9, 0.1, -0.3, 0.3])] * 4]
)
LIMITS = np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0])
TIMES = np.arange(0.0, 8.0, H)
PLAN_LIMITS = dict(max_angular_speed=0.3, max_angular_accel=0.08, max_speed=0.25, max_accel=0.05)


def _sample(a_rad: float, a_m: float):
    _, V, V_dot = ExcitationManoeuvre(POSE0, 0.0, 8.0, a_rad, a_m).sample(TIMES)
    return V, V_dot


def test_inverse_dynamics_and_reference_information_agree_with_the_samplewise_forms(motion):
    X, W = motion
    V = X[:-1, 7:13]
    info = fisher_information(PAPER_MAIN, X[:, 7:13], W, SIGMA)
    M = PAPER_MAIN.spatial_inertia()
    omega, v = V[:, :3], V[:, 3:]
    Lp = V @ M.T
    bias = np.concatenate(
        [np.cross(omega, Lp[:, :3]) + np.cross(v, Lp[:, 3:]), np.cross(omega, Lp[:, 3:])], axis=1
    )
    V_dot = np.linalg.solve(M, (W - bias).T).T
    # the plan's accelerations are those of the commanded wrenches here: the same information
    np.testing.assert_allclose(
        reference_information(V, V_dot, SIGMA), info, rtol=1e-10, atol=1e-12 * np.abs(info).max()
    )
    W_id = inverse_dynamics(PAPER_MAIN, V, V_dot)
    for k in (0, 57, 199):
        np.testing.assert_allclose(
            W_id[k], newton_euler_wrench(PAPER_MAIN, V[k], V_dot[k]), rtol=1e-12, atol=1e-12
        )
    np.testing.assert_allclose(W_id, W, rtol=1e-9, atol=1e-12)


def test_bound_relative_std_uses_the_estimators_definitions():
    cov = np.diag(np.arange(1.0, 11.0)) * 1e-6
    rel = bound_relative_std(PAPER_MAIN, cov)
    sd = np.sqrt(np.diag(cov))
    pi = PAPER_MAIN.pi
    assert rel["mass"] == pytest.approx(sd[9] / pi[9])
    assert rel["com_m"] == pytest.approx(np.linalg.norm(sd[6:9]) / pi[9])
    assert rel["inertia"] == pytest.approx(np.linalg.norm(sd[:6]) / np.linalg.norm(pi[:6]))
    with pytest.raises(ValueError, match="covariance"):
        bound_relative_std(PAPER_MAIN, np.eye(3))


def test_designed_excitation_respects_its_limits_and_sits_on_them():
    d = design_excitation(
        PAPER_MAIN, _sample, LIMITS, max_amplitude_rad=0.2, max_amplitude_m=0.05, **PLAN_LIMITS
    )
    assert 0.0 < d.amplitude_rad <= 0.2 and 0.0 < d.amplitude_m <= 0.05
    bounds = {
        "angular_speed": 0.3,
        "angular_accel": 0.08,
        "speed": 0.25,
        "accel": 0.05,
        "wrench_fraction": 0.5,
    }
    for key, bound in bounds.items():
        assert d.peaks[key] <= bound, key
    V, V_dot = _sample(d.amplitude_rad, d.amplitude_m)
    assert np.max(np.abs(inverse_dynamics(PAPER_MAIN, V, V_dot)) / LIMITS) == pytest.approx(
        d.peaks["wrench_fraction"]
    )
    # on the boundary: 1 % more of both amplitudes breaks a limit (the information grows with both)
    V, V_dot = _sample(1.01 * d.amplitude_rad, 1.01 * d.amplitude_m)
    assert (
        np.max(np.linalg.norm(V_dot[:, :3], axis=1)) > 0.08
        or np.max(np.linalg.norm(V_dot[:, 3:] + np.cross(V[:, :3], V[:, 3:]), axis=1)) > 0.05
    )
    # a tighter actuator budget binds instead: the wrench peak then sits at it
    tight = design_excitation(
        PAPER_MAIN, _sample, LIMITS, max_amplitude_rad=0.2, max_amplitude_m=0.05, limit_fraction=0.02
    )
    assert tight.peaks["wrench_fraction"] == pytest.approx(0.02, rel=2e-3)


def test_the_designed_bound_falls_as_designed():
    """The design beats the hand-made ±0.02 rad / ±1 cm manoeuvre in log det and in every group's
    bound-based relative std; over n cycles the bound falls as 1/n (sd as 1/√n)."""
    d = design_excitation(
        PAPER_MAIN, _sample, LIMITS, max_amplitude_rad=0.2, max_amplitude_m=0.05, **PLAN_LIMITS
    )
    info = reference_information(*_sample(d.amplitude_rad, d.amplitude_m), SIGMA)
    hand = reference_information(*_sample(0.02, 0.01), SIGMA)
    assert np.linalg.slogdet(info)[1] > np.linalg.slogdet(hand)[1] + 5.0
    bound = cramer_rao_bound(PAPER_MAIN, *_sample_twists_wrenches(d), SIGMA)
    rel1 = bound_relative_std(PAPER_MAIN, np.linalg.inv(info))
    rel_hand = bound_relative_std(PAPER_MAIN, np.linalg.inv(hand))
    assert all(rel1[k] < rel_hand[k] for k in rel1)
    # n cycles: n times the information (additive), so sd / sqrt(n)
    rel4 = bound_relative_std(PAPER_MAIN, np.linalg.inv(4.0 * info))
    for k in rel1:
        assert rel4[k] == pytest.approx(0.5 * rel1[k], rel=1e-9)
    # the reference information is the bound of the commanded wrenches along the plan
    np.testing.assert_allclose(np.linalg.inv(info), bound, rtol=1e-6, atol=1e-9 * np.abs(bound).max())


def _sample_twists_wrenches(d):
    V, V_dot = _sample(d.amplitude_rad, d.amplitude_m)
    return V, inverse_dynamics(PAPER_MAIN, V, V_dot)


def test_design_validation():
    kw = dict(max_amplitude_rad=0.2, max_amplitude_m=0.05)
    with pytest.raises(ValueError, match="wrench_limit_B"):
        design_excitation(PAPER_MAIN, _sample, np.ones(5), **kw)
    with pytest.raises(ValueError, match="max_amplitude_m"):
        design_excitation(PAPER_MAIN, _sample, LIMITS, max_amplitude_rad=0.2, max_amplitude_m=0.0)
    with pytest.raises(ValueError, match="limit_fraction"):
        design_excitation(PAPER_MAIN, _sample, LIMITS, limit_fraction=1.5, **kw)
    # a family that cannot determine pi (no motion at all)
    with pytest.raises(ValueError, match="singular"):
        design_excitation(PAPER_MAIN, lambda a, b: (np.zeros((10, 6)), np.zeros((10, 6))), LIMITS, **kw)
