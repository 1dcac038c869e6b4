"""Real-robot timing defects: accuracy against the uniform log, per-update latency, bag read speed.

Every log is the main parameter set flying the paper's multisine (adaptive.signals.paper_excitation,
docs/experiments.md#excitation) for ``--duration`` seconds at h = 0.05 s from a start twist drawn
per seed, with exact poses, simulated at its own stamps by freeflyer_env.timed.simulate_at (each
command held from its stamp until the next).  Timing defects (docs/contracts.md#robot-logs):

* ``uniform``: one row per control step (the reference);
* ``jitter 10%``: a jittered control loop: rows at ``(k + j_k) h``, ``j_k ~ N(0, 0.1²)`` clipped at
  ±0.3, the command switching at the row's stamp;
* ``async h/2``: commands on the grid, poses half a step later (separate streams);
* ``async h/2 + jitter``: the pose stream of ``async h/2`` also jittered by 10 % (as
  freeflyer_env.wrappers.RecordRobotLog's ``jitter`` does);
* ``lost 2% + outage``: ``async h/2`` with 2 % of the poses lost and no pose for 0.5 s;
* ``jitter + lost 2%``: ``async h/2 + jitter`` with 2 % of the poses lost (the two together: a
  lost pose next to jittered ones gives steps of very different lengths);
* ``missing rows``: ``uniform`` with 2 % of the rows (pose and command) lost;
* ``flipped q``: ``uniform`` with the quaternion of a random half of the rows negated;
* ``torque about c0``: ``uniform`` written as an Astrobee ROS 1 bag with the torque about a
  configured CoM (``/mob/inertia``) and read back with adaptive.bags.read_bag (needs the ``ros``
  extra); the row ``(read as about B)`` ignores the configuration, to show the bias it removes.

Table 1: the docs/experiments.md#error-metrics group errors (inertia / CoM / mass) of
adaptive.estimator.estimate_from_log's final estimate, median over ``--seeds`` seeds, for
``dqvi`` (variable-step DQVI) and ``dqvi4`` (the CLI's default: Richardson on uniform logs,
step-ratio rows elsewhere), and the ratio of each median to the uniform log's DQVI median (worst
group; the issue's goal is <= 1.5 for DQVI).  ``smooth="none"`` (the poses are exact).

A probe line under it: the ``jitter + lost 2%`` log's variable-step DQVI rows by batch least squares,
with all rows unweighted, with the residual-variance weights (adaptive.row_weights.batch_row_weights,
docs/irregular.md#row-weights; the online estimator weights its rows the same way) and, for
comparison, unweighted without the rows whose two steps differ by more than a factor 1.5.

Table 2: fly, log, estimate: one FreeFlyer-v0 episode per seed (random start, the same excitation
through the env's actuator limits) recorded at once by stacked freeflyer_env.wrappers.RecordRobotLog
wrappers in each format and timing defect, read back from the files (adaptive.logs.read_log_csv,
adaptive.bags.read_bag) and estimated as in Table 1, against the episode's uniform CSV.

Table 3: per-update latency (thread CPU time per pose sample, the median call of a run; for
asynchronous streams the add_pose call plus the add_command calls since the previous pose; ``async,
same stamps`` is the uniform log through that API, the cost of the API without irregular steps),
median [min–max] over ``--repeats`` interleaved runs, uniform next to irregular in the same run.

Table 4: bag read throughput: adaptive.bags.read_bag of a ROS 1 bag and ROS 2 sqlite3 / MCAP bags
(62.5 Hz poses and commands, like Astrobee), messages per second of wall time, median of the
repeats.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_real_logs.py [--quick] [--seeds 5] [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from adaptive.estimator import OnlineEstimator, estimate_from_log
from adaptive.inertia import group_errors
from adaptive.logs import RobotLog, validate_log_arrays
from adaptive.results import DuplicateSampleWarning, GapWarning
from adaptive.robots import PAPER_MAIN
from adaptive.signals import (
    PAPER_AMPLITUDES,
    PAPER_FREQUENCIES_HZ,
    PAPER_PHASES_RAD,
    paper_excitation,
    sinusoid_wrenches,
)
from freeflyer_env.state import pose_from_state, state_from_pose_twist
from freeflyer_env.timed import simulate_at

H = 0.05
METHODS = ("dqvi", "dqvi4")
GROUPS = ("inertia", "com", "mass")
#: The configured CoM of the ``torque about c0`` case [m] (body axes, from B).
CONFIGURED_COM = np.array([0.03, -0.02, 0.04])


# ---------------------------------------------------------------------------------- the logs
def _start_state(rng: np.random.Generator) -> np.ndarray:
    """At the origin, identity attitude, a start twist uniform in ±0.05 rad/s, m/s per axis."""
    return state_from_pose_twist([0.0, 0, 0, 1, 0, 0, 0], rng.uniform(-0.05, 0.05, 6))


def _jittered(n: int, rel: float, rng: np.random.Generator, offset: float = 0.0) -> np.ndarray:
    j = np.clip(rng.normal(0.0, rel, n), -0.3, 0.3) if rel else np.zeros(n)
    return (np.arange(n) + offset + j) * H


def _sync(x0: np.ndarray, t: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return t, pose_from_state(simulate_at(PAPER_MAIN, x0, t, W, t)), W


def _async_log(
    x0: np.ndarray,
    n: int,
    keep: Callable[[np.ndarray], np.ndarray] | None = None,
    jitter: tuple[float, np.random.Generator] | None = None,
) -> RobotLog:
    command_t = np.arange(n) * H
    W = paper_excitation(n, H)
    pose_t = (np.arange(n) + 0.5) * H if jitter is None else _jittered(n, jitter[0], jitter[1], 0.5)
    if keep is not None:
        pose_t = pose_t[keep(pose_t)]
    P = pose_from_state(simulate_at(PAPER_MAIN, x0, command_t, W, pose_t, t_start=0.0))
    return validate_log_arrays(pose_t, P, None, command_t=command_t, command_wrenches=W)


def make_logs(seed: int, duration: float, tmp: Path | None) -> dict[str, RobotLog]:
    """The logs of every timing case for one seed (``tmp`` None: no bag cases)."""
    rng = np.random.default_rng(seed)
    x0 = _start_state(rng)
    n = round(duration / H) + 1
    t = np.arange(n) * H
    W = paper_excitation(n, H)
    t, P, W = _sync(x0, t, W)
    logs = {"uniform": validate_log_arrays(t, P, W)}
    tj = _jittered(n, 0.1, rng)
    logs["jitter 10%"] = validate_log_arrays(
        *_sync(x0, tj, sinusoid_wrenches(tj, PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD))
    )
    logs["async h/2"] = _async_log(x0, n)
    logs["async h/2 + jitter"] = _async_log(x0, n, jitter=(0.1, rng))

    def lost(pose_t: np.ndarray) -> np.ndarray:
        keep = rng.random(pose_t.shape[0]) >= 0.02
        mid = 0.4 * pose_t[-1]
        keep &= ~((pose_t > mid) & (pose_t < mid + 0.5))
        keep[0] = keep[-1] = True
        return keep

    logs["lost 2% + outage"] = _async_log(x0, n, lost)

    def lost_only(pose_t: np.ndarray) -> np.ndarray:
        keep = rng.random(pose_t.shape[0]) >= 0.02
        keep[0] = keep[-1] = True
        return keep

    logs["jitter + lost 2%"] = _async_log(x0, n, lost_only, jitter=(0.1, rng))
    rows = np.ones(n, dtype=bool)
    rows[rng.choice(np.arange(5, n - 5), size=n // 50, replace=False)] = False
    logs["missing rows"] = validate_log_arrays(t[rows], P[rows], W[rows])
    Pf = P.copy()
    Pf[rng.random(n) < 0.5, 3:] *= -1.0
    logs["flipped q"] = validate_log_arrays(t, Pf, W)
    if tmp is not None:
        from adaptive.bags import read_bag, write_bag

        bag = tmp / f"c0_{seed}.bag"
        write_bag(bag, logs["uniform"], configured_com=CONFIGURED_COM, mass=PAPER_MAIN.mass)
        logs["torque about c0"] = read_bag(bag)
        logs["(read as about B)"] = read_bag(bag, torque_about="B")
    return logs


def _errors(log: RobotLog, method: str) -> np.ndarray:
    run = estimate_from_log(log, method, smooth="none")
    e = group_errors(run.final.params, PAPER_MAIN)
    return np.array([e[g] for g in GROUPS])


def accuracy_table(seeds: int, duration: float, bags: bool) -> None:
    errs: dict[str, dict[str, list[np.ndarray]]] = {}
    probe: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]] = []
    with tempfile.TemporaryDirectory() as d:
        for seed in range(seeds):
            for case, log in make_logs(seed, duration, Path(d) if bags else None).items():
                for m in METHODS:
                    errs.setdefault(case, {}).setdefault(m, []).append(_errors(log, m))
                if case == PROBE_CASE:
                    probe.append(_ratio_probe(log))
    med = {c: {m: np.median(np.array(v), axis=0) for m, v in by.items()} for c, by in errs.items()}
    print(
        f"\naccuracy: main set, {duration:g} s, h = {H} s, paper excitation, exact poses; group errors "
        f"(median of {seeds} seeds)"
    )
    _print_accuracy(med)
    all_rows, weighted, kept = (np.median(np.array([p[i] for p in probe]), axis=0) for i in range(3))
    share = 100.0 * float(np.median([p[3] for p in probe]))
    ref = med["uniform"]["dqvi"]
    print(
        f"probe, {PROBE_CASE}, DQVI batch LS (adaptive.irregular): all rows {_fmt(all_rows)} "
        f"({np.max(all_rows / ref):.3f} of uniform DQVI); weighted rows {_fmt(weighted)} "
        f"({np.max(weighted / ref):.3f}); without the {share:.1f} % of rows whose step ratio h1/h0 is "
        f"outside [2/3, 3/2]: {_fmt(kept)} ({np.max(kept / ref):.3f})"
    )


#: The case of the step-ratio probe under the accuracy table.
PROBE_CASE = "jitter + lost 2%"


def _fmt(e: np.ndarray) -> str:
    return " ".join(f"{x:8.2e}" for x in e)


def _ratio_probe(log: RobotLog) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Group errors of the batch LS of the variable-step DQVI rows: all rows unweighted, all rows
    with the residual-variance weights, and unweighted without the rows whose two steps differ by
    more than a factor 1.5 (their first-order term in h1 − h0 is large); and the share of rows
    left out."""
    from adaptive.inertia import InertialParameters
    from adaptive.irregular import dqvi_regressor_irregular
    from adaptive.row_weights import batch_row_weights

    rows = dqvi_regressor_irregular(log.t, log.poses, log.command_t, log.command_wrenches)
    dt = np.diff(log.t)
    k = rows.nodes
    even = np.abs(np.log(dt[k] / dt[k - 1])) <= np.log(1.5)
    w, _ = batch_row_weights(rows.H, rows.T, (dt[k] - dt[k - 1]) / log.h)
    out = []
    for mask, wk in ((slice(None), np.ones(len(k))), (slice(None), w), (even, np.ones(int(even.sum())))):
        A = (rows.H[mask] * wk[:, None, None]).reshape(-1, 10)
        b = (rows.T[mask] * wk[:, None]).reshape(-1)
        e = group_errors(InertialParameters.from_pi(np.linalg.lstsq(A, b, rcond=None)[0]), PAPER_MAIN)
        out.append(np.array([e[g] for g in GROUPS]))
    return out[0], out[1], out[2], float(1.0 - even.mean())


