"""``FreeFlyerExcitation-v0``: learn motions that make the online inertial-parameter estimate accurate.

The robot's true parameters are randomised around a preset at every reset; the
:class:`~adaptive.estimator.OnlineEstimator` runs inside the env on the *commanded* wrenches and the
observed (noisy, if configured) poses, and the reward is the decrease of the estimate's
normalised error against the truth, minus workspace and speed penalties.

## Arguments
Those of ``FreeFlyer-v0`` (``control_dt``, limits, noise levels, ``payloads``, initial ranges,
``reference_pose_I``, render options; its reward weights are unused) with these defaults
changed as stated above, and:

* ``robots=DEFAULT_PRESETS``: preset names (or ``InertialParameters``) to draw nominal robots
  from; a single name or parameter set is accepted.
* ``randomize=True``: draw the true robot around the nominal; False uses the nominal itself.
* ``mass_scale=(0.8, 1.25)``, ``inertia_scale=(0.8, 1.25)``, ``axes_rotation_rad=0.3``,
  ``com_offset_m=0.05``: the ranges of :func:`random_robot`.
* ``duration=20.0`` [s]: episode length.
* ``estimator_method="dqvi4"``: ``"dqvi4"`` or ``"dqvi"`` (the pose-only methods).
* ``solve_every=5``: steps between SDP solves when the LS estimate is inconsistent (see above).
* ``estimate_weight=1.0``, ``error_floor=1e-5``, ``error_ceiling=10.0``, ``com_floor_m=0.05``.
* ``workspace_half_width=1.0`` [m], ``workspace_margin=0.25`` [m], ``workspace_weight=1.0``.
* ``max_angular_speed=2.0`` [rad/s], ``max_linear_speed=0.5`` [m/s], ``speed_weight=1.0``.

``reset(options=...)`` also accepts ``"robot"`` (the true robot for this episode; an
``InertialParameters``, a mapping or a preset name) and ``"nominal"`` (the prior; default
the true robot's preset when drawn, else the true robot itself).

## Info
As ``FreeFlyer-v0`` plus, at reset and every step: ``"estimate_pi"`` (π̂, 10),
``"estimate_status"`` (the :class:`~adaptive.estimator.Status` value), ``"error"`` (e),
``"error_inertia"``, ``"error_com"``, ``"error_mass"``, ``"outside_workspace"``,
``"over_speed"`` (bools), ``"nominal"`` (the preset name or ``"custom"``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any, ClassVar, SupportsFloat

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_from_rotation_vector, quat_to_rotation_matrix
from adaptive.estimator import EstimateResult, OnlineEstimator, RejectedStepWarning
from adaptive.inertia import InertialParameters
from adaptive.signals import paper_noise
from freeflyer_env.dynamics import RigidBodyModel
from freeflyer_env.envs._excitation_fast import BatchRobotEstimator, compiled_step_for
from freeflyer_env.envs.freeflyer import FreeFlyerEnv
from freeflyer_env.state import IDX_OMEGA, IDX_P, IDX_V
from freeflyer_env.tasks import excitation_penalties, is_lost, require_finite
from freeflyer_env.validation import coerce_robot, finite_number, finite_range

FloatArray = NDArray[np.float64]

__all__ = [
    "DEFAULT_PRESETS",
    "EXCITATION_OBSERVATION_LABELS",
    "EXCITATION_REWARD_TERMS",
    "BatchRobotEstimator",
    "FreeFlyerExcitationEnv",
    "estimate_features",
    "normalised_errors",
    "random_robot",
]

#: Presets the randomised robots are drawn around (uniformly), by default.
DEFAULT_PRESETS: tuple[str, ...] = ("paper", "paper_i", "paper_ii", "paper_iii", "astrobee")
#: The seed paper's wrench noise at h = 0.05 s (docs/experiments.md#noise-model) [Nm, N].
PAPER_WRENCH_NOISE_STD = paper_noise(0.05).wrench
#: The seed paper's process disturbance at h = 0.05 s [rad/s², m/s²].
PAPER_DISTURBANCE_STD = paper_noise(0.05).acceleration

#: Reward terms of ``FreeFlyerExcitation-v0``, in summation order.
EXCITATION_REWARD_TERMS: tuple[str, ...] = (
    "reward_estimate",
    "reward_workspace",
    "reward_speed",
    "reward_termination",
)
#: Labels of the observation vector, in order (see the class docstring's table).
EXCITATION_OBSERVATION_LABELS: tuple[str, ...] = (
    *(f"p_I.{a}" for a in "xyz"),
    *(f"q_IB.{a}" for a in "wxyz"),
    *(f"omega_B.{a}" for a in "xyz"),
    *(f"v_B.{a}" for a in "xyz"),
    "time_left",
    *(f"log_eig.{i}" for i in range(10)),
    "est.log_mass",
    *(f"est.com_B.{a}" for a in "xyz"),
    *(f"est.inertia.{n}" for n in ("xx", "yy", "zz", "xy", "xz", "yz")),
    "est.from_data",
)
_N_OBS = len(EXCITATION_OBSERVATION_LABELS)  # 35
#: The measured pose ``[p_I, q_IB]`` in the observation.
OBS_POSE = slice(0, 7)


# ============================================================================ pure functions
def random_robot(
    rng: np.random.Generator,
    nominal: InertialParameters,
    mass_scale: tuple[float, float] = (0.8, 1.25),
    inertia_scale: tuple[float, float] = (0.8, 1.25),
    axes_rotation_rad: float = 0.3,
    com_offset_m: float = 0.05,
) -> InertialParameters:
    """A physically consistent robot drawn around ``nominal`` (all draws from ``rng``, fixed order).

    * mass ``m = m₀ · U(mass_scale)``;
    * inertia about the CoM ``J_C = R diag(d) Rᵀ`` with the nominal principal moments ``d₀``
      each scaled by ``U(inertia_scale)`` (redrawn until the triangle inequalities hold with a 5 %
      margin, so the body is a real rigid body) and the nominal principal axes turned by a rotation
      vector uniform in the ball of radius ``axes_rotation_rad``;
    * CoM offset ``com_B = com₀ + δ``, δ uniform in the ball of radius ``com_offset_m`` [m].
    """
    m = nominal.mass * rng.uniform(*mass_scale)
    d0, V0 = np.linalg.eigh(nominal.inertia_C)
    for _ in range(100):
        d = d0 * rng.uniform(*inertia_scale, size=3)
        s = d.sum()
        if np.all(d < 0.95 * (s - d)):
            break
    else:  # pragma: no cover - the nominal bodies satisfy the inequalities with room to spare
        raise ValueError("random_robot: could not draw principal moments satisfying the triangle inequality")
    rv = _uniform_ball(rng, axes_rotation_rad)
    R = quat_to_rotation_matrix(quat_from_rotation_vector(rv)) @ V0
    J_C = R @ np.diag(d) @ R.T
    com = nominal.com_B + _uniform_ball(rng, com_offset_m)
    return InertialParameters.from_com_inertia(m, com, 0.5 * (J_C + J_C.T))


def episode_robot(
    rng: np.random.Generator,
    nominals: Sequence[tuple[str, InertialParameters]],
    randomize: bool,
    ranges: tuple[Any, Any, float, float],
    options: dict[str, Any],
) -> tuple[str, InertialParameters, InertialParameters]:
    """``(nominal name, nominal, truth)`` of an episode: a nominal drawn uniformly from
    ``nominals``, the truth drawn around it (:func:`random_robot` with ``ranges``, if
    ``randomize``), then the ``"robot"`` / ``"nominal"`` reset options.  The draws happen even when
    the options override them, so that the start state and the noise depend on the seed only."""
    i = int(rng.integers(len(nominals)))
    name, nominal = nominals[i]
    truth = random_robot(rng, nominal, *ranges) if randomize else nominal
    robot_option = options.get("robot")
    if robot_option is not None:
        if isinstance(robot_option, str):
            name = robot_option
        truth = coerce_robot(robot_option, "options['robot']")
        nominal = truth if isinstance(robot_option, str) else nominal
    nominal_option = options.get("nominal")
    if nominal_option is not None:
        name = nominal_option if isinstance(nominal_option, str) else "custom"
        nominal = coerce_robot(nominal_option, "options['nominal']")
    return name, nominal, truth


def nominal_robots(
    robots: str | InertialParameters | Sequence[str | InertialParameters],
) -> tuple[tuple[str, InertialParameters], ...]:
    """The ``robots`` argument as ``(name, parameters)`` pairs (``"custom"`` for parameter sets)."""
    if isinstance(robots, str | InertialParameters):
        robots = (robots,)
    try:
        robot_list = list(robots)
    except TypeError:
        raise ValueError(f"robots: expected preset names or InertialParameters, got {robots!r}") from None
    if not robot_list:
        raise ValueError("robots: expected at least one preset name or InertialParameters")
    return tuple((r if isinstance(r, str) else "custom", coerce_robot(r, "robots")) for r in robot_list)


def estimate_feature_values(
    pi: FloatArray, prior_values: tuple[float, list[float], list[float]], inertia_norm: float, from_data: bool
) -> list[float]:
    """:func:`estimate_features` in Python floats (the same arithmetic, element by element), with
    the prior's part ``(m₀, r₀, J₀,₆)`` computed once."""
    m0, r0, j0 = prior_values
    p = pi.tolist()
    m = p[9]
    values = [
        math.log(m / m0),
        (p[6] / m - r0[0]) / 0.1,
        (p[7] / m - r0[1]) / 0.1,
        (p[8] / m - r0[2]) / 0.1,
        *[(a - b) / inertia_norm for a, b in zip(p[:6], j0, strict=True)],
    ]
    values = [min(max(v, -10.0), 10.0) for v in values]
    values.append(1.0 if from_data else 0.0)
    return values


