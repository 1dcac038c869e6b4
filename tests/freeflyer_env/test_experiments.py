"""freeflyer_env.experiments: the paper's noise of run_paper_experiment, and score_events on hand-made
runs whose scores follow from the definition.

The runs are built by hand (no simulation): h = 0.05 s, samples t_k = k h for k = 0 … 200 (10 s),
200 estimates.  A "10 % mass" estimate scales m·r and m by 1.1, so the CoM and the inertia are
exact and the largest group error is exactly the mass error 0.1.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from adaptive.robots import PAPER_MAIN, PAPER_SET_III
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.experiments import EventScore, ExperimentRun, run_paper_experiment, score_events

H = 0.05
N = 200
T = np.arange(N + 1) * H
OLD, NEW = PAPER_MAIN.pi, PAPER_SET_III.pi


def mass_off(pi: np.ndarray, factor: float) -> np.ndarray:
    """π with the mass (and m·r, so the CoM stays) scaled by ``factor``: mass error |factor − 1|."""
    out = pi.copy()
    out[6:10] *= factor
    return out


def make_run(events: list[tuple[str, int]], bodies: list[np.ndarray]) -> ExperimentRun:
    """Events ``(kind, sample index)``; ``bodies[i]`` is in effect from the i-th event on
    (``bodies[0]`` before the first)."""
    params = np.empty((N + 1, 10))
    starts = [0, *(k for _, k in events), N + 1]
    for body, k0, k1 in zip(bodies, starts[:-1], starts[1:], strict=True):
        params[k0:k1] = body
    return ExperimentRun(
        t=T,
        poses=np.zeros((N + 1, 7)),
        wrenches=np.zeros((N, 6)),
        params=params,
        events=tuple({"kind": kind, "time": float(T[k])} for kind, k in events),
    )


def estimates(pis: list[np.ndarray | None]) -> list[SimpleNamespace]:
    return [SimpleNamespace(pi=pi) for pi in pis]


def changes(*times: float) -> list[SimpleNamespace]:
    return [SimpleNamespace(t_detected=t) for t in times]


def test_late_detection_extra_detection_missed_event_and_recovery_time():
    """Grasp at 2 s (sample 40), release at 6 s (sample 120).

    Confirmed changes at 1.0 s (before any event: counts for none), 2.1 s (the grasp, 0.1 s late)
    and 3.0 s (an extra detection in the grasp's span); none after the release (missed).
    Estimates: exact before the grasp; in the grasp's span 10 % mass error over [2.0, 2.5) and again
    over [3.0, 3.5), exact in between and from 3.5 s on, so the errors *stay* below 1 % from 3.5 s:
    time to 1 % = 1.5 s (not 0.5 s), final error 0.  After the release the estimate keeps a 2 %
    mass error against the restored body: never below 1 %, final error 0.02.
    """
    run = make_run([("grasp", 40), ("release", 120)], [OLD, NEW, OLD])
    pis = []
    for k in range(N):
        if k < 40:
            pis.append(OLD)
        elif k < 120:
            pis.append(mass_off(NEW, 1.1) if 40 <= k < 50 or 60 <= k < 70 else NEW)
        else:
            pis.append(mass_off(OLD, 1.02))
    grasp, release = score_events(run, changes(1.0, 2.1, 3.0), estimates(pis), h=H)

    assert isinstance(grasp, EventScore) and grasp.kind == "grasp"
    assert grasp.time_s == pytest.approx(2.0, abs=1e-12)
    assert grasp.delay_s == pytest.approx(0.1, abs=1e-12)
    assert grasp.extra_detections == 1
    assert grasp.time_to_tol_s == pytest.approx(1.5, abs=1e-12)
    assert grasp.final_error == pytest.approx(0.0, abs=1e-12)

    assert release.kind == "release"
    assert release.time_s == pytest.approx(6.0, abs=1e-12)
    assert release.delay_s is None and release.extra_detections == 0
    assert release.time_to_tol_s is None
    assert release.final_error == pytest.approx(0.02, rel=1e-9)

    # a looser tolerance: the 2 % error counts as recovered at once, the grasp's 10 % still not
    grasp, release = score_events(run, changes(2.1), estimates(pis), h=H, tol=0.05)
    assert grasp.time_to_tol_s == pytest.approx(1.5, abs=1e-12) and grasp.extra_detections == 0
    assert release.time_to_tol_s == 0.0


def test_detection_at_the_event_sample_counts_and_the_last_span_ends_after_the_last_sample():
    """A change confirmed at the event's own sample has delay 0; the last event's span ends at
    t_{n-1} + h, so a detection at the last sample time still counts for it."""
    run = make_run([("grasp", 40)], [OLD, NEW])
    pis = [OLD] * 40 + [NEW] * (N - 40)
    (score,) = score_events(run, changes(float(T[40]), float(T[N - 1])), estimates(pis), h=H)
    assert score.delay_s == 0.0 and score.extra_detections == 1
    assert score.time_to_tol_s == 0.0 and score.final_error == pytest.approx(0.0, abs=1e-12)


def test_missing_estimates_count_as_infinite_error():
    """No π (warming up) is an infinite error: recovery starts at the first estimate after them."""
    run = make_run([("grasp", 40)], [OLD, NEW])
    pis: list[np.ndarray | None] = [OLD] * 40 + [None] * 4 + [NEW] * (N - 44)
    (score,) = score_events(run, [], estimates(pis), h=H)
    assert score.delay_s is None
    assert score.time_to_tol_s == pytest.approx(4 * H, abs=1e-12)
    (never,) = score_events(run, [], estimates([OLD] * 40 + [None] * (N - 40)), h=H)
    assert never.time_to_tol_s is None and never.final_error == np.inf


def test_no_events_no_scores():
    run = make_run([], [OLD])
    assert score_events(run, changes(3.0), estimates([OLD] * N), h=H) == []


def test_paper_experiment_noise_is_measurement_noise_by_default():
    """docs/experiments.md#noise-model: the estimator's wrench = the flown (commanded) wrench +
    white noise of std 1e-3/√h;
    with ``wrench_noise="actuation"`` the noise is applied instead and the returned wrench is the
    commanded one, so the body moves differently."""
    n, h = 400, 0.05
    sigma = paper_noise(h).wrench
    commanded = paper_excitation(n, h, PAPER_MAIN)
    meas = run_paper_experiment(3, n * h, h=h)
    noise = meas.wrenches - commanded
    assert abs(noise.std() / sigma - 1.0) < 0.05, noise.std() / sigma
    assert abs(noise.mean()) < 4 * sigma / np.sqrt(noise.size)
    assert abs(np.corrcoef(noise[1:].ravel(), noise[:-1].ravel())[0, 1]) < 0.05  # white
    act = run_paper_experiment(3, n * h, h=h, wrench_noise="actuation")
    np.testing.assert_allclose(act.wrenches, commanded, rtol=0, atol=1e-12)
    assert np.abs(act.poses[-1, :3] - meas.poses[-1, :3]).max() > 1e-4  # the noise moved the body
    quiet = run_paper_experiment(3, n * h, h=h, noise_scale=0.0)
    np.testing.assert_allclose(quiet.wrenches, commanded, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="wrench_noise: expected"):
        run_paper_experiment(3, 1.0, wrench_noise="sensor")
