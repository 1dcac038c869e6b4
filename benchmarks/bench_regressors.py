"""Cost of the batch regressors (adaptive.regressors) on a simulated log.

Simulates the paper's main-set excitation (docs/experiments.md#excitation) for ``--samples``
samples at h = 0.05 s and times :func:`dqvi_regressor`, :func:`dqvi4_regressor` and
:func:`fd_regressor` (forward) on the whole log, ``--repeats`` times (thread CPU time); prints the
median and the spread (min–max) per call [ms] and per row [µs].  The online estimator does not
use these functions (it evaluates the same rows through a precomputed map, see
``benchmarks/bench_estimator.py``).

    .venv/bin/python benchmarks/bench_regressors.py [--samples 5000] [--repeats 7]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from adaptive.regressors import RegressorRows, dqvi4_regressor, dqvi_regressor, fd_regressor
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state, simulate


def time_call(fn: Callable[[], RegressorRows], repeats: int) -> tuple[np.ndarray, int]:
    """Thread CPU times [s] of ``repeats`` calls of ``fn`` and the number of rows it returns."""
    clock = time.thread_time_ns
    times = []
    n_rows = 0
    for _ in range(repeats):
        t0 = clock()
        rows = fn()
        times.append(clock() - t0)
        n_rows = len(rows.nodes)
    return np.array(times) / 1e9, n_rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    if args.samples < 5 or args.repeats < 1:
        parser.error("--samples: expected at least 5; --repeats: expected at least 1")
    h = 0.05
    W = paper_excitation(args.samples, h, PAPER_MAIN)
    X = simulate(initial_state(), PAPER_MAIN, W, h)
    poses = np.concatenate([X[:, 4:7], X[:, :4]], axis=1)
    twists = X[:, 7:13]
    cases = {
        "dqvi_regressor": lambda: dqvi_regressor(poses, W, h),
        "dqvi4_regressor": lambda: dqvi4_regressor(poses, W, h),
        "fd_regressor (forward)": lambda: fd_regressor(twists, W, h, "forward"),
    }
    print(f"{args.samples} samples, {args.repeats} repeats (thread CPU time): median [min–max]")
    for name, fn in cases.items():
        t, n_rows = time_call(fn, args.repeats)
        per_row = t / n_rows * 1e6
        print(
            f"{name:24s} {np.median(t) * 1e3:8.2f} ms [{t.min() * 1e3:.2f}–{t.max() * 1e3:.2f}]"
            f"   {np.median(per_row):6.3f} µs/row [{per_row.min():.3f}–{per_row.max():.3f}]"
        )


if __name__ == "__main__":
    main()
