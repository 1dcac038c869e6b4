"""Closed-loop docking episodes: the reference controllers of the docking benchmark.

:func:`run_docking_episode` flies one ``FreeFlyerDocking-v0`` episode with one of
:data:`DOCKING_CONTROLLERS` (an oracle and a nominal fixed-model controller, and the adaptive
agents with the DQVI4 or FD online estimator) along the plan of
:mod:`freeflyer_env.docking_plan`, and records it as a :class:`DockingEpisode`.  The benchmark
(``benchmarks/bench_docking.py``), the demo (``examples/adaptive_docking.py``) and the tests use it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.adaptive_control import AdaptiveTrackingAgent, make_estimator
from adaptive.control import CONTROL_LAWS, SE3TrackingController, TrackingGains, robust_tracking_gains
from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters
from adaptive.results import BETTER_MODEL_LEVEL
from freeflyer_env.docking_plan import DockingPlan, design_identification_stage, plan_docking_trajectory
from freeflyer_env.envs.docking import (
    OBS_HOLDING,
    OBS_PICKUP,
    OBS_PORT,
    OBS_POSE,
    OBS_TWIST,
    FreeFlyerDockingEnv,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "DOCKING_CONTROLLERS",
    "DockingEpisode",
    "configure_gyro",
    "control_law_gains",
    "declare_pose_noise",
    "feed_gyro",
    "make_docking_agent",
    "payload_guess",
    "plan_for_observation",
    "pose_noise_model",
    "run_docking_episode",
]

#: The controllers of the docking benchmark (see :func:`run_docking_episode`).
DOCKING_CONTROLLERS: tuple[str, ...] = ("oracle", "nominal", "adaptive-dqvi4", "adaptive-fd")


@dataclass
class DockingEpisode:
    """Record of one closed-loop docking episode (:func:`run_docking_episode`).

    Time series (one entry per control step, at the time the wrench was chosen): ``t`` [s],
    ``position_error`` (|p_meas − p_ref| [m]) and ``attitude_error`` ([rad]) w.r.t. the agent's
    reference, ``p_I`` (measured positions, (N, 3)), ``model_mass`` / ``model_com_B`` (what the
    controller believed, [kg] / [m] (N, 3)), ``true_mass`` / ``true_com_B``.
    """

    controller: str
    seed: int | None
    adaptation: str
    outcome: str
    success: bool
    t_grasp: float | None
    t_end: float
    final_position_error: float
    final_attitude_error: float
    final_speed: float
    delta_v: float
    steps: int
    wall_time: float
    cpu_time: float
    plan: DockingPlan
    t: FloatArray = field(repr=False)
    position_error: FloatArray = field(repr=False)
    attitude_error: FloatArray = field(repr=False)
    p_I: FloatArray = field(repr=False)
    model_mass: FloatArray = field(repr=False)
    model_com_B: FloatArray = field(repr=False)
    true_mass: FloatArray = field(repr=False)
    true_com_B: FloatArray = field(repr=False)

    @property
    def steps_per_second(self) -> float:
        """Closed-loop steps per wall-clock second (env + trajectory + estimator + controller)."""
        return self.steps / self.wall_time if self.wall_time > 0 else math.inf

    @property
    def steps_per_cpu_second(self) -> float:
        """Closed-loop steps per second of process CPU time (robust on a shared machine)."""
        return self.steps / self.cpu_time if self.cpu_time > 0 else math.inf

    def rms_after(self, t_from: float | None, t_to: float = math.inf) -> tuple[float, float]:
        """RMS (position [m], attitude [rad]) tracking error over ``t_from < t ≤ t_to``
        (NaN if empty or ``t_from`` is None)."""
        if t_from is None:
            return math.nan, math.nan
        m = (self.t > t_from) & (self.t <= t_to)
        if not m.any():
            return math.nan, math.nan
        return (
            float(np.sqrt(np.mean(self.position_error[m] ** 2))),
            float(np.sqrt(np.mean(self.attitude_error[m] ** 2))),
        )


def payload_guess(env: FreeFlyerDockingEnv) -> InertialParameters:
    """The body the designed identification stage is planned for: the robot holding a point-mass
    payload at the top of the task's declared ranges (``payload_mass_ratio[1]`` times the robot's
    mass, ``payload_offset_range[1]`` from B along the body x axis, the docking face), so that the
    design's wrench check holds for the heaviest, farthest payload the task declares."""
    robot = env.robot
    mass = env.payload_mass_ratio[1] * robot.mass
    r = np.array([env.payload_offset_range[1], 0.0, 0.0])
    J = mass * (r @ r * np.eye(3) - np.outer(r, r))
    return InertialParameters(
        robot.mass + mass, (robot.first_moment_B + mass * r) / (robot.mass + mass), robot.inertia_B + J
    )


