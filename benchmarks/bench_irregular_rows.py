"""Accuracy and cost of the variable-step rows (adaptive.irregular) on jittered and asynchronous logs.

Simulates the main parameter set under the paper's multisine (docs/experiments.md#excitation),
30 s, exact poses, with the timing of each case (jitter: Gaussian of the stated std in units of
h, clipped at ±0.3 h, independently for the command and pose streams; docs/irregular.md), and
prints for every method the batch-LS inertia / CoM / mass errors and the rms row residual, median
over ``--seeds`` seeds:

* ``dqvi``: variable-step DQVI (:func:`dqvi_regressor_irregular`);
* ``fixed-rich``: the uniform grid's Richardson weights (4 row(h₀, h₁) − row(H₀, H₁))/3;
* ``ratio``: the four-stencil step-ratio rows of :func:`dqvi4_regressor_irregular` (orders 1 and 2
  cancelled, docs/irregular.md#fourth-order-on-irregular-grids);
* ``six``: six stencils (those four and ``(k−1, k+3)``, ``(k−3, k+1)``) with the order-3 term
  cancelled too (:func:`step_ratio_weights` with 4 conditions): the research variant.

``--orders`` repeats the table at h = 0.1 … 0.0125 and prints the observed orders;
``--noise`` adds the paper's wrench noise (adaptive.signals.paper_noise) to every command.  The
last lines time the batch functions (thread CPU, median [min–max] of ``--repeats``).

    .venv/bin/python benchmarks/bench_irregular_rows.py [--seeds 5] [--h 0.05] [--orders] [--noise]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from adaptive.inertia import InertialParameters, group_errors
from adaptive.irregular import (
    DQVI4_STENCILS,
    dqvi4_regressor_irregular,
    dqvi_regressor_irregular,
    interval_wrench_moments,
    step_ratio_weights,
    variable_step_rows,
)
from adaptive.regressors import RegressorRows
from adaptive.robots import PAPER_MAIN
from adaptive.signals import (
    PAPER_AMPLITUDES,
    PAPER_FREQUENCIES_HZ,
    PAPER_PHASES_RAD,
    paper_noise,
    sinusoid_wrenches,
)
from freeflyer_env.dynamics import initial_state
from freeflyer_env.state import pose_from_state
from freeflyer_env.timed import simulate_at


def _stamps(n: int, h: float, rel: float, rng: np.random.Generator, offset: float = 0.0) -> np.ndarray:
    """``(k + offset + j_k) h``, ``j_k`` Gaussian of std ``rel`` clipped at ±0.3."""
    j = np.clip(rng.normal(0.0, rel, n), -0.3, 0.3) if rel else np.zeros(n)
    return (np.arange(n) + offset + j) * h


Timing = Callable[[int, float, np.random.Generator], tuple[np.ndarray, np.ndarray, np.ndarray]]


def _separate(rel: float, offset: float, command_rel: float | None = None) -> Timing:
    """Commands at ``k h`` and poses at ``(k + offset) h``, each with its own jitter."""

    def timing(n: int, h: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        command_t = _stamps(n, h, rel if command_rel is None else command_rel, rng)
        return _stamps(n, h, rel, rng, offset), command_t, command_t

    return timing


def _synchronous(rel: float, shift: float = 0.0, values: str = "stamps") -> Timing:
    """Poses at jittered stamps; commands switched ``shift h`` after each pose, their values
    sampled at the switch (``stamps``), on the uniform grid ``k h`` or at the hold's midpoint."""

    def timing(n: int, h: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        pose_t = _stamps(n, h, rel, rng)
        command_t = pose_t + shift * h
        if values == "uniform":
            value_t = np.arange(n) * h
        elif values == "midpoint":
            value_t = np.r_[command_t[:-1] + 0.5 * np.diff(command_t), command_t[-1] + 0.5 * h]
        else:
            value_t = command_t
        return pose_t, command_t, value_t

    return timing


#: timing case → its stamps (jitter: Gaussian of the stated std in units of h, clipped at ±0.3 h).
CASES: dict[str, Timing] = {
    "uniform, synchronous": _synchronous(0.0),
    "10 % jitter, synchronous": _synchronous(0.1),
    "uniform commands, poses offset h/2": _separate(0.0, 0.5),
    "10 % jitter, poses offset h/2": _separate(0.1, 0.5),
    "20 % jitter, poses offset 0.37 h": _separate(0.2, 0.37),
    "uniform commands, poses 10 % jitter +h/4": _separate(0.1, 0.25, 0.0),
    "uniform poses +h/2, commands 10 % jitter": _separate(0.0, 0.5, 0.1),
    "10 % sync, values from the uniform grid": _synchronous(0.1, values="uniform"),
    "10 % sync, values at the hold midpoint": _synchronous(0.1, values="midpoint"),
    "10 % jitter, switches 0.2 h after poses": _synchronous(0.1, shift=0.2),
}


def simulate_log(pose_t: np.ndarray, command_t: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """Poses (N, 7) ``[p_I, q_IB]`` at ``pose_t`` of the main-set body, at rest at the origin at the
    first stamp, under commands held from their stamps (zero wrench before the first)."""
    return pose_from_state(simulate_at(PAPER_MAIN, initial_state(), command_t, commands, pose_t))



def make_log(h: float, case: str, seed: int, noise: bool) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    pose_t, command_t, value_t = CASES[case](round(30.0 / h) + 1, h, rng)
    commands = sinusoid_wrenches(value_t, PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD)
    poses = simulate_log(pose_t, command_t, commands)
    measured = commands + (rng.normal(0.0, paper_noise(h).wrench, commands.shape) if noise else 0.0)
    return pose_t, poses, command_t, measured


def fixed_richardson(t: np.ndarray, P: np.ndarray, ct: np.ndarray, cw: np.ndarray) -> RegressorRows:
    moments = interval_wrench_moments(t, ct, cw)
    k = np.arange(2, len(t) - 2)
    H1, T1 = variable_step_rows(t, P, moments, k - 1, k, k + 1)
    H2, T2 = variable_step_rows(t, P, moments, k - 2, k, k + 2)
    return RegressorRows((4.0 * H1 - H2) / 3.0, (4.0 * T1 - T2) / 3.0, k)


SIX_STENCILS = (*DQVI4_STENCILS, (-1, 3), (-3, 1))


def six_stencils(t: np.ndarray, P: np.ndarray, ct: np.ndarray, cw: np.ndarray) -> RegressorRows:
    moments = interval_wrench_moments(t, ct, cw)
    k = np.arange(3, len(t) - 3)
    before = np.stack([t[k] - t[k + ob] for ob, _ in SIX_STENCILS], axis=1)
    after = np.stack([t[k + oa] - t[k] for _, oa in SIX_STENCILS], axis=1)
    w = step_ratio_weights(before, after, 4)
    H, T = np.zeros((len(k), 6, 10)), np.zeros((len(k), 6))
    for i, (ob, oa) in enumerate(SIX_STENCILS):
        Hi, Ti = variable_step_rows(t, P, moments, k + ob, k, k + oa)
        H += w[:, i, None, None] * Hi
        T += w[:, i, None] * Ti
    return RegressorRows(H, T, k)


METHODS: dict[str, Callable[..., RegressorRows]] = {
    "dqvi": dqvi_regressor_irregular,
    "fixed-rich": fixed_richardson,
    "ratio": dqvi4_regressor_irregular,
    "six": six_stencils,
}


def errors(rows: RegressorRows) -> np.ndarray:
    """Batch-LS inertia, CoM, mass errors and the rms residual at the true π."""
    pi_hat = np.linalg.lstsq(rows.H.reshape(-1, 10), rows.T.reshape(-1), rcond=None)[0]
    e = group_errors(InertialParameters.from_pi(pi_hat), PAPER_MAIN)
    res = np.einsum("kij,j->ki", rows.H, PAPER_MAIN.pi) - rows.T
    return np.array([e["inertia"], e["com"], e["mass"], np.sqrt(np.mean(res * res))])


def table(hs: list[float], seeds: int, noise: bool) -> dict[tuple[str, str, float], np.ndarray]:
    out = {}
    for case in CASES:
        for h in hs:
            per_seed = {m: [] for m in METHODS}
            for seed in range(seeds):
                data = make_log(h, case, seed, noise)
                for m, fn in METHODS.items():
                    per_seed[m].append(errors(fn(*data)))
            cells = []
            for m in METHODS:
                med = np.median(per_seed[m], axis=0)
                out[case, m, h] = med
                cells.append(f"{m} {med[0]:.2e} / {med[1]:.2e} / {med[2]:.2e} (res {med[3]:.1e})")
            print(f"{case:42s} h={h:<7g} " + " | ".join(cells), flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--h", type=float, default=0.05)
    parser.add_argument("--orders", action="store_true", help="h = 0.1, 0.05, 0.025, 0.0125 and orders")
    parser.add_argument("--noise", action="store_true", help="the paper's wrench noise on the commands")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    if args.seeds < 1 or args.repeats < 1 or not args.h > 0.0:
        parser.error("--seeds, --repeats: expected at least 1; --h: expected a positive step in s")
    hs = [0.1, 0.05, 0.025, 0.0125] if args.orders else [args.h]
    print(
        f"main set, 30 s, exact poses{', paper wrench noise' if args.noise else ''}; batch LS "
        f"inertia / CoM / mass errors and rms residual, median of {args.seeds} seeds"
    )
    out = table(hs, args.seeds, args.noise)
    if args.orders:
        print("observed orders log2(e(h)/e(h/2)) for h = 0.1→0.05, 0.05→0.025, 0.025→0.0125:")
        for case in CASES:
            for m in METHODS:
                e = np.array([out[case, m, h] for h in hs])
                o = np.log2(e[:-1] / e[1:])
                cells = ", ".join(f"{name} {' '.join(f'{x:.2f}' for x in o[:, i])}" for i, name in enumerate(
                    ("inertia", "CoM", "mass", "res")))
                print(f"  {case:42s} {m:10s} {cells}")
    data = make_log(args.h, "10 % jitter, poses offset h/2", 0, False)
    print(f"cost on one log ({len(data[0])} poses, {len(data[2])} commands), thread CPU, median [min–max]:")
    for m in ("dqvi", "ratio"):
        times = []
        for _ in range(args.repeats):
            t0 = time.thread_time_ns()
            rows = METHODS[m](*data)
            times.append((time.thread_time_ns() - t0) / 1e6)
        spread = f"[{min(times):.2f}–{max(times):.2f}]"
        print(f"  {m:8s} {np.median(times):7.2f} ms {spread}, {len(rows.nodes)} rows")


if __name__ == "__main__":
    main()
