"""Per-update latency of OnlineEstimator (regressor rows + recursive QR + excitation test + consistency).

Cases (h = 0.05 s, paper excitation (docs/experiments.md#excitation), 2,400 samples = 120 s per run, paper
noise):
  (a) main set: the LS solution is consistent, the SDP is skipped (Cholesky test only);
  (a') as (a), each result checked (``eigvalsh`` of P(π)) right after its update, untimed: work
      between updates evicts the estimator's code and data from the CPU caches (as the rest of a
      control loop does), which costs the next update ≈ 7 µs here; (a) checks after the run;
  (c) as (a) with change detection (block test by a tentative QR update, snapshot/restore);
  (d) as (a) with pose smoothing, window 13 (streaming PoseSmoother, local-chart attitudes);
  (f) (``--compare`` only) the docking agent's estimator options (prior, change detection, lazy
      consistency, kept rows, ``smooth="auto"``) on the log of (a) with the pose noise of
      ``bench_docking.py --noise``: the auto decision, its replay and the smoothed stream;
  (e) as (a) on a log with 10 % timing jitter (steps ``h (1 + j_{k+1} − j_k)``, ``j`` Gaussian of std
      0.1 clipped at ±0.3): every block is a variable-step row (docs/irregular.md#variable-step-rows),
      timed in the same run as (a);
  (b) a body whose inertia about the CoM violates the triangle inequality (J_C = diag(0.5, 0.5, 1.5)):
      the LS fit converges to an inconsistent π, so the constraint is active at (almost) every step;
  (b') as (b) with the SDP forced through clarabel (no active-set Newton shortcut);
  (ref) cvxpy with Parameters (R, z) solving the same SDP ``min ‖Rπ − z‖ s.t. P(π) ⪰ εI`` on the (R, z) of
      case (b), with clarabel and with SCS as cvxpy's solver (compiled once; the time is per
      ``problem.solve``).

Statistics are over the updates after the first 50 samples (those only fill the stencil / warm up).
The ``--repeats`` runs of every case are interleaved (one run of each case per round); each case
prints its median run, and the irregular/uniform ratios are the medians over the rounds of the
ratio of the two cases' thread CPU medians in that round.
Each case prints wall-clock latency and, for the same run, the thread's CPU time: on a shared
2-core machine the wall-clock tail (p99) is dominated by preemption (≈ 4 ms scheduler ticks when
other processes compete for the cores); the CPU time is what the code itself costs.
Old against new (``--compare PATH``, PATH a checkout of another commit, e.g. the pre-refactor one):
the cases (a)–(b') run in alternating subprocesses (old, new, old, new, …; ``--repeats`` pairs, the
order of each pair alternating too), each importing ``adaptive`` from its own checkout and timing
the same logs (made once, here); per case it prints the median over the runs of each run's median
thread CPU time per update, for old and new, their ratio, the *paired* ratio (the median over the
rounds of new/old within a round: robust to a machine load that changes during the comparison) and
the interquartile range of the runs.

Backends (docs/estimation.md#the-compiled-path): ``--backend numba|numpy`` forces the estimator's
backend (default: ``FREEFLYER_BACKEND``, else numba when installed); with ``--compare`` it is the new
side's and the old side runs numpy, so ``--compare . --backend numba`` times the numpy path against
the compiled one in this checkout.

Run:  .venv/bin/python benchmarks/bench_estimator.py [--steps N] [--repeats R] [--ref-solves M] [--only TEXT]
      .venv/bin/python benchmarks/bench_estimator.py --compare /path/to/old/checkout [--steps N] [--repeats R]
      .venv/bin/python benchmarks/bench_estimator.py --compare . --backend numba
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import timeit
import warnings
from pathlib import Path

import numpy as np

from adaptive.accelerate import BACKEND_ENV_VAR, resolve_backend
from adaptive.estimator import OnlineEstimator
from adaptive.inertia import CONSISTENCY_EPS, InertialParameters
from adaptive.logs import RobotLog
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation, paper_noise

H = 0.05
SKIP = 50
INCONSISTENT = InertialParameters.from_com_inertia(5.0, np.array([0.05, 0.1, 0.05]), np.diag([0.5, 0.5, 1.5]))


def make_log(params: InertialParameters, n: int, seed: int = 0) -> RobotLog:
    # (imported here: the --compare workers import this file with another checkout's packages)
    from freeflyer_env.dynamics import initial_state, simulate
    from freeflyer_env.state import log_from_states

    rng = np.random.default_rng(seed)
    W = paper_excitation(n, H, params)
    D = rng.normal(0.0, paper_noise(H).acceleration, (n, 6))
    X = simulate(initial_state(), params, W, H, D)
    return log_from_states(X, W + rng.normal(0.0, paper_noise(H).wrench, W.shape), H)


#: ``--compare`` case (f): the pose noise of ``bench_docking.py --noise`` (1 mm, 0.1° per axis).
POSE_NOISE = (1e-3, np.radians(0.1))


def noisy_poses(poses: np.ndarray, seed: int = 1) -> np.ndarray:
    """``poses`` (n, 7) with white :data:`POSE_NOISE`: the position plus Gaussian noise, the attitude
    turned by a Gaussian rotation vector (as the docking env's pose sensor)."""
    from adaptive.dualquat import quat_from_rotation_vector, quat_multiply

    rng = np.random.default_rng(seed)
    out = np.array(poses, dtype=float)
    out[:, :3] += rng.normal(0.0, POSE_NOISE[0], (len(out), 3))
    for k in range(len(out)):
        q = quat_multiply(out[k, 3:], quat_from_rotation_vector(rng.normal(0.0, POSE_NOISE[1], 3)))
        out[k, 3:] = q / np.linalg.norm(q)
    return out


def make_jittered_log(params: InertialParameters, n: int, seed: int = 0, rel: float = 0.1) -> RobotLog:
    """As :func:`make_log` on the time stamps ``(k + j_k) h``, ``j_k`` Gaussian of std ``rel``
    clipped at ±0.3 (each row's wrench and disturbance held until the next stamp)."""
    from freeflyer_env.dynamics import RigidBodyModel, initial_state, integrate_interval
    from freeflyer_env.state import pose_from_state, twist_from_state

    rng = np.random.default_rng(seed)
    t = (np.arange(n) + np.clip(rng.normal(0.0, rel, n), -0.3, 0.3)) * H
    t -= t[0]
    W = paper_excitation(n, H, params)
    D = rng.normal(0.0, paper_noise(H).acceleration, (n, 6))
    model = RigidBodyModel.from_params(params)
    X = [initial_state()]
    for k in range(n - 1):
        X.append(integrate_interval(X[-1], model, W[k], t[k + 1] - t[k], D[k]))
    S = np.array(X)
    noisy_W = W + rng.normal(0.0, paper_noise(H).wrench, W.shape)
    return RobotLog(t, pose_from_state(S), noisy_W, twist_from_state(S), H)


def time_updates(
    log: RobotLog,
    method: str,
    force_clarabel: bool = False,
    keep_qr: bool = False,
    check_between: bool = False,
    **kwargs: object,
):
    """Time ``est.update`` per sample.  Every result is checked for physical consistency (λ_min of
    P(π) by ``eigvalsh``) after the run, or, with ``check_between``, right after each update: that
    untimed work between updates evicts the update's code and data from the CPU caches, like the
    other work of a control loop would."""
    est = OnlineEstimator(method, H, sdp_solver="clarabel" if force_clarabel else "auto", **kwargs)
    twists = log.twists if method == "fd" else None
    times = np.empty(log.n_samples)
    cpu = np.empty(log.n_samples)
    active = 0
    qr_states = []
    results = []
    clock = time.perf_counter_ns
    cpu_clock = time.thread_time_ns
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no rejected steps or gaps expected on these data
        for k in range(log.n_samples):
            tw = None if twists is None else twists[k]
            c0, t0 = cpu_clock(), clock()
            res = est.update(log.t[k], log.poses[k], log.wrenches[k], tw)
            times[k] = clock() - t0
            cpu[k] = cpu_clock() - c0
            active += res.constraint_active
            results.append(res)
            if check_between:
                assert res.pi is None or res.physically_consistent
            if keep_qr and k >= SKIP and res.constraint_active:
                qr_states.append(est.fit_factors())
    assert all(r.pi is None or r.physically_consistent for r in results)
    stats = est.solver_stats
    sdp_us = stats.time_s / max(stats.n_solves, 1) * 1e6
    by = stats.solved_by
    return times[SKIP:] * 1e-3, active, res, qr_states, (sdp_us, by, cpu[SKIP:] * 1e-3)


def cvxpy_reference(qr_states, solver: str, n_solves: int):
    import cvxpy as cp

    R = cp.Parameter((10, 10))
    z = cp.Parameter(10)
    x = cp.Variable(10)
    jxx, jyy, jzz, jxy, jxz, jyz, hx, hy, hz, m = (x[i] for i in range(10))
    half = 0.5 * (jxx + jyy + jzz)
    P = cp.bmat(
        [
            [half - jxx, -jxy, -jxz, hx],
            [-jxy, half - jyy, -jyz, hy],
            [-jxz, -jyz, half - jzz, hz],
            [hx, hy, hz, m],
        ]
    )
    prob = cp.Problem(cp.Minimize(cp.norm(R @ x - z)), [0.5 * (P + P.T) >> CONSISTENCY_EPS * np.eye(4)])
    idx = np.linspace(0, len(qr_states) - 1, n_solves).astype(int)
    times = []
    opts = {"eps": 1e-9} if solver == "SCS" else {}
    for i in idx:
        R.value, z.value = qr_states[i]
        t0 = time.perf_counter()
        prob.solve(solver=solver, **opts)
        times.append(time.perf_counter() - t0)
    return np.array(times) * 1e6


def fmt(name: str, t_us: np.ndarray, extra: str = "") -> str:
    return (
        f"{name:52s} median {np.median(t_us):8.1f} us   p90 {np.percentile(t_us, 90):8.1f}   "
        f"p99 {np.percentile(t_us, 99):8.1f}   max {t_us.max():9.1f}  (n={t_us.size}) {extra}"
    )


def fmt_cpu(cpu_us: np.ndarray) -> str:
    return (
        f"{'    same run, thread CPU time (no preemption)':52s} median {np.median(cpu_us):8.1f} us   "
        f"p90 {np.percentile(cpu_us, 90):8.1f}   p99 {np.percentile(cpu_us, 99):8.1f}   "
        f"max {cpu_us.max():9.1f}"
    )


#: The cases of the old-against-new comparison: (name, log, method, SDP via clarabel, options).
COMPARE_CASES = [
    ("(a) LS consistent, dqvi4", "a", "dqvi4", False, {}),
    ("(a) LS consistent, dqvi", "a", "dqvi", False, {}),
    ("(a) LS consistent, fd", "a", "fd", False, {}),
    ("(c) dqvi4, detect_changes=True", "a", "dqvi4", False, {"detect_changes": True}),
    ("(d) dqvi4, smooth=13", "a", "dqvi4", False, {"smooth": 13}),
    ("(b) constraint active, dqvi4", "b", "dqvi4", False, {}),
    ("(b) constraint active, dqvi", "b", "dqvi", False, {}),
    ("(b') constraint active, dqvi4, clarabel", "b", "dqvi4", True, {}),
    # the docking agent's estimator (freeflyer_env.docking_runs.make_docking_agent) on noisy poses:
    # smooth="auto" decides a window after its first samples and replays them through the smoother
    (
        "(f) docking options, noisy poses, auto",
        "n",
        "dqvi4",
        False,
        {"detect_changes": True, "consistency": "lazy", "keep_rows": True, "prior": PAPER_MAIN},
    ),
]


def _worker(logs_path: str) -> None:
    """One run of the comparison cases with the ``adaptive`` on ``sys.path``: prints a JSON dict
    {case: median thread CPU time per update [us]}.  Uses only the API common to old and new."""
    from adaptive.estimator import OnlineEstimator as Estimator

    data = np.load(logs_path)
    out = {}
    for name, key, method, clarabel, kwargs in COMPARE_CASES:
        t, poses, wrenches, twists = (data[f"{key}_{f}"] for f in ("t", "poses", "wrenches", "twists"))
        if clarabel:
            try:
                est = Estimator(method, H, sdp_solver="clarabel", **kwargs)
            except TypeError:  # the pre-refactor estimator: its private benchmark hook
                est = Estimator(method, H, **kwargs)
                est._sdp.force_clarabel = True
        else:
            try:
                est = Estimator(method, H, **kwargs)
            except TypeError:  # an old estimator without these options: the case is not timed
                out[name] = float("nan")
                continue
        cpu = np.empty(len(t))
        clock = time.thread_time_ns
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for k in range(len(t)):
                tw = twists[k] if method == "fd" else None
                c0 = clock()
                est.update(t[k], poses[k], wrenches[k], tw)
                cpu[k] = clock() - c0
        out[name] = float(np.median(cpu[SKIP:])) * 1e-3
    print(json.dumps(out))


def paired_ratio(old: np.ndarray, new: np.ndarray) -> float:
    """Median over the rounds of ``new_r / old_r``: the two runs of a round are adjacent in time, so a
    load that drifts over the minutes of a comparison cancels in each ratio (the ratio of the two
    medians mixes runs from different minutes)."""
    return float(np.median(np.asarray(new) / np.asarray(old)))


def compare(old_root: str, steps: int, repeats: int, backend: str | None = None) -> None:
    """Old against new in alternating subprocesses (module doc).  ``backend``: the new side's
    ``FREEFLYER_BACKEND`` (the old side's is then ``numpy``; an old checkout without backends
    ignores it), e.g. ``--compare . --backend numba`` for the numpy path against the compiled one
    in one checkout; None: both sides inherit the environment."""
    new_root = str(Path(__file__).resolve().parents[1])
    old_root = str(Path(old_root).resolve())
    n = steps + SKIP
    with tempfile.TemporaryDirectory() as tmp:
        logs_path = os.path.join(tmp, "logs.npz")
        arrays = {}
        for key, params in (("a", PAPER_MAIN), ("b", INCONSISTENT)):
            log = make_log(params, n)
            arrays.update({f"{key}_t": log.t, f"{key}_poses": log.poses, f"{key}_wrenches": log.wrenches})
            arrays[f"{key}_twists"] = log.twists
        arrays.update({f"n_{f}": arrays[f"a_{f}"] for f in ("t", "wrenches", "twists")})
        arrays["n_poses"] = noisy_poses(arrays["a_poses"])
        np.savez(logs_path, **arrays)
        runs: dict[str, dict[str, list[float]]] = {"old": {}, "new": {}}
        for r in range(repeats):
            order = ("old", "new") if r % 2 == 0 else ("new", "old")
            for side in order:
                root = old_root if side == "old" else new_root
                env = dict(os.environ, PYTHONPATH=root)
                if backend is not None:
                    env[BACKEND_ENV_VAR] = backend if side == "new" else "numpy"
                cmd = [sys.executable, __file__, "--worker", logs_path]
                res = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True, check=True)
                for name, us in json.loads(res.stdout.strip().splitlines()[-1]).items():
                    runs[side].setdefault(name, []).append(us)
    sides = "" if backend is None else f" (backends: old numpy, new {backend})"
    print(
        f"old {old_root} against new {new_root}{sides}: {steps} timed updates per run, {repeats} runs "
        f"each, alternating; thread CPU time per update, median over runs of each run's median [us]; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"{'case':42s} {'old':>8s} {'new':>8s} {'new/old':>8s} {'paired':>7s}   {'old IQR':>15s}   "
        f"{'new IQR':>15s}"
    )
    for name, *_ in COMPARE_CASES:
        a, b = np.array(runs["old"][name]), np.array(runs["new"][name])
        qa, qb = np.percentile(a, [25, 75]), np.percentile(b, [25, 75])
        print(
            f"{name:42s} {np.median(a):8.1f} {np.median(b):8.1f} {np.median(b) / np.median(a):8.3f} "
            f"{paired_ratio(a, b):7.3f}   {qa[0]:6.1f} – {qa[1]:6.1f}   {qb[0]:6.1f} – {qb[1]:6.1f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2400)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ref-solves", type=int, default=100)
    ap.add_argument("--compare", metavar="PATH", help="checkout of the old commit to compare against")
    ap.add_argument("--only", metavar="TEXT", help="cases whose name contains one of these (comma-separated)")
    ap.add_argument(
        "--backend",
        choices=("numba", "numpy"),
        help="the estimator backend (docs/estimation.md#the-compiled-path; default: FREEFLYER_BACKEND or "
        "auto); with --compare: the new side's, the old side's numpy",
    )
    ap.add_argument("--worker", metavar="LOGS", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.backend and not args.compare:
        os.environ[BACKEND_ENV_VAR] = args.backend
    if args.worker:
        _worker(args.worker)
        return
    if args.compare:
        compare(args.compare, args.steps, max(args.repeats, 7), args.backend)
        return
    n = args.steps + SKIP
    a6 = np.ones(6)
    unit = min(timeit.repeat(lambda: np.add(a6, a6), number=20000, repeat=5)) / 20000 * 1e6
    print(
        f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, one small numpy call "
        f"(np.add on (6,)) = {unit:.2f} us; estimator backend {resolve_backend('auto')}"
    )
    log_a = make_log(PAPER_MAIN, n)
    log_b = make_log(INCONSISTENT, n)
    log_e = make_jittered_log(PAPER_MAIN, n)
    print(
        f"OnlineEstimator per-update latency, {args.steps} timed updates per run, the median of "
        f"{args.repeats} interleaved runs"
    )
    medians: dict[str, float] = {}
    qr_states = None
    cases = [
        ("(a) LS consistent, dqvi4 (default)", log_a, "dqvi4", False, {}),
        ("(a') as (a), other work between updates", log_a, "dqvi4", False, {"check_between": True}),
        ("(e) as (a) dqvi4, 10 % timing jitter", log_e, "dqvi4", False, {}),
        ("(a) LS consistent, dqvi", log_a, "dqvi", False, {}),
        ("(e) as (a) dqvi, 10 % timing jitter", log_e, "dqvi", False, {}),
        ("(a) LS consistent, fd", log_a, "fd", False, {}),
        ("(e) as (a) fd, 10 % timing jitter", log_e, "fd", False, {}),
        ("(c) as (a) dqvi4, detect_changes=True", log_a, "dqvi4", False, {"detect_changes": True}),
        ("(d) as (a) dqvi4, smooth=13", log_a, "dqvi4", False, {"smooth": 13}),
        ("(b) constraint active, dqvi4", log_b, "dqvi4", False, {}),
        ("(b) constraint active, dqvi", log_b, "dqvi", False, {}),
        ("(b') constraint active, dqvi4, SDP via clarabel", log_b, "dqvi4", True, {}),
    ]
    if args.only:
        cases = [c for c in cases if any(part in c[0] for part in args.only.split(","))]
    # Interleaved repeats: every case once per round, so that the load of the shared machine falls
    # on all cases alike; per case the run with the median per-run median is printed, and the
    # irregular/uniform ratios are medians of the per-round ratios of thread CPU medians.
    kw_of = {name: dict(kwargs) for name, _, _, _, kwargs in cases}
    between = {name: kw_of[name].pop("check_between", False) for name in kw_of}
    runs: dict[str, list] = {name: [] for name, *_ in cases}
    for r in range(args.repeats):
        for name, log, method, force, _ in cases:
            keep = qr_states is None and r == 0 and name.startswith("(b)")
            t_us, active, res, states, sdp_us = time_updates(
                log, method, force, keep, between[name], **kw_of[name]
            )
            if states:
                qr_states = states
            runs[name].append((t_us, active, res, sdp_us))
    cpu_medians: dict[str, list[float]] = {}
    for name, *_ in cases:
        order = sorted(runs[name], key=lambda run: float(np.median(run[0])))
        t_us, active, res, sdp_us = order[len(order) // 2]
        medians[name] = float(np.median(t_us))
        cpu_medians[name] = [float(np.median(run[3][2])) for run in runs[name]]
        extra = f"constraint active {active}/{n}"
        if active:
            extra += f", mean time in the SDP call {sdp_us[0]:.0f} us, solved by {sdp_us[1]}"
        print(fmt(name, t_us, extra))
        print(fmt_cpu(sdp_us[2]))
    pairs = [
        ("(e) as (a) dqvi4, 10 % timing jitter", "(a) LS consistent, dqvi4 (default)"),
        ("(e) as (a) dqvi, 10 % timing jitter", "(a) LS consistent, dqvi"),
        ("(e) as (a) fd, 10 % timing jitter", "(a) LS consistent, fd"),
    ]
    if any(e in medians and u in medians for e, u in pairs):
        print(
            f"\nirregular against uniform steps (thread CPU time per update; median over {args.repeats} "
            "interleaved rounds of the ratio of the two runs' medians in each round):"
        )
        for e, u in pairs:
            if e in medians and u in medians:
                ratios = [a / b for a, b in zip(cpu_medians[e], cpu_medians[u], strict=True)]
                print(
                    f"  {e:42s} / {u:36s} = {float(np.median(ratios)):6.3f}  "
                    f"(uniform {float(np.median(cpu_medians[u])):5.1f} us, irregular "
                    f"{float(np.median(cpu_medians[e])):5.1f} us; rounds {min(ratios):.3f}-{max(ratios):.3f})"
                )
    if args.only:
        return
    assert qr_states, "case (b) produced no active-constraint steps"
    for solver in ("CLARABEL", "SCS"):
        try:
            t_ref = cvxpy_reference(qr_states, solver, args.ref_solves)
        except Exception as exc:  # pragma: no cover - reference only
            print(f"cvxpy/{solver}: unavailable ({exc})")
            continue
        name = f"(ref) cvxpy+Parameters/{solver}, one solve"
        medians[name] = float(np.median(t_ref))
        print(fmt(name, t_ref))
    print("\nratios (median cvxpy solve / median estimator update):")
    for ref in [k for k in medians if k.startswith("(ref)")]:
        for case in (
            "(a) LS consistent, dqvi4 (default)",
            "(b) constraint active, dqvi4",
            "(b') constraint active, dqvi4, SDP via clarabel",
        ):
            print(f"  {ref:42s} / {case:48s} = {medians[ref] / medians[case]:7.1f}x")
    print("\ntargets: median <= 60 us in (a), <= 300 us in (b), p99 <= 1 ms")


if __name__ == "__main__":
    main()
