"""Per-call latency of the estimator's least-squares back end: RecursiveQR.update, the LS solve and
consistency check, ConsistentLeastSquares.solve, and cvxpy (with Parameters) on the same SDP.

Three streams of 6-row Newton–Euler blocks on a smooth multisine twist (h = 0.05 s, the paper's
wrench noise ``adaptive.signals.paper_noise(h).wrench``, docs/experiments.md#noise-model), fed one
block per control step:

  (a) consistent: data from the paper's main body, so the LS solution is consistent (the SDP is
      skipped after the Cholesky test);
  (b) active: data from an inconsistent "truth" (Jzz > Jxx + Jyy), so the constraint is active at
      every step (certified active-set Newton, warm-started from the previous step; clarabel when
      that fails);
  (c) active, with the CoM far outside a small body: the optimal face switches between rank 1
      and rank 2 during the stream (the harder case for the active-set path).

Run:  .venv/bin/python benchmarks/bench_sdp.py [--steps 3000] [--cvxpy-steps 2000]
Targets of the whole estimator update (regressor + QR + consistency, issue 3): median ≤ 60 µs in
(a), ≤ 300 µs in (b), p99 ≤ 1 ms; a regressor row costs ≈ 15 µs on top of what is measured here.
"""

from __future__ import annotations

import argparse
import collections
import os
import time

import numpy as np

from adaptive.recursive import RecursiveQR
from adaptive.rigid_body import newton_euler_regressor
from adaptive.robots import PAPER_MAIN
from adaptive.sdp import ConsistentLeastSquares
from adaptive.signals import paper_noise

H_STEP = 0.05
WARMUP = 40  # steps before timing (R becomes full rank after 2)


