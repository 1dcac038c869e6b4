"""Noisy localization: OnlineEstimator's ``smooth`` option on data from FreeFlyer-v0's own sensor
noise model (white position noise per axis, small random body rotation per axis), main set,
paper excitation (docs/experiments.md#excitation) and noise, 30 s (docs/smoothing.md, issue 4 targets: 1 mm /
0.1° → all group errors
≤ 3 %; 0.1 mm / 0.01° → ≤ 0.5 %).  Truth is the env's ``info["params"]``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import freeflyer_env  # noqa: F401  (registers FreeFlyer-v0)
from adaptive.estimator import OnlineEstimator, Status
from adaptive.inertia import InertialParameters, group_errors
from adaptive.signals import paper_noise
from adaptive.smoothing import edge_width, smooth_poses, twists_from_poses
from freeflyer_env.experiments import run_paper_experiment
from freeflyer_env.payload import Payload, grasp

H = 0.05
SIGMA_WRENCH = paper_noise(H).wrench
SIGMA_ACCEL = paper_noise(H).acceleration
LIMITS = np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0])
COARSE = (1e-3, math.radians(0.1))
FINE = (1e-4, math.radians(0.01))


def simulate_env(seed: int, duration: float, pose_noise=(0.0, 0.0), events=()) -> dict:
    return vars(
        run_paper_experiment(
            seed,
            duration,
            events=events,
            position_noise_std=pose_noise[0],
            attitude_noise_std=pose_noise[1],
            h=H,
        )
    )


def stream(est: OnlineEstimator, t, poses, wrenches, twists=None) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [
            est.update(t[k], poses[k], wrenches[k], None if twists is None else twists[k])
            for k in range(len(wrenches))
        ]


def errors(pi_hat, pi_true) -> dict[str, float]:
    return group_errors(InertialParameters.from_pi(pi_hat), InertialParameters.from_pi(pi_true))


@pytest.fixture(scope="module")
def coarse_runs() -> list[dict]:
    return [simulate_env(seed, 30.0, COARSE) for seed in (0, 1, 2)]


def test_exact_poses_are_left_untouched_by_auto():
    run = simulate_env(7, 12.0)
    auto = OnlineEstimator("dqvi4", H)  # smooth="auto" is the default
    none = OnlineEstimator("dqvi4", H, smooth="none")
    ra = stream(auto, run["t"], run["poses"], run["wrenches"])
    rn = stream(none, run["t"], run["poses"], run["wrenches"])
    assert auto.smoothing_window is None and auto.smoothing_delay == 0
    assert len(auto.smoothing_messages) == 1 and "no smoothing" in auto.smoothing_messages[0]
    # decided early (after 24 samples), then every result equals the unsmoothed estimator's
    k0 = next(k for k, r in enumerate(ra) if any("smooth='auto'" in w for w in r.warnings))
    assert k0 <= 30
    for a, b in zip(ra[k0:], rn[k0:], strict=True):
        assert a.status == b.status and a.n_rows == b.n_rows and a.t == b.t
        np.testing.assert_array_equal(a.pi, b.pi)


@pytest.mark.parametrize(("level", "tol"), [(COARSE, 0.03), (FINE, 0.005)])
def test_auto_smoothing_meets_the_pose_noise_targets(coarse_runs, level, tol):
    runs = coarse_runs if level == COARSE else [simulate_env(seed, 30.0, FINE) for seed in (0, 1, 2)]
    for run in runs:
        est = OnlineEstimator("dqvi4", H)
        res = stream(est, run["t"], run["poses"], run["wrenches"])
        assert est.smoothing_window is not None and 5 <= est.smoothing_window <= 41
        final = res[-1]
        assert final.status is Status.CONVERGED and final.physically_consistent
        e = errors(final.pi, run["params"][-1])
        assert max(e.values()) <= tol, e


def test_raw_noisy_poses_fail_without_smoothing(coarse_runs):
    """The errors-in-variables effect (docs/smoothing.md#error-model): raw DQVI4 on 1 mm / 0.1° poses shrinks
    π towards 0."""
    run = coarse_runs[0]
    res = stream(OnlineEstimator("dqvi4", H, smooth="none"), run["t"], run["poses"], run["wrenches"])
    e = errors(res[-1].pi, run["params"][-1])
    assert e["mass"] > 0.5 and e["inertia"] > 0.5


def test_fd_with_twists_differentiated_from_the_same_noisy_poses(coarse_runs):
    """The fair FD baseline: twists from the same noisy poses (same smoothing window as DQVI4's
    auto choice), edges dropped; it gets the same robustness (errors of a few %, not ~100 %)."""
    for run in coarse_runs[:2]:
        auto = OnlineEstimator("dqvi4", H)
        stream(auto, run["t"], run["poses"], run["wrenches"])
        w = auto.smoothing_window
        tw = twists_from_poses(run["poses"], H, w)
        e0 = edge_width(w)
        n = len(run["wrenches"])
        sl = slice(e0, n - e0)
        res = stream(OnlineEstimator("fd", H), run["t"][sl], run["poses"][sl], run["wrenches"][sl], tw[sl])
        e = errors(res[-1].pi, run["params"][-1])
        assert max(e.values()) <= 0.05, e


def test_streaming_smoothing_equals_batch_smoothed_poses(coarse_runs):
    """smooth=w: the rows are those of the batch-smoothed poses (adaptive.smoothing.smooth_poses)
    at the interior samples, each paired with its own wrench; results carry the input's time."""
    run = coarse_runs[1]
    w = 15
    d = w // 2
    est = OnlineEstimator("dqvi4", H, smooth=w)
    assert est.smoothing_delay == d
    res = stream(est, run["t"], run["poses"], run["wrenches"])
    n = len(run["wrenches"])
    smoothed = smooth_poses(run["poses"][: n + 0], w)
    ref = OnlineEstimator("dqvi4", H, smooth="none")
    sl = slice(d, n - d)
    rref = stream(ref, run["t"][sl], smoothed[sl], run["wrenches"][sl])
    assert res[-1].t == run["t"][n - 1] and res[-1].n_samples == n
    assert res[-1].n_rows == rref[-1].n_rows
    np.testing.assert_allclose(res[-1].pi, rref[-1].pi, rtol=1e-9, atol=1e-12)


def test_grasp_detected_with_smoothed_noisy_poses():
    """Change detection on 0.1 mm / 0.01° poses with smoothing: detected once, late by at most
    the smoothing delay (window // 2 samples) plus 0.2 s; then the fit converges again."""
    payload = Payload.box(mass=2.0, size=[0.1] * 3, com_B=[0.3, -0.2, 0.15])
    run = simulate_env(3, 25.0, FINE, events=(grasp(15.0, payload),))
    est = OnlineEstimator("dqvi4", H, detect_changes=True)
    res = stream(est, run["t"], run["poses"], run["wrenches"])
    assert est.smoothing_window is not None
    assert len(est.changes) == 1, est.changes
    delay = est.changes[0].t_detected - 15.0
    assert 0.0 < delay <= 0.2 + est.smoothing_delay * H + 1e-9
    e = errors(res[-1].pi, run["params"][-1])
    assert max(e.values()) < 0.01, e


def test_smoothing_option_validation():
    with pytest.raises(ValueError, match="smooth"):
        OnlineEstimator("fd", H, smooth=11)
    with pytest.raises(ValueError, match="smooth"):
        OnlineEstimator(smooth=4)
    assert OnlineEstimator("fd", H).smoothing_window is None  # auto: fd uses the given twists