def plan_for_observation(env: FreeFlyerDockingEnv, obs: FloatArray, **plan_kwargs: Any) -> DockingPlan:
    """The episode's reference, :func:`~freeflyer_env.docking_plan.plan_docking_trajectory` from
    the first observation (start pose, pick-up point, port pose) and the env's port normal."""
    return plan_docking_trajectory(
        obs[OBS_POSE], obs[OBS_PICKUP], obs[OBS_PORT], approach_normal_I=env.port_normal_I, **plan_kwargs
    )


#: The relative model error the ``"robust"`` laws are sized for: twice the adaptive agent's
#: precision gate on mass and CoM (relative std 0.05), i.e. an adopted estimate at its gate's 2σ.
ROBUST_MODEL_ERROR = 0.1
#: The plan's acceleration limits (:func:`~freeflyer_env.docking_plan.plan_docking_trajectory`'s
#: defaults, which the transfer and the designed stage reach) [m/s², rad/s²].
PLAN_MAX_ACCEL, PLAN_MAX_ANGULAR_ACCEL = 0.05, 0.08


def control_law_gains(env: FreeFlyerDockingEnv, control_law: str) -> TrackingGains:
    """The gains of one of :data:`~adaptive.control.CONTROL_LAWS` for ``env``: ``"pd"`` the
    defaults; ``"robust"`` / ``"robust-pid"``
    :func:`~adaptive.control.robust_tracking_gains` for :data:`ROBUST_MODEL_ERROR`, the plan's
    acceleration limits, the env's pose noise (:func:`pose_noise_model`) and control interval
    (docs/control.md#the-benchmarks-laws)."""
    if control_law not in CONTROL_LAWS:
        raise ValueError(f"control_law: expected one of {', '.join(CONTROL_LAWS)}, got {control_law!r}")
    if control_law == "pd":
        return TrackingGains()
    sigma_p, sigma_theta, _tau = pose_noise_model(env)
    return robust_tracking_gains(
        ROBUST_MODEL_ERROR,
        PLAN_MAX_ACCEL,
        PLAN_MAX_ANGULAR_ACCEL,
        sigma_p,
        sigma_theta,
        env.control_dt,
        integral_fraction=0.25 if control_law == "robust-pid" else 0.0,
    )


