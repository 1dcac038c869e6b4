"""Generalisation matrix of the online estimator: other robots, sample periods and noise levels.

The estimator was tuned on one setting (the paper's main set, h = 0.05 s,
docs/experiments.md#parameter-sets).  This script
flies ``FreeFlyer-v0`` (its integrator, its momentum-conserving grasp, its noise models) over

* sample period h ∈ {0.01, 0.02, 0.05, 0.1} s,
* robots: PAPER_MAIN (5 kg), PAPER_SET_III (6 kg, J ≈ 0.05 kg m², r = 0), ASTROBEE (9.6 kg,
  J ≈ 0.15, r = 0) and HEAVY (50 kg, J_C = diag(8, 10, 12) kg m², |r| = 0.2 m),
* noise: ``none``; ``s7`` (wrench std 1e-3/√h as the env's actuation noise, held acceleration
  disturbance 1e-5/√h); ``s7meas`` (the same wrench noise as the paper defines it: measurement noise on the
  wrench the estimator gets, the robot driven by the commanded one);
  ``s7x10`` (both × 10); ``s7+p01`` / ``s7+p1`` (the paper noise plus white pose noise 0.1 mm / 0.01° and
  1 mm / 0.1° per sample and axis, the env's sensor model),

with the paper multisine (docs/experiments.md#excitation), body-scaled
(:func:`adaptive.signals.paper_excitation`), from rest, for
30 s.  The actuator limits are set to twice the excitation amplitudes so that the wrench noise is
never clipped.  For change detection a second run grasps at 15 s a box payload of 40 % of the
robot's mass whose CoM sits at half the robot's radius of gyration ``ρ = √(tr J_C / 2m)`` from B
(direction (0.3, −0.2, 0.15)), edges ρ/2.

Per cell: the final DQVI4 (default options) group errors (inertia, CoM, mass; CoM absolute in m
when r = 0) and their z-scores in units of the fit's own uncertainty (``EstimateResult.relative_std``),
the final status, the rejected steps, the auto-smoothing window; with ``detect_changes=True``: false
detections on the event-free run, and on the grasp run the detection delay, detections before the
grasp, extra detections after it and the time to < 1 % (all groups) after the grasp.

Run:  .venv/bin/python benchmarks/bench_generalization.py [--quick] [--seeds N] [--h 0.01,0.1]
      [--robots main,heavy] [--noise none,s7]
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

import freeflyer_env  # noqa: F401  (registers FreeFlyer-v0)
from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters, group_errors
from adaptive.robots import ASTROBEE, PAPER_MAIN, PAPER_SET_III
from freeflyer_env.experiments import ExperimentRun, run_paper_experiment, score_events
from freeflyer_env.payload import Payload, grasp

#: A heavy free-flyer: 50 kg, J_C ≈ 10 kg m² with small products, CoM 0.2 m from B.
HEAVY = InertialParameters.from_com_inertia(
    50.0,
    np.array([0.12, -0.1, 0.13]) * (0.2 / math.sqrt(0.12**2 + 0.1**2 + 0.13**2)),
    np.array([[8.0, 0.3, -0.2], [0.3, 10.0, 0.4], [-0.2, 0.4, 12.0]]),
)
ROBOTS: dict[str, InertialParameters] = {
    "main": PAPER_MAIN,
    "set3": PAPER_SET_III,
    "astrobee": ASTROBEE,
    "heavy": HEAVY,
}
#: noise name → (scale of the paper wrench / disturbance noise, pose noise std [m], [rad], wrench noise
#: model): "actuation" is the env's (and freeflyer_env.experiments'): the robot is driven by the
#: commanded wrench plus the noise and the estimator gets the commanded one; "measurement" is
#: the paper's (docs/experiments.md#noise-model): the robot is driven by the commanded wrench and the
#: estimator gets it plus
#: the noise.  They differ: actuation noise moves the poses, so the regressor is correlated with the
#: rows' error and least squares attenuates the inertia by ≈ σ²/(σ² + torque signal variance).
NOISES: dict[str, tuple[float, float, float, str]] = {
    "none": (0.0, 0.0, 0.0, "actuation"),
    "s7": (1.0, 0.0, 0.0, "actuation"),
    "s7meas": (1.0, 0.0, 0.0, "measurement"),
    "s7x10": (10.0, 0.0, 0.0, "actuation"),
    "s7+p01": (1.0, 1e-4, math.radians(0.01), "actuation"),
    "s7+p1": (1.0, 1e-3, math.radians(0.1), "actuation"),
}
PERIODS = (0.01, 0.02, 0.05, 0.1)
DURATION_S = 30.0
GRASP_T = 15.0
QUICK = {"h": (0.01, 0.1), "robots": ("main", "set3", "heavy"), "noise": ("s7", "s7+p1")}


def payload_for(robot: InertialParameters, fraction: float = 0.4) -> Payload:
    """A box of ``fraction`` × the robot's mass at half its radius of gyration from B (module doc)."""
    J_C = robot.inertia_C
    rho = math.sqrt(np.trace(J_C) / (2.0 * robot.mass))
    direction = np.array([0.3, -0.2, 0.15]) / np.linalg.norm([0.3, -0.2, 0.15])
    edge = 0.5 * rho
    return Payload.box(fraction * robot.mass, [edge, edge, edge], robot.com_B + 0.5 * rho * direction)


