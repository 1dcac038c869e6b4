"""Adaptive docking benchmark: four controllers on seeded FreeFlyerDocking-v0 episodes.

Every episode draws a robot (below) and the env draws its start pose, pick-up point and payload
(mass 0.3–1.5× the robot's, CoM 0.1–0.4 m from B, box edges 0.1–0.4 m; the env defaults).  The
same episode (same robot, seed, payload) is flown by each controller:

* ``oracle``: the tracking controller with the true parameters (the post-grasp truth is swapped
  in at the grasp);
* ``nominal``: the pre-grasp model, no adaptation;
* ``adaptive-dqvi4``: online DQVI4 estimator → controller (change detection if the estimator has
  it, else forgetting + a fit-residual gate; the table's caption says which);
* ``adaptive-fd``: the same with the FD-forward estimator (measured twists).

All fly the same plan in an episode (``freeflyer_env.docking_plan.plan_docking_trajectory``):
approach, capture, a 4 s identification manoeuvre (±0.02 rad, ±1 cm), then, while the DQVI4
agent's estimate fails its precision gate, one designed 8 s identification stage (D-optimal within
the plan's limits, docs/docking.md#identification-stage), transfer, final approach.  The stage
depends on the estimator, so ``adaptive-dqvi4`` flies first and the other controllers fly its
recorded plan (docs/docking.md#fairness); ``--identification fixed`` drops the stage.  Noise-free sensors
and actuators (the env defaults), or with ``--noise`` the levels of :data:`NOISE` (env arguments):

* pose sensor: white, 1 mm per position axis and 0.1° per attitude axis (``position_noise_std``,
  ``attitude_noise_std``; a localization filter's level, issue 4);
* twist sensor: white, 2 mm/s and 0.2°/s per axis: the pose noise over a ~0.5 s filter time constant
  (what the same filter's velocity output would carry; raw differencing of the poses at h = 0.05 s
  would give ≈ 28 mm/s, 2.8°/s);
* actuation: white wrench noise of std 1e-3/√h (≈ 4.5 mN, mNm at h = 0.05 s) on every commanded
  component, and an unmeasured held acceleration disturbance of std 1e-5/√h: the paper's levels,
  ``adaptive.signals.paper_noise`` (docs/experiments.md#noise-model; as in ``bench_changes.py``).

The estimators keep their defaults (DQVI4: ``smooth="auto"``, which decides on a smoothing window
after its first 10 s of data and returns the prior until then; FD: the measured, noisy twists).
With noisy poses the inertia is the hard part (its angular accelerations are small against the
pose noise differentiated twice) while mass and CoM are usually determined: the agent's partial
adoption (``AdaptiveTrackingAgent(partial_adoption=...)``) takes those; the README reports what
``--noise`` and ``--contact-switch`` measure.

Columns: success rate; RMS position / attitude tracking error after the grasp (mean over episodes;
error = measured pose vs the reference at the same step); the same over the transfer phase (from
the end of the identification manoeuvre to the stand-off point: the largest accelerations); the
final docking errors (mean; over all episodes); Δv = Σ|F_cmd| Δt / m_true [m/s] (mean); and
closed-loop steps/s (median over episodes; env + trajectory + estimator + controller + recording,
single process), per second of process CPU time (robust when other jobs share the machine) and
per wall-clock second.  Ratio rows: per-episode ``adaptive / oracle`` post-grasp RMS position error.

    python benchmarks/bench_docking.py                 # 50 episodes (~1-2 min)
    python benchmarks/bench_docking.py --episodes 8    # quick check
    python benchmarks/bench_docking.py --noise         # the same with sensor and actuation noise
    python benchmarks/bench_docking.py --noise --contact-switch   # the grasp declared, not detected
    python benchmarks/bench_docking.py --no-change-detection   # ablation: forgetting + residual gate
    python benchmarks/bench_docking.py --noise --identification fixed   # ablation: no designed stage
    python benchmarks/bench_docking.py --sensors imu   # the realistic sensors: IMU + correlated poses
    python benchmarks/bench_docking.py --sensors imu --gyro-fusion off   # ablation: gyro not used
    python benchmarks/bench_docking.py --sensors white-imu   # the --noise sensors plus the IMU
    python benchmarks/bench_docking.py --noise --control-law pd   # the original tracking law

Every controller flies the same tracking law, ``--control-law`` (docs/control.md#the-benchmarks-laws):
``robust`` (the default) has the gains of ``adaptive.control.robust_tracking_gains`` for the env's
pose noise and control interval (2 rad/s in position, 1 rad/s in attitude here, noisy or not);
``pd`` is the original law (1 rad/s in both, the library's default), ``robust-pid`` adds integral
action.  The ratios compare models under one law.

``--sensors white`` is ``--noise``.  ``--sensors imu`` (docs/sensors.md): the same actuation noise
and twist sensor, the pose error a Gauss–Markov process of the same stationary std (1 mm, 0.1°)
with the correlation time of that twist sensor's filter (0.5 s) instead of white, and an IMU of
Astrobee's class (``ImuModel.astrobee_class``, two samples per control step) whose gyro the
adaptive agents fuse with the pose attitude (``--gyro-fusion off``: they ignore it).  With
``imu`` the adaptive agents also declare the pose error (stds and τ) to their estimators, as a
localization filter reports its covariance, and ``smooth="auto"`` decides its window from that
model (docs/sensors.md#declared-noise-model); ``--smooth`` overrides the window.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
import warnings

import numpy as np

from adaptive.control import CONTROL_LAWS
from adaptive.dualquat import quat_to_rotation_matrix
from adaptive.inertia import InertialParameters
from adaptive.signals import paper_noise
from freeflyer_env.docking_runs import DOCKING_CONTROLLERS, run_docking_episode
from freeflyer_env.envs.docking import FreeFlyerDockingEnv
from freeflyer_env.imu import ImuModel, PoseErrorModel


def random_robot(rng: np.random.Generator) -> InertialParameters:
    """A random free-flyer: mass U(3, 12) kg, CoM offset |r| U(0, 0.1) m (random direction),
    inertia about the CoM of a solid box with edges U(0.3, 0.8) m, principal axes randomly turned."""
    mass = rng.uniform(3.0, 12.0)
    direction = rng.standard_normal(3)
    com = rng.uniform(0.0, 0.1) * direction / np.linalg.norm(direction)
    a, b, c = rng.uniform(0.3, 0.8, 3)
    J_principal = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    q = rng.standard_normal(4)
    R = quat_to_rotation_matrix(q / np.linalg.norm(q))
    return InertialParameters.from_com_inertia(mass, com, R @ J_principal @ R.T)


H = 0.05
#: The controller whose recorded plan (with its identification stages) the others fly.
PLAN_MAKER = "adaptive-dqvi4"
#: A diagnostic controller (with :data:`PLAN_MAKER` in the run): the oracle, told the truth after
#: the grasp only when the plan maker's model took the payload on
#: (:func:`payload_adoption_time`; docs/docking.md#the-noise-free-ratio).
LATE_ORACLE = "oracle-late"


def payload_adoption_time(episode) -> float:
    """Time [s] from which ``episode``'s controller model carries the payload: the first step after
    the grasp whose model mass is nearer the true mass after the grasp than the one before it
    (inf if none)."""
    if episode.t_grasp is None:
        return math.inf
    k0 = int(np.searchsorted(episode.t, episode.t_grasp - 1e-9))
    if k0 == 0 or k0 >= len(episode.t):
        return math.inf
    m_before, m_after = episode.true_mass[k0 - 1], episode.true_mass[k0]
    model = episode.model_mass[k0:]
    hits = np.flatnonzero(np.abs(model - m_after) < np.abs(model - m_before))
    return float(episode.t[k0 + hits[0]]) if hits.size else math.inf
#: ``--noise``: sensor and actuation noise of the env (see the module docstring).
NOISE: dict[str, float] = {
    "position_noise_std": 1e-3,
    "attitude_noise_std": math.radians(0.1),
    "linear_velocity_noise_std": 2e-3,
    "angular_velocity_noise_std": math.radians(0.2),
    "torque_noise_std": paper_noise(H).wrench,
    "force_noise_std": paper_noise(H).wrench,
    "angular_accel_disturbance_std": paper_noise(H).acceleration,
    "linear_accel_disturbance_std": paper_noise(H).acceleration,
}

#: ``--sensors imu``: the realistic sensors (module docstring): the white pose noise of
#: :data:`NOISE` replaced by a Gauss–Markov error of the same std, plus an IMU.
POSE_CORRELATION_TIME = 0.5
IMU_SENSORS: dict[str, object] = {
    **{k: v for k, v in NOISE.items() if k not in ("position_noise_std", "attitude_noise_std")},
    "pose_error": PoseErrorModel(
        NOISE["position_noise_std"], NOISE["attitude_noise_std"], POSE_CORRELATION_TIME
    ),
    "imu": ImuModel.astrobee_class(samples_per_step=2),
}
#: ``--sensors white-imu``: the white sensors of :data:`NOISE` plus the same IMU (the fusion on
#: white poses, where the estimator's noise model holds).
WHITE_IMU_SENSORS: dict[str, object] = {**NOISE, "imu": IMU_SENSORS["imu"]}


def run(
    n_episodes: int,
    controllers: tuple[str, ...],
    first_seed: int,
    detect_changes: bool = True,
    env_options: dict[str, object] | None = None,
    contact_switch: bool = False,
    identification: str = "designed",
    gyro_fusion: bool = True,
    estimator_options: dict[str, object] | None = None,
    control_law: str = "robust",
) -> dict[str, list]:
    results: dict[str, list] = {c: [] for c in controllers}
    # fairness: the adaptive DQVI4 agent flies first and decides its identification stages; every
    # other controller then flies its recorded plan in that episode
    order = sorted(controllers, key=lambda c: c != PLAN_MAKER)
    if LATE_ORACLE in controllers and PLAN_MAKER not in controllers:
        raise ValueError(f"controllers: {LATE_ORACLE} needs {PLAN_MAKER} in the same run")
    for i in range(n_episodes):
        seed = first_seed + i
        robot = random_robot(np.random.default_rng([2026, seed]))
        plan = None
        truth_at = None
        for c in order:
            env = FreeFlyerDockingEnv(robot=robot, control_dt=H, **(env_options or {}))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # rejected-step warnings are counted by the estimator
                episode = run_docking_episode(
                    env,
                    "oracle" if c == LATE_ORACLE else c,
                    seed=seed,
                    detect_changes=detect_changes,
                    contact_switch=contact_switch,
                    plan=plan,
                    identification=identification,
                    gyro_fusion=gyro_fusion,
                    estimator_options=estimator_options,
                    control_law=control_law,
                    oracle_truth_at=truth_at if c == LATE_ORACLE else None,
                )
                if c == LATE_ORACLE:
                    episode.controller = LATE_ORACLE
                if c == PLAN_MAKER:
                    plan = episode.plan
                    truth_at = payload_adoption_time(episode)
                if contact_switch and c.startswith("adaptive") and "contact switch" not in episode.adaptation:
                    episode.adaptation += " + contact switch"
                results[c].append(episode)
    return {c: results[c] for c in controllers}


def _fmt(x: float, scale: float = 1.0, digits: int = 2) -> str:
    return "–" if not math.isfinite(x) else f"{x * scale:.{digits}f}"


def table(results: dict[str, list]) -> str:
    lines = [
        "| controller | success | RMS pos after grasp [mm] | RMS att after grasp [°] | RMS pos transfer [mm] "
        "| final pos err [mm] | final att err [°] | final speed [mm/s] | Δv [m/s] "
        "| steps/s (CPU) | steps/s (wall) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c, eps in results.items():
        pg = np.array([e.rms_after(e.t_grasp) for e in eps])
        tr = np.array([e.rms_after(e.plan.t_excitation[1], e.plan.t_standoff) for e in eps])
        succ = np.mean([e.success for e in eps])
        lines.append(
            f"| {c} | {100 * succ:.0f} % ({sum(e.success for e in eps)}/{len(eps)}) "
            f"| {_fmt(np.nanmean(pg[:, 0]), 1e3)} | {_fmt(np.nanmean(pg[:, 1]), 180 / math.pi, 3)} "
            f"| {_fmt(np.nanmean(tr[:, 0]), 1e3)} "
            f"| {_fmt(np.mean([e.final_position_error for e in eps]), 1e3)} "
            f"| {_fmt(np.mean([e.final_attitude_error for e in eps]), 180 / math.pi, 3)} "
            f"| {_fmt(np.mean([e.final_speed for e in eps]), 1e3, 1)} "
            f"| {_fmt(np.mean([e.delta_v for e in eps]), 1.0, 3)} "
            f"| {np.median([e.steps_per_cpu_second for e in eps]):.0f} "
            f"| {np.median([e.steps_per_second for e in eps]):.0f} |"
        )
    return "\n".join(lines)


def ratios(results: dict[str, list]) -> list[str]:
    if "oracle" not in results:
        return []
    oracle = results["oracle"]
    out = []
    for c, eps in results.items():
        if c == "oracle":
            continue
        for label, window in (("after grasp", lambda e: (e.t_grasp,)), ("transfer", None)):
            r = []
            for e, o in zip(eps, oracle, strict=True):
                if window is None:
                    a = e.rms_after(e.plan.t_excitation[1], e.plan.t_standoff)[0]
                    b = o.rms_after(o.plan.t_excitation[1], o.plan.t_standoff)[0]
                else:
                    a, b = e.rms_after(*window(e))[0], o.rms_after(*window(o))[0]
                r.append(a / b if b > 0 else math.nan)
            r = np.array(r)
            mean_ratio = np.nanmean([e.rms_after(e.t_grasp)[0] for e in eps]) / np.nanmean(
                [o.rms_after(o.t_grasp)[0] for o in oracle]
            )
            extra = f"; ratio of the means {mean_ratio:.2f}" if window is not None else ""
            out.append(
                f"- {c} / oracle, RMS position {label}: median {np.nanmedian(r):.2f}, "
                f"90th percentile {np.nanpercentile(r, 90):.2f}, max {np.nanmax(r):.2f}{extra}"
            )
    if LATE_ORACLE in results and PLAN_MAKER in results:
        r = np.array(
            [
                e.rms_after(e.t_grasp)[0] / o.rms_after(o.t_grasp)[0]
                for e, o in zip(results[PLAN_MAKER], results[LATE_ORACLE], strict=True)
            ]
        )
        out.append(
            f"- {PLAN_MAKER} / {LATE_ORACLE} (the truth from when the adaptive agent's model took the "
            f"payload on), RMS position after grasp: median {np.nanmedian(r):.2f}, "
            f"90th percentile {np.nanpercentile(r, 90):.2f}, max {np.nanmax(r):.2f}"
        )
    return out


def _smooth_options(smooth: str) -> dict[str, object] | None:
    """``--smooth``: None (the estimator's default) or its ``smooth`` option."""
    if smooth == "auto":
        return None
    return {"smooth": smooth if smooth == "none" else int(smooth)}


def _sensor_caption(sensors: str | None, gyro_fusion: str) -> str:
    if sensors is None:
        return "noise-free"
    text = "noise: " + ", ".join(f"{k}={v:.3g}" for k, v in NOISE.items())
    if sensors == "imu":
        text += (
            f"; sensors imu: Gauss-Markov pose error (tau {POSE_CORRELATION_TIME:g} s) instead of white, "
            f"IMU astrobee-class x2/step, gyro fusion {gyro_fusion}"
        )
    elif sensors == "white-imu":
        text += f"; sensors white-imu: plus an IMU astrobee-class x2/step, gyro fusion {gyro_fusion}"
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--episodes", type=int, default=50, help="seeded episodes per controller (default 50)"
    )
    parser.add_argument("--first-seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument(
        "--controllers",
        default=",".join(DOCKING_CONTROLLERS),
        help=f"comma-separated subset of {','.join(DOCKING_CONTROLLERS)}; also {LATE_ORACLE} (a diagnostic, "
        f"with {PLAN_MAKER}: the oracle told the truth only when the adaptive agent's model took the payload "
        "on)",
    )
    parser.add_argument(
        "--no-change-detection",
        action="store_true",
        help="ablation: adaptive controllers with forgetting + a fit-residual gate, no change detection",
    )
    parser.add_argument(
        "--contact-switch",
        action="store_true",
        help="the adaptive controllers tell their estimator of the grasp from the gripper's contact switch "
        "(the observation's holding flag) instead of waiting for its change detection",
    )
    parser.add_argument(
        "--noise",
        action="store_true",
        help="sensor (pose 1 mm / 0.1 deg, twist 2 mm/s / 0.2 deg/s) and actuation noise (section 7 levels)",
    )
    parser.add_argument(
        "--identification",
        choices=("designed", "fixed"),
        default="designed",
        help="designed (default): after the first manoeuvre, a D-optimal identification stage while "
        "the estimate does not pass the precision gate (docs/docking.md#identification-stage); "
        "fixed: the first manoeuvre only",
    )
    parser.add_argument(
        "--sensors",
        choices=("white", "imu", "white-imu"),
        default=None,
        help="white: the --noise sensors; imu: Gauss-Markov pose error (1 mm / 0.1 deg, 0.5 s) and an "
        "IMU of Astrobee's class, the same actuation noise (docs/sensors.md); white-imu: the --noise "
        "sensors plus that IMU",
    )
    parser.add_argument(
        "--gyro-fusion",
        choices=("on", "off"),
        default="on",
        help="with --sensors imu: the adaptive agents fuse the gyro with the pose attitude (default on)",
    )
    parser.add_argument(
        "--smooth",
        default="auto",
        help="the adaptive agents' estimator pose smoothing: auto (default), none or an odd window",
    )
    parser.add_argument(
        "--control-law",
        choices=CONTROL_LAWS,
        default="robust",
        help="the tracking controller's law, flown by every controller: robust (default; gains from the "
        "pose noise and the control interval), pd (the original law) or robust-pid "
        "(docs/control.md#the-benchmarks-laws)",
    )
    args = parser.parse_args(argv)
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    bad = [c for c in controllers if c not in (*DOCKING_CONTROLLERS, LATE_ORACLE)]
    if bad or not controllers:
        parser.error(f"--controllers: unknown {bad}; expected a subset of {','.join(DOCKING_CONTROLLERS)}")
    if LATE_ORACLE in controllers and PLAN_MAKER not in controllers:
        parser.error(f"--controllers: {LATE_ORACLE} needs {PLAN_MAKER} in the same run")
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    started = time.perf_counter()
    sensors = args.sensors or ("white" if args.noise else None)
    env_options: dict[str, object] | None = {
        "white": NOISE,
        "imu": IMU_SENSORS,
        "white-imu": WHITE_IMU_SENSORS,
        None: None,
    }[sensors]
    results = run(
        args.episodes,
        controllers,
        args.first_seed,
        not args.no_change_detection,
        env_options,
        args.contact_switch,
        args.identification,
        args.gyro_fusion == "on",
        _smooth_options(args.smooth),
        args.control_law,
    )
    elapsed = time.perf_counter() - started
    adaptations = sorted({e.adaptation for eps in results.values() for e in eps if e.adaptation != "none"})
    print(
        f"FreeFlyerDocking-v0, {args.episodes} seeded episodes (seeds {args.first_seed}.."
        f"{args.first_seed + args.episodes - 1}), random robots and payloads, "
        f"{_sensor_caption(sensors, args.gyro_fusion)}; "
        f"{'' if args.smooth == 'auto' else f'estimator smooth={args.smooth}; '}"
        f"control law {args.control_law}; "
        f"adaptation: {'; '.join(adaptations) or 'n/a'}\n"
    )
    print(table(results))
    print()
    for line in ratios(results):
        print(line)
    fails = [(c, e.seed, e.outcome) for c, eps in results.items() for e in eps if not e.success]
    if fails:
        print("\nunsuccessful episodes (controller, seed, outcome): " + ", ".join(map(str, fails)))
    print(
        f"\n{sum(len(v) for v in results.values())} episodes in {elapsed:.1f} s on "
        f"{platform.processor() or platform.machine()} (Python {platform.python_version()})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
