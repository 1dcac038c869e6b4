"""Change detection on the simulator: detection delay, time to 1 %, false alarms (issue 4).

Data come from ``FreeFlyer-v0`` itself (its integrator, its momentum-conserving grasp/release and
its noise model): the main parameter set (robot "paper"), the §7 multisine excitation from rest,
§7 noise as the env's actuation noise (std 1e-3/√h on every commanded wrench component: the
estimator gets the commanded wrench, so this is wrench measurement noise) and its unmeasured
acceleration disturbance (std 1e-5/√h), exact poses.  The estimator is given only
``(t, measured pose, commanded wrench)``: never the env's events.

Scenarios:
* events: a 2 kg payload (0.1 m cube, CoM at (0.3, −0.2, 0.15) m in B, |r| = 0.39 m) grasped at
  15 s, released at 22 s; 30 s.  Detection delay = first confirmed change after the event minus
  the event time; time to 1 % = time after the event from which all three group errors
  (ESTIMATOR_SPEC §7) stay below 1 % until the next event / the end.
* no events: 60 s; any confirmed change is a false alarm.  At the §7 noise and at 10×.

Run:  .venv/bin/python benchmarks/bench_changes.py [--seeds 20] [--methods dqvi4,dqvi]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import freeflyer_env  # noqa: F401  (registers FreeFlyer-v0)
from adaptive.estimator import OnlineEstimator
from adaptive.signals import paper_noise
from freeflyer_env.experiments import EventScore, ExperimentRun, run_paper_experiment, score_events
from freeflyer_env.payload import Payload, grasp, release

H = 0.05
SIGMA_WRENCH = paper_noise(H).wrench
SIGMA_ACCEL = paper_noise(H).acceleration
LIMITS = np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0])
PAYLOAD = Payload.box(mass=2.0, size=[0.1, 0.1, 0.1], com_B=[0.3, -0.2, 0.15])
EVENTS = (grasp(15.0, PAYLOAD), release(22.0))


def simulate_env(
    seed: int,
    duration: float,
    events: tuple = (),
    noise_scale: float = 1.0,
    position_noise_std: float = 0.0,
    attitude_noise_std: float = 0.0,
) -> dict[str, np.ndarray | tuple]:
    """One FreeFlyer-v0 run of the §7 experiment (freeflyer_env.experiments) as a dict: ``t``,
    measured ``poses``, commanded ``wrenches``, true ``params`` and the env's ``events``."""
    return vars(
        run_paper_experiment(
            seed,
            duration,
            events=events,
            noise_scale=noise_scale,
            position_noise_std=position_noise_std,
            attitude_noise_std=attitude_noise_std,
            h=H,
        )
    )


def stream(run: dict, method: str, **kwargs) -> tuple[OnlineEstimator, list, float]:
    """Stream a run through an estimator; returns it, the results and the median update time [µs]."""
    est = OnlineEstimator(method, H, detect_changes=True, **kwargs)
    results, times = [], []
    t, poses, wrenches = run["t"], run["poses"], run["wrenches"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(len(wrenches)):
            t0 = time.perf_counter_ns()
            results.append(est.update(t[k], poses[k], wrenches[k]))
            times.append(time.perf_counter_ns() - t0)
    return est, results, float(np.median(times)) / 1e3


def _stats(values: list[float | None]) -> str:
    """``median [min, max]`` of the values that exist, plus how many are missing."""
    got = [v for v in values if v is not None]
    if not got:
        return f"none ({len(values)} missing)"
    a = np.array(got)
    missing = len(values) - len(got)
    return f"{np.median(a):.3g} [{a.min():.3g}, {a.max():.3g}]" + (f" ({missing} missing)" if missing else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--methods", default="dqvi4,dqvi")
    parser.add_argument(
        "--cusum", type=float, default=30.0, help="change_cusum level (default 30; <= 0: off)"
    )
    parser.add_argument("--no-recall-off", action="store_true", help="skip the recall_fits=False rows")
    args = parser.parse_args()
    if args.cusum is not None and args.cusum <= 0:
        args.cusum = None
    seeds = range(args.seeds)
    print(f"{args.seeds} seeds; values: median [min, max] over seeds; h = {H} s; change_cusum {args.cusum}")
    print(
        "| method | recall | noise | event | detection delay [s] | time to 1 % [s] | final max error "
        "| spurious |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for method in args.methods.split(","):
        for recall in (True,) if args.no_recall_off else (True, False):
            for scale in (1.0, 10.0):
                rows: dict[str, list[EventScore]] = {"grasp": [], "release": []}
                spurious = 0
                for seed in seeds:
                    run = simulate_env(seed, 30.0, EVENTS, noise_scale=scale)
                    est, res, _ = stream(run, method, recall_fits=recall, change_cusum=args.cusum)
                    for r in score_events(ExperimentRun(**run), est.changes, res, h=H):
                        rows[r.kind].append(r)
                        spurious += r.extra_detections
                    spurious += len([c for c in est.changes if c.t_detected < run["events"][0]["time"]])
                for kind, rs in rows.items():
                    print(
                        f"| {method} | {'on' if recall else 'off'} | x{scale:g} | {kind} | "
                        f"{_stats([r.delay_s for r in rs])} | {_stats([r.time_to_tol_s for r in rs])} | "
                        f"{_stats([r.final_error for r in rs])} | {spurious} |"
                    )
    print()
    print(
        "| method | noise | runs (60 s, no event) | false detections | largest passing statistic "
        "| update [us] |"
    )
    print("|---|---|---|---|---|---|")
    for method in args.methods.split(","):
        for scale in (1.0, 10.0):
            n_false, margins, tus = 0, [], []
            threshold = None
            for seed in seeds:
                run = simulate_env(1000 + seed, 60.0, (), noise_scale=scale)
                est, _, tu = stream(run, method, change_cusum=args.cusum)
                n_false += len(est.changes)
                stats = est.detector_statistics
                assert stats is not None
                margins.append(stats.max_passing_statistic)
                threshold = stats.threshold
                tus.append(tu)
            print(
                f"| {method} | x{scale:g} | {args.seeds} | {n_false} | median {np.median(margins):.3g}, "
                f"max {max(margins):.3g} (threshold {threshold:g}) | {np.median(tus):.1f} |"
            )


if __name__ == "__main__":
    main()
