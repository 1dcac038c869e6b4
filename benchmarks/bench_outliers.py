"""Outlier screen (docs/outliers.md): group errors with and without one outlier, screen off and on,
and the per-update cost of the screen on a clean log.

Data: ``FreeFlyer-v0`` runs of the paper experiment (docs/experiments.md), main set, h = 0.05 s,
DQVI4 at the default settings.  Per glitch kind (a 1 cm position glitch, a 0.5 deg attitude glitch,
a 1e4 N force spike, each at one sample in the middle of the log) and per noise level (noise-free;
the paper's noise; the paper's noise plus 0.1 mm / 0.01 deg pose noise, smoothed by
``smooth="auto"``), the table gives the median over seeds of

* the largest change of a group error (inertia, CoM, mass; docs/experiments.md#error-metrics)
  caused by the outlier, with the screen off and on, against the same log without the outlier
  (screen on; on a clean log the screen changes no number);
* the same change per group in units of the estimate's standard error (the result's
  ``relative_std``; meaningful on the noisy logs only);
* false changes with ``detect_changes=True`` (summed over seeds, screen off / on).

Then the median per-update thread CPU time on the clean log, screen off and on, interleaved repeats
in one run, the order alternating (the median of the per-round ratios is the figure; the machine is
noisy).

Run: ``python benchmarks/bench_outliers.py [--seeds 5] [--duration 30] [--repeats 7] [--latency-only]``;
``--compare PATH`` times the screen of the checkout PATH (old) against this one, interleaved.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
import warnings

import numpy as np

from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters, group_errors
from freeflyer_env.experiments import run_paper_experiment

H = 0.05
KINDS = ("position 1 cm", "attitude 0.5 deg", "force 1e4 N")
NOISES = ("noise-free", "paper noise", "paper + pose noise, smoothed")


def glitched(run: dict, kind: str, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The run's poses and wrenches with one outlier of ``kind`` at sample k."""
    P, W = run["poses"].copy(), run["wrenches"].copy()
    if kind.startswith("position"):
        P[k, 0] += 0.01
    elif kind.startswith("attitude"):
        half = np.deg2rad(0.5) / 2.0
        w0, x0, y0, z0 = P[k, 3:]
        c, s = np.cos(half), np.sin(half)  # q ⊗ (rotation about the body y axis)
        P[k, 3:] = [w0 * c - y0 * s, x0 * c + z0 * s, y0 * c + w0 * s, z0 * c - x0 * s]
    else:
        W[k, 3] += 1e4
    return P, W