def stream(n_steps: int, pi_true: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(n_steps, 6, 10) rows and (n_steps, 6) noisy wrenches on a multisine twist."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_steps)[:, None] * H_STEP
    amp = np.array([1.2, 1.0, 0.8, 1.0, 0.8, 0.6])
    freq = np.array([0.11, 0.17, 0.23, 0.13, 0.19, 0.29])
    arg = 2.0 * np.pi * freq * t + np.array([0.0, 1.1, 2.3, 0.5, 1.9, 3.1])
    twist, twist_dot = amp * np.sin(arg), amp * 2.0 * np.pi * freq * np.cos(arg)
    Y = newton_euler_regressor(twist[:, :3], twist[:, 3:], twist_dot[:, :3], twist_dot[:, 3:])
    W = Y @ pi_true + paper_noise(H_STEP).wrench * rng.standard_normal((n_steps, 6))
    return Y, W


def stats_us(samples: list[float]) -> tuple[float, float, float]:
    a = np.asarray(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def line(label: str, samples: list[float]) -> tuple[float, float]:
    med, p99, mx = stats_us(samples)
    print(f"  {label:<46s} median {med:8.1f} µs   p99 {p99:8.1f} µs   max {mx:9.1f} µs   (n={len(samples)})")
    return med, p99


def run_stream(name: str, pi_true: np.ndarray, n_steps: int, seed: int, active_set: bool = True):
    """Each step: RecursiveQR.update, then ConsistentLeastSquares.solve_recursive (LS solve, Cholesky
    test, active set / clarabel): the estimator's back end.  The pieces are also timed apart."""
    Y, W = stream(n_steps + WARMUP, pi_true, seed)
    qr = RecursiveQR()
    cls = ConsistentLeastSquares(active_set=active_set)
    t_upd, t_ls, t_chk, t_step = [], [], [], []
    by: collections.Counter[str] = collections.Counter()
    iters: collections.Counter[int] = collections.Counter()
    perf = time.perf_counter
    for k in range(n_steps + WARMUP):
        t0 = perf()
        qr.update(Y[k], W[k])
        t1 = perf()
        res = cls.solve_recursive(qr)
        t2 = perf()
        # pieces, for information (not part of the step)
        t3 = perf()
        sol = qr.solve()
        t4 = perf()
        if sol.pi is not None:
            cls.is_consistent(sol.pi)
        t5 = perf()
        if k >= WARMUP:
            assert res.ok, res
            t_upd.append(t1 - t0)
            t_step.append(t2 - t0)
            t_ls.append(t4 - t3)
            t_chk.append(t5 - t4)
            by[res.solved_by] += 1
            iters[res.iterations] += 1
    print(f"\n({name})  {n_steps} steps, solved_by {dict(by)}, iterations {dict(sorted(iters.items()))}")
    line("RecursiveQR.update (6 rows)", t_upd)
    line("RecursiveQR.solve (rcond + back-substitution)", t_ls)
    line("consistency check (Cholesky of P(pi) - eps I)", t_chk)
    sdp = [b - a for a, b in zip(t_upd, t_step, strict=True)]
    med_sdp, _ = line("ConsistentLeastSquares.solve_recursive", sdp)
    med_tot, p99_tot = line("step: update + solve_recursive", t_step)
    return Y, W, med_sdp, med_tot, p99_tot


def time_clarabel_only(Y, W, n_steps: int) -> float:
    qr = RecursiveQR()
    cls = ConsistentLeastSquares(active_set=False, polish=False)
    samples = []
    for k in range(n_steps + WARMUP):
        qr.update(Y[k], W[k])
        if k >= WARMUP:
            R, z = qr.R, qr.z
            t0 = time.perf_counter()
            res = cls.solve(R, z, method="clarabel")
            samples.append(time.perf_counter() - t0)
            assert res.ok, res
    med, _ = line("ConsistentLeastSquares.solve(method='clarabel')", samples)
    return med


def time_cvxpy(Y, W, n_steps: int, solver: str) -> float | None:
    try:
        import cvxpy as cp
    except ImportError:  # pragma: no cover
        print("  cvxpy not installed: reference skipped")
        return None
    from adaptive.inertia import pseudo_inertia

    R_par = cp.Parameter((10, 10))
    z_par = cp.Parameter(10)
    pi = cp.Variable(10)
    basis = [pseudo_inertia(np.eye(10)[i]) for i in range(10)]
    P = sum(pi[i] * basis[i] for i in range(10))
    prob = cp.Problem(cp.Minimize(cp.norm(R_par @ pi - z_par)), [P >> 1e-6 * np.eye(4)])
    kwargs = {"eps_abs": 1e-9, "eps_rel": 1e-9} if solver == "SCS" else {}
    qr = RecursiveQR()
    samples = []
    for k in range(n_steps + WARMUP):
        qr.update(Y[k], W[k])
        if k >= WARMUP:
            t0 = time.perf_counter()
            R_par.value, z_par.value = qr.R, qr.z
            prob.solve(solver=solver, warm_start=True, **kwargs)
            samples.append(time.perf_counter() - t0)
            assert prob.status in ("optimal", "optimal_inaccurate"), prob.status
    med, _ = line(f"cvxpy + Parameters, {solver} backend, warm", samples)
    return med


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=3000, help="timed steps per stream (default 3000)")
    ap.add_argument("--cvxpy-steps", type=int, default=2000, help="timed cvxpy solves (default 2000)")
    ap.add_argument("--no-cvxpy", action="store_true", help="skip the cvxpy reference")
    args = ap.parse_args()

    print("micro: one call each, hot loop")
    qr = RecursiveQR()
    rng = np.random.default_rng(0)
    for _ in range(5):
        qr.update(rng.standard_normal((6, 10)), rng.standard_normal(6))
    for k_rows in (6, 12):
        H, T = rng.standard_normal((k_rows, 10)), rng.standard_normal(k_rows)
        qr.update(H, T)
        samples = []
        for _ in range(args.steps):
            t0 = time.perf_counter()
            qr.update(H, T)
            samples.append(time.perf_counter() - t0)
        line(f"RecursiveQR.update ({k_rows} rows)", samples)
    samples = []
    M = np.vstack([qr.R, rng.standard_normal((6, 10))])
    for _ in range(args.steps):
        t0 = time.perf_counter()
        np.linalg.qr(M, mode="r")
        samples.append(time.perf_counter() - t0)
    line("(reference) np.linalg.qr of the 16x10 stack", samples)

    _, _, _, med_a, p99_a = run_stream("a: LS consistent", PAPER_MAIN.pi, args.steps, seed=1)
    bad = PAPER_MAIN.pi.copy()
    bad[2] = 4.0  # Jzz > Jxx + Jyy: inconsistent, the constraint stays active
    Y, W, med_b_sdp, med_b, p99_b = run_stream("b: constraint active", bad, args.steps, seed=2)
    far = PAPER_MAIN.pi.copy()
    far[6:9] = [4.0, 3.0, 2.0]  # CoM far outside a small body: optimal face of rank 1 or 2
    _, _, _, med_c, p99_c = run_stream("c: active, face rank switching 1 <-> 2", far, args.steps, seed=3)
    print("\n(b) reference solvers on the same stream:")
    med_cl = time_clarabel_only(Y, W, args.steps)
    med_cvx_cl = med_cvx_scs = None
    if not args.no_cvxpy:
        med_cvx_cl = time_cvxpy(Y, W, args.cvxpy_steps, "CLARABEL")
        med_cvx_scs = time_cvxpy(Y, W, min(args.cvxpy_steps, 500), "SCS")

    print(f"\nsummary (medians; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    print(f"  (a) step: {med_a:7.1f} µs  (+ ~15 µs regressor; target 60 µs), p99 {p99_a:.1f} µs")
    print(f"  (b) step: {med_b:7.1f} µs  (+ ~15 µs regressor; target 300 µs), p99 {p99_b:.1f} µs")
    print(f"  (c) step: {med_c:7.1f} µs  (+ ~15 µs regressor), p99 {p99_c:.1f} µs (target p99 1 ms)")
    print(
        f"  (b) ConsistentLeastSquares.solve_recursive {med_b_sdp:.1f} µs vs clarabel-only {med_cl:.1f} µs: "
        f"x{med_cl / med_b_sdp:.1f}"
    )
    for label, med in (("cvxpy/CLARABEL", med_cvx_cl), ("cvxpy/SCS", med_cvx_scs)):
        if med is not None:
            print(
                f"  {label:<15s} {med:9.1f} µs: x{med / med_b_sdp:.0f} solve_recursive, "
                f"x{med / med_cl:.1f} direct clarabel"
            )


if __name__ == "__main__":
    main()