def _uniform_ball(rng: np.random.Generator, radius: float) -> FloatArray:
    direction = rng.standard_normal(3)
    direction /= np.linalg.norm(direction)
    return radius * rng.uniform() ** (1.0 / 3.0) * direction


def normalised_errors(
    pi_est: ArrayLike, pi_true: ArrayLike, com_floor_m: float = 0.05
) -> tuple[float, float, float]:
    """``(inertia, com, mass)`` errors of an estimate π̂ against the truth π (both (10,)).

    As the group errors of docs/experiments.md#error-metrics (``adaptive.inertia.group_errors``)
    except that the CoM error is divided by ``max(|r|, com_floor_m)`` instead of ``|r|`` (so that
    robots with a CoM at or near B do not make the relative error explode): inertia
    ``‖Ĵ₆ − J₆‖/‖J₆‖``, CoM ``‖r̂ − r‖ / max(‖r‖, floor)``, mass ``|m̂ − m|/m``, with
    ``r̂ = (m r)^ / m̂``.  A non-positive estimated mass gives an infinite CoM error.  (Scalar
    arithmetic: this runs every step.)
    """
    e = np.asarray(pi_est, dtype=float).tolist()
    t = np.asarray(pi_true, dtype=float).tolist()
    if len(e) != 10 or len(t) != 10:
        raise ValueError("pi_est, pi_true: expected parameter vectors of shape (10,)")
    num = math.fsum((a - b) * (a - b) for a, b in zip(e[:6], t[:6], strict=True))
    den = math.fsum(b * b for b in t[:6])
    inertia = math.sqrt(num / den)
    mass = abs(e[9] - t[9]) / abs(t[9])
    if not e[9] > 0.0:
        return inertia, math.inf, mass
    rt = [t[6] / t[9], t[7] / t[9], t[8] / t[9]]
    re = [e[6] / e[9], e[7] / e[9], e[8] / e[9]]
    d = math.dist(re, rt)
    com = d / max(math.hypot(*rt), com_floor_m)
    return inertia, com, mass


