"""Change detection (adaptive.changes, OnlineEstimator(detect_changes=True)), docs/changes.md.

Data come from FreeFlyer-v0 (its integrator, its momentum-conserving grasp and its release, its
actuation noise = wrench measurement noise for an estimator fed the commanded wrench, its
acceleration disturbance), main set, paper excitation (docs/experiments.md#excitation) and noise; the
estimator never sees the env's
events.  Truth is the env's ``info["params"]``.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import freeflyer_env  # noqa: F401  (registers FreeFlyer-v0)
from adaptive.changes import ChangeEvent, ResidualChangeDetector, Verdict
from adaptive.estimator import OnlineEstimator, Status
from adaptive.inertia import InertialParameters, group_errors
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.dynamics import initial_state
from freeflyer_env.experiments import run_paper_experiment
from freeflyer_env.payload import Payload, grasp, release

H = 0.05
SIGMA_WRENCH = paper_noise(H).wrench
SIGMA_ACCEL = paper_noise(H).acceleration
LIMITS = np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0])
PAYLOAD = Payload.box(mass=2.0, size=[0.1, 0.1, 0.1], com_B=[0.3, -0.2, 0.15])
T_GRASP, T_RELEASE = 15.0, 22.0


def simulate_env(seed: int, duration: float, events=(), noise_scale: float = 1.0) -> dict:
    return vars(run_paper_experiment(seed, duration, events=events, noise_scale=noise_scale, h=H))


def stream(run: dict, method: str = "dqvi4", **kwargs) -> tuple[OnlineEstimator, list]:
    est = OnlineEstimator(method, H, detect_changes=True, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning expected on this data
        res = [
            est.update(run["t"][k], run["poses"][k], run["wrenches"][k]) for k in range(len(run["wrenches"]))
        ]
    return est, res


def max_error(result, pi_true) -> float:
    e = group_errors(InertialParameters.from_pi(result.pi), InertialParameters.from_pi(pi_true))
    return max(e.values())


@pytest.fixture(scope="module")
def event_runs() -> list[dict]:
    return [simulate_env(seed, 30.0, (grasp(T_GRASP, PAYLOAD), release(T_RELEASE))) for seed in (0, 1, 2)]


# ----------------------------------------------------------------------------- the detector
def test_detector_confirms_after_consecutive_failures_and_counts_outliers():
    det = ResidualChangeDetector(threshold=30.0, confirm=2, min_dof=30, cusum_threshold=math.inf)
    # s = Δrss / (k σ̂²), σ̂² = rss/dof: 6 rows, rss 60, dof 60 → s = Δrss / 6
    assert det.statistic(12.0, 60.0, 60.0, 6) == pytest.approx(2.0)
    assert det.test(30.0, 60.0, 20.0, 6, 0.0) is Verdict.UNTESTED  # dof below min_dof
    assert det.test(30.0, 60.0, 60.0, 6, 0.1) is Verdict.PASS  # s = 5
    assert det.test(600.0, 60.0, 60.0, 6, 0.2) is Verdict.FAIL  # s = 100
    assert det.test(30.0, 60.0, 60.0, 6, 0.3) is Verdict.PASS  # a lone failure is an outlier
    assert det.n_outliers == 1
    assert det.test(600.0, 60.0, 60.0, 6, 0.4) is Verdict.FAIL
    assert det.test(6e6, 60.0, 60.0, 6, 0.5) is Verdict.CHANGE
    assert det.run_start_t == 0.4 and det.run == [100.0, 1e6]
    assert det.test(math.nan, 60.0, 60.0, 6, 0.6) is not Verdict.PASS  # NaN never passes
    assert det.max_passing_statistic == 5.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"threshold": 1.0}, "threshold"),
        ({"confirm": 0}, "confirm"),
        ({"confirm": True}, "confirm"),
        ({"min_dof": 0.5}, "min_dof"),
        ({"threshold": math.nan}, "threshold"),
    ],
)
def test_detector_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ResidualChangeDetector(**kwargs)


def test_estimator_statistic_is_the_batch_cost_increase():
    """The block statistic is Δrss·dof/(6 rss) with Δrss the increase of the batch LS cost
    (independent computation with lstsq on the kept rows)."""
    run = simulate_env(5, 6.0)
    est = OnlineEstimator("dqvi4", H, detect_changes=True, keep_rows=True)
    for k in range(len(run["wrenches"])):
        est.update(run["t"][k], run["poses"][k], run["wrenches"][k])
    H_all = np.concatenate([r[1] for r in est.rows])
    T_all = np.concatenate([r[2] for r in est.rows])
    n = len(est.rows)

    # the statistic of the last block, from batch fits with and without it
    def rss(m):
        pi = np.linalg.lstsq(H_all[: 6 * m], T_all[: 6 * m], rcond=None)[0]
        return float(np.sum((H_all[: 6 * m] @ pi - T_all[: 6 * m]) ** 2))

    before, after = rss(n - 1), rss(n)
    expected = (after - before) * (6 * (n - 1) - 10) / (6 * before)
    assert est.detector_statistics.last_statistic == pytest.approx(expected, rel=1e-6)


# ----------------------------------------------------------------------------- on the simulator
def test_grasp_and_release_detected_within_0p2_s_and_errors_below_1pct_within_2p5_s(event_runs):
    for run in event_runs:
        assert [e["time"] for e in run["events"]] == [T_GRASP, T_RELEASE]
        est, res = stream(run)
        detected = [c.t_detected for c in est.changes]
        assert len(detected) == 2, detected
        for t_event, t_det, change in zip((T_GRASP, T_RELEASE), detected, est.changes, strict=True):
            assert 0.0 < t_det - t_event <= 0.2 + 1e-9
            assert t_event - H - 1e-9 <= change.t_change <= t_event + 2 * H + 1e-9
        t = run["t"]
        for t_event, t_end in ((T_GRASP, T_RELEASE), (T_RELEASE, 30.0)):
            ks = [k for k in range(len(res)) if t_event + 2.5 - 1e-9 <= t[k] < t_end - 1e-9]
            worst = max(max_error(res[k], run["params"][k]) for k in ks)
            assert worst < 0.01, (t_event, worst)


def test_failing_blocks_are_held_out_and_straddling_blocks_dropped(event_runs):
    """The pitfall of docs/changes.md#residual-test: no block whose stencil straddles the grasp is ever
    fitted (DQVI4 node t_k uses
    the intervals [t_{k−2}, t_{k+2}), so nodes t_e − h, t_e, t_e + h straddle an event at t_e)."""
    run = event_runs[0]
    est, res = stream(run, keep_rows=True)
    nodes = np.array([r[0] for r in est.rows])
    straddling = (nodes > T_GRASP - 1.5 * H) & (nodes < T_GRASP + 1.5 * H)
    assert not np.any(straddling), nodes[straddling]
    assert est.n_held_out >= 2 and est.n_dropped >= 1
    first = est.changes[0]
    assert isinstance(first, ChangeEvent) and min(first.statistics) > est.detector_statistics.threshold
    # the result at the detection carries the event; the estimate is then the old one, not a fit
    k_det = round(first.t_detected / H)
    assert res[k_det].change is first and res[k_det].status is Status.WARMING_UP
    assert not res[k_det].from_data
    np.testing.assert_array_equal(res[k_det].pi, res[k_det - 1].pi)
    assert res[k_det + 1].change is None
    assert res[k_det].to_dict()["change"]["t_detected"] == first.t_detected


def test_release_resumes_the_fit_of_the_robot_without_payload(event_runs):
    run = event_runs[1]
    est, res = stream(run)
    assert len(est.recalls) == 1 and est.recalls[0][0] < T_RELEASE + 1.0
    k = round((T_RELEASE + 1.0) / H)
    assert max_error(res[k], run["params"][k]) < 0.01
    est2, _res2 = stream(run, recall_fits=False)
    assert est2.recalls == [] and [round(c.t_detected, 2) for c in est2.changes] == [
        round(c.t_detected, 2) for c in est.changes
    ]


@pytest.mark.parametrize("noise_scale", [1.0, 10.0])
@pytest.mark.parametrize("seed", [100, 101])
def test_no_false_detection_without_events(seed, noise_scale):
    run = simulate_env(seed, 60.0, (), noise_scale=noise_scale)
    assert len(run["events"]) == 0
    est, res = stream(run)
    assert est.changes == [] and est.n_held_out == 0
    # margin: the largest statistic stays an order of magnitude below the threshold
    stats = est.detector_statistics
    assert stats.max_passing_statistic < stats.threshold / 3
    assert res[-1].status is Status.CONVERGED and max_error(res[-1], run["params"][-1]) < 0.01 * noise_scale


def test_detection_with_forgetting_and_with_dqvi(event_runs):
    run = event_runs[2]
    for kwargs in ({"forgetting": 0.999}, {"method": "dqvi"}):
        method = kwargs.pop("method", "dqvi4")
        est, _res = stream(run, method, **kwargs)
        assert len(est.changes) == 2, (method, kwargs, est.changes)
        delays = [c.t_detected - e for c, e in zip(est.changes, (T_GRASP, T_RELEASE), strict=True)]
        assert all(0.0 < d <= 0.2 + 1e-9 for d in delays), (method, delays)


def test_reset_clears_the_detector_and_the_recall_bank(event_runs):
    run = event_runs[0]
    est, _ = stream(run)
    est.reset()
    assert est.n_banked_fits == 0 and est.n_recall_candidates == 0 and est.detector_statistics.run == ()
    assert len(est.changes) == 2  # the record of past changes is kept


def test_detect_changes_option_validation():
    with pytest.raises(ValueError, match="detect_changes"):
        OnlineEstimator(detect_changes=1)
    with pytest.raises(ValueError, match="threshold"):
        OnlineEstimator(detect_changes=True, change_threshold=0.5)


def test_cusum_accumulates_moderate_statistics_and_dates_the_excursion():
    """s = 6 per block (below the threshold 30) raises S by 3 per block: alarm at the 11th block
    (S = 33 > 30), dated to the excursion's first block; s ≤ ν never starts one."""
    det = ResidualChangeDetector(threshold=30.0, cusum_drift=3.0, cusum_threshold=30.0)
    # s = Δrss / 6 with rss = dof = 60
    for i in range(5):
        assert det.test(6.0, 60.0, 60.0, 6, 0.05 * i) is Verdict.PASS  # s = 1
    assert det.cusum == 0.0
    verdicts = [det.test(36.0, 60.0, 60.0, 6, 1.0 + 0.05 * i) for i in range(11)]
    assert verdicts[:10] == [Verdict.PASS] * 10 and verdicts[10] is Verdict.DRIFT
    assert det.excursion_start_t == 1.0 and det.cusum == pytest.approx(33.0)
    det.clear()
    assert det.cusum == 0.0 and det.excursion == []
    # a lone huge outlier adds at most threshold/2 − ν = 12: no alarm on its own
    off = ResidualChangeDetector(cusum_threshold=30.0)
    assert off.test(6e6, 60.0, 60.0, 6, 0.0) is Verdict.FAIL
    assert off.test(6.0, 60.0, 60.0, 6, 0.05) is Verdict.PASS and off.cusum == pytest.approx(10.0)
    with pytest.raises(ValueError, match="cusum_drift"):
        ResidualChangeDetector(cusum_drift=1.0)