def _print_accuracy(med: dict[str, dict[str, np.ndarray]]) -> None:
    """The table of median group errors with the ratios to the uniform log: ``/u`` the worst group
    over the uniform log's same method, ``/uD`` over the uniform log's DQVI."""
    ref = med["uniform"]
    head = " ".join(f"{g:>8}" for g in GROUPS)
    print(f"{'case':<22}| {'DQVI ' + head:>31} {'/u':>6} | {'DQVI4 ' + head:>32} {'/u':>6} {'/uD':>6}")
    for case, by in med.items():
        d, d4 = by["dqvi"], by["dqvi4"]
        print(
            f"{case:<22}|      {' '.join(f'{x:8.2e}' for x in d)} {np.max(d / ref['dqvi']):6.3f} |       "
            f"{' '.join(f'{x:8.2e}' for x in d4)} {np.max(d4 / ref['dqvi4']):6.2f} "
            f"{np.max(d4 / ref['dqvi']):6.3f}"
        )


# ---------------------------------------------------------------------------------- fly, log, estimate
def fly_logs(seed: int, duration: float, tmp: Path, bags: bool) -> dict[str, RobotLog]:
    """One episode recorded by stacked RecordRobotLog wrappers, read back from the files."""
    import gymnasium as gym

    import freeflyer_env  # noqa: F401  (registers the envs)
    from adaptive.logs import read_log_csv
    from freeflyer_env.wrappers import RecordRobotLog

    n = round(duration / H)
    mid = 0.4 * n * H
    env = gym.make("FreeFlyer-v0", max_position_error=float("inf"), max_episode_steps=n)
    files: dict[str, tuple[Path, dict]] = {
        "uniform": (tmp / f"u{seed}.csv", {}),
        "merged CSV jitter 10%": (tmp / f"j{seed}.csv", {"fmt": "merged-csv", "jitter": 0.1}),
        "CSV 2% missing rows": (tmp / f"m{seed}.csv", {"drop": 0.02}),
    }
    if bags:
        files["ROS 2 jitter+lost+out"] = (
            tmp / f"r2_{seed}",
            {"fmt": "ros2", "jitter": 0.1, "drop": 0.02, "outages": [(mid, mid + 0.5)]},
        )
        files["ROS 1 latency h/2, c0"] = (tmp / f"r1_{seed}.bag", {"fmt": "ros1", "latency": 0.5 * H})
    wrapped: gym.Env = env
    for path, kw in files.values():
        wrapped = RecordRobotLog(wrapped, path, seed=seed, **kw)
    wrapped.reset(seed=seed)
    W = paper_excitation(n, H)
    limits = env.unwrapped.actuators.limits
    for k in range(n):
        wrapped.step(W[k] / limits)
    out = {}
    for case, (path, kw) in files.items():
        if kw.get("fmt") in ("ros1", "ros2"):
            from adaptive.bags import read_bag

            out[case] = read_bag(path)
        else:
            out[case] = read_log_csv(path)
    return out


