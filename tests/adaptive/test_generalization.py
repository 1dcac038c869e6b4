"""The estimator away from its tuning point (the paper's main set at h = 0.05 s,
docs/experiments.md#parameter-sets): other sample
periods and robots (benchmarks/bench_generalization.py has the whole matrix).

Data come from FreeFlyer-v0 (its integrator, momentum-conserving grasp and noise models) driven
from rest by the body-scaled paper multisine (docs/experiments.md#excitation), with actuator limits at twice
the excitation so that
nothing saturates.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import freeflyer_env  # noqa: F401  (registers FreeFlyer-v0)
from adaptive.changes import ResidualChangeDetector, Verdict
from adaptive.estimator import OnlineEstimator, auto_max_window, auto_smooth_samples
from adaptive.inertia import InertialParameters, group_errors
from adaptive.robots import PAPER_MAIN, PAPER_SET_III
from freeflyer_env.experiments import run_paper_experiment
from freeflyer_env.payload import Payload, grasp

#: 50 kg, J_C ≈ 10 kg m², |r| = 0.2 m (the heavy robot of bench_generalization).
HEAVY = InertialParameters.from_com_inertia(
    50.0,
    np.array([0.12, -0.1, 0.13]) * (0.2 / math.sqrt(0.12**2 + 0.1**2 + 0.13**2)),
    np.array([[8.0, 0.3, -0.2], [0.3, 10.0, 0.4], [-0.2, 0.4, 12.0]]),
)


def fly(robot, h, duration, seed=0, noise_scale=0.0, pose_noise=(0.0, 0.0), events=()):
    """(t, poses, commanded wrenches, true π per sample) of the paper experiment (docs/experiments.md) for
    ``robot`` (the
    paper noise (docs/experiments.md#noise-model) × ``noise_scale`` as actuation noise; actuator
    limits at twice the excitation)."""
    run = run_paper_experiment(
        seed,
        duration,
        events=events,
        noise_scale=noise_scale,
        position_noise_std=pose_noise[0],
        attitude_noise_std=pose_noise[1],
        h=h,
        robot=robot,
        wrench_noise="actuation",
        actuator_margin=2.0,
    )
    n = len(run.wrenches)
    return run.t[:n], run.poses[:n], run.wrenches, run.params[:n]


def stream(est, t, poses, wrenches):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [est.update(t[k], poses[k], wrenches[k]) for k in range(len(t))]


def max_error(pi_hat, pi_true) -> float:
    e = group_errors(InertialParameters.from_pi(pi_hat), InertialParameters.from_pi(pi_true))
    return max(e["inertia"], e["com"], e["mass"])


def decision_time(est: OnlineEstimator) -> float:
    (message,) = est.smoothing_messages
    return float(message.split("at t = ")[1].split(" s")[0])


# ------------------------------------------------------------------------------ smooth="auto"
def test_auto_smoothing_limits_are_times_equal_to_the_h_0p05_values():
    """The buffer (10 s) and the largest window (3.05 s) are durations: 200 / 61 samples at
    h = 0.05 s as before, 5× as many samples at h = 0.01 s."""
    assert auto_smooth_samples(0.05) == 200 and auto_max_window(0.05) == 61
    assert auto_smooth_samples(0.01) == 1000 and auto_max_window(0.01) == 305
    assert auto_smooth_samples(0.1) == 100 and auto_max_window(0.1) == 29
    assert auto_max_window(10.0) == 5 and auto_smooth_samples(10.0) == 24


def test_noisy_poses_at_a_fast_rate_are_smoothed_at_least_as_well_as_at_h_0p05():
    """1 mm / 0.1° pose noise per sample: at h = 0.01 s the estimator has 5× the samples of the
    same per-sample noise over the same motion, so its final errors must not be worse than at
    h = 0.05 s.  With the window capped at 61 *samples* (0.61 s) they were 2× worse (3.4 % vs
    1.6 %); the error model wants ≈ 85 there.  The window is chosen after 10 s of data at both
    rates (it was 2 s at h = 0.01 s)."""
    pose_noise = (1e-3, math.radians(0.1))
    err, windows = {}, {}
    for h in (0.01, 0.05):
        t, poses, wrenches, params = fly(PAPER_MAIN, h, 30.0, seed=0, noise_scale=1.0, pose_noise=pose_noise)
        est = OnlineEstimator("dqvi4", h)
        res = stream(est, t, poses, wrenches)
        err[h] = max_error(res[-1].pi, params[-1])
        windows[h] = est.smoothing_window
        assert decision_time(est) == pytest.approx(10.0 - h, abs=1e-9)
    assert windows[0.01] > 61  # longer than the old cap in samples
    assert err[0.01] <= err[0.05], (err, windows)


# ------------------------------------------------------------------------------ change detection
@pytest.mark.parametrize(
    ("robot", "h"), [(PAPER_MAIN, 0.01), (PAPER_MAIN, 0.05), (HEAVY, 0.02), (PAPER_SET_III, 0.1)]
)
def test_no_false_detection_on_exact_noise_free_data(robot, h):
    """FreeFlyer-v0's default (no noise at all): the residual is the DQVI4 truncation error alone
    (deterministic, motion-following).  Without the model-error floor the CUSUM flagged it within
    10 s in each of these cases (first false alarm at 0.96, 1.4, 1.5, 4.3 s)."""
    t, poses, wrenches, _ = fly(robot, h, 10.0)
    est = OnlineEstimator("dqvi4", h, detect_changes=True)
    stream(est, t, poses, wrenches)
    assert est.changes == []


@pytest.mark.parametrize(("robot", "h"), [(PAPER_MAIN, 0.01), (HEAVY, 0.05)])
def test_grasp_on_exact_data_is_still_detected_at_once(robot, h):
    """A 40 %-mass payload grasped at 5 s on noise-free data: detected within 2 samples of the
    grasp (the first two blocks whose stencils see the twist jump fail), < 1 % within 1 s."""
    rho = math.sqrt(np.trace(robot.inertia_C) / (2.0 * robot.mass))
    d = np.array([0.3, -0.2, 0.15]) / np.linalg.norm([0.3, -0.2, 0.15])
    box = Payload.box(0.4 * robot.mass, [0.5 * rho] * 3, robot.com_B + 0.5 * rho * d)
    t, poses, wrenches, params = fly(robot, h, 7.0, events=(grasp(5.0, box),))
    est = OnlineEstimator("dqvi4", h, detect_changes=True)
    res = stream(est, t, poses, wrenches)
    assert len(est.changes) == 1
    assert 5.0 <= est.changes[0].t_detected <= 5.0 + 3 * h + 1e-9
    k1 = round(6.0 / h)
    assert all(max_error(r.pi, params[k]) < 0.01 for k, r in enumerate(res[k1:], start=k1))


def test_detector_model_error_floor():
    """s = Δrss / (k max(σ̂², δ² P_T)): the floor acts only when σ̂² < δ² P_T."""
    det = ResidualChangeDetector(relative_floor=1e-3, cusum_threshold=math.inf)
    # σ̂² = rss/dof = 1e-4 > δ² P_T = 1e-6 · 1: unchanged
    assert det.statistic(6e-4, 6e-3, 60.0, 6, signal_power=1.0) == pytest.approx(1.0)
    # σ̂² = 1e-10 < 1e-6: s = Δrss / (6 · 1e-6)
    assert det.statistic(6e-6, 6e-9, 60.0, 6, signal_power=1.0) == pytest.approx(1.0)
    assert det.statistic(6e-6, 6e-9, 60.0, 6) == pytest.approx(1e4)  # no P_T: no floor
    assert det.test(6e-6 * 40, 6e-9, 60.0, 6, 0.0, signal_power=1.0) is Verdict.FAIL  # s = 40
    off = ResidualChangeDetector(relative_floor=0.0)
    assert off.statistic(6e-6, 6e-9, 60.0, 6, 1.0) == pytest.approx(1e4)
    with pytest.raises(ValueError, match="relative_floor"):
        ResidualChangeDetector(relative_floor=-1e-3)
    with pytest.raises(ValueError, match="relative_floor"):
        OnlineEstimator(detect_changes=True, change_relative_floor=math.nan)


def test_auto_smoothing_of_a_robot_without_com_offset_ignores_the_noise_in_the_first_fits_offset():
    """Set (iii) (r = 0) with 1 mm / 0.1° pose noise, no prior: the first fit's |r̂| (≈ 2 mm) is
    noise, within 3 of its standard errors, so the CoM bias weight stays 1.  Taking it at face
    value (κ = A_p / (|r̂| A_a) ≈ 10²) halved the window (15 / 13 instead of 29) and left 4–8 %
    inertia and mass errors; the target for this noise is ≤ 3 % (tests/adaptive/test_noisy_poses.py)."""
    h = 0.05
    for seed in (0, 1):
        t, poses, wrenches, params = fly(
            PAPER_SET_III, h, 30.0, seed=seed, noise_scale=1.0, pose_noise=(1e-3, math.radians(0.1))
        )
        est = OnlineEstimator("dqvi4", h)
        res = stream(est, t, poses, wrenches)
        assert "not distinguishable from 0" in est.smoothing_messages[0]
        e = group_errors(InertialParameters.from_pi(res[-1].pi), InertialParameters.from_pi(params[-1]))
        assert e["inertia"] < 0.03 and e["mass"] < 0.03, (seed, e, est.smoothing_window)
        assert e["com"] < 3e-3  # absolute [m] for r = 0
