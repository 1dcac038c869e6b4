"""The seed paper's experiment (docs/experiments.md) flown by ``FreeFlyer-v0``.

One function shared by the tests, the benchmarks and ``examples/reproduce_paper.py``: the main
robot driven from rest by the paper's multisine (docs/experiments.md#excitation), with its noise
(docs/experiments.md#noise-model): wrench *measurement* noise (std
1e-3/√h on every component of the wrench the estimator is given; the env flies the commanded
wrench) and the env's acceleration disturbance (1e-5/√h), both × ``noise_scale``, optional white
pose noise from the env's sensor model, and optional payload events (grasp / release, with the
env's momentum-conserving attachment).

``wrench_noise="actuation"`` puts the same noise on the *applied* wrench instead (the env's
actuation noise; the estimator gets the commanded wrench).  That is not the same experiment: the
noise then moves the body, so the regressor built from the poses is correlated with the residual
(errors in variables) and least squares shrinks the inertia of small robots
(``benchmarks/bench_generalization.py`` measures by how much).

The events are returned for scoring only: :func:`score_events` scores an estimator's change
detection and recovery against them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from adaptive.inertia import InertialParameters, group_errors
from adaptive.robots import PRESETS
from adaptive.signals import PAPER_DISTURBANCE_DENSITY, PAPER_WRENCH_NOISE_DENSITY, paper_excitation
from freeflyer_env import FREEFLYER_ID
from freeflyer_env.dynamics import initial_state
from freeflyer_env.payload import PayloadEvent

if TYPE_CHECKING:
    from adaptive.changes import ChangeEvent
    from adaptive.estimator import EstimateResult

FloatArray = NDArray[np.float64]

__all__ = [
    "PAPER_PROCESS_NOISE_DENSITY",
    "PAPER_WRENCH_NOISE_DENSITY",
    "EventScore",
    "ExperimentRun",
    "run_paper_experiment",
    "score_events",
]

#: The paper's velocity process noise density [m/s²/√Hz, rad/s²/√Hz] (held disturbance std =
#: density/√h); the name of :data:`adaptive.signals.PAPER_DISTURBANCE_DENSITY` kept for callers.
PAPER_PROCESS_NOISE_DENSITY = PAPER_DISTURBANCE_DENSITY


@dataclass(frozen=True)
class ExperimentRun:
    """Samples ``t`` (N+1,), measured poses ``[p_I, q_IB]`` (N+1, 7), commanded wrenches (N, 6)
    held over ``[t_k, t_{k+1})``, true ``params`` π (N+1, 10) in effect from ``t_k`` on, and the
    env's ``events`` (``info["event"]`` as dicts, for scoring only)."""

    t: FloatArray
    poses: FloatArray
    wrenches: FloatArray
    params: FloatArray
    events: tuple[dict[str, Any], ...]


def run_paper_experiment(
    seed: int,
    duration_s: float,
    *,
    events: Sequence[PayloadEvent] = (),
    noise_scale: float = 1.0,
    position_noise_std: float = 0.0,
    attitude_noise_std: float = 0.0,
    h: float = 0.05,
    robot: str | InertialParameters = "paper",
    wrench_noise: str = "measurement",
    actuator_margin: float | None = None,
) -> ExperimentRun:
    """Fly the paper's experiment for ``duration_s`` [s] at control step ``h`` [s] (see the module doc).

    The excitation is body-scaled for ``robot`` (a preset name or :class:`InertialParameters`);
    raises RuntimeError if it exceeds the env's actuator limits.  ``actuator_margin``: if given,
    the actuator limits are this many times the excitation's peak per axis (for robots the env's
    default limits do not fit) instead of the env's defaults.  ``wrench_noise``: ``"measurement"``
    (the paper's; the returned wrenches are the commanded ones plus noise drawn from
    ``numpy.random.default_rng([seed, 7])``) or
    ``"actuation"`` (the env's actuation noise; the returned wrenches are the commanded ones).
    """
    if wrench_noise not in ("measurement", "actuation"):
        raise ValueError(f"wrench_noise: expected 'measurement' or 'actuation', got {wrench_noise!r}")
    n = round(duration_s / h)
    params = PRESETS[robot] if isinstance(robot, str) else InertialParameters.coerce(robot, "robot")
    excitation = paper_excitation(n, h, params)
    limit_options: dict[str, Any] = {}
    if actuator_margin is not None:
        if not (float(actuator_margin) >= 1.0 and math.isfinite(float(actuator_margin))):
            raise ValueError(f"actuator_margin: expected a factor >= 1 or None, got {actuator_margin!r}")
        peak = float(actuator_margin) * np.max(np.abs(excitation), axis=0) + 1e-9
        limit_options = {"torque_limit": peak[:3], "force_limit": peak[3:]}
    wrench_std = noise_scale * PAPER_WRENCH_NOISE_DENSITY / math.sqrt(h)
    actuation_std = wrench_std if wrench_noise == "actuation" else 0.0
    accel_std = noise_scale * PAPER_PROCESS_NOISE_DENSITY / math.sqrt(h)
    env = gym.make(
        FREEFLYER_ID,
        robot=robot,
        payloads=list(events),
        control_dt=h,
        max_episode_steps=n + 1,  # (None would keep the registered 400-step limit)
        torque_noise_std=actuation_std,
        force_noise_std=actuation_std,
        angular_accel_disturbance_std=accel_std,
        linear_accel_disturbance_std=accel_std,
        position_noise_std=position_noise_std,
        attitude_noise_std=attitude_noise_std,
        max_position_error=math.inf,
        max_angular_velocity=math.inf,
        **limit_options,
    )
    limits = env.unwrapped.actuators.limits
    if np.any(np.abs(excitation) > limits):
        raise RuntimeError("the paper's excitation exceeds FreeFlyer-v0's actuator limits")
    obs, info = env.reset(seed=seed, options={"state": initial_state()})
    t, poses, wrenches = [0.0], [obs[:7].copy()], []
    params = [np.asarray(info["params"], dtype=float)]
    seen = []
    for k in range(n):
        obs, _, _, _, info = env.step(excitation[k] / limits)
        wrenches.append(np.asarray(info["wrench_commanded_B"], dtype=float))
        poses.append(obs[:7].copy())
        t.append(float(info["time"]))
        params.append(np.asarray(info["params"], dtype=float))  # π in effect from t_{k+1} on
        if info["event"] is not None:
            seen.append(dict(info["event"]))
    env.close()
    wrenches_out = np.array(wrenches)
    if wrench_noise == "measurement" and wrench_std > 0.0:
        wrenches_out = wrenches_out + np.random.default_rng([seed, 7]).normal(
            0.0, wrench_std, wrenches_out.shape
        )
    return ExperimentRun(np.array(t), np.array(poses), wrenches_out, np.array(params), tuple(seen))