def fly(
    robot: InertialParameters,
    h: float,
    seed: int,
    noise: str,
    events: tuple = (),
    duration_s: float = DURATION_S,
) -> ExperimentRun:
    """The paper experiment (docs/experiments.md) for any robot flown by FreeFlyer-v0 at step h, actuator
    limits at twice
    the excitation's peak (nothing clipped)."""
    scale, sp, sa, model = NOISES[noise]
    return run_paper_experiment(
        seed,
        duration_s,
        events=events,
        noise_scale=scale,
        position_noise_std=sp,
        attitude_noise_std=sa,
        h=h,
        robot=robot,
        wrench_noise=model,
        actuator_margin=2.0,
    )


def stream(est: OnlineEstimator, run: ExperimentRun) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [est.update(run.t[k], run.poses[k], run.wrenches[k]) for k in range(len(run.wrenches))]


def errors_of(pi_hat: np.ndarray | None, pi_true: np.ndarray) -> dict[str, float]:
    if pi_hat is None:
        return {"inertia": math.inf, "com": math.inf, "mass": math.inf}
    return group_errors(InertialParameters.from_pi(pi_hat), InertialParameters.from_pi(pi_true))


@dataclass
class Cell:
    robot: str
    h: float
    noise: str
    seed: int
    err: dict[str, float]
    z: dict[str, float] | None
    status: str
    n_rejected: int
    window: int | None
    false_detections: int
    delay_s: float | None
    pre_detections: int
    extra_detections: int
    t_to_1pct_s: float | None
    final_after_grasp: float | None
    seconds: float


def z_scores(result, pi_true: np.ndarray, err: dict[str, float], com_zero: bool) -> dict[str, float] | None:
    """Errors in units of the fit's own group uncertainties (relative_std)."""
    rel = result.relative_std
    if rel is None:
        return None
    m = float(pi_true[9])
    r = np.linalg.norm(pi_true[6:9]) / m
    com_std = rel["com_m"] if com_zero else rel["com_m"] / r
    return {
        "inertia": err["inertia"] / rel["inertia"],
        "com": err["com"] / com_std,
        "mass": err["mass"] / rel["mass"],
    }


