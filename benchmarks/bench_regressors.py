"""Per-sample cost of the streaming regressor rows (adaptive.regressors streaming API).

Simulates the §7 main-set excitation and feeds the poses one at a time through ``relative_pose`` +
``dqvi_row`` (DQVI) and ``dqvi4_row`` (DQVI4) exactly as the module docstring describes; prints the
median and p90 per call over ``--samples`` samples, ``--repeats`` times.

    .venv/bin/python benchmarks/bench_regressors.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from adaptive.regressors import dqvi4_row, dqvi_row, relative_pose
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state, simulate


def run_once(poses: np.ndarray, W: np.ndarray, h: float) -> list[np.ndarray]:
    clock = time.perf_counter_ns
    t_rel, t_row, t_dqvi, t_dqvi4 = [], [], [], []
    rel = [relative_pose(poses[0], poses[1])]
    rel2: list = [None, None]
    for n in range(2, len(poses)):
        t0 = clock()
        rel.append(relative_pose(poses[n - 1], poses[n]))
        t1 = clock()
        k = n - 1
        dqvi_row(rel[k - 1], rel[k], W[k - 1], W[k], h)
        t2 = clock()
        t_rel.append(t1 - t0)
        t_row.append(t2 - t1)
        t_dqvi.append(t2 - t0)
        t3 = clock()
        rel2.append(relative_pose(poses[n - 2], poses[n]))
        if n >= 4:
            k = n - 2
            dqvi4_row(rel[k - 1], rel[k], rel2[k], rel2[k + 2], W[k - 2], W[k - 1], W[k], W[k + 1], h)
            t_dqvi4.append((t1 - t0) + (clock() - t3))
    return [np.array(x) / 1e3 for x in (t_rel, t_row, t_dqvi, t_dqvi4)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    h = 0.05
    W = paper_excitation(args.samples, h, PAPER_MAIN)
    X = simulate(initial_state(), PAPER_MAIN, W, h)
    poses = np.concatenate([X[:, 4:7], X[:, :4]], axis=1)
    names = ("relative_pose", "dqvi_row", "DQVI per sample", "DQVI4 per sample")
    print("median / p90 per call [us]")
    for _ in range(args.repeats):
        res = run_once(poses, W, h)
        print(
            " | ".join(
                f"{nm}: {np.median(x):.1f} / {np.percentile(x, 90):.1f}"
                for nm, x in zip(names, res, strict=True)
            )
        )


if __name__ == "__main__":
    main()