@dataclass(frozen=True)
class EventScore:
    """How an online estimator handled one true parameter-change event (:func:`score_events`).

    Attributes:
        kind: the event's kind (``"grasp"`` / ``"release"``).
        time_s: the event's time [s] (when the new body took effect).
        delay_s: detection delay [s], the first confirmed change in the event's span minus
            ``time_s``; None if none was confirmed (a missed event).
        extra_detections: further changes confirmed in the span (false alarms after the first).
        time_to_tol_s: time [s] from the event after which the largest group error stays below
            ``tol`` until the span ends (0 if it always is); None if it never settles below.
        final_error: the largest group error of the span's last estimate (None if the span has no
            sample).
    """

    kind: str
    time_s: float
    delay_s: float | None
    extra_detections: int
    time_to_tol_s: float | None
    final_error: float | None


def _max_group_error(pi_hat: FloatArray | None, pi_true: FloatArray) -> float:
    """Largest group error (inertia, CoM, mass; docs/experiments.md#error-metrics); inf without π̂."""
    if pi_hat is None:
        return math.inf
    e = group_errors(InertialParameters.from_pi(pi_hat), InertialParameters.from_pi(pi_true))
    return float(np.max([e["inertia"], e["com"], e["mass"]]))


def score_events(
    run: ExperimentRun,
    changes: Sequence[ChangeEvent],
    estimates: Sequence[EstimateResult],
    *,
    h: float,
    tol: float = 0.01,
) -> list[EventScore]:
    """Score an online estimator's change detection and recovery per true event of ``run``.

    Args:
        run: the experiment (its ``events`` are the truth; the estimator must not have seen them).
        changes: the changes the estimator confirmed (``OnlineEstimator.changes``; anything with a
            ``t_detected`` [s]).
        estimates: the estimator's answers after the samples ``k = 0 … n−1`` (anything with ``pi``,
            π (10,) or None); ``estimates[k]`` is scored against ``run.params[k]``, the body in
            effect over ``[t_k, t_{k+1})``.
        h: sample period [s] (the last sample's interval ends at ``t_{n−1} + h``).
        tol: the group-error level of ``time_to_tol_s`` (default 1 %).

    Returns:
        One :class:`EventScore` per event, in order.  The span of an event runs from its time to the
        next event's time (the last one's to ``t_{n−1} + h``); detections at ``t_event − 1e-9 ≤
        t_detected < span end`` count for it and so do the samples at ``t_event − 1e-9 ≤ t_k < span
        end − 1e-9``.  An estimate without π counts as an infinite error, a NaN error as above ``tol``.
    """
    t = run.t
    n = len(estimates)
    event_times = [float(e["time"]) for e in run.events]
    out = []
    for i, (event, t_event) in enumerate(zip(run.events, event_times, strict=True)):
        t_end = event_times[i + 1] if i + 1 < len(event_times) else t[n - 1] + h
        detected = [c.t_detected for c in changes if t_event - 1e-9 <= c.t_detected < t_end]
        ks = [k for k in range(n) if t_event - 1e-9 <= t[k] < t_end - 1e-9]
        errors = [_max_group_error(estimates[k].pi, run.params[k]) for k in ks]
        above = [j for j, err in enumerate(errors) if not err < tol]
        if not above:
            t_ok: float | None = 0.0
        elif above[-1] == len(ks) - 1:
            t_ok = None
        else:  # the sample after the last one above tol
            t_ok = float(t[ks[above[-1] + 1]] - t_event)
        out.append(
            EventScore(
                kind=str(event["kind"]),
                time_s=t_event,
                delay_s=None if not detected else float(detected[0] - t_event),
                extra_detections=max(0, len(detected) - 1),
                time_to_tol_s=t_ok,
                final_error=errors[-1] if errors else None,
            )
        )
    return out