def test_cusum_option_detects_a_light_release_through_smoothed_noisy_poses():
    """A 0.54 kg payload at 0.49 m released with no separation velocity (the twist stays
    continuous) seen through 0.1 mm / 0.01° poses: the per-block test alone misses it (its
    statistics stay ≈ 3–9), the CUSUM (change_cusum=30) detects it within 2 s and the estimate
    returns to the robot without payload."""
    box = Payload.box(mass=0.5413, size=[0.2, 0.3, 0.25], com_B=[0.0929, -0.0976, 0.4730])
    n = round(45.0 / H)
    excitation = paper_excitation(n, H, PAPER_MAIN)
    env = gym.make(
        "FreeFlyer-v0",
        payloads=[grasp(10.0, box), release(36.3)],
        max_episode_steps=n + 1,
        torque_noise_std=SIGMA_WRENCH,
        force_noise_std=SIGMA_WRENCH,
        angular_accel_disturbance_std=SIGMA_ACCEL,
        linear_accel_disturbance_std=SIGMA_ACCEL,
        position_noise_std=1e-4,
        attitude_noise_std=math.radians(0.01),
        max_position_error=math.inf,
        max_angular_velocity=math.inf,
    )
    obs, _ = env.reset(seed=0, options={"state": initial_state()})
    t, poses, wrenches = [], [], []
    for k in range(n):
        t.append(k * H)
        poses.append(obs[:7].copy())
        wrenches.append(excitation[k])
        obs, _, _, _, _ = env.step(excitation[k] / LIMITS)
    base = PAPER_MAIN.pi
    results = {}
    for cusum in (None, 30.0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est = OnlineEstimator("dqvi4", H, detect_changes=True, change_cusum=cusum)
            res = [est.update(t[k], poses[k], wrenches[k]) for k in range(n)]
        results[cusum] = (est, res)
    est, res = results[30.0]
    after = [c for c in est.changes if c.t_detected > 36.3]
    assert after and after[0].t_detected < 36.3 + 2.0 and after[0].test == "cusum"
    assert max(errors(res[-1].pi, base).values()) < 0.01
    est0, res0 = results[None]
    assert not [c for c in est0.changes if c.t_detected > 36.3]  # missed without the CUSUM
    assert max(errors(res0[-1].pi, base).values()) > 0.05


def errors(pi_hat, pi_true) -> dict[str, float]:
    return group_errors(InertialParameters.from_pi(pi_hat), InertialParameters.from_pi(pi_true))


def test_forgetting_tracks_a_slow_drift_without_false_detections():
    """Fuel use: mass and inertia fall by 10 % over 60 s (continuous twist; simulated step by step
    with the current parameters).  With forgetting λ = 0.99 (memory h/(1 − λ) = 5 s) the detector
    stays silent and the fit tracks with a lag error ≈ rate × memory = 0.17 %/s × 5 s ≈ 0.8 %;
    λ = 1 without the CUSUM averages over the run (≈ 5 %); λ = 1 with the CUSUM flags the
    accumulated drift (restarts) and ends closer than the average."""
    from freeflyer_env.dynamics import simulate

    n = round(60.0 / H)
    rng = np.random.default_rng(0)
    excitation = paper_excitation(n, H, PAPER_MAIN)
    x = initial_state()
    poses, pis = [], []
    for k in range(n + 1):
        scale = 1.0 - 0.1 * min(k * H / 60.0, 1.0)
        p = InertialParameters(PAPER_MAIN.mass * scale, PAPER_MAIN.com_B, PAPER_MAIN.inertia_B * scale)
        pis.append(p.pi)
        poses.append(np.concatenate([x[4:7], x[0:4]]))
        if k < n:
            x = simulate(x, p, excitation[k : k + 1], H, rng.normal(0.0, SIGMA_ACCEL, (1, 6)))[-1]
    wrenches = excitation + rng.normal(0.0, SIGMA_WRENCH, excitation.shape)
    final, kinds = {}, {}
    for lam, cusum in ((0.99, 30.0), (1.0, None), (1.0, 30.0)):
        est = OnlineEstimator("dqvi4", H, detect_changes=True, forgetting=lam, change_cusum=cusum)
        for k in range(n):
            res = est.update(k * H, poses[k], wrenches[k])
        kinds[lam, cusum] = [c.test for c in est.changes]
        final[lam, cusum] = max(errors(res.pi, pis[n - 1]).values())
    assert kinds[0.99, 30.0] == [] and kinds[1.0, None] == [], kinds
    assert kinds[1.0, 30.0] and set(kinds[1.0, 30.0]) == {"cusum"}
    assert final[0.99, 30.0] < 0.015 and final[1.0, None] > 0.03, final
    assert final[1.0, 30.0] < final[1.0, None]


def test_row_noise_correlation_time_is_the_variance_ratio_of_the_residual_sum_of_squares():
    """τ = Σ ρ_j² (docs/changes.md#correlated-rows): white rows give 1; for white noise filtered by
    the DQVI4 stencil and a 27-sample smoother, the sum of n squares varies τ times as much as that
    of n white ones (Monte Carlo, 4000 sums of 400 samples: the ratio's sampling error is ~3 %)."""
    from adaptive.smoothing.auto import ACCELERATION_STENCILS
    from adaptive.smoothing.filters import savgol_centre_coefficients
    from adaptive.smoothing.noise import row_noise_correlation_time

    assert row_noise_correlation_time([1.0], [1.0]) == 1.0
    weights = savgol_centre_coefficients(27, 3, "biweight")
    stencil = ACCELERATION_STENCILS["dqvi4"]
    tau = row_noise_correlation_time(weights, stencil)
    d = np.convolve(stencil, weights)
    rng = np.random.default_rng(7)
    n, reps = 400, 4000
    white = rng.standard_normal((reps, n + d.size - 1))
    rows = np.stack([np.convolve(w, d, "valid") for w in white])
    rows /= np.sqrt(d @ d)  # unit variance per row
    ratio = np.var((rows**2).sum(axis=1)) / (2.0 * n)
    assert tau > 5.0
    assert abs(ratio / tau - 1.0) < 0.12
    with pytest.raises(ValueError, match="smoothing_weights"):
        row_noise_correlation_time([], stencil)


def test_detector_warm_up_scales_with_the_correlation_time():
    """Testing starts at ``min_dof · τ`` residual degrees of freedom (docs/changes.md#correlated-rows)."""
    det = ResidualChangeDetector(min_dof=30)
    assert det.test(600.0, 40.0, 40.0, 6, 0.0) is Verdict.FAIL  # tested at 40 dof: s = 100
    det = ResidualChangeDetector(min_dof=30)
    det.correlation_time = 7.0
    assert det.test(600.0, 40.0, 40.0, 6, 0.0) is Verdict.UNTESTED
    assert det.test(600.0, 220.0, 220.0, 6, 0.0) is Verdict.FAIL  # 220 >= 210: tested, s = 100


def test_smoothing_estimator_gives_its_detector_the_windows_correlation_time():
    """The estimator's detector gets τ of the smoothing window (1 without smoothing)."""
    from adaptive.smoothing.auto import ACCELERATION_STENCILS
    from adaptive.smoothing.filters import savgol_centre_coefficients
    from adaptive.smoothing.noise import row_noise_correlation_time

    plain_est = OnlineEstimator("dqvi4", H, detect_changes=True, smooth="none")
    assert plain_est._front.correlation_time == 1.0
    expected = row_noise_correlation_time(
        savgol_centre_coefficients(27, 3, "biweight"), ACCELERATION_STENCILS["dqvi4"]
    )
    est, _ = stream(simulate_env(0, 4.0), smooth=27)
    assert est._front.correlation_time == pytest.approx(expected, rel=1e-12)
    assert est._changes.detector.correlation_time == pytest.approx(expected, rel=1e-12)