def fly_table(seeds: int, duration: float, bags: bool) -> None:
    errs: dict[str, dict[str, list[np.ndarray]]] = {}
    with tempfile.TemporaryDirectory() as d:
        for seed in range(seeds):
            for case, log in fly_logs(seed, duration, Path(d), bags).items():
                for m in METHODS:
                    errs.setdefault(case, {}).setdefault(m, []).append(_errors(log, m))
    med = {c: {m: np.median(np.array(v), axis=0) for m, v in by.items()} for c, by in errs.items()}
    print(
        f"\nfly, log, estimate: FreeFlyer-v0 (main set), {duration:g} s episodes recorded by RecordRobotLog, "
        f"read back from the files (median of {seeds} seeds)"
    )
    _print_accuracy(med)


# ---------------------------------------------------------------------------------- latency
def _time_stream(log: RobotLog, method: str) -> float:
    """Median thread CPU time [µs] per pose sample of one run of ``log`` through a new estimator."""
    est = OnlineEstimator(method, log.h, smooth="none")
    clock = time.thread_time_ns
    costs = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GapWarning)
        warnings.simplefilter("ignore", DuplicateSampleWarning)
        if log.command_t is None:
            for k in range(log.n_samples):
                c0 = clock()
                est.update(log.t[k], log.poses[k], log.wrenches[k])
                costs.append(clock() - c0)
        else:
            assert log.command_wrenches is not None
            ct, cw = log.command_t, log.command_wrenches
            i = 0
            for k in range(log.n_samples):
                tk = log.t[k]
                c0 = clock()
                while i < ct.shape[0] and ct[i] <= tk:
                    est.add_command(ct[i], cw[i])
                    i += 1
                est.add_pose(tk, log.poses[k])
                costs.append(clock() - c0)
    return statistics.median(costs) * 1e-3


