"""Beyond the paper (issue 4): pose noise and a payload grasp/release, on ``FreeFlyer-v0`` data.

The experiment is flown by :func:`freeflyer_env.experiments.run_paper_experiment` (the env's
integrator, its momentum-conserving grasp and release, its sensor and actuation noise models):
main set, the paper's multisine from rest, the paper's noise (wrench measurement noise on the
commanded wrench the estimator gets, and the env's acceleration disturbance).  The estimators
get only ``(t, measured pose, commanded wrench)`` (FD also twists differentiated from the poses),
never the env's events.  The targets are in ``reference.json``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.estimator import EstimateResult, OnlineEstimator
from adaptive.inertia import InertialParameters
from adaptive.smoothing import edge_width, twists_from_poses
from freeflyer_env.experiments import ExperimentRun, run_paper_experiment, score_events

from .estimators import group_error_vector
from .experiment import DURATION_S, H_S
from .reference import TARGETS

FloatArray = NDArray[np.float64]

__all__ = [
    "DETECTION_TARGET_S",
    "FALSE_ALARM_DURATION_S",
    "PAYLOAD_COM_B",
    "PAYLOAD_MASS_KG",
    "POSE_NOISE_LEVELS",
    "POSE_NOISE_ROWS",
    "POSE_NOISE_TARGETS",
    "RECOVERY_TARGET_S",
    "RECOVERY_TOL",
    "T_GRASP_S",
    "T_RELEASE_S",
    "BeyondConfig",
    "change_detection_runs",
    "pose_noise_errors",
    "simulate_env",
]

#: Pose-noise levels of the "beyond the paper" table: label → (position std [m], attitude std [rad]).
POSE_NOISE_LEVELS: dict[str, tuple[float, float]] = {
    "1 mm / 0.1°": (1e-3, math.radians(0.1)),
    "0.1 mm / 0.01°": (1e-4, math.radians(0.01)),
}
#: Issue 4 targets: all group errors at most this (median over seeds) with ``smooth="auto"``.
POSE_NOISE_TARGETS: dict[str, float] = {
    label: float(v) for label, v in TARGETS["pose_noise_max_group_error"].items()
}
#: Rows of the pose-noise table: key → label.
POSE_NOISE_ROWS = {
    "dqvi4_auto": 'DQVI4, smooth="auto"',
    "dqvi4_none": "DQVI4, no smoothing",
    "fd_from_poses": "FD forward, twists from the poses",
}
#: The payload of the change-detection runs: 2 kg, 0.1 m cube, CoM at |r| = 0.39 m in B,
#: grasped at 15 s and released at 22 s of a 30 s run.
PAYLOAD_MASS_KG = 2.0
PAYLOAD_COM_B = (0.3, -0.2, 0.15)
T_GRASP_S, T_RELEASE_S = 15.0, 22.0
#: Issue 4 targets: detection within 0.2 s; all group errors < 1 % within 2.5 s after the event.
DETECTION_TARGET_S = float(TARGETS["detection_delay_s"])
RECOVERY_TARGET_S = float(TARGETS["recovery_time_s"])
RECOVERY_TOL = float(TARGETS["recovery_tol"])
FALSE_ALARM_DURATION_S = 60.0
#: Differentiation window [samples] for FD's twists when ``smooth="auto"`` kept the poses as given.
FALLBACK_WINDOW = 11


@dataclass(frozen=True)
class BeyondConfig:
    """Seeds of the "beyond the paper" runs (FreeFlyer-v0 data, main set, the paper's excitation)."""

    pose_seeds: int = 10
    event_seeds: int = 5
    false_alarm_seeds: int = 5
    false_alarm_scales: tuple[float, ...] = (1.0, 10.0)


def simulate_env(
    seed: int,
    duration_s: float,
    *,
    with_payload: bool = False,
    noise_scale: float = 1.0,
    position_noise_std: float = 0.0,
    attitude_noise_std: float = 0.0,
    h: float = H_S,
) -> ExperimentRun:
    """The experiment flown by ``FreeFlyer-v0`` (see the module doc), the noise × ``noise_scale``;
    white pose noise ``position_noise_std`` [m] per axis and ``attitude_noise_std`` [rad] per body
    axis from the env's pose sensor model; with ``with_payload``, the payload grasped and released."""
    from freeflyer_env.payload import Payload, grasp, release

    events = []
    if with_payload:
        payload = Payload.box(mass=PAYLOAD_MASS_KG, size=[0.1, 0.1, 0.1], com_B=list(PAYLOAD_COM_B))
        events = [grasp(T_GRASP_S, payload), release(T_RELEASE_S)]
    return run_paper_experiment(
        seed,
        duration_s,
        events=events,
        noise_scale=noise_scale,
        position_noise_std=position_noise_std,
        attitude_noise_std=attitude_noise_std,
        h=h,
    )


def _stream(est: OnlineEstimator, samples: Iterable[tuple]) -> list[EstimateResult]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # rejected-step / change warnings: counted by the estimator
        return [est.update(*s) for s in samples]


def _samples(run: ExperimentRun) -> list[tuple]:
    return [(run.t[k], run.poses[k], run.wrenches[k]) for k in range(len(run.wrenches))]


def pose_noise_errors(config: BeyondConfig, h: float = H_S) -> dict[str, dict[str, FloatArray]]:
    """Final group errors (seeds, 3) at 30 s per pose-noise level and row of
    :data:`POSE_NOISE_ROWS`, plus the smoothing windows ``"window"`` (seeds,) DQVI4 chose.  FD is
    fed body twists differentiated from the same noisy poses
    (:func:`adaptive.smoothing.twists_from_poses`, the window DQVI4 chose, edge samples dropped)."""
    out: dict[str, dict[str, FloatArray]] = {}
    for label, (sp, sa) in POSE_NOISE_LEVELS.items():
        rows: dict[str, list] = {k: [] for k in (*POSE_NOISE_ROWS, "window")}
        for seed in range(config.pose_seeds):
            run = simulate_env(seed, DURATION_S, position_noise_std=sp, attitude_noise_std=sa, h=h)
            n = len(run.wrenches)
            truth = InertialParameters.from_pi(run.params[-1])
            samples = _samples(run)
            auto = OnlineEstimator("dqvi4", h, smooth="auto")
            rows["dqvi4_auto"].append(group_error_vector(_stream(auto, samples)[-1].pi, truth))
            raw = OnlineEstimator("dqvi4", h, smooth="none")
            rows["dqvi4_none"].append(group_error_vector(_stream(raw, samples)[-1].pi, truth))
            window = auto.smoothing_window
            if window is None:
                window = FALLBACK_WINDOW
            twists = twists_from_poses(run.poses, h, window)
            e = edge_width(window)
            fd_samples = [(run.t[k], run.poses[k], run.wrenches[k], twists[k]) for k in range(e, n - e)]
            fd = OnlineEstimator("fd", h)
            rows["fd_from_poses"].append(group_error_vector(_stream(fd, fd_samples)[-1].pi, truth))
            rows["window"].append(window)
        out[label] = {k: np.array(v, dtype=float) for k, v in rows.items()}
    return out


def change_detection_runs(config: BeyondConfig, h: float = H_S) -> dict[str, Any]:
    """DQVI4 with ``detect_changes=True`` (defaults otherwise): per event kind the detection delays
    and times to 1 % over ``event_seeds`` (exact poses, the paper's noise), detections before the
    first event, and false detections in event-free 60 s runs per noise scale."""
    scores: dict[str, list[dict]] = {"grasp": [], "release": []}
    early = 0
    for seed in range(config.event_seeds):
        run = simulate_env(seed, DURATION_S, with_payload=True, h=h)
        est = OnlineEstimator("dqvi4", h, detect_changes=True)
        results = _stream(est, _samples(run))
        for s in score_events(run, est.changes, results, h=h, tol=RECOVERY_TOL):
            scores[s.kind].append(
                {
                    "kind": s.kind,
                    "delay_s": s.delay_s,
                    "extra_detections": s.extra_detections,
                    "time_to_tol_s": s.time_to_tol_s,
                }
            )
        early += sum(c.t_detected < run.events[0]["time"] - 1e-9 for c in est.changes)
    false: dict[str, list[int]] = {}
    for scale in config.false_alarm_scales:
        counts = []
        for seed in range(config.false_alarm_seeds):
            run = simulate_env(1000 + seed, FALSE_ALARM_DURATION_S, noise_scale=scale, h=h)
            est = OnlineEstimator("dqvi4", h, detect_changes=True)
            _stream(est, _samples(run))
            counts.append(len(est.changes))
        false[f"{scale:g}"] = counts
    return {"events": scores, "detections_before_first_event": early, "false_detections": false}