class _Truth:
    """The truth's part of :func:`normalised_errors`, computed once per truth (the same arithmetic:
    :meth:`errors` returns exactly what ``normalised_errors(pi_est, pi, com_floor_m)`` returns)."""

    __slots__ = ("com_den", "den", "rt", "t", "t9")

    def __init__(self, pi_true: FloatArray, com_floor_m: float) -> None:
        t = pi_true.tolist()
        self.t = t
        self.den = math.fsum(b * b for b in t[:6])
        self.t9 = t[9]
        self.rt = [t[6] / t[9], t[7] / t[9], t[8] / t[9]]
        self.com_den = max(math.hypot(*self.rt), com_floor_m)

    def errors(self, pi_est: FloatArray) -> tuple[float, float, float]:
        e = pi_est.tolist()
        t = self.t
        num = math.fsum((a - b) * (a - b) for a, b in zip(e[:6], t[:6], strict=True))
        inertia = math.sqrt(num / self.den)
        mass = abs(e[9] - self.t9) / abs(self.t9)
        if not e[9] > 0.0:
            return inertia, math.inf, mass
        re = [e[6] / e[9], e[7] / e[9], e[8] / e[9]]
        return inertia, math.dist(re, self.rt) / self.com_den, mass


def estimate_features(
    pi: FloatArray, prior_pi: FloatArray, inertia_norm: float, from_data: bool, out: FloatArray
) -> None:
    """Write the estimate part of the observation (entries 24–34 of the table) into ``out`` (11,):
    ``log(m̂/m₀)``, ``(r̂ − r₀)/0.1 m``, ``(Ĵ₆ − J₀,₆)/inertia_norm`` (all clipped to ±10) and the
    from-data flag."""
    out[0] = math.log(pi[9] / prior_pi[9])
    out[1:4] = (pi[6:9] / pi[9] - prior_pi[6:9] / prior_pi[9]) / 0.1
    out[4:10] = (pi[:6] - prior_pi[:6]) / inertia_norm
    np.clip(out[:10], -10.0, 10.0, out=out[:10])
    out[10] = 1.0 if from_data else 0.0