def latency_table(repeats: int, duration: float) -> None:
    logs = make_logs(0, duration, None)
    u = logs["uniform"]  # the same rows through the asynchronous API (its cost without irregular steps)
    logs["async, same stamps"] = validate_log_arrays(
        u.t, u.poses, None, command_t=u.t, command_wrenches=u.wrenches
    )
    cases = ("uniform", "jitter 10%", "async, same stamps", "async h/2")
    for case in cases:  # warm-up (imports, caches)
        _time_stream(logs[case], "dqvi")
    runs: dict[tuple[str, str], list[float]] = {}
    for _ in range(repeats):
        for m in METHODS:
            for case in cases:
                runs.setdefault((m, case), []).append(_time_stream(logs[case], m))
    print(
        f"\nper-update latency: thread CPU µs per pose sample (median call of a run), median "
        f"[min-max] of {repeats} interleaved runs, {duration:g} s logs"
    )
    for m in METHODS:
        base = statistics.median(runs[(m, "uniform")])
        for case in cases:
            v = runs[(m, case)]
            med = statistics.median(v)
            print(
                f"  {m:<6} {case:<19} {med:7.1f} µs [{min(v):6.1f}-{max(v):6.1f}]  "
                f"x{med / base:5.2f} of uniform"
            )


# ---------------------------------------------------------------------------------- bag reading
def _throughput_log(duration: float) -> RobotLog:
    """An asynchronous log at Astrobee's 62.5 Hz (poses offset by half a period); values only
    need to be valid (unit quaternions), not dynamic."""
    n = round(duration * 62.5)
    t = np.arange(n) / 62.5
    a = 0.1 * t
    poses = np.column_stack([0.01 * t, np.zeros(n), np.zeros(n), np.cos(a / 2), np.sin(a / 2), 0 * t, 0 * t])
    return validate_log_arrays(
        t + 0.008, poses, None, command_t=t, command_wrenches=np.tile(PAPER_AMPLITUDES, (n, 1))
    )


