"""Tests of adaptive.smoothing: SG pose smoothing on SE(3), noise-level estimation, the auto rule.

Reference values come from SG theory (coefficient sums, bias ∝ Σ c_j j⁴), exact polynomial motions,
the simulator (freeflyer_env.dynamics) and Monte-Carlo noise: never from printed outputs.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_coeffs

from adaptive.dualquat import (
    QUAT_NORM_TOL,
    quat_from_rotation_vector,
    quat_multiply,
    quat_to_rotation_matrix,
    rotation_angle_between,
)
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation, paper_noise
from adaptive.smoothing import (
    EXACT_POSE_THRESHOLD,
    KERNELS,
    MotionScale,
    PoseNoiseEstimator,
    PoseSmoother,
    auto_smoothing_window,
    choose_smoothing,
    com_bias_weight,
    edge_width,
    estimate_motion_scale,
    estimate_pose_noise,
    make_sign_continuous,
    savgol_centre_coefficients,
    smooth_poses,
    smoothing_error_model,
    twists_from_poses,
)
from freeflyer_env.dynamics import initial_state, simulate, state_derivative

H = 0.05
DEG = np.pi / 180.0


@pytest.fixture(scope="module")
def exact_poses() -> np.ndarray:
    """30 s of the main-set motion under the paper's excitation (docs/experiments.md#excitation),
    exact poses [p_I, q_IB], 601 samples."""
    n = 600
    wrenches = paper_excitation(n, H, PAPER_MAIN)
    states = simulate(initial_state(), PAPER_MAIN, wrenches, H)
    return np.concatenate([states[:, 4:7], states[:, 0:4]], axis=1)


def add_pose_noise(poses: np.ndarray, sigma_p: float, sigma_a: float, rng: np.random.Generator) -> np.ndarray:
    """White noise per axis: p + N(0, σ_p²), q ∘ exp(½ δθ) with δθ ~ N(0, σ_a² I) (body frame)."""
    out = poses.copy()
    out[:, :3] += sigma_p * rng.standard_normal((len(poses), 3))
    out[:, 3:] = quat_multiply(
        poses[:, 3:], quat_from_rotation_vector(sigma_a * rng.standard_normal((len(poses), 3)))
    )
    return out


def fixed_axis_poses(n: int, angle_coeffs, pos_coeffs, axis=(1.0, 2.0, -0.5)) -> np.ndarray:
    """Positions with polynomial components and a rotation about a fixed axis by a polynomial angle."""
    t = np.arange(n) * H
    axis = np.asarray(axis) / np.linalg.norm(axis)
    theta = np.polyval(angle_coeffs, t)
    q = quat_from_rotation_vector(theta[:, None] * axis)
    q0 = quat_from_rotation_vector(np.array([0.3, -0.2, 0.9]))  # a non-trivial start attitude
    q = quat_multiply(q0, q)
    p = np.stack([np.polyval(c, t) for c in pos_coeffs], axis=1)
    return np.concatenate([p, q], axis=1)


# ------------------------------------------------------------------------------------ smoothing
@pytest.mark.parametrize("kernel", ["uniform", "biweight"])
@pytest.mark.parametrize(("window", "polyorder"), [(5, 3), (11, 3), (21, 3), (9, 2)])
def test_polynomial_positions_are_reproduced_everywhere(window: int, polyorder: int, kernel: str) -> None:
    rng = np.random.default_rng(window)
    pos_coeffs = [rng.normal(size=polyorder + 1) for _ in range(3)]
    poses = fixed_axis_poses(80, [0.0], pos_coeffs)
    out = smooth_poses(poses, window, polyorder, kernel=kernel)
    scale = np.abs(poses[:, :3]).max()
    np.testing.assert_allclose(out[:, :3], poses[:, :3], rtol=0, atol=1e-12 * max(scale, 1.0))


@pytest.mark.parametrize("kernel", ["uniform", "biweight"])
@pytest.mark.parametrize("window", [7, 21])
def test_fixed_axis_cubic_rotation_is_reproduced_by_the_chart_method(window: int, kernel: str) -> None:
    # angle(t) cubic about a fixed axis: the local rotation vectors are exactly cubic in j.
    poses = fixed_axis_poses(90, [0.05, -0.3, 1.2, 0.4], [[0.0], [0.0], [0.0]])
    out = smooth_poses(poses, window, kernel=kernel)
    assert rotation_angle_between(out[:, 3:], poses[:, 3:]).max() < 1e-12
    # the quaternion-component variant is not exact for an accelerating rotation
    out_q = smooth_poses(poses, window, attitude="quaternion", kernel=kernel)
    assert rotation_angle_between(out_q[:, 3:], poses[:, 3:]).max() > 1e-9


@pytest.mark.parametrize("kernel", ["uniform", "biweight"])
def test_smooth_simulated_motion_bias_follows_sg_theory(exact_poses: np.ndarray, kernel: str) -> None:
    """On exact smooth motion the SG error is β_w h⁴ x⁽⁴⁾ with β_w = Σ c_j j⁴ / 4!: error/|β_w| is the
    same for every small window, and small in absolute terms."""
    poses = exact_poses[:301]
    ratios_p, ratios_a = [], []
    for w in (5, 7, 9, 11):
        c = savgol_centre_coefficients(w, 3, kernel)
        beta = abs(c @ (np.arange(w) - w // 2) ** 4 / 24.0)
        out = smooth_poses(poses, w, kernel=kernel)
        e = edge_width(w)
        sl = slice(e, len(poses) - e)
        err_p = np.sqrt(np.mean(np.sum((out[sl, :3] - poses[sl, :3]) ** 2, axis=1)))
        err_a = np.sqrt(np.mean(rotation_angle_between(out[sl, 3:], poses[sl, 3:]) ** 2))
        ratios_p.append(err_p / beta)
        ratios_a.append(err_a / beta)
        if w == 5:
            assert err_p < 1e-5 and err_a < 1e-5  # nearly unchanged
    for r in (ratios_p, ratios_a):
        assert max(r) / min(r) < 1.05


def test_kernels_reproduce_polynomials_and_uniform_is_scipy_savgol() -> None:
    for w in (5, 11, 31):
        np.testing.assert_allclose(
            savgol_centre_coefficients(w, 3, "uniform"), savgol_coeffs(w, 3, use="dot")
        )
        j = np.arange(w) - w // 2
        for kernel in ("uniform", "biweight"):
            c = savgol_centre_coefficients(w, 3, kernel)
            np.testing.assert_allclose([c @ j**d for d in range(4)], [1.0, 0.0, 0.0, 0.0], atol=1e-9 * w**3)
    # the biweight tapers its weights to the window ends, so the regressor's second difference of
    # the weights (the acceleration noise gain) is far smaller at the same window
    for w in (21, 41):
        gain = {
            k: np.sum(np.convolve(savgol_centre_coefficients(w, 3, k), [1.0, -2.0, 1.0]) ** 2)
            for k in KERNELS
        }
        assert gain["biweight"] < gain["uniform"] / 10


def test_output_quaternions_unit_and_sign_continuous() -> None:
    rng = np.random.default_rng(3)
    n = 200
    # fast tumbling (0.6 rad per step) with random sign flips of the input
    omega = np.array([8.0, -5.0, 6.0])
    q = quat_from_rotation_vector(np.arange(n)[:, None] * H * omega[None, :])
    q = quat_multiply(q, quat_from_rotation_vector(1e-3 * rng.standard_normal((n, 3))))
    flips = rng.random(n) < 0.3
    q[flips] *= -1.0
    poses = np.concatenate([rng.normal(size=(n, 3)), q], axis=1)
    for attitude in ("chart", "quaternion"):
        out = smooth_poses(poses, 11, attitude=attitude)
        np.testing.assert_allclose(np.linalg.norm(out[:, 3:], axis=1), 1.0, atol=1e-13)
        assert np.all(np.sum(out[1:, 3:] * out[:-1, 3:], axis=1) >= 0.0)
        # same rotation as the input up to the smoothing error (q and −q alike)
        assert rotation_angle_between(out[:, 3:], q).max() < 0.05
    sc = make_sign_continuous(q)
    assert np.all(np.sum(sc[1:] * sc[:-1], axis=1) >= 0.0)
    np.testing.assert_array_equal(sc[0], q[0])


def _sample_variance_tolerance(c: np.ndarray, n: int) -> float:
    """4 std of the relative sampling error of a variance estimated from n correlated samples of
    an MA process with weights c: var(s²)/σ⁴ = (2/n) Σ_τ ρ_τ²."""
    acf = np.correlate(c, c, mode="full") / (c @ c)
    return 4.0 * np.sqrt(2.0 * np.sum(acf**2) / n)


@pytest.mark.parametrize("kernel", ["uniform", "biweight"])
@pytest.mark.parametrize("window", [7, 21])
def test_white_noise_variance_reduction_matches_sg_theory(window: int, kernel: str) -> None:
    rng = np.random.default_rng(window)
    n = 20000
    sigma_p, sigma_a = 1e-3, 1e-3
    clean = fixed_axis_poses(n, [0.0], [[0.0], [0.0], [0.0]])
    noisy = add_pose_noise(clean, sigma_p, sigma_a, rng)
    out = smooth_poses(noisy, window, kernel=kernel)
    e = edge_width(window)
    c = savgol_centre_coefficients(window, 3, kernel)
    expected = float(c @ c)  # variance gain of the centred filter
    m = n - 2 * e
    tol = _sample_variance_tolerance(c, 3 * m)
    ratio_p = np.mean((out[e:-e, :3] - clean[e:-e, :3]) ** 2) / sigma_p**2
    assert abs(ratio_p / expected - 1.0) < tol
    ang = rotation_angle_between(out[e:-e, 3:], clean[e:-e, 3:])
    ratio_a = np.mean(ang**2) / 3.0 / sigma_a**2
    assert abs(ratio_a / expected - 1.0) < tol


def test_no_smoothing_leaves_poses_untouched(exact_poses: np.ndarray) -> None:
    for w in (None, 0, 1):
        out = smooth_poses(exact_poses, w)
        np.testing.assert_array_equal(out, exact_poses)
        s = PoseSmoother(w)
        assert s.delay == 0
        np.testing.assert_array_equal(s.push(exact_poses[5]), exact_poses[5])


# ------------------------------------------------------------------------------------ twists
@pytest.mark.parametrize("kernel", ["uniform", "biweight"])
def test_twists_exact_for_polynomial_motion(kernel: str) -> None:
    n = 60
    angle = [0.05, -0.3, 1.2, 0.4]
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    pos = [[0.1, -0.2, 0.3, 1.0], [0.0, 0.5, -1.0, 0.0], [-0.05, 0.0, 0.7, 2.0]]
    poses = fixed_axis_poses(n, angle, pos)
    t = np.arange(n) * H
    omega_true = np.polyval(np.polyder(angle), t)[:, None] * axis  # body rate about the fixed axis
    p_dot = np.stack([np.polyval(np.polyder(c), t) for c in pos], axis=1)
    R = np.array([quat_to_rotation_matrix(q) for q in poses[:, 3:]])
    v_true = np.einsum("nji,nj->ni", R, p_dot)
    twist = twists_from_poses(poses, H, 11, kernel=kernel)
    np.testing.assert_allclose(twist[:, :3], omega_true, atol=1e-9)
    np.testing.assert_allclose(twist[:, 3:], v_true, atol=1e-9)


def test_twists_on_simulated_motion_reach_the_zero_order_hold_floor(exact_poses: np.ndarray) -> None:
    """With a held wrench the acceleration jumps at every sample by ΔV̇_k, so no pose-based derivative
    at t_k is better than O(h |ΔV̇|); a short window reaches that floor."""
    wrenches = paper_excitation(600, H, PAPER_MAIN)
    states = simulate(initial_state(), PAPER_MAIN, wrenches, H)
    jumps = np.array(
        [
            state_derivative(states[k], PAPER_MAIN, wrenches[k])[7:]
            - state_derivative(states[k], PAPER_MAIN, wrenches[k - 1])[7:]
            for k in range(1, 600)
        ]
    )
    floor = H * np.sqrt(np.mean(jumps**2, axis=0))
    twist = twists_from_poses(exact_poses, H, 7)
    err = np.sqrt(np.mean((twist[3:-3] - states[3:-3, 7:13]) ** 2, axis=0))
    assert np.all(err < floor)
    assert np.all(err > 0.05 * floor)  # the floor is real, not an artefact of a loose bound


# ------------------------------------------------------------------------------------ streaming
@pytest.mark.parametrize("kernel", ["uniform", "biweight"])
@pytest.mark.parametrize("attitude", ["chart", "quaternion"])
@pytest.mark.parametrize("window", [5, 11, 21])
def test_streaming_equals_batch_in_the_interior(
    exact_poses: np.ndarray, window: int, attitude: str, kernel: str
) -> None:
    rng = np.random.default_rng(window)
    poses = add_pose_noise(exact_poses[:200], 1e-3, 1e-3, rng)
    poses[::7, 3:] *= -1.0  # the stream must handle sign flips like the batch function
    poses[3, 3:] *= 1.0005  # and renormalise quaternions within the 1e-3 tolerance
    batch = smooth_poses(poses, window, attitude=attitude, kernel=kernel)
    smoother = PoseSmoother(window, attitude=attitude, kernel=kernel)
    outputs = [smoother.push(p) for p in poses]
    d = window // 2
    assert smoother.delay == d
    assert all(o is None for o in outputs[: window - 1])
    stream = np.array(outputs[window - 1 :])
    np.testing.assert_allclose(stream, batch[d : len(poses) - d], rtol=0, atol=1e-12)
    smoother.reset()
    assert smoother.push(poses[0]) is None


# ------------------------------------------------------------------------------------ noise level
@pytest.mark.parametrize(
    ("sigma_p", "sigma_a"),
    [(1e-5, 0.001 * DEG), (1e-4, 0.01 * DEG), (1e-3, 0.1 * DEG), (1e-2, 1.0 * DEG), (1e-4, 0.1 * DEG)],
)
def test_noise_estimate_recovers_sigma_on_simulated_motion(
    exact_poses: np.ndarray, sigma_p: float, sigma_a: float
) -> None:
    for seed in range(3):
        noisy = add_pose_noise(exact_poses, sigma_p, sigma_a, np.random.default_rng(seed))
        est = estimate_pose_noise(noisy, H)
        assert abs(est.sigma_position_m / sigma_p - 1.0) < 0.2
        assert abs(est.sigma_attitude_rad / sigma_a - 1.0) < 0.2


def test_noise_estimate_is_tiny_for_exact_poses(exact_poses: np.ndarray) -> None:
    est = estimate_pose_noise(exact_poses, H)
    assert est.sigma_position_m < 1e-9
    assert est.sigma_attitude_rad < 1e-9


def test_noise_estimate_ignores_a_momentum_jump(exact_poses: np.ndarray) -> None:
    """A grasp makes the twist jump: the few differences straddling it are outliers for the median."""
    wrenches = paper_excitation(600, H, PAPER_MAIN)
    first = simulate(initial_state(), PAPER_MAIN, wrenches[:300], H)
    jumped = first[-1].copy()
    jumped[7:13] += [0.4, -0.3, 0.2, 0.3, 0.2, -0.25]  # sudden twist change (rad/s, m/s)
    second = simulate(jumped, PAPER_MAIN, wrenches[300:], H)
    states = np.concatenate([first, second[1:]])
    poses = np.concatenate([states[:, 4:7], states[:, 0:4]], axis=1)
    assert max(estimate_pose_noise(poses, H)) < 1e-9
    noisy = add_pose_noise(poses, 1e-4, 0.01 * DEG, np.random.default_rng(2))
    est = estimate_pose_noise(noisy, H)
    assert abs(est.sigma_position_m / 1e-4 - 1.0) < 0.2
    assert abs(est.sigma_attitude_rad / (0.01 * DEG) - 1.0) < 0.2


def test_auto_rule_on_exact_poses_of_a_disturbed_trajectory() -> None:
    """The paper's process noise (docs/experiments.md#noise-model) makes exact poses slightly rough
    (motion, not pose noise).  At the paper's level the roughness stays below the exact-pose
    threshold: no smoothing.  At 10× it reads as ~1e-7 m of 'noise' and the rule may pick a minimal
    window, but only one whose predicted effect is negligible."""
    n = 600
    wrenches = paper_excitation(n, H, PAPER_MAIN)
    for scale in (1.0, 10.0):
        disturbance = scale * paper_noise(H).acceleration * np.random.default_rng(4).standard_normal((n, 6))
        states = simulate(initial_state(), PAPER_MAIN, wrenches, H, disturbance)
        poses = np.concatenate([states[:, 4:7], states[:, 0:4]], axis=1)
        noise = estimate_pose_noise(poses, H)
        w = auto_smoothing_window(poses, H)
        if scale == 1.0:
            assert max(noise) < EXACT_POSE_THRESHOLD
            assert w is None
            # and the error model alone (without the threshold) also declines to smooth
            motion = estimate_motion_scale(poses, H, *noise)
            forced = [max(s, 2 * EXACT_POSE_THRESHOLD) for s in noise]
            assert choose_smoothing(*forced, H, motion, n_samples=n) is None
        else:
            assert max(noise) < 1e-6
            assert w is None or w <= 7
            model = smoothing_error_model(w, *noise, H, estimate_motion_scale(poses, H, *noise), n_samples=n)
            assert model.total < 1e-4


def test_streaming_noise_estimator_equals_batch_on_its_memory(exact_poses: np.ndarray) -> None:
    noisy = add_pose_noise(exact_poses, 1e-3, 0.1 * DEG, np.random.default_rng(7))
    noisy[::5, 3:] *= -1.0
    est = PoseNoiseEstimator(H, memory=300, min_samples=50)
    for k, p in enumerate(noisy):
        est.push(p)
        if k + 1 - est.order < 50:
            assert est.estimate() is None
    running = est.estimate()
    batch = estimate_pose_noise(noisy[-(300 + est.order) :], H)
    np.testing.assert_allclose(running, batch, rtol=1e-12)


# ------------------------------------------------------------------------------------ the auto rule
def test_auto_rule_leaves_exact_poses_untouched(exact_poses: np.ndarray) -> None:
    assert auto_smoothing_window(exact_poses, H) is None
    motion = MotionScale.single_tone(0.2, 0.4, 2.0)
    assert choose_smoothing(0.0, 0.0, H, motion) is None
    assert choose_smoothing(0.5 * EXACT_POSE_THRESHOLD, 0.5 * EXACT_POSE_THRESHOLD, H, motion) is None


def test_auto_rule_windows_at_the_spec_noise_levels(exact_poses: np.ndarray) -> None:
    """Sensible windows: smoothing at 0.1 mm / 0.01°, longer at 1 mm / 0.1°, within the range where
    the SG bias on this motion stays below the noise (docs/smoothing.md#auto-rule)."""
    windows = []
    for sigma_p, sigma_a in [(1e-5, 0.001 * DEG), (1e-4, 0.01 * DEG), (1e-3, 0.1 * DEG), (1e-2, 1.0 * DEG)]:
        noisy = add_pose_noise(exact_poses, sigma_p, sigma_a, np.random.default_rng(11))
        windows.append(auto_smoothing_window(noisy, H))
    assert all(w is not None and w % 2 == 1 for w in windows)
    assert windows == sorted(windows) and len(set(windows)) == 4  # strictly longer with more noise
    assert 7 <= windows[1] <= 21
    assert 15 <= windows[2] <= 45


def test_motion_spectrum_is_robust_to_the_noise(exact_poses: np.ndarray) -> None:
    m0 = estimate_motion_scale(exact_poses, H, 0.0, 0.0)
    noisy = add_pose_noise(exact_poses, 1e-3, 0.1 * DEG, np.random.default_rng(5))
    m1 = estimate_motion_scale(noisy, H, *estimate_pose_noise(noisy, H))
    for a, b in ((m0.psd_position, m1.psd_position), (m0.psd_attitude, m1.psd_attitude)):
        assert abs(np.sqrt(b.sum() / a.sum()) - 1.0) < 0.05
    for a, b in zip(m0.bandwidth_rad_s(), m1.bandwidth_rad_s(), strict=True):
        assert abs(b / a - 1.0) < 0.1


@pytest.mark.parametrize(("stencil", "subsample"), [("dqvi", 1), ("dqvi", 2), ("dqvi4", 1)])
def test_error_model_noise_gain_matches_monte_carlo(stencil: str, subsample: int) -> None:
    """ρ² of the model = variance of the regressor's acceleration stencil applied to smoothed noise."""
    rng = np.random.default_rng(1)
    n, window, sigma = 40000, 11, 1e-3
    noisy = fixed_axis_poses(n, [0.0], [[0.0], [0.0], [0.0]])
    noisy[:, :3] += sigma * rng.standard_normal((n, 3))
    x = smooth_poses(noisy, window)[:, :3]
    d = {"dqvi": [1.0, -2.0, 1.0], "dqvi4": [-1 / 12, 4 / 3, -5 / 2, 4 / 3, -1 / 12]}[stencil]
    r, s = len(d) // 2, subsample
    e = edge_width(window) + r * s
    acc = sum(di * x[e + (i - r) * s : n - e + (i - r) * s] for i, di in enumerate(d)) / (s * H) ** 2
    var_mc = np.mean(acc**2)
    a2 = 0.3**2
    model = smoothing_error_model(
        window, sigma, 0.0, H, MotionScale.single_tone(0.3, 0.0, 1e-3), subsample=subsample, stencil=stencil
    )
    var_model = model.noise_position * a2  # ρ² A² = σ² gain
    assert abs(var_mc / var_model - 1.0) < 0.05


def test_error_model_bias_is_the_sg_response_on_a_sinusoid() -> None:
    """Smooth a sinusoid, difference it twice: its acceleration amplitude shrinks by the model's bias."""
    omega, window, n = 3.0, 21, 2000
    t = np.arange(n) * H
    poses = fixed_axis_poses(n, [0.0], [[0.0], [0.0], [0.0]])
    poses[:, 0] = np.sin(omega * t)
    x = smooth_poses(poses, window)[:, 0]
    e = edge_width(window) + 1
    acc_s = (x[e + 1 : n - e + 1] - 2 * x[e : n - e] + x[e - 1 : n - e - 1]) / H**2
    p = poses[:, 0]
    acc_r = (p[e + 1 : n - e + 1] - 2 * p[e : n - e] + p[e - 1 : n - e - 1]) / H**2
    shrink = 1.0 - (acc_s @ acc_r) / (acc_r @ acc_r)
    model = smoothing_error_model(window, 1e-9, 0.0, H, MotionScale.single_tone(1.0, 0.0, omega))
    assert abs(model.bias_position / shrink - 1.0) < 1e-6


def test_choose_smoothing_follows_the_asymptotic_optimum() -> None:
    """For a single slow tone, e(w) ≈ B w⁴ + C w⁻⁵ (biweight: bias ∝ β_w ∝ w⁴, noise gain ∝ w⁻⁵, C ∝ σ²):
    the optimum scales like σ^(2/9) (×4 in σ → w* × 1.36) and like κ^(−1/9) in the bias weight.
    Tolerance: odd windows (±2/w) and the not yet asymptotic exponents at w ≈ 20."""
    motion = MotionScale.single_tone(0.3, 0.5, 0.5)
    w1 = choose_smoothing(1e-4, 1e-4, H, motion, max_window=301)
    w2 = choose_smoothing(4e-4, 4e-4, H, motion, max_window=301)
    w3 = choose_smoothing(1e-4, 1e-4, H, motion, max_window=301, bias_weight=8.0)
    assert w1 is not None and w2 is not None and w3 is not None
    assert abs(w2 / w1 / 4 ** (2 / 9) - 1.0) < 0.1
    assert abs(w3 / w1 / 8 ** (-1 / 9) - 1.0) < 0.1


def test_com_bias_weight() -> None:
    motion = MotionScale.single_tone(0.2, 0.4, 2.0)
    assert com_bias_weight(motion, None) == 1.0
    assert com_bias_weight(motion, 0.0) == 1.0
    assert com_bias_weight(motion, 0.1) == pytest.approx(0.2 / (0.1 * 0.4))
    assert com_bias_weight(motion, 10.0) == 1.0


# ------------------------------------------------------------------------------------ validation
def test_bad_input_raises_value_error(exact_poses: np.ndarray) -> None:
    with pytest.raises(ValueError, match="poses"):
        smooth_poses(np.zeros((10, 6)), 5)
    with pytest.raises(ValueError, match="window"):
        smooth_poses(exact_poses, 6)
    with pytest.raises(ValueError, match="window"):
        smooth_poses(exact_poses, 3)  # not > polyorder
    with pytest.raises(ValueError, match="window"):
        smooth_poses(exact_poses[:9], 11)
    bad = exact_poses.copy()
    bad[4, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        smooth_poses(bad, 5)
    bad = exact_poses.copy()
    bad[4, 3:] *= 1.01
    with pytest.raises(ValueError, match="norm"):
        estimate_pose_noise(bad, H)
    with pytest.raises(ValueError, match="attitude"):
        smooth_poses(exact_poses, 5, attitude="euler")
    with pytest.raises(ValueError, match="h"):
        estimate_pose_noise(exact_poses, 0.0)
    with pytest.raises(ValueError, match="order"):
        estimate_pose_noise(exact_poses, H, order=5)
    s = PoseSmoother(5)
    with pytest.raises(ValueError, match="pose"):
        s.push(np.full(7, np.nan))
    with pytest.raises(ValueError, match="pose"):
        s.push(np.zeros(6))
    with pytest.raises(ValueError, match="sigma_position_m"):
        choose_smoothing(-1.0, 0.0, H, MotionScale.single_tone(0.2, 0.4, 2.0))


@pytest.mark.parametrize("streamed", [False, True])
def test_quaternion_norm_tolerance_is_the_project_one(exact_poses: np.ndarray, streamed: bool) -> None:
    """Batch and streamed poses accept a quaternion norm within QUAT_NORM_TOL of 1 (renormalised)
    and reject one beyond it (the streamed check works on |q|², docs/contracts.md#robot-logs)."""
    pose = exact_poses[100].copy()

    def accepts(norm: float) -> bool:
        p = pose.copy()
        p[3:] *= norm
        try:
            if streamed:
                PoseSmoother(None).push(p)
                PoseNoiseEstimator(H).push(p)
            else:
                estimate_pose_noise(np.vstack([exact_poses[:20], p]), H)
        except ValueError:
            return False
        return True

    inside = 1.0 - 0.999 * QUAT_NORM_TOL, 1.0 + 0.999 * QUAT_NORM_TOL
    outside = 1.0 - 1.002 * QUAT_NORM_TOL, 1.0 + 1.001 * QUAT_NORM_TOL
    assert all(accepts(n) for n in inside)
    assert not any(accepts(n) for n in outside)


# ----------------------------------------------------------------------------------------------
# window bound (docs/smoothing.md#window-bound)
# ----------------------------------------------------------------------------------------------
class _FullTable:
    """Reference stencil: every output sample's weights in one (n, window) table, in chunks of 4096
    rows (the layout the chunked stencils replaced), duck-typed for the filters' private loops."""

    def __init__(self, n: int, window: int, deriv: int = 0) -> None:
        from adaptive.smoothing.filters import DEFAULT_KERNEL, edge_coefficients, edge_polynomial_basis

        self.n, self.window = n, window
        half = window // 2
        Q, R = edge_polynomial_basis(window, 3)
        self.start = np.clip(np.arange(n) - half, 0, n - window)
        self.weights = np.empty((n, window))
        self.weights[:] = savgol_centre_coefficients(window, 3, DEFAULT_KERNEL, deriv)
        for k in range(half):
            self.weights[k] = edge_coefficients(Q, R, k, deriv)
            self.weights[n - 1 - k] = edge_coefficients(Q, R, window - 1 - k, deriv)

    def chunks(self) -> range:
        return range(0, self.n, 4096)

    def chunk(self, lo: int):
        hi = min(self.n, lo + 4096)
        return hi, self.start[lo:hi], self.weights[lo:hi]


def test_chunked_stencils_equal_the_full_table_bit_for_bit(exact_poses) -> None:
    from adaptive.smoothing.filters import _smooth_attitudes, _smooth_positions

    rng = np.random.default_rng(7)
    poses = add_pose_noise(np.vstack([exact_poses, exact_poses[::-1]]), 1e-3, 0.1 * DEG, rng)
    n = len(poses)
    q = make_sign_continuous(poses[:, 3:] / np.linalg.norm(poses[:, 3:], axis=1, keepdims=True))
    for window in (5, 61, 301, 1201):  # 1201: 218-row chunks
        full, d_full = _FullTable(n, window), _FullTable(n, window, deriv=1)
        ref = np.empty_like(poses)
        ref[:, :3] = _smooth_positions(poses[:, :3], full)
        ref[:, 3:] = _smooth_attitudes(q, full)[0]
        np.testing.assert_array_equal(smooth_poses(poses, window), ref)
        q_hat, phi_dot = _smooth_attitudes(q, full, d_full)
        tw = twists_from_poses(poses, H, window)
        np.testing.assert_array_equal(tw[:, :3], phi_dot / H)
        p_dot = _smooth_positions(poses[:, :3], d_full) / H
        np.testing.assert_array_equal(
            tw[:, 3:], np.einsum("nji,nj->ni", quat_to_rotation_matrix(q_hat), p_dot)
        )
    # the streaming smoother's ring weights are views of [c, c]: the rolls of c
    sm = PoseSmoother(7)
    c = savgol_centre_coefficients(7, 3, "biweight")
    for s in range(7):
        np.testing.assert_array_equal(sm._c2[7 - s : 14 - s], np.roll(c, s))


def test_edge_coefficients_are_exact() -> None:
    """The one-sided edge weights equal the exact rational least-squares weights (to 1e-14 of
    their size), where scipy's savgol_coeffs loses digits as the window grows."""
    from fractions import Fraction

    from adaptive.smoothing import edge_coefficients, edge_polynomial_basis

    def exact(window: int, pos: int, deriv: int) -> np.ndarray:
        V = [[Fraction(j) ** i for i in range(4)] for j in range(window)]
        G = [[sum(V[j][a] * V[j][b] for j in range(window)) for b in range(4)] for a in range(4)]
        v = [
            Fraction(0) if i < deriv else Fraction(i) ** deriv * Fraction(pos) ** (i - deriv)
            for i in range(4)
        ]
        A = [[*G[i], v[i]] for i in range(4)]
        for col in range(4):  # Gauss-Jordan on the SPD Gram matrix (no pivoting needed)
            for r in range(4):
                if r != col:
                    f = A[r][col] / A[col][col]
                    A[r] = [x - f * y for x, y in zip(A[r], A[col], strict=True)]
        y = [A[i][4] / A[i][i] for i in range(4)]
        return np.array([float(sum(V[j][i] * y[i] for i in range(4))) for j in range(window)])

    for window in (21, 101):
        Q, R = edge_polynomial_basis(window, 3)
        for pos in (0, window // 4, window // 2 - 1):
            for deriv in (0, 1):
                ref = exact(window, pos, deriv)
                got = edge_coefficients(Q, R, pos, deriv)
                assert np.abs(got - ref).max() <= 1e-14 * np.abs(ref).max() * window
                if deriv == 0:
                    np.testing.assert_allclose(got, savgol_coeffs(window, 3, pos=pos, use="dot"), atol=1e-9)


def test_window_beyond_the_bound_is_an_error(exact_poses) -> None:
    from adaptive.smoothing import MAX_WINDOW

    with pytest.raises(ValueError, match=rf"^window: expected a window of at most {MAX_WINDOW} samples"):
        PoseSmoother(MAX_WINDOW + 2)
    with pytest.raises(ValueError, match=r"^window: expected at most the number of samples"):
        smooth_poses(exact_poses, len(exact_poses) + 2)
    with pytest.raises(ValueError, match=r"^window: expected at most the number of samples"):
        twists_from_poses(exact_poses, H, len(exact_poses) + 2)
    for bad in (10**30, 2.5, "7"):
        with pytest.raises(ValueError, match=r"^window: "):
            PoseSmoother(bad)  # type: ignore[arg-type]
    assert PoseSmoother(MAX_WINDOW).delay == MAX_WINDOW // 2


def test_estimator_smooth_beyond_the_bound_is_a_clear_error() -> None:
    """OnlineEstimator(smooth=...) above MAX_WINDOW fails at construction with a message naming
    ``smooth`` and the bound (no allocation is tried); values print as plain numbers."""
    import numpy as np

    from adaptive.estimator import OnlineEstimator
    from adaptive.smoothing import MAX_WINDOW

    for bad in (MAX_WINDOW + 2, 100_001, np.int64(MAX_WINDOW + 2)):
        with pytest.raises(ValueError, match=rf"^smooth: .*at most MAX_WINDOW = {MAX_WINDOW} samples"):
            OnlineEstimator("dqvi4", H, smooth=bad)
    with pytest.raises(ValueError, match=r"^smooth: .*got 4$"):
        OnlineEstimator("dqvi4", H, smooth=np.int64(4))
    assert OnlineEstimator("dqvi4", H, smooth=MAX_WINDOW).smoothing_window == MAX_WINDOW


def test_largest_streaming_window_memory_is_linear() -> None:
    """PoseSmoother(MAX_WINDOW) through a full window and a few centred outputs allocates O(window)
    (a few MB), not the W × W table of rolled weights (800 MB at W = 10001)."""
    import tracemalloc

    from adaptive.smoothing import MAX_WINDOW

    pose = np.array([0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0])
    tracemalloc.start()
    try:
        sm = PoseSmoother(MAX_WINDOW)
        out = [sm.push(pose) for _ in range(MAX_WINDOW + 3)]
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert out[MAX_WINDOW - 2] is None and out[-1] is not None
    np.testing.assert_allclose(out[-1], pose, atol=1e-12)  # a constant pose is reproduced
    assert peak < 100 * 8 * MAX_WINDOW  # 8 MB; linear in the window
