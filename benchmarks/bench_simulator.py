"""Speed and accuracy of the simulator's integrator (freeflyer_env.dynamics).

Prints, in one run:
  * the median time per ``integrate_interval`` call and steps/s on the paper's excitation of PAPER_MAIN
    (dt = 0.05 s), and the same for a per-step scipy ``solve_ivp`` (DOP853) integration whose
    tolerance is chosen as the loosest of 1e-3 … 1e-12 that keeps its own 30 s error ≤ 1e-9;
  * the 30 s accuracy of both against ``simulate_reference`` (DOP853, rtol = atol = 1e-12), and
    of the fast integrator on a faster run (amplitudes ×3), ASTROBEE and with a disturbance;
  * batched throughput of ``integrate_interval_batch``;
  * env steps/s through ``gymnasium.make("FreeFlyer-v0")`` with default settings (if registered).

Times are medians over ``--repeats`` repeats (time.perf_counter), all on one thread (BLAS limited
to one thread; ``--pin`` also pins the process to one core).  On a shared machine compare ratios
rather than absolute numbers.

    .venv/bin/python benchmarks/bench_simulator.py [--repeats 7] [--quick] [--pin]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from adaptive.dualquat import rotation_angle_between  # noqa: E402
from adaptive.robots import ASTROBEE, PAPER_MAIN  # noqa: E402
from adaptive.signals import paper_excitation  # noqa: E402
from freeflyer_env.dynamics import (  # noqa: E402
    MAX_SUBSTEP_ANGLE,
    BatchRigidBodyModel,
    RigidBodyModel,
    initial_state,
    integrate_interval,
    integrate_interval_batch,
    simulate,
    simulate_reference,
    state_derivative,
)
from freeflyer_env.state import IDX_P, IDX_Q  # noqa: E402

DT = 0.05
N_STEPS = 600  # 30 s


def timings(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median and best wall time [s] of ``fn()`` over ``repeats`` calls (after one warm-up call)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def median_time(fn: Callable[[], object], repeats: int) -> float:
    return timings(fn, repeats)[0]


def errors(X: np.ndarray, X_ref: np.ndarray) -> tuple[float, float, float]:
    """Max position [m], attitude [rad] and twist errors over a trajectory."""
    return (
        float(np.abs(X[:, IDX_P] - X_ref[:, IDX_P]).max()),
        float(np.max(rotation_angle_between(X[:, IDX_Q], X_ref[:, IDX_Q]))),
        float(np.abs(X[:, 7:] - X_ref[:, 7:]).max()),
    )


def fmt_err(e: tuple[float, float, float]) -> str:
    return f"position {e[0]:.1e} m, attitude {e[1]:.1e} rad, twist {e[2]:.1e}"


def run_fast(model: RigidBodyModel, W: np.ndarray) -> np.ndarray:
    x = initial_state()
    for k in range(len(W)):
        x = integrate_interval(x, model, W[k], DT)
    return x


def run_scipy(W: np.ndarray, tol: float) -> tuple[np.ndarray, float]:
    """Per-step solve_ivp DOP853 (what integrate_interval_reference does); returns the states and the
    mean number of right-hand-side evaluations per interval."""
    X = np.empty((len(W) + 1, 13))
    X[0] = initial_state()
    nfev = 0
    for k in range(len(W)):
        sol = solve_ivp(
            lambda _t, x, w=W[k]: state_derivative(x, PAPER_MAIN, w),
            (0.0, DT),
            X[k],
            method="DOP853",
            rtol=tol,
            atol=tol,
        )
        X[k + 1] = sol.y[:, -1]
        X[k + 1, :4] /= np.linalg.norm(X[k + 1, :4])
        nfev += sol.nfev
    return X, nfev / len(W)


def pin_to_one_core() -> str:
    if hasattr(os, "sched_setaffinity"):
        try:
            cpu = min(os.sched_getaffinity(0))
            os.sched_setaffinity(0, {cpu})
            return f"pinned to CPU {cpu}"
        except OSError as exc:  # pragma: no cover - depends on the OS
            return f"not pinned ({exc})"
    return "not pinned (no sched_setaffinity)"


def bench_env(repeats: int, n_steps: int) -> str:
    try:
        import gymnasium

        from freeflyer_env import FREEFLYER_ID  # (importing freeflyer_env registers the envs)

        env = gymnasium.make(FREEFLYER_ID)
    except Exception as exc:  # the env may not exist yet, or fail to build
        return f"FreeFlyer-v0 not available ({type(exc).__name__}: {exc})"
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, size=(n_steps, *env.action_space.shape)).astype(env.action_space.dtype)
    env.reset(seed=0)

    def episode_steps() -> None:
        for a in actions:
            _obs, _r, terminated, truncated, _info = env.step(a)
            if terminated or truncated:
                env.reset()

    t, best = timings(episode_steps, repeats)
    env.close()
    rate = n_steps / t
    return (
        f"FreeFlyer-v0 (gymnasium.make defaults): {rate:,.0f} env steps/s ({1e6 / rate:.1f} µs/step; "
        f"best repeat {n_steps / best:,.0f} steps/s)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timing repeats (median), default 7")
    parser.add_argument("--pin", action="store_true", help="pin the process to one CPU (sched_setaffinity)")
    parser.add_argument(
        "--quick", action="store_true", help="skip the extra accuracy cases and the tolerance search"
    )
    args = parser.parse_args()
    repeats = max(1, args.repeats)
    pinned = pin_to_one_core() if args.pin else "single-threaded BLAS, not pinned"
    print(f"bench_simulator: {pinned}, repeats = {repeats}, dt = {DT} s, 30 s = {N_STEPS} steps")

    W = paper_excitation(N_STEPS, DT, PAPER_MAIN)
    model = RigidBodyModel.from_params(PAPER_MAIN)

    # ---------------------------------------------------------------- accuracy (reference once)
    t0 = time.perf_counter()
    X_ref = simulate_reference(initial_state(), PAPER_MAIN, W, DT)
    t_ref = time.perf_counter() - t0
    X_fast = simulate(initial_state(), PAPER_MAIN, W, DT)
    print(f"\nreference: solve_ivp DOP853 rtol = atol = 1e-12, 30 s in {t_ref:.2f} s")
    print(f"accuracy, fast integrator (DOP853 fixed step, max {MAX_SUBSTEP_ANGLE} rad/substep), 30 s run:")
    print(f"  PAPER_MAIN:            {fmt_err(errors(X_fast, X_ref))}")
    if not args.quick:
        Wa = paper_excitation(N_STEPS, DT, ASTROBEE)
        t = np.arange(N_STEPS) * DT
        Dd = np.array([0.02, -0.01, 0.03, 0.01, 0.005, -0.02]) * np.sin(0.7 * t + 0.3)[:, None]
        for name, params, WW, D in (
            ("PAPER_MAIN, ampl. x3", PAPER_MAIN, 3.0 * W, None),
            ("ASTROBEE body-scaled", ASTROBEE, Wa, None),
            ("PAPER_MAIN + disturb.", PAPER_MAIN, W, Dd),
        ):
            ref = simulate_reference(initial_state(), params, WW, DT, D)
            fast = simulate(initial_state(), params, WW, DT, D)
            print(f"  {name}:  {fmt_err(errors(fast, ref))}")

    # ---------------------------------------------------------------- scipy of equal accuracy
    tol = 1e-6  # --quick: one DOP853 step per interval, 30 s error ~3e-13 on the development machine
    if not args.quick:
        print("\nper-step solve_ivp DOP853 of equal accuracy: loosest rtol = atol with 30 s error <= 1e-9")
        for candidate in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12):
            X, nfev = run_scipy(W, candidate)
            e = errors(X, X_ref)
            print(f"  rtol = atol = {candidate:.0e}: {fmt_err(e)}, {nfev:.1f} RHS evaluations per interval")
            if max(e[0], e[1]) <= 1e-9:
                tol = candidate
                break
        print(
            "  (the step is capped by the 0.05 s interval, so at loose tolerances solve_ivp takes one\n"
            "   8th-order step per interval, like the fast integrator with one substep)"
        )

    # ---------------------------------------------------------------- speed
    t_fast, best_fast = (t / N_STEPS for t in timings(lambda: run_fast(model, W), repeats))
    n_scipy = 60
    t_scipy = median_time(lambda: run_scipy(W[:n_scipy], tol), max(1, repeats // 2)) / n_scipy
    t_tight = median_time(lambda: run_scipy(W[:n_scipy], 1e-12), max(1, repeats // 2)) / n_scipy
    print("\nspeed per 0.05 s interval (median, PAPER_MAIN paper run):")
    print(
        f"  integrate_interval:                 {1e6 * t_fast:8.1f} µs  {1 / t_fast:10,.0f} steps/s"
        f"  (best repeat {1e6 * best_fast:.1f} µs)"
    )
    print(f"  solve_ivp DOP853 rtol=atol={tol:.0e}:  {1e6 * t_scipy:8.1f} µs  {1 / t_scipy:10,.0f} steps/s")
    print(f"  solve_ivp DOP853 rtol=atol=1e-12:  {1e6 * t_tight:8.1f} µs  {1 / t_tight:10,.0f} steps/s")
    print(
        f"  speed-up vs equal-accuracy solve_ivp: {t_scipy / t_fast:.0f}x (vs the 1e-12 reference: "
        f"{t_tight / t_fast:.0f}x)"
    )

    # ---------------------------------------------------------------- batch
    print("\nbatched (integrate_interval_batch, PAPER_MAIN states of the run, one substep count per batch):")
    rng = np.random.default_rng(1)
    for n in (1, 64, 1024, 8192):
        rows = rng.integers(0, N_STEPS, size=n)
        batch_model = BatchRigidBodyModel([model] * n)
        X0, WW = X_ref[rows], W[rows]
        tb = median_time(
            lambda X0=X0, bm=batch_model, WW=WW: integrate_interval_batch(X0, bm, WW, DT), repeats
        )
        print(f"  n = {n:5d}: {1e3 * tb:8.3f} ms per call  {n / tb:12,.0f} body-steps/s")

    # ---------------------------------------------------------------- env
    print("\n" + bench_env(repeats, 2000))


if __name__ == "__main__":
    main()