def bag_table(repeats: int, duration: float) -> None:
    from adaptive.bags import read_bag, write_bag

    log = _throughput_log(duration)
    n_msgs = 2 * log.n_samples
    print(f"\nbag read throughput: read_bag of {n_msgs} messages (pose + command at 62.5 Hz, {duration:g} s)")
    with tempfile.TemporaryDirectory() as d:
        for storage, name in (("ros1", "x.bag"), ("sqlite3", "x_sqlite"), ("mcap", "x_mcap")):
            path = Path(d) / name
            if storage == "ros1":
                write_bag(path, log, storage=storage, configured_com=CONFIGURED_COM)
            else:
                write_bag(
                    path,
                    log,
                    storage=storage,
                    pose_topic="/pose",
                    pose_type="geometry_msgs/msg/PoseStamped",
                    wrench_topic="/wrench",
                    wrench_type="geometry_msgs/msg/WrenchStamped",
                )
            read_bag(path)  # warm-up
            walls = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                back = read_bag(path)
                walls.append(time.perf_counter() - t0)
            assert back.n_samples == log.n_samples
            med = statistics.median(walls)
            label = "ROS 1 (Astrobee, c0)" if storage == "ros1" else f"ROS 2 {storage}"
            print(
                f"  {label:<22} {n_msgs / med:10,.0f} msg/s  (median {med * 1e3:.1f} ms, "
                f"[{min(walls) * 1e3:.1f}-{max(walls) * 1e3:.1f}] of {repeats})"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small run (< 1 min): fewer repeats, shorter logs")
    ap.add_argument("--seeds", type=int, default=None, help="seeds of the accuracy table (default 5 / 10)")
    ap.add_argument("--repeats", type=int, default=None, help="timing repeats (default 3 / 7)")
    ap.add_argument("--duration", type=float, default=30.0, help="log length [s] of the accuracy table")
    args = ap.parse_args()
    seeds = args.seeds or (5 if args.quick else 10)
    repeats = args.repeats or (3 if args.quick else 7)
    if seeds < 1 or repeats < 1 or not args.duration > 1.0:
        ap.error("--seeds, --repeats: expected >= 1; --duration: expected > 1 s")
    try:
        import rosbags  # noqa: F401

        bags = True
    except ImportError:
        bags = False
        print("rosbags not installed (pip install 'freeflyer[ros]'): no bag cases, no bag throughput")
    accuracy_table(seeds, args.duration, bags)
    fly_table(seeds, args.duration, bags)
    latency_table(repeats, 10.0 if args.quick else args.duration)
    if bags:
        bag_table(repeats, 20.0 if args.quick else 120.0)


if __name__ == "__main__":
    main()