def make_docking_agent(
    env: FreeFlyerDockingEnv,
    plan: DockingPlan,
    controller: str,
    *,
    detect_changes: bool = True,
    estimator_options: Mapping[str, Any] | None = None,
    declared_changes_only: bool = False,
    control_law: str = "pd",
    better_than_model: float | None = BETTER_MODEL_LEVEL,
    reference_instruments: bool = True,
) -> AdaptiveTrackingAgent:
    """The agent of one benchmark controller, tracking ``plan`` (:func:`plan_for_observation`).

    ``"oracle"`` and ``"nominal"``: fixed-model tracking controllers (the oracle's model is replaced
    by the truth by :func:`run_docking_episode`); ``"adaptive-dqvi4"`` / ``"adaptive-fd"``: the
    :class:`~adaptive.adaptive_control.AdaptiveTrackingAgent` with an online estimator
    (:func:`~adaptive.adaptive_control.make_estimator`: the estimator's change detection;
    ``detect_changes=False``: forgetting + the agent's fit-residual gate; ``estimator_options`` go
    to the :class:`~adaptive.estimator.OnlineEstimator`; the agent's defaults otherwise, among them
    the precision gate with partial adoption of mass and CoM).  All start from the robot's nominal
    model; the agent's ``adaptation`` says how it handles changes.  ``declared_changes_only``
    (the contact switch tells the agent of every grasp): no change detection, whose false alarms
    would only restart the fit, and partial adoption on (the declared change keeps fits from
    spanning the grasp; DQVI4 only, as without the switch).  ``control_law``: the tracking
    controller's gains, a key of
    :data:`~adaptive.control.CONTROL_LAWS` (docs/control.md#the-benchmarks-laws); every controller
    of an episode should fly the same law, so that a comparison compares models, not laws.
    """
    if controller not in DOCKING_CONTROLLERS:
        raise ValueError(f"controller: expected one of {', '.join(DOCKING_CONTROLLERS)}, got {controller!r}")
    limits = env.actuators.limits
    ctrl = SE3TrackingController(
        env.robot,
        control_law_gains(env, control_law),
        torque_limit_B=limits[:3],
        force_limit_B=limits[3:],
        control_dt=env.control_dt,
    )
    if controller in ("oracle", "nominal"):
        return AdaptiveTrackingAgent(ctrl, plan.trajectory, adaptation="none")
    # the agent reads the consistent estimate only when its gate would adopt one in full
    options = {"consistency": "lazy", **dict(estimator_options or {})}
    method = controller.split("-", 1)[1]
    # the reference-instrumented mass and CoM (docs/docking.md#reference-instruments) read the
    # estimator's kept rows; only for DQVI4 (the instrument is the reference's DQVI4 rows)
    reference_instruments = reference_instruments and method == "dqvi4"
    if reference_instruments:
        options["keep_rows"] = True
    if declared_changes_only:
        est = OnlineEstimator(method, env.control_dt, prior=env.robot, **options)
        return AdaptiveTrackingAgent(
            ctrl,
            plan.trajectory,
            est,
            # DQVI4 only: FD fits on noisy measured twists are biased with small standard errors
            # (the agent's partial_adoption docstring), and their mass and CoM mislead the controller
            partial_adoption=method == "dqvi4",
            adaptation="declared changes (contact switch)",
            better_than_model=better_than_model,
            reference_instruments=reference_instruments,
        )
    choice = make_estimator(method, env.control_dt, env.robot, detect_changes=detect_changes, **options)
    return AdaptiveTrackingAgent(
        ctrl,
        plan.trajectory,
        choice.estimator,
        max_residual_rms=choice.max_residual_rms,
        adaptation=choice.description,
        better_than_model=better_than_model,
        reference_instruments=reference_instruments,
    )


def pose_noise_model(env: FreeFlyerDockingEnv) -> tuple[float, float, float | None]:
    """What the robot's localization reports of its error: ``(σ_p [m], σ_θ [rad], τ [s] or None)``
    per axis.  A Gauss–Markov error (``env.pose_error``) with its correlation time τ; otherwise the
    white sensor noise (τ None).  (With both, the Gauss–Markov model with the two stds combined.)"""
    white = env.sensor_noise
    gm = env.pose_error
    if gm is None or not gm.enabled:
        return white.position_std, white.attitude_std, None
    return (
        math.hypot(white.position_std, gm.position_std),
        math.hypot(white.attitude_std, gm.attitude_std),
        gm.correlation_time,
    )


def configure_gyro(env: FreeFlyerDockingEnv, estimator: OnlineEstimator | None) -> bool:
    """Give ``estimator`` the env's gyro model (:meth:`~adaptive.estimator.OnlineEstimator.set_gyro_model`:
    the IMU's gyro densities and turn-on bias, the pose attitude's std); False (nothing done)
    without an estimator, an IMU or pose attitude noise (exact attitudes need no fusion)."""
    imu = env.imu
    sigma_p, sigma, tau = pose_noise_model(env)
    if estimator is None or imu is None or sigma == 0.0:
        return False
    estimator.set_gyro_model(
        imu.gyro_noise_density,
        sigma,
        gyro_bias_random_walk=imu.gyro_bias_random_walk,
        initial_bias_std=imu.gyro_bias_std,
        correlation_time=tau,
    )
    if sigma_p > 0.0:
        estimator.set_accel_model(
            imu.accel_noise_density,
            sigma_p,
            accel_bias_random_walk=imu.accel_bias_random_walk,
            initial_bias_std=imu.accel_bias_std,
            mounting_point_B=imu.mounting_point_B,
            correlation_time=tau,
        )
    return True