# ============================================================================ the env
class FreeFlyerExcitationEnv(FreeFlyerEnv):
    """Excite a free-flyer so that its online inertial-parameter estimate becomes accurate.

    ## Description
    At every reset a robot is drawn around a preset (:func:`random_robot`; ``robots`` lists the
    presets, default all five of ``adaptive.robots.PRESETS``: mass × U(0.8, 1.25), principal
    moments about the CoM each × U(0.8, 1.25), principal axes turned by up to 0.3 rad, CoM moved
    by up to 0.05 m).  The preset itself is the *nominal* robot: the estimator's prior and the
    scale of the estimate part of the observation.  Optionally (``payloads``, as in
    ``FreeFlyer-v0``) a payload is grasped/released during the episode.

    An :class:`~adaptive.estimator.OnlineEstimator` (``estimator_method``, default Richardson
    DQVI ``"dqvi4"``, prior = nominal robot) receives, at every step k, the observed pose of
    ``t_k`` and the *commanded* wrench held over ``[t_k, t_{k+1})``: it never sees the truth or the
    actuation noise (the pose of ``t_{k+1}`` enters at the next step, so the estimate lags the
    physics by one sample).  With exact pose sensors (the default) it uses the poses as given
    (``smooth="none"``); with pose noise its auto rule decides (docs/smoothing.md#auto-rule: the
    estimate is then withheld, the prior, for the first 10 s).  The estimator's consistency is
    lazy: the env's *current estimate* is the LS solution when it passes the Cholesky test of
    ``P(π) − εI``, else the estimator's
    :meth:`~adaptive.estimator.OnlineEstimator.consistent_estimate` (the pseudo-inertia SDP on its
    fit, docs/consistency.md#the-sdp), read only every ``solve_every`` steps (default 5) and on the
    last step; in between the last consistent estimate is kept.  At a payload event the estimator
    is restarted (oracle change detection) and the error baseline is re-taken against the new
    truth, so the event itself is neither rewarded nor penalised.

    By default the actuators have the seed paper's wrench noise (:func:`adaptive.signals.paper_noise`
    at h = 0.05 s: σ = 4.47e-3 Nm, N per axis, docs/experiments.md#noise-model) and process
    disturbance (4.47e-5 rad/s², m/s²); pose sensors are exact (set ``position_noise_std`` /
    ``attitude_noise_std`` for noisy poses).  The estimate's accuracy is then limited by the
    information the motion collects, which is what the agent controls.

    ## Action Space
    As ``FreeFlyer-v0``: ``Box(-1, 1, (6,), float32)``, the normalised body wrench ``[τ; F]``
    multiplied by ``[torque_limit; force_limit]`` (default 2 Nm, 3 N per axis).

    ## Observation Space
    ``Box(-inf, inf, (35,), float64)`` (labels in :data:`EXCITATION_OBSERVATION_LABELS`):

    | index | observation | unit / normalisation |
    |---|---|---|
    | 0–2 | measured position of B, ``p_I`` (I frame) | m |
    | 3–6 | measured attitude ``q_IB`` (w, x, y, z) | – |
    | 7–9 | measured body angular velocity ``ω_B`` | rad/s |
    | 10–12 | measured velocity of B, ``v_B`` (body frame) | m/s |
    | 13 | time left / episode duration | 1 → 0 |
    | 14–23 | ``log10(1 + λ_i) / 10``, λ the eigenvalues (ascending) of ``S RᵀR S`` (below) | – |
    | 24 | estimated mass, ``log(m̂ / m₀)`` | – |
    | 25–27 | estimated CoM offset change ``(r̂ − r₀) / 0.1 m`` | – |
    | 28–33 | estimated inertia change ``(Ĵ₆ − J₀,₆) / (tr J₀ / 3)``, ``[xx, yy, zz, xy, xz, yz]`` | – |
    | 34 | 1 if the estimate comes from the data, 0 while it is the prior / fallback | – |

    (subscript 0: the nominal robot; entries 24–33 are clipped to ±10.)  ``R`` is the upper factor
    of the estimator's recursive QR (``RᵀR`` the information matrix of its rows, wrench units) and
    ``S = diag(tr J₀/2 (×6), 0.1 m · m₀ (×3), m₀)`` puts the parameters on the nominal robot's
    scale; the eigenvalues are refreshed every ``solve_every`` steps.  With noise-free sensors
    entries 0–12 are the true state; the true parameters and the error are only in ``info``.

    ## Rewards
    The terms are in ``info`` and sum (in this order) exactly to the reward:

    * ``reward_estimate = estimate_weight · (L_{k−1} − L_k)`` with the log error
      ``L = log10(clip(e, error_floor, error_ceiling))`` and ``e`` the mean of the three normalised
      errors of the current estimate (:func:`normalised_errors`: inertia, CoM with a 0.05 m floor,
      mass).  ``L_0`` is the error of the prior (the nominal robot).  Without events the sum over an
      episode is ``estimate_weight · (L_0 − L_final)``: the decades of error removed.
    * ``reward_workspace = −workspace_weight · min(1, d / workspace_margin)`` per step, ``d`` [m]
      the distance of the true position of B outside the box ``|p_I,i − p_ref_I,i| ≤
      workspace_half_width`` (default 1 m: a 2 m box, about an ISS module; ``workspace_margin``
      0.25 m: the penalty saturates 0.25 m outside).
    * ``reward_speed = −speed_weight · (min(1, ω_excess) + min(1, v_excess))`` with
      ``ω_excess = max(0, |ω_B| − max_angular_speed)/max_angular_speed`` and ``v_excess`` likewise
      (true twist; defaults 2 rad/s, 0.5 m/s).
    * ``reward_termination = −(termination_penalty + P · n_left)`` on a terminating step, with
      ``P = workspace_weight + 2 speed_weight`` the largest per-step penalty and ``n_left`` the
      steps left in the episode, so that ending an episode early (losing the robot) never pays.

    Every per-step penalty is bounded, so the return is too.

    ## Starting State
    As ``FreeFlyer-v0`` around the reference (default the origin), with smaller default ranges:
    position ±0.1 m, attitude ±0.3 rad, twist ±0.02 rad/s, ±0.02 m/s per axis.

    ## Episode End
    Terminated when the robot is lost (``|p_I − p_ref_I| > max_position_error``, default 5 m, or
    ``|ω_B| > max_angular_velocity``, default 10 rad/s, where the estimator rejects steps).
    Truncated by the env itself after ``duration`` seconds (default 20 s = 400 steps); no
    ``TimeLimit`` is needed.

    ## Arguments, Info
    In the module docstring (the reference of every argument and ``info`` key).

    ## Version History
    * v0: initial version.
    """

    reward_terms: ClassVar[tuple[str, ...]] = EXCITATION_REWARD_TERMS
    reset_options: ClassVar[tuple[str, ...]] = (*FreeFlyerEnv.reset_options, "robot", "nominal")

    def __init__(
        self,
        *,
        robots: str | InertialParameters | Sequence[str | InertialParameters] = DEFAULT_PRESETS,
        randomize: bool = True,
        mass_scale: tuple[float, float] = (0.8, 1.25),
        inertia_scale: tuple[float, float] = (0.8, 1.25),
        axes_rotation_rad: float = 0.3,
        com_offset_m: float = 0.05,
        duration: float = 20.0,
        estimator_method: str = "dqvi4",
        solve_every: int = 5,
        estimate_weight: float = 1.0,
        error_floor: float = 1e-5,
        error_ceiling: float = 10.0,
        com_floor_m: float = 0.05,
        workspace_half_width: float = 1.0,
        workspace_margin: float = 0.25,
        workspace_weight: float = 1.0,
        max_angular_speed: float = 2.0,
        max_linear_speed: float = 0.5,
        speed_weight: float = 1.0,
        torque_noise_std: float | ArrayLike = PAPER_WRENCH_NOISE_STD,
        force_noise_std: float | ArrayLike = PAPER_WRENCH_NOISE_STD,
        angular_accel_disturbance_std: float | ArrayLike = PAPER_DISTURBANCE_STD,
        linear_accel_disturbance_std: float | ArrayLike = PAPER_DISTURBANCE_STD,
        initial_position_range: float = 0.1,
        initial_attitude_range: float = 0.3,
        initial_angular_velocity_range: float = 0.02,
        initial_linear_velocity_range: float = 0.02,
        max_position_error: float = 5.0,
        max_angular_velocity: float = 10.0,
        termination_penalty: float = 10.0,
        backend: str | None = "auto",
        **kwargs: Any,
    ) -> None:
        if "robot" in kwargs:
            raise ValueError("robot: FreeFlyerExcitation-v0 draws its robot; pass robots=... (and randomize)")
        self._nominals = nominal_robots(robots)
        super().__init__(
            robot=self._nominals[0][1],
            torque_noise_std=torque_noise_std,
            force_noise_std=force_noise_std,
            angular_accel_disturbance_std=angular_accel_disturbance_std,
            linear_accel_disturbance_std=linear_accel_disturbance_std,
            initial_position_range=initial_position_range,
            initial_attitude_range=initial_attitude_range,
            initial_angular_velocity_range=initial_angular_velocity_range,
            initial_linear_velocity_range=initial_linear_velocity_range,
            max_position_error=max_position_error,
            max_angular_velocity=max_angular_velocity,
            termination_penalty=termination_penalty,
            **kwargs,
        )
        self.randomize = bool(randomize)
        self.mass_scale = finite_range(mass_scale, "mass_scale", positive=True)
        self.inertia_scale = finite_range(inertia_scale, "inertia_scale", positive=True)
        self.axes_rotation_rad = finite_number(axes_rotation_rad, "axes_rotation_rad")
        self.com_offset_m = finite_number(com_offset_m, "com_offset_m")
        self.duration = finite_number(duration, "duration", positive=True)
        self.episode_steps = max(1, round(self.duration / self.control_dt))
        if estimator_method not in ("dqvi4", "dqvi"):
            raise ValueError(f"estimator_method: expected 'dqvi4' or 'dqvi', got {estimator_method!r}")
        self.estimator_method = estimator_method
        if isinstance(solve_every, bool) or not isinstance(solve_every, int | np.integer) or solve_every < 1:
            raise ValueError(f"solve_every: expected an integer >= 1 (steps), got {solve_every!r}")
        self.solve_every = int(solve_every)
        self.estimate_weight = finite_number(estimate_weight, "estimate_weight")
        self.error_floor = finite_number(error_floor, "error_floor", positive=True)
        self.error_ceiling = finite_number(error_ceiling, "error_ceiling", positive=True)
        if not self.error_ceiling > self.error_floor:
            raise ValueError("error_ceiling: expected a value > error_floor")
        self.com_floor_m = finite_number(com_floor_m, "com_floor_m", positive=True)
        self.workspace_half_width = finite_number(workspace_half_width, "workspace_half_width", positive=True)
        self.workspace_margin = finite_number(workspace_margin, "workspace_margin", positive=True)
        self.workspace_weight = finite_number(workspace_weight, "workspace_weight")
        self.max_angular_speed = finite_number(max_angular_speed, "max_angular_speed", positive=True)
        self.max_linear_speed = finite_number(max_linear_speed, "max_linear_speed", positive=True)
        self.speed_weight = finite_number(speed_weight, "speed_weight")
        self._log_floor = math.log10(self.error_floor)
        self._log_ceiling = math.log10(self.error_ceiling)
        self._nominal_name = self._nominals[0][0]
        self._nominal = self._nominals[0][1]
        self._fast = None  # the compiled step (docs/vector_env.md#the-single-env-on-the-compiled-kernels)
        self._init_episode_estimator()
        self._fast = compiled_step_for(self, backend)
        self.backend = "numpy" if self._fast is None else "numba"

    # ------------------------------------------------------------------ public views
    @property
    def nominal(self) -> InertialParameters:
        """The nominal robot of this episode (the estimator's prior)."""
        return self._nominal

    @property
    def nominal_name(self) -> str:
        """The preset name of :attr:`nominal`, or ``"custom"``."""
        return self._nominal_name

    @property
    def estimator(self) -> Any:
        """The estimator running inside the env (read it; do not feed it): an ``OnlineEstimator``
        on the numpy backend, else a :class:`BatchRobotEstimator` (its read API, the same fit)."""
        return self._estimator if self._fast is None else self._fast.view

    @property
    def estimate(self) -> EstimateResult:
        return self.estimator.estimate

    # ------------------------------------------------------------------ gymnasium API
    def _make_observation_space(self) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=(_N_OBS,), dtype=np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        if self._fast is not None:
            self._fast.check_options(options)
        obs, info = super().reset(seed=seed, options=options)
        # the error baseline L_0: the prior's error against the episode's truth (after t = 0 events)
        self._truth_pi = self._pi
        self._errors, self._log_error = self._error_of(self._prior_pi, self._pi)
        self._last_pose = obs[OBS_POSE].copy()
        if self._fast is not None:
            self._fast.start_episode(self, obs)
        return obs, self._add_info(info)

    def step(self, action: ArrayLike) -> tuple[FloatArray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._fast is not None:
            return self._fast.step(self, action)
        obs, reward, terminated, _, info = super().step(action)
        truncated = self._steps >= self.episode_steps and not terminated
        return obs, reward, terminated, truncated, self._add_info(info)

    # ------------------------------------------------------------------ task
    def _reset_task(self, options: dict[str, Any]) -> None:
        super()._reset_task(options)
        ranges = (self.mass_scale, self.inertia_scale, self.axes_rotation_rad, self.com_offset_m)
        name, nominal, truth = episode_robot(self.np_random, self._nominals, self.randomize, ranges, options)
        self._nominal_name, self._nominal = name, nominal
        # the base class starts every episode from self.robot / _base_model / _base_pi
        self.robot = truth
        self._base_model = RigidBodyModel.from_params(truth)
        base_pi = truth.pi
        base_pi.setflags(write=False)
        self._base_pi = base_pi
        self._init_episode_estimator()

    def _init_episode_estimator(self) -> None:
        nom = self._nominal
        # exact pose sensors: poses as given (the auto rule can take disturbance for pose noise)
        smooth = "auto" if self.sensor_noise.pose_enabled else "none"
        if self._fast is None:  # (the compiled step's estimator is restarted by its reset)
            self._estimator = OnlineEstimator(
                self.estimator_method, self.control_dt, prior=nom, consistency="lazy", smooth=smooth
            )
        self._prior_pi = nom.pi
        self._estimate_pi = self._prior_pi  # the env's current (always consistent) estimate
        self._estimate_from_data = False
        tr = float(np.trace(nom.inertia_B))
        self._eig_scale = np.array([tr / 2.0] * 6 + [nom.mass * 0.1] * 3 + [nom.mass])
        self._est_features = np.zeros(11)
        self._eig_features = np.zeros(10)
        self._inertia_norm = tr / 3.0
        prior = self._prior_pi.tolist()
        self._prior_values = (
            prior[9],
            [prior[6] / prior[9], prior[7] / prior[9], prior[8] / prior[9]],
            prior[:6],
        )
        self._last_pose: FloatArray | None = None
        self._restart_estimator = False
        self._truth_pi = None  # set by reset (the error baseline)
        self._truth_errors: tuple[FloatArray, _Truth] | None = None
        self._errors = (math.nan,) * 3
        self._log_error = math.nan
        self._outside = self._over_speed = False

    def _error_of(self, pi_est: FloatArray, pi_true: FloatArray) -> tuple[tuple[float, float, float], float]:
        """:func:`normalised_errors` (the truth's part cached) and the clipped log10 of their mean."""
        truth = self._truth_errors
        if truth is None or truth[0] is not pi_true:
            truth = self._truth_errors = (pi_true, _Truth(pi_true, self.com_floor_m))
        errs = truth[1].errors(pi_est)
        e = (errs[0] + errs[1] + errs[2]) / 3.0
        log_e = math.log10(min(max(e, self.error_floor), self.error_ceiling)) if e == e else self._log_ceiling
        return errs, log_e

    def _observe(self) -> FloatArray:
        sensors = super()._observe()
        obs = np.empty(_N_OBS)
        obs[:13] = sensors[:13]
        self._fill_summary(obs)
        return obs

    def _fill_summary(self, obs: FloatArray) -> None:
        obs[13] = max(0.0, 1.0 - self._steps / self.episode_steps)
        obs[14:24] = self._eig_features
        obs[24:35] = self._est_features

    def _refresh_estimate(self, result: EstimateResult, force_solve: bool) -> bool:
        """Update the env's consistent estimate from this step's LS result; True if it changed.

        The LS fit (``result.pi``; the estimator's consistency is lazy) is used when it passes the
        Cholesky test of ``P(π) − εI`` (``result.ls_consistent``); otherwise the estimator's
        :meth:`~adaptive.estimator.OnlineEstimator.consistent_estimate` (the pseudo-inertia SDP on
        its fit, pulled towards the env's last estimate) is read, but only every ``solve_every``
        steps and on the last step (``force_solve``); in between the last consistent estimate is kept.
        """
        if not result.from_data or result.pi is None:
            return False
        if result.ls_consistent:
            self._estimate_pi = result.pi
        elif force_solve or self._steps % self.solve_every == 0:
            consistent = self._estimator.consistent_estimate(prior=self._estimate_pi)
            if not consistent.from_data:
                return False
            self._estimate_pi = consistent.pi
        else:
            return False
        self._estimate_from_data = True
        return True

    def _update_summary(self) -> None:
        """Refresh the estimator part of the observation (eigenvalues every ``solve_every`` steps)."""
        est = self._estimator
        if est.n_rows > 0 and self._steps % self.solve_every == 0:
            sv = est.information_singular_values(self._eig_scale)  # of R S: S RᵀR S = (R S)ᵀ(R S)
            self._eig_features = np.log10(1.0 + (sv * sv)[::-1]) / 10.0
        values = estimate_feature_values(
            self._estimate_pi, self._prior_values, self._inertia_norm, self._estimate_from_data
        )
        self._est_features[:] = values

    def _task_step(
        self, obs: FloatArray, action: FloatArray, wrench_commanded_B: FloatArray, wrench_B: FloatArray
    ) -> tuple[dict[str, float], bool]:
        k = self._steps - 1  # this step integrated [t_k, t_{k+1})
        est = self._estimator
        if self._restart_estimator:
            est.reset(keep_estimate=False)
            self._restart_estimator = False
        t_k = k * self.control_dt
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RejectedStepWarning)
            result = est.update(t_k, self._last_pose, wrench_commanded_B)
        self._last_pose = obs[OBS_POSE].copy()
        s = self._state
        p = s[IDX_P] - self._reference[:3]
        w2 = float(s[IDX_OMEGA] @ s[IDX_OMEGA])
        require_finite(float(s @ s), s, self._steps * self.control_dt)
        terminated = is_lost(float(p @ p), w2, self._max_pos_sq, self._max_omega_sq)
        last = terminated or self._steps >= self.episode_steps
        truth = self._truth_pi
        r_est = 0.0
        if self._refresh_estimate(result, last):
            self._errors, log_e = self._error_of(self._estimate_pi, truth)
            r_est = self.estimate_weight * (self._log_error - log_e)
            self._log_error = log_e
        if self._pi is not truth:  # a payload event at the end of this step: new truth, new baseline
            self._truth_pi = self._pi
            self._errors, self._log_error = self._error_of(self._estimate_pi, self._pi)
            self._estimate_from_data = False
            self._restart_estimator = True
        self._update_summary()
        self._fill_summary(obs)

        pen = excitation_penalties(
            p,
            math.sqrt(w2),
            math.sqrt(float(s[IDX_V] @ s[IDX_V])),
            half_width=self.workspace_half_width,
            margin=self.workspace_margin,
            workspace_weight=self.workspace_weight,
            max_angular_speed=self.max_angular_speed,
            max_linear_speed=self.max_linear_speed,
            speed_weight=self.speed_weight,
        )
        self._outside, self._over_speed = pen.outside, pen.over_speed
        per_step_max = self.workspace_weight + 2.0 * self.speed_weight
        n_left = max(0, self.episode_steps - self._steps)
        terms = {
            "reward_estimate": r_est,
            "reward_workspace": pen.workspace,
            "reward_speed": pen.speed,
            "reward_termination": -(self.termination_penalty + per_step_max * n_left) if terminated else 0.0,
        }
        return terms, terminated

    def _add_info(self, info: dict[str, Any]) -> dict[str, Any]:
        e_i, e_c, e_m = self._errors
        info["estimate_pi"] = self._estimate_pi.copy()
        info["estimate_status"] = self._estimator.estimate.status.value
        info["error"] = (e_i + e_c + e_m) / 3.0
        info["error_inertia"] = e_i
        info["error_com"] = e_c
        info["error_mass"] = e_m
        info["outside_workspace"] = self._outside
        info["over_speed"] = self._over_speed
        info["nominal"] = self._nominal_name
        return info