def fit(run: dict, P: np.ndarray, W: np.ndarray, **kw) -> tuple[OnlineEstimator, object]:
    est = OnlineEstimator("dqvi4", H, **kw)
    t = run["t"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(len(W)):
            r = est.update(t[k], P[k], W[k])
    return est, r


def errors(result, truth: InertialParameters) -> np.ndarray:
    e = group_errors(InertialParameters.from_pi(result.pi), truth)
    return np.array([e["inertia"], e["com"], e["mass"]])


def standard_errors(result, truth: InertialParameters) -> np.ndarray:
    rel = result.relative_std
    return np.array([rel["inertia"], rel["com_m"] / np.linalg.norm(truth.com_B), rel["mass"]])


def simulate(seed: int, duration: float, noise: str) -> dict:
    kw = {"noise_scale": 0.0} if noise == "noise-free" else {}
    if noise.startswith("paper +"):
        kw = {"position_noise_std": 1e-4, "attitude_noise_std": np.deg2rad(0.01)}
    return vars(run_paper_experiment(seed, duration, h=H, **kw))


def latency(run: dict, repeats: int) -> tuple[float, float, float]:
    """Median per-update thread CPU time [us] with the screen off and on, and the median over the
    rounds of the on/off ratio of the two runs of that round (interleaved repeats, the order
    alternating; the updates after the first 50)."""
    t, P, W = run["t"], run["poses"], run["wrenches"]
    out: dict[str, list[float]] = {"off": [], "hold_out": []}
    ratios = []
    clock = time.thread_time_ns
    for r in range(repeats):
        for mode in ("off", "hold_out") if r % 2 == 0 else ("hold_out", "off"):
            est = OnlineEstimator("dqvi4", H, outliers=mode, smooth="none")
            times = []
            for k in range(len(W)):
                t0 = clock()
                est.update(t[k], P[k], W[k])
                times.append(clock() - t0)
            out[mode].append(float(np.median(times[50:])) / 1e3)
        ratios.append(out["hold_out"][-1] / out["off"][-1])
    return float(np.median(out["off"])), float(np.median(out["hold_out"])), float(np.median(ratios))


def compare(run: dict, repeats: int, checkout: str) -> dict[str, tuple[float, float]]:
    """Per-update thread CPU [us] with the screen off, with the ``OutlierScreen`` of
    ``checkout/adaptive/outliers.py`` ("old") and with this one ("new"), interleaved (the order
    reversed every other round): per case the median over the rounds, and the median over the
    rounds of the ratio to "off" of that round."""
    from adaptive.stencil_tables import TIME_STEP_RTOL

    spec = importlib.util.spec_from_file_location("_old_outliers", f"{checkout}/adaptive/outliers.py")
    assert spec is not None and spec.loader is not None
    old = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(old)
    t, P, W = run["t"], run["poses"], run["wrenches"]
    cases = ("off", "old", "new")
    med: dict[str, list[float]] = {c: [] for c in cases}
    ratio: dict[str, list[float]] = {c: [] for c in cases}
    clock = time.thread_time_ns
    for r in range(repeats):
        for case in cases if r % 2 == 0 else cases[::-1]:
            est = OnlineEstimator("dqvi4", H, outliers="off" if case == "off" else "hold_out", smooth="none")
            if case == "old":
                est._screen = old.OutlierScreen(H, TIME_STEP_RTOL)
            times = []
            for k in range(len(W)):
                t0 = clock()
                est.update(t[k], P[k], W[k])
                times.append(clock() - t0)
            med[case].append(float(np.median(times[50:])) / 1e3)
        for case in cases:
            ratio[case].append(med[case][-1] / med["off"][-1])
    return {c: (float(np.median(med[c])), float(np.median(ratio[c]))) for c in cases}


def _groups(values: list[np.ndarray]) -> str:
    """Median over seeds per group (inertia / CoM / mass)."""
    return " / ".join(f"{v:.2g}" for v in np.median(np.array(values), axis=0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--latency-only", action="store_true", help="only the per-update cost")
    parser.add_argument("--compare", metavar="PATH", help="time the screen of another checkout too")
    args = parser.parse_args()
    if args.compare:
        timings = compare(simulate(0, args.duration, "paper noise"), args.repeats, args.compare)
        for case, (us, ratio) in timings.items():
            print(f"{case}: {us:.2f} us per update, ratio to off {ratio:.3f}")
        return
    if args.latency_only:
        off, on, ratio = latency(simulate(0, args.duration, "paper noise"), args.repeats)
        print(f"per-update thread CPU: off {off:.2f} us, on {on:.2f} us, median ratio {ratio:.3f}")
        return
    print(f"{args.seeds} seeds, {args.duration:g} s logs, h = {H} s, DQVI4, outlier at t = duration/2")
    print(
        "| noise | outlier | max group-error change, screen off | screen on "
        "| in std errors (inertia / CoM / mass), off | on "
        "| false changes off / on | found |"
    )
    print("|---|---|---|---|---|---|---|---|")
    k = round(args.duration / H / 2)
    for noise in NOISES:
        runs = [simulate(seed, args.duration, noise) for seed in range(args.seeds)]
        base = []
        for run in runs:
            truth = InertialParameters.from_pi(run["params"][-1])
            _, r = fit(run, run["poses"], run["wrenches"])
            base.append((errors(r, truth), standard_errors(r, truth), truth))
        for kind in KINDS:
            d_off, d_on, s_off, s_on, found = [], [], [], [], 0
            false = {"off": 0, "hold_out": 0}
            for run, (e0, se, truth) in zip(runs, base, strict=True):
                P, W = glitched(run, kind, k)
                for mode in ("off", "hold_out"):
                    est, r = fit(run, P, W, outliers=mode)
                    d = np.abs(errors(r, truth) - e0)
                    (d_off if mode == "off" else d_on).append(d.max())
                    (s_off if mode == "off" else s_on).append(d / se)
                    if mode == "hold_out":
                        found += [round(t / H) for t, _ in est.outliers] == [k]
                    est_c, _ = fit(run, P, W, outliers=mode, detect_changes=True)
                    false[mode] += len(est_c.changes)
            print(
                f"| {noise} | {kind} | {np.median(d_off):.2e} | {np.median(d_on):.2e} | "
                f"{_groups(s_off)} | {_groups(s_on)} | {false['off']} / {false['hold_out']} | "
                f"{found}/{len(runs)} |"
            )
    off, on, ratio = latency(simulate(0, args.duration, "paper noise"), args.repeats)
    print()
    print(
        f"per-update thread CPU (clean log, smooth='none'): off {off:.2f} us, on {on:.2f} us, "
        f"median ratio of the rounds {ratio:.3f}"
    )


if __name__ == "__main__":
    main()
