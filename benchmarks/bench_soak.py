"""Soak: 10⁵ control steps of FreeFlyer-v0 with random payload grasps/releases and sensor noise,
streamed through OnlineEstimator with change detection (issue 4; a benchmark, not CI).

One episode of ``--steps`` control steps (h = 0.05 s: 10⁵ steps = 5000 s) of the main set under
the §7 multisine, §7 noise (actuation noise = wrench noise for the estimator, which gets the
commanded wrench; acceleration disturbance), pose noise 0.1 mm / 0.01° (so ``smooth="auto"``
smooths), and a random schedule: alternately a grasp of a random box (mass U(0.5, 3) kg, edges
U(0.1, 0.4) m, CoM offset U(0.2, 0.6) m in a random direction) and a release, 10–40 s apart.
The estimator (DQVI4, detect_changes=True, all defaults otherwise) never sees the schedule.
A weak rate damping (0.3 Nm/(rad/s), 0.3 N/(m/s)) on the measured twist is added to the
multisine: without it the robot spins up over many grasps (|ω| h > 0.35 rad: steps rejected).

Checked at every step: no NaN anywhere in the result, every estimate physically consistent
(λ_min P(π) > 0).  Reported: time per update (median / p99 per block of 10⁴ steps: no growth),
traced Python memory and RSS per block (no growth), events detected within 0.2 s + the smoothing
delay, missed events, extra detections, and the max group error 5 s after each event.

Run:  .venv/bin/python benchmarks/bench_soak.py [--steps 100000] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import resource
import time
import warnings

import gymnasium as gym
import numpy as np

import freeflyer_env  # noqa: F401  (registers FreeFlyer-v0)
from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters, group_errors
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.dynamics import initial_state
from freeflyer_env.payload import Payload, grasp, release

H = 0.05
LIMITS = np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0])
DAMPING = np.array([0.3, 0.3, 0.3, 0.3, 0.3, 0.3])  # Nm/(rad/s), N/(m/s)
BLOCK = int(__import__("os").environ.get("SOAK_BLOCK", 10_000))


def random_schedule(rng: np.random.Generator, duration: float) -> list:
    events, t, held = [], 10.0, False
    while t < duration - 15.0:
        if held:
            events.append(release(t))
        else:
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            box = Payload.box(
                mass=float(rng.uniform(0.5, 3.0)),
                size=rng.uniform(0.1, 0.4, 3),
                com_B=direction * rng.uniform(0.2, 0.6),
            )
            events.append(grasp(t, box))
        held = not held
        t = round((t + rng.uniform(10.0, 40.0)) / H) * H
    return events


def _rss_mb() -> float:
    """Current resident set size [MB] (Linux /proc; else the peak from getrusage)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * resource.getpagesize() / 1e6
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _estimator_items(est: OnlineEstimator) -> int:
    """Entries in the estimator's growing containers (records of changes, recalls, rejected steps;
    the bounded bank / candidates / delay line; rows only with keep_rows)."""
    return (
        len(est.changes)
        + len(est.recalls)
        + len(est.rejected_steps)
        + len(est.rows)
        + est.n_banked_fits
        + est.n_recall_candidates
        + est.n_buffered_samples
        + len(est.smoothing_messages)
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--verbose", action="store_true", help="one line per event")
    parser.add_argument(
        "--cusum", type=float, default=30.0, help="change_cusum level (default 30; <= 0: off)"
    )
    parser.add_argument("--pose-noise", type=float, default=1e-4, help="position noise std [m] (0: exact)")
    args = parser.parse_args()
    n = args.steps
    rng = np.random.default_rng(args.seed)
    schedule = random_schedule(rng, n * H)
    # §7 excitation for the whole run (multisine, periodic, zero mean)
    excitation = paper_excitation(n, H, PAPER_MAIN)
    env = gym.make(
        "FreeFlyer-v0",
        robot="paper",
        payloads=schedule,
        max_episode_steps=n + 1,
        torque_noise_std=paper_noise(H).wrench,
        force_noise_std=paper_noise(H).wrench,
        angular_accel_disturbance_std=paper_noise(H).acceleration,
        linear_accel_disturbance_std=paper_noise(H).acceleration,
        position_noise_std=args.pose_noise,
        attitude_noise_std=math.radians(0.1) * args.pose_noise / 1e-3,
        max_position_error=math.inf,
        max_angular_velocity=math.inf,
    )
    obs, info = env.reset(seed=args.seed, options={"state": initial_state()})
    cusum = args.cusum if args.cusum > 0 else None
    est = OnlineEstimator("dqvi4", H, detect_changes=True, change_cusum=cusum)
    times = np.zeros(n)
    cpu = np.zeros(n)  # thread CPU time: excludes preemption by other processes
    true_events: list[float] = []
    check_at: dict[int, float] = {}  # step index → event time (5 s after each event)
    errors_5s: list[float] = []
    n_nan = n_inconsistent = 0
    max_omega = 0.0
    params = np.asarray(info["params"], dtype=float)
    print(f"{len(schedule)} scheduled events over {n * H:.0f} s; blocks of {BLOCK} steps:")
    print(
        "| steps | update median [us] | p99 [us] | CPU p99 / max [us] | RSS [MB] | items held by the "
        "estimator | changes so far |"
    )
    print("|---|---|---|---|---|---|---|")
    t_wall = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(n):
            t_k = k * H
            pose = obs[:7].copy()
            # §7 multisine plus a weak rate damping on the measured twist (keeps |ω| bounded over
            # hours of random grasps); the estimator gets this commanded wrench
            wrench = np.clip(excitation[k] - DAMPING * obs[7:13], -LIMITS, LIMITS)
            c0 = time.thread_time_ns()
            t0 = time.perf_counter_ns()
            res = est.update(t_k, pose, wrench)
            times[k] = time.perf_counter_ns() - t0
            cpu[k] = time.thread_time_ns() - c0
            # checks (the estimate at t_k against the parameters in effect over [t_k, t_{k+1}))
            if res.pi is not None:
                if not np.all(np.isfinite(res.pi)) or not math.isfinite(res.rss):
                    n_nan += 1
                elif not res.physically_consistent:
                    n_inconsistent += 1
            if k in check_at:
                errors_5s.append(
                    max(
                        group_errors(
                            InertialParameters.from_pi(res.pi), InertialParameters.from_pi(params)
                        ).values()
                    )
                    if res.pi is not None
                    else math.inf
                )
            obs, _, terminated, truncated, info = env.step(wrench / LIMITS)
            max_omega = max(max_omega, float(np.linalg.norm(obs[7:10])))
            params = np.asarray(info["params"], dtype=float)
            if info["event"] is not None:
                te = float(info["event"]["time"])
                true_events.append(te)
                check_at[round((te + 5.0) / H)] = te
            if terminated or truncated:
                raise RuntimeError(f"episode ended at step {k}")
            if (k + 1) % BLOCK == 0:
                blk = times[k + 1 - BLOCK : k + 1] / 1e3
                blk_cpu = cpu[k + 1 - BLOCK : k + 1] / 1e3
                rss = _rss_mb()
                held = _estimator_items(est)
                print(
                    f"| {k + 1} | {np.median(blk):.1f} | {np.percentile(blk, 99):.0f} | "
                    f"{np.percentile(blk_cpu, 99):.0f} / {blk_cpu.max():.0f} | {rss:.1f} | "
                    f"{held} | {len(est.changes)} |"
                )
    wall = time.perf_counter() - t_wall
    slack = 0.2 + est.smoothing_delay * H + 1e-9
    detected = [c.t_detected for c in est.changes]
    delays = []
    missed = 0
    for te in true_events:
        hit = [d for d in detected if te < d <= te + slack]
        if hit:
            delays.append(hit[0] - te)
        else:
            missed += 1
    matched = sum(1 for d in detected if any(te < d <= te + slack for te in true_events))
    late = sum(
        1
        for d in detected
        if not any(te < d <= te + slack for te in true_events)
        and any(te < d <= te + 5.0 for te in true_events)
    )
    extra = len(detected) - matched - late
    print()
    print(f"wall time {wall:.0f} s for {n} steps (env + estimator); smoothing window {est.smoothing_window}")
    print(
        f"NaN results: {n_nan}; inconsistent estimates: {n_inconsistent}; max |omega| {max_omega:.3g} rad/s"
    )
    print(f"rejected steps {est.n_rejected_steps}; held out {est.n_held_out}; dropped {est.n_dropped}")
    d = np.array(delays) if delays else np.array([math.nan])
    print(
        f"events: {len(true_events)}; detected within {slack:.2f} s: {len(delays)} (delay median "
        f"{np.median(d):.3g} s, max {d.max():.3g} s); not within it {missed}; later detections (within "
        f"5 s of an event) {late}; other detections {extra}; recalls {len(est.recalls)}"
    )
    if args.verbose:
        for te, err in zip(true_events, errors_5s, strict=False):
            hit = [round(x, 2) for x in detected if te - 1.0 < x <= te + 2.0]
            print(
                f"  event {te:8.2f} s: detections near it {hit}; max group error 5 s later {err * 100:.2f} %"
            )
    e = np.array(errors_5s)
    print(
        f"max group error 5 s after an event: median {np.median(e) * 100:.2f} %, 90th pct "
        f"{np.percentile(e, 90) * 100:.2f} %, max {e.max() * 100:.2f} % (n = {len(e)})"
    )


if __name__ == "__main__":
    main()
