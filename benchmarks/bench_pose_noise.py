"""Pose noise: ``smooth="auto"`` of OnlineEstimator and the fair FD baseline (issue 4).

FreeFlyer-v0, main set, paper excitation (docs/experiments.md#excitation) and noise (actuation noise as
wrench noise, acceleration
disturbance), 30 s, white pose noise from the env's sensor model (``position_noise_std`` per axis,
``attitude_noise_std``: a small random body rotation per axis).  Final estimate at 30 s
(recursive QR + SDP), group errors (docs/experiments.md#error-metrics), median and max over the seeds.

Rows:
* ``dqvi4 auto`` / ``dqvi auto``: the estimator with its default ``smooth="auto"`` (the window
  is chosen online from the first 10 s, then the poses are smoothed on the fly).
* ``dqvi4 none``: raw noisy poses (errors-in-variables: the estimate shrinks towards 0).
* ``fd (twists from poses)``: FD forward fed with body twists differentiated from the *same*
  noisy poses (:func:`adaptive.smoothing.twists_from_poses`, same window as ``dqvi4 auto`` chose;
  the one-sided edge samples dropped).

Run:  .venv/bin/python benchmarks/bench_pose_noise.py [--seeds 10]

``--memory [W ...]``: instead, the smoothers' resources per window W (default 101 1001 10001, the
largest allowed, :data:`adaptive.smoothing.MAX_WINDOW`): the tracemalloc peak of a
:class:`~adaptive.smoothing.PoseSmoother` over ``W + 500`` pushes and its median time per push,
and the time and peak of :func:`~adaptive.smoothing.smooth_poses` on ``W + 2000`` samples
(times measured without tracemalloc)
(docs/smoothing.md#window-bound).
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np
from bench_changes import H, simulate_env

from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters, group_errors
from adaptive.smoothing import PoseSmoother, edge_width, smooth_poses, twists_from_poses

LEVELS = {"1 mm / 0.1 deg": (1e-3, math.radians(0.1)), "0.1 mm / 0.01 deg": (1e-4, math.radians(0.01))}


def final_errors(est: OnlineEstimator, samples, pi_true) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for s in samples:
            res = est.update(*s)
    if res.pi is None:
        return np.full(3, np.inf)
    e = group_errors(InertialParameters.from_pi(res.pi), InertialParameters.from_pi(pi_true))
    return np.array([e["inertia"], e["com"], e["mass"]])


def _random_poses(n: int, seed: int = 0) -> np.ndarray:
    """A random-walk pose sequence (n, 7): positions and small-step rotations."""
    rng = np.random.default_rng(seed)
    p = np.cumsum(rng.normal(scale=1e-2, size=(n, 3)), axis=0)
    half = np.cumsum(rng.normal(scale=1e-2, size=(n, 3)), axis=0)
    a = np.linalg.norm(half, axis=1, keepdims=True)
    q = np.hstack([np.cos(a), np.sinc(a / np.pi) * half])
    return np.hstack([p, q])


def memory_table(windows: list[int]) -> None:
    """The ``--memory`` table (module docstring)."""
    import tracemalloc

    print("| window | PoseSmoother peak [MB] | push [us] (median) | smooth_poses N | peak [MB] | time [s] |")
    print("|---|---|---|---|---|---|")
    for w in windows:
        poses = _random_poses(w + 2000)
        tracemalloc.start()
        sm = PoseSmoother(w)
        for k in range(w + 500):
            sm.push(poses[k])
        _, peak_stream = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        sm = PoseSmoother(w)  # timed without tracemalloc (which slows every allocation)
        times = []
        for k in range(w + 500):
            t0 = time.perf_counter()
            sm.push(poses[k])
            times.append(time.perf_counter() - t0)
        push_us = float(np.median(times[w:])) * 1e6
        t0 = time.perf_counter()
        smooth_poses(poses, w)
        t_batch = time.perf_counter() - t0
        tracemalloc.start()
        smooth_poses(poses, w)
        _, peak_batch = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(
            f"| {w} | {peak_stream / 1e6:.2f} | {push_us:.1f} | {len(poses)} | {peak_batch / 1e6:.1f} | "
            f"{t_batch:.2f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--memory", type=int, nargs="*", default=None, metavar="W")
    args = parser.parse_args()
    if args.memory is not None:
        memory_table(args.memory or [101, 1001, 10001])
        return
    print(f"{args.seeds} seeds, 30 s, h = {H} s; group errors [%] inertia / CoM / mass: median (max)")
    print("| pose noise | estimator | window | inertia | CoM | mass |")
    print("|---|---|---|---|---|---|")
    t_start = time.perf_counter()
    for label, (sp, sa) in LEVELS.items():
        errs: dict[str, list[np.ndarray]] = {}
        windows: dict[str, list[int | None]] = {}
        for seed in range(args.seeds):
            run = simulate_env(seed, 30.0, position_noise_std=sp, attitude_noise_std=sa)
            pi_true = run["params"][-1]
            n = len(run["wrenches"])
            samples = [(run["t"][k], run["poses"][k], run["wrenches"][k]) for k in range(n)]
            for method, smooth in (("dqvi4", "auto"), ("dqvi", "auto"), ("dqvi4", "none")):
                est = OnlineEstimator(method, H, smooth=smooth)
                key = f"{method} {smooth}"
                errs.setdefault(key, []).append(final_errors(est, samples, pi_true))
                windows.setdefault(key, []).append(est.smoothing_window)
                if key == "dqvi4 auto":
                    w = est.smoothing_window
            w_fd = w if w is not None else 11
            tw = twists_from_poses(run["poses"], H, w_fd)
            e = edge_width(w_fd)
            fd_samples = [(run["t"][k], run["poses"][k], run["wrenches"][k], tw[k]) for k in range(e, n - e)]
            errs.setdefault("fd (twists from poses)", []).append(
                final_errors(OnlineEstimator("fd", H), fd_samples, pi_true)
            )
            windows.setdefault("fd (twists from poses)", []).append(w_fd)
        for key, E in errs.items():
            a = np.array(E) * 100
            med, mx = np.median(a, axis=0), a.max(axis=0)
            ws = sorted({w for w in windows[key] if w is not None})
            wtxt = "none" if not ws else (f"{ws[0]}" if len(ws) == 1 else f"{ws[0]}–{ws[-1]}")
            cells = " | ".join(f"{m:.3g} ({x:.3g})" for m, x in zip(med, mx, strict=True))
            print(f"| {label} | {key} | {wtxt} | {cells} |")
    print(f"(took {time.perf_counter() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