def run_cell(robot_name: str, h: float, noise: str, seed: int, changes: bool = True) -> Cell:
    t0 = time.perf_counter()
    robot = ROBOTS[robot_name]
    run = fly(robot, h, seed, noise)
    est = OnlineEstimator("dqvi4", h)
    trace = stream(est, run)
    final = trace[-1]
    err = errors_of(final.pi, run.params[-1])
    com_zero = bool(np.linalg.norm(robot.com_B) == 0.0)
    z = None if final.pi is None else z_scores(final, run.params[-1], err, com_zero)
    false_det = delay = t_ok = final_g = None
    pre = extra = 0
    if changes:
        det = OnlineEstimator("dqvi4", h, detect_changes=True)
        stream(det, run)
        false_det = len(det.changes)
        grun = fly(robot, h, seed + 1000, noise, events=(grasp(GRASP_T, payload_for(robot)),))
        gest = OnlineEstimator("dqvi4", h, detect_changes=True)
        gtrace = stream(gest, grun)
        t_event = float(grun.events[0]["time"])
        pre = sum(1 for c in gest.changes if c.t_detected < t_event - 1e-9)
        (score,) = score_events(grun, gest.changes, gtrace, h=h)
        delay, extra, t_ok, final_g = (
            score.delay_s,
            score.extra_detections,
            score.time_to_tol_s,
            score.final_error,
        )
    return Cell(
        robot_name,
        h,
        noise,
        seed,
        err,
        z,
        final.status.value,
        est.n_rejected_steps,
        est.smoothing_window,
        false_det if false_det is not None else -1,
        delay,
        pre,
        extra,
        t_ok,
        final_g,
        time.perf_counter() - t0,
    )


def _f(x: float | None, fmt: str = "{:.1e}") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf"
    return fmt.format(x)


HEADER = (
    f"{'robot':8s} {'h':>5s} {'noise':7s} {'e_J':>8s} {'e_r':>8s} {'e_m':>8s} {'zJ':>6s} {'zr':>6s} "
    f"{'zm':>6s} {'status':>10s} {'rej':>4s} {'win':>4s} {'FD0':>3s} {'delay':>6s} {'pre':>3s} "
    f"{'xtra':>4s} {'t1%':>6s} {'e_end':>8s} {'sec':>5s}"
)


def format_cell(c: Cell) -> str:
    z = c.z or {}
    return (
        f"{c.robot:8s} {c.h:5.2f} {c.noise:7s} {_f(c.err['inertia']):>8s} {_f(c.err['com']):>8s} "
        f"{_f(c.err['mass']):>8s} {_f(z.get('inertia'), '{:.2g}'):>6s} {_f(z.get('com'), '{:.2g}'):>6s} "
        f"{_f(z.get('mass'), '{:.2g}'):>6s} {c.status[:10]:>10s} {c.n_rejected:4d} "
        f"{str(c.window) if c.window else '-':>4s} {c.false_detections:3d} {_f(c.delay_s, '{:.2f}'):>6s} "
        f"{c.pre_detections:3d} {c.extra_detections:4d} {_f(c.t_to_1pct_s, '{:.2f}'):>6s} "
        f"{_f(c.final_after_grasp):>8s} {c.seconds:5.1f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"subset {QUICK}")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--h", type=str, default=None, help="comma-separated sample periods")
    ap.add_argument("--robots", type=str, default=None, help=f"comma-separated of {list(ROBOTS)}")
    ap.add_argument("--noise", type=str, default=None, help=f"comma-separated of {list(NOISES)}")
    ap.add_argument("--no-changes", action="store_true", help="skip the change-detection runs")
    args = ap.parse_args()
    periods = QUICK["h"] if args.quick else PERIODS
    robots = QUICK["robots"] if args.quick else tuple(ROBOTS)
    noises = QUICK["noise"] if args.quick else tuple(NOISES)
    if args.h:
        periods = tuple(float(x) for x in args.h.split(","))
    if args.robots:
        robots = tuple(args.robots.split(","))
    if args.noise:
        noises = tuple(args.noise.split(","))
    t_start = time.perf_counter()
    print(
        "DQVI4 default options, 30 s body-scaled paper excitation; errors: final group errors (CoM in m "
        "when r = 0); z: error / own relative_std; FD0: detections on the event-free run; delay, pre, "
        "xtra, t1%, e_end: grasp of 40 % mass at 15 s (detect_changes=True)"
    )
    print(HEADER)
    for robot in robots:
        for h in periods:
            for noise in noises:
                for seed in range(args.seeds):
                    cell = run_cell(robot, h, noise, seed, changes=not args.no_changes)
                    print(format_cell(cell), flush=True)
    print(f"total {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