def declare_pose_noise(env: FreeFlyerDockingEnv, estimator: OnlineEstimator | None) -> bool:
    """Declare the env's correlated pose error to ``estimator``
    (:meth:`~adaptive.estimator.OnlineEstimator.set_pose_noise_model` with :func:`pose_noise_model`),
    as a robot's localization filter reports its covariance and time constant; ``smooth="auto"``
    then decides its window from it (docs/sensors.md#declared-noise-model).  False (nothing done)
    without an estimator or without a Gauss–Markov pose error (white poses: the rule's own estimate
    holds, and the fixed-seed runs stay as they were)."""
    gm = env.pose_error
    if estimator is None or gm is None or not gm.enabled:
        return False
    estimator.set_pose_noise_model(*pose_noise_model(env))
    return True


def feed_gyro(estimator: OnlineEstimator, imu_info: Mapping[str, FloatArray]) -> None:
    """The gyro samples of one step (``info["imu"]``) into the estimator, in time order."""
    for t, omega, f in zip(imu_info["t"].tolist(), imu_info["gyro_B"], imu_info["accel_B"], strict=True):
        estimator.add_gyro(t, omega, f)


def run_docking_episode(
    env: FreeFlyerDockingEnv,
    controller: str = "adaptive-dqvi4",
    seed: int | None = None,
    *,
    max_time: float | None = None,
    on_step: Callable[[FreeFlyerDockingEnv, AdaptiveTrackingAgent, FloatArray, dict[str, Any]], None]
    | None = None,
    detect_changes: bool = True,
    estimator_options: Mapping[str, Any] | None = None,
    contact_switch: bool = False,
    plan: DockingPlan | None = None,
    identification: str = "designed",
    max_identification_stages: int = 1,
    gyro_fusion: bool = True,
    control_law: str = "pd",
    oracle_truth_at: float | None = None,
    **plan_kwargs: Any,
) -> DockingEpisode:
    """One closed-loop episode of ``env`` (an unwrapped :class:`FreeFlyerDockingEnv`) with one of
    :data:`DOCKING_CONTROLLERS`; returns a :class:`DockingEpisode`.

    Each step: the agent maps the *observed* pose and twist to a body wrench (the estimator sees
    the commanded wrench and the observed pose only), the wrench is normalised by the actuator
    limits into the action, the env steps.  The oracle alone is told the truth: its model is set
    to ``info["params"]`` at reset and after every event.  Runs until the episode terminates or
    ``max_time`` (default: the env's TimeLimit, 60 s at 0.05 s, i.e. 1200 steps).  ``on_step(env,
    agent, obs, info)`` is called after every step (e.g. to grab frames).

    Δv (fuel) is ``Σ_k |F_cmd,k| Δt / m_k`` [m/s] with the commanded force and the true mass at
    step k (the velocity change the thrusters could impart; torques not counted).

    ``contact_switch``: the adaptive agents read the observation's ``holding`` flag (the gripper's
    contact switch) and, when it changes, tell the estimator of a change at that step's time
    (:meth:`~adaptive.adaptive_control.AdaptiveTrackingAgent.notify_change`, a grasp or a
    release) instead of waiting for its change detection to find it; their estimators then have
    no change detection (``make_docking_agent(declared_changes_only=True)``).

    The plan (docs/docking.md#identification-stage): by default an adaptive agent flies, after the
    first identification manoeuvre, up to ``max_identification_stages`` designed stages
    (:func:`~freeflyer_env.docking_plan.design_identification_stage` for the robot with
    :func:`payload_guess`), each only if its estimate does not yet pass its precision gate
    (:meth:`~adaptive.adaptive_control.AdaptiveTrackingAgent.identified`) when the previous
    manoeuvre ends; ``identification="fixed"`` flies the first manoeuvre only (as fixed-model
    controllers do).  ``plan``: fly this recorded plan instead (``DockingEpisode.plan`` of
    another controller in the same episode: the fairness rule of the benchmark, so that
    controllers are compared on one plan).  ``plan_kwargs`` go to
    :func:`~freeflyer_env.docking_plan.plan_docking_trajectory`.

    ``gyro_fusion`` (with an env that has an IMU and noisy pose attitudes): the adaptive agents
    feed the gyro samples of ``info["imu"]`` to their estimator (:func:`configure_gyro`), which
    fuses them with the pose attitude (docs/sensors.md#attitude-fusion); the controller still
    sees the observation.  With a Gauss–Markov pose error (``env.pose_error``) the adaptive agents
    declare it to their estimator (:func:`declare_pose_noise`), fused or not.

    ``control_law``: the tracking controller's law (:func:`make_docking_agent`).

    ``oracle_truth_at`` (the oracle only; a diagnostic): the truth after an event reaches the
    oracle's model at this time [s] rather than right after the event, when that is later; until
    then the oracle keeps the true model of before the event.  The benchmark's ``oracle-late``
    sets it to the time the adaptive agent's model took the payload on, which separates the
    timing of the adoption from the quality of the estimate (docs/docking.md#the-noise-free-ratio).
    """
    if identification not in ("designed", "fixed"):
        raise ValueError(f"identification: expected 'designed' or 'fixed', got {identification!r}")
    if oracle_truth_at is not None:
        if controller != "oracle":
            raise ValueError(f"oracle_truth_at: only for the 'oracle' controller, got {controller!r}")
        if isinstance(oracle_truth_at, bool) or not (
            isinstance(oracle_truth_at, int | float) and oracle_truth_at >= 0  # inf: never
        ):
            raise ValueError(
                f"oracle_truth_at: expected a time >= 0 [s] (or inf) or None, got {oracle_truth_at!r}"
            )
    late_truth: InertialParameters | None = None  # the truth the oracle_truth_at delay holds back
    if plan is not None and not isinstance(plan, DockingPlan):
        raise ValueError(f"plan: expected a DockingPlan or None, got {type(plan).__name__}")
    if isinstance(max_identification_stages, bool) or not (
        isinstance(max_identification_stages, int) and max_identification_stages >= 0
    ):
        raise ValueError(
            f"max_identification_stages: expected an integer >= 0, got {max_identification_stages!r}"
        )
    obs, info = env.reset(seed=seed)
    obs0 = obs.copy()
    if plan is None:
        plan = plan_for_observation(env, obs, **plan_kwargs)
        staged = controller.startswith("adaptive") and identification == "designed"
        staged = staged and max_identification_stages > 0
    else:
        staged = False
    agent = make_docking_agent(
        env,
        plan,
        controller,
        detect_changes=detect_changes,
        estimator_options=estimator_options,
        declared_changes_only=contact_switch,
        control_law=control_law,
    )
    if controller.startswith("adaptive"):
        declare_pose_noise(env, agent.estimator)
    fusing = gyro_fusion and controller.startswith("adaptive") and configure_gyro(env, agent.estimator)
    stages: list[tuple[float, float, float]] = list(plan.excitation_stages)
    if staged:
        stage, _design = design_identification_stage(
            plan.pickup_pose_I, payload_guess(env), env.actuators.limits
        )
        decide_at = plan.t_excitation[1]
    if controller == "oracle":
        agent.set_model(InertialParameters.from_pi(info["params"]))
    inv_limits = 1.0 / env.actuators.limits
    dt = env.control_dt
    horizon = 1200 * 0.05 if max_time is None else float(max_time)
    n_max = round(horizon / dt)
    # logs: preallocated rows, filled in the loop (cheap), reduced after it
    poses = np.empty((n_max, 7))
    refs = np.empty((n_max, 7))
    forces = np.empty((n_max, 3))
    ctrl = agent.controller
    model_changes: list[tuple[int, float, FloatArray]] = [(0, *ctrl.model_mass_com())]
    model_version = ctrl.model_version
    truth_changes: list[tuple[int, float, FloatArray]] = [(0, env.params.mass, env.params.com_B)]
    t_grasp = None
    started = time.perf_counter()
    cpu_started = time.process_time()
    k = 0
    while k < n_max:
        if staged and k * dt >= decide_at - 1e-9 * dt:  # the end of an identification manoeuvre
            if agent.identified():
                staged = False
            else:
                stages.append(stage)
                plan = plan_for_observation(env, obs0, excitation_stages=tuple(stages), **plan_kwargs)
                agent.trajectory = plan.trajectory  # the same reference up to now
                decide_at = plan.t_excitation[1]
                staged = len(stages) < max_identification_stages
        if late_truth is not None and k * dt >= oracle_truth_at - 1e-9 * dt:
            agent.set_model(late_truth)
            late_truth = None
        wrench = agent.act(k * dt, obs[OBS_POSE], obs[OBS_TWIST])
        poses[k] = obs[OBS_POSE]
        refs[k] = agent.last_reference.pose_I
        forces[k] = wrench[3:]
        if ctrl.model_version != model_version:
            model_version = ctrl.model_version
            model_changes.append((k, *ctrl.model_mass_com()))
        holding_before = obs[OBS_HOLDING]
        obs, _, terminated, _, info = env.step(wrench * inv_limits)
        k += 1
        if fusing:
            feed_gyro(agent.estimator, info["imu"])
        if contact_switch and obs[OBS_HOLDING] != holding_before and controller.startswith("adaptive"):
            agent.notify_change(float(info["time"]), "grasp" if obs[OBS_HOLDING] else "release")
        if info["event"] is not None:
            truth_changes.append((k, env.params.mass, env.params.com_B))
            if t_grasp is None and info["event"]["kind"] == "grasp":
                t_grasp = float(info["time"])
            if controller == "oracle":
                truth = InertialParameters.from_pi(info["params"])
                if oracle_truth_at is not None and k * dt < oracle_truth_at - 1e-9 * dt:
                    late_truth = truth
                else:
                    agent.set_model(truth)
        if on_step is not None:
            on_step(env, agent, obs, info)
        if terminated:
            break
    wall = time.perf_counter() - started
    cpu = time.process_time() - cpu_started

    def timeline(changes: list[tuple[int, float, FloatArray]]) -> tuple[FloatArray, FloatArray]:
        mass, com = np.empty(k), np.empty((k, 3))
        for (k0, m, c), (k1, *_) in zip(changes, [*changes[1:], (k,)], strict=True):
            mass[k0:k1] = m
            com[k0:k1] = c
        return mass, com

    model_mass, model_com = timeline(model_changes)
    true_mass, true_com = timeline(truth_changes)
    poses, refs = poses[:k], refs[:k]
    dots = np.minimum(1.0, np.abs(np.einsum("ij,ij->i", poses[:, 3:], refs[:, 3:])))
    return DockingEpisode(
        controller=controller,
        seed=seed,
        adaptation=agent.adaptation,
        outcome=info["outcome"] or "timeout",
        success=bool(info["success"]),
        t_grasp=t_grasp,
        t_end=float(info["time"]),
        final_position_error=float(info["position_error"]),
        final_attitude_error=float(info["attitude_error"]),
        final_speed=float(info["approach_speed"]),
        delta_v=float(np.sum(np.linalg.norm(forces[:k], axis=1) / true_mass) * dt),
        steps=k,
        wall_time=wall,
        cpu_time=cpu,
        plan=plan,
        t=np.arange(k) * dt,
        position_error=np.linalg.norm(poses[:, :3] - refs[:, :3], axis=1),
        attitude_error=2.0 * np.arccos(dots),
        p_I=poses[:, :3].copy(),
        model_mass=model_mass,
        model_com_B=model_com,
        true_mass=true_mass,
        true_com_B=true_com,
    )
