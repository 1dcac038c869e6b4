"""The native vectorized ``FreeFlyerExcitation-v0``: B robots simulated and estimated together.

``gymnasium.make_vec("FreeFlyerExcitation-v0", num_envs=B, **kwargs)`` (the env's
``vector_entry_point``) or :class:`FreeFlyerExcitationVectorEnv` directly gives a Gymnasium
:class:`~gymnasium.vector.VectorEnv` whose sub-env i runs the episodes that
``FreeFlyerExcitation-v0`` with the same kwargs runs for the same seed and actions
(docs/vector_env.md#equivalence): the same robot draws, start states and noise (each sub-env keeps
the single env's random generator and draw order), the simulator's integrator stacked over
robots (:func:`freeflyer_env.envs.vector_physics.integrate_intervals`) and the batched estimator
(:class:`adaptive.batch.BatchEstimator`: the same DQVI4 rows and recursive QR as the single env's
:class:`~adaptive.estimator.OnlineEstimator`).

Autoreset is Gymnasium's same-step mode (``metadata["autoreset_mode"] = AutoresetMode.SAME_STEP``):
when a sub-env's episode ends, the step returns the first observation of its next episode, and
``infos["final_obs"]`` / ``infos["final_info"]`` (with their ``_final_obs`` / ``_final_info``
masks) hold the last observation and info of the episode that ended.  ``infos`` holds, for every
sub-env, the reward terms, ``"error"`` (e), ``"error_inertia"``, ``"error_com"``, ``"error_mass"``,
``"estimate_pi"`` (B, 10), ``"outside_workspace"``, ``"over_speed"``, ``"time"`` and
``"elapsed_steps"`` (each with its all-true ``_key`` mask, Gymnasium's convention).

``backend`` (``"auto"``, ``"numba"``, ``"numpy"``; :func:`adaptive.accelerate.resolve_backend`, the
environment variable ``FREEFLYER_BACKEND`` overrides ``"auto"``) chooses the compiled kernels of the
integrator and the estimator (numba, the ``fast`` extra) or their stacked numpy form
(docs/vector_env.md#the-numba-accelerator); both give the single env's episodes.

Supported configuration (else ValueError naming the argument): exact pose sensors (the default;
with pose noise the single env's estimator smooths, which the batched one does not), no payload
events, ``estimator_method="dqvi4"``, no rendering.  Everything else is the single env's
(validated by it).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from adaptive.accelerate import resolve_backend
from adaptive.batch import BatchEstimator
from freeflyer_env.envs.excitation import EXCITATION_REWARD_TERMS, OBS_POSE, FreeFlyerExcitationEnv
from freeflyer_env.envs.vector_physics import StackedModels, integrate_intervals

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "FreeFlyerExcitationVectorEnv",
    "batch_estimate_features",
    "batch_excitation_penalties",
    "batch_log_errors",
    "batch_normalised_errors",
    "batch_truth_terms",
]

_OBS_TWIST = slice(7, 13)
#: Steps of noise drawn ahead per sub-env (:class:`_NoiseStreams`).
_NOISE_CHUNK = 32


# ============================================================================ pure batched functions
def batch_truth_terms(pi_true: FloatArray, com_floor_m: float = 0.05) -> FloatArray:
    """The parts of :func:`batch_normalised_errors` that depend on the true π only (fixed for an
    episode), (n, 6): ``[‖J_true‖², |m_true|, r_true (3), max(‖r_true‖, com_floor_m)]``."""
    out = np.empty((len(pi_true), 6))
    out[:, 0] = np.einsum("ij,ij->i", pi_true[:, :6], pi_true[:, :6])
    out[:, 1] = np.abs(pi_true[:, 9])
    rt = pi_true[:, 6:9] / pi_true[:, 9:10]
    out[:, 2:5] = rt
    out[:, 5] = np.maximum(np.sqrt(np.einsum("ij,ij->i", rt, rt)), com_floor_m)
    return out


def batch_normalised_errors(
    pi_est: FloatArray, pi_true: FloatArray, com_floor_m: float = 0.05, truth_terms: FloatArray | None = None
) -> FloatArray:
    """:func:`~freeflyer_env.envs.excitation.normalised_errors` of the rows of ``pi_est`` against
    ``pi_true`` (both (n, 10)): (n, 3) ``[inertia, com, mass]``; a non-positive estimated mass
    gives an infinite CoM error.  ``truth_terms``: :func:`batch_truth_terms` of ``pi_true`` and
    ``com_floor_m`` when the caller keeps them (the same values, fewer operations per call)."""
    t = batch_truth_terms(pi_true, com_floor_m) if truth_terms is None else truth_terms
    out = np.empty((len(pi_est), 3))
    de = pi_est[:, :6] - pi_true[:, :6]
    np.sqrt(np.einsum("ij,ij->i", de, de) / t[:, 0], out=out[:, 0])
    m_est = pi_est[:, 9]
    np.divide(np.abs(m_est - pi_true[:, 9]), t[:, 1], out=out[:, 2])
    positive = m_est > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        dr = pi_est[:, 6:9] / np.where(positive, m_est, 1.0)[:, None] - t[:, 2:5]
    com = np.sqrt(np.einsum("ij,ij->i", dr, dr)) / t[:, 5]
    out[:, 1] = np.where(positive, com, np.inf)
    return out


def batch_log_errors(errors: FloatArray, floor: float, ceiling: float) -> FloatArray:
    """``log10(clip(e, floor, ceiling))`` of the mean ``e`` of each row of ``errors`` (n, 3); a NaN
    mean counts as the ceiling (the single env's rule)."""
    e = (errors[:, 0] + errors[:, 1] + errors[:, 2]) / 3.0
    return np.where(np.isnan(e), math.log10(ceiling), np.log10(np.clip(e, floor, ceiling)))


def batch_estimate_features(
    pi: FloatArray, prior_pi: FloatArray, inertia_norm: FloatArray, from_data: BoolArray
) -> FloatArray:
    """:func:`~freeflyer_env.envs.excitation.estimate_features` of the rows (n, 11)."""
    out = np.empty((len(pi), 11))
    out[:, 0] = np.log(pi[:, 9] / prior_pi[:, 9])
    out[:, 1:4] = (pi[:, 6:9] / pi[:, 9:10] - prior_pi[:, 6:9] / prior_pi[:, 9:10]) / 0.1
    out[:, 4:10] = (pi[:, :6] - prior_pi[:, :6]) / inertia_norm[:, None]
    np.clip(out[:, :10], -10.0, 10.0, out=out[:, :10])
    out[:, 10] = from_data
    return out


def batch_excitation_penalties(
    offset_I: FloatArray,
    omega_norm: FloatArray,
    speed: FloatArray,
    *,
    half_width: float,
    margin: float,
    workspace_weight: float,
    max_angular_speed: float,
    max_linear_speed: float,
    speed_weight: float,
) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray]:
    """:func:`freeflyer_env.tasks.excitation_penalties` for n robots: ``(workspace (n,), speed (n,),
    outside (n,), over_speed (n,))``."""
    out = np.maximum(np.abs(offset_I) - half_width, 0.0)
    d_out = np.sqrt(np.einsum("ij,ij->i", out, out))
    over_w = np.maximum(0.0, omega_norm - max_angular_speed) / max_angular_speed
    over_v = np.maximum(0.0, speed - max_linear_speed) / max_linear_speed
    workspace = -workspace_weight * np.minimum(1.0, d_out / margin)
    speed_pen = -speed_weight * (np.minimum(1.0, over_w) + np.minimum(1.0, over_v))
    return workspace, speed_pen, d_out > 0.0, (over_w > 0.0) | (over_v > 0.0)


# ============================================================================ the vector env
class FreeFlyerExcitationVectorEnv(VectorEnv):
    """``num_envs`` copies of ``FreeFlyerExcitation-v0`` stepped together (see the module docstring).

    Arguments: ``num_envs`` (B ≥ 1), ``backend`` (see the module docstring) and the keyword
    arguments of ``FreeFlyerExcitation-v0``.
    ``reset(seed=s)`` seeds sub-env i with ``s + i`` (a list gives one seed per sub-env), as
    Gymnasium's ``SyncVectorEnv``; ``reset(options=...)`` passes the options to every sub-env.
    The sub-envs (:attr:`envs`) are the single envs that draw each episode's robot, start state and
    noise; the vector env never steps them.
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 16, backend: str | None = "auto", **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs: expected a positive integer, got {num_envs!r}")
        self.backend = resolve_backend(backend)
        kwargs.pop("max_episode_steps", None)  # (make_vec passes the spec's; the env truncates itself)
        if kwargs.get("render_mode") is not None:
            raise ValueError(
                "render_mode: the native vector env does not render; use vectorization_mode='sync'"
            )
        for name in ("position_noise_std", "attitude_noise_std"):
            if float(kwargs.get(name, 0.0)) != 0.0:
                raise ValueError(
                    f"{name}: the native vector env needs exact pose sensors (its estimator does not "
                    "smooth); use gymnasium.make_vec(..., vectorization_mode='sync') for noisy poses"
                )
        if kwargs.get("payloads") is not None:
            raise ValueError(
                "payloads: the native vector env has no payload events; use vectorization_mode='sync'"
            )
        if kwargs.get("estimator_method", "dqvi4") != "dqvi4":
            raise ValueError("estimator_method: the native vector env supports 'dqvi4' only")
        self.num_envs = int(num_envs)
        # (the sub-envs only draw the episodes: their own Python step and estimator are never run)
        self.envs = [FreeFlyerExcitationEnv(backend="numpy", **kwargs) for _ in range(self.num_envs)]
        env0 = self.envs[0]
        self.single_observation_space = env0.observation_space
        self.single_action_space = env0.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**type(self).metadata, "render_fps": env0.metadata["render_fps"]}
        self.render_mode = None
        self.closed = False
        B = self.num_envs
        self.dt = env0.control_dt
        self.episode_steps = env0.episode_steps
        self._action_scale = env0._action_scale
        self._limits = env0.actuators.limits
        self._noise_std = env0.actuators.noise_std
        self._dist_std = env0.disturbance.std
        self._actuation_noisy = env0._actuation_noisy
        self._disturbed = env0._disturbed
        self._twist_noisy = env0.sensor_noise.twist_enabled
        self._estimator = BatchEstimator(B, self.dt, backend=self.backend)
        self._states = np.zeros((B, 13))
        self._models = StackedModels([env._model for env in self.envs])
        self._steps = np.zeros(B, dtype=np.int64)
        self._reference = np.zeros((B, 7))
        self._obs = np.zeros((B, env0.observation_space.shape[0]))
        self._last_pose = np.zeros((B, 7))
        self._truth = np.zeros((B, 10))
        self._truth_terms = np.ones((B, 6))
        self._prior = np.zeros((B, 10))
        self._estimate = np.zeros((B, 10))
        self._from_data = np.zeros(B, dtype=bool)
        self._errors = np.zeros((B, 3))
        self._log_error = np.zeros(B)
        self._eig_scale = np.zeros((B, 10))
        self._inertia_norm = np.ones(B)
        self._eig = np.zeros((B, 10))
        self._est = np.zeros((B, 11))
        self._outside = np.zeros(B, dtype=bool)
        self._over_speed = np.zeros(B, dtype=bool)
        self._draws = np.empty((B, 6 * (self._actuation_noisy + self._disturbed)))
        self._rngs: list[np.random.Generator] = []  # each sub-env's generator, set at its reset
        self._needs_reset = True
        # per-step draws ahead in chunks; per step when the twist noise draws between them
        self._noise = _NoiseStreams(B, self._draws.shape[1], 1 if self._twist_noisy else _NOISE_CHUNK)
        self._compiled = _CompiledStep(B) if self.backend == "numba" else None

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        B = self.num_envs
        if seed is None or isinstance(seed, int | np.integer):
            seeds = [None if seed is None else int(seed) + i for i in range(B)]
        else:
            seeds = list(seed)
            if len(seeds) != B:
                raise ValueError(f"seed: expected an int, None or {B} seeds, got {len(seeds)}")
        infos: dict[str, Any] = {}
        for i in range(B):
            info_i = self._reset_one(i, seeds[i], options)
            infos = self._add_info(infos, info_i, i)
        self._needs_reset = False
        return self._obs.copy(), infos

    def _reset_one(self, i: int, seed: int | None, options: dict[str, Any] | None) -> dict[str, Any]:
        """Reset sub-env i through the single env (its draws), and copy its episode into the batch."""
        env = self.envs[i]
        if options is not None and options.get("payloads") is not None:
            raise ValueError("options['payloads']: the native vector env has no payload events")
        self._noise.sync(i)  # (its generator where the single env's is: the draws of the steps taken)
        obs, info = env.reset(seed=seed, options=options)
        if len(self._rngs) < self.num_envs:
            self._rngs = [e.np_random for e in self.envs]
        self._rngs[i] = env.np_random  # (a seeded reset makes a new generator)
        self._noise.attach(i, env.np_random)
        self._states[i] = env._state
        self._models.set(i, env._model)
        self._steps[i] = 0
        self._reference[i] = env._reference
        self._obs[i] = obs
        self._last_pose[i] = obs[OBS_POSE]
        self._truth[i] = env._truth_pi
        self._truth_terms[i] = batch_truth_terms(env._truth_pi[None], env.com_floor_m)[0]
        self._prior[i] = env._prior_pi
        self._estimate[i] = env._prior_pi
        self._from_data[i] = False
        self._errors[i] = env._errors
        self._log_error[i] = env._log_error
        self._eig_scale[i] = env._eig_scale
        self._inertia_norm[i] = env._inertia_norm
        self._eig[i] = 0.0
        self._est[i] = 0.0
        self._outside[i] = self._over_speed[i] = False
        self._estimator.reset([i], env._prior_pi)
        return info

    def step(self, actions: ArrayLike) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("step: call reset() before the first step of the vector env")
        B = self.num_envs
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (B, 6):
            raise ValueError(
                f"actions: expected shape ({B}, 6) (normalised wrenches [tau; F]), got {a.shape}"
            )
        if not np.isfinite(a).all():
            raise ValueError(f"actions: non-finite values in rows {np.flatnonzero(~np.isfinite(a).all(1))}")
        a = np.minimum(np.maximum(a, -1.0), 1.0)  # (np.clip's value for finite a)
        wrench_cmd = a * self._action_scale
        if self._compiled is not None:
            return self._compiled.step(self, wrench_cmd)
        wrench, dist = self._actuate(wrench_cmd)
        self._states = integrate_intervals(self._states, self._models, wrench, self.dt, dist, self.backend)
        self._steps += 1
        steps = self._steps
        s = self._states
        obs = self._obs
        obs[:, 0:3] = s[:, 4:7]
        obs[:, 3:7] = s[:, 0:4]
        obs[:, 7:13] = s[:, 7:13]
        if self._twist_noisy:
            self._measure_twists(obs)
        est = self._estimator
        est.update(self._last_pose, wrench_cmd)
        self._last_pose[:] = obs[:, OBS_POSE]
        env0 = self.envs[0]
        p = s[:, 4:7] - self._reference[:, :3]
        w2 = np.einsum("ij,ij->i", s[:, 7:10], s[:, 7:10])
        terminated = (np.einsum("ij,ij->i", p, p) > env0._max_pos_sq) | (w2 > env0._max_omega_sq)
        last = terminated | (steps >= self.episode_steps)
        r_est = self._refresh_estimates(last)
        self._update_summary()
        obs[:, 13] = np.maximum(0.0, 1.0 - steps / self.episode_steps)
        obs[:, 14:24] = self._eig
        obs[:, 24:35] = self._est
        ws, sp, self._outside, self._over_speed = batch_excitation_penalties(
            p,
            np.sqrt(w2),
            np.sqrt(np.einsum("ij,ij->i", s[:, 10:13], s[:, 10:13])),
            half_width=env0.workspace_half_width,
            margin=env0.workspace_margin,
            workspace_weight=env0.workspace_weight,
            max_angular_speed=env0.max_angular_speed,
            max_linear_speed=env0.max_linear_speed,
            speed_weight=env0.speed_weight,
        )
        per_step_max = env0.workspace_weight + 2.0 * env0.speed_weight
        n_left = np.maximum(0, self.episode_steps - steps)
        r_term = np.where(terminated, -(env0.termination_penalty + per_step_max * n_left), 0.0)
        rewards = ((r_est + ws) + sp) + r_term
        truncated = (steps >= self.episode_steps) & ~terminated
        infos = self._infos((r_est, ws, sp, r_term))
        done = terminated | truncated
        if done.any():
            infos = self._autoreset(np.flatnonzero(done), infos)
        return obs.copy(), rewards, terminated, truncated, infos

    # ------------------------------------------------------------------ step parts
    def _actuate(self, wrench_cmd: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        """The applied wrenches (commanded + actuation noise, saturated) and the disturbances, with
        each sub-env's generator in the single env's draw order (actuation, then disturbance)."""
        act, dist = self._actuation_noisy, self._disturbed
        n_draw = 6 * (act + dist)
        if n_draw == 0:
            return wrench_cmd, None
        draws = self._draws
        if self._twist_noisy:  # pragma: no cover - not a default setting
            for i, rng in enumerate(self._rngs):
                rng.standard_normal(n_draw, out=draws[i])
        else:
            self._noise.draw(draws)
        wrench = wrench_cmd
        if act:
            wrench = wrench_cmd + self._noise_std * draws[:, :6]
            wrench = np.minimum(np.maximum(wrench, -self._limits), self._limits)
        D = self._dist_std * draws[:, n_draw - 6 :] if dist else None
        return wrench, D

    def _measure_twists(self, obs: FloatArray) -> None:  # pragma: no cover - not a default setting
        from freeflyer_env.sensors import measure_twist

        for i, env in enumerate(self.envs):
            obs[i, _OBS_TWIST] = measure_twist(obs[i, _OBS_TWIST], env.sensor_noise, env.np_random)

    def _refresh_estimates(self, last: BoolArray) -> FloatArray:
        """The single env's ``_refresh_estimate`` for every sub-env; returns ``reward_estimate``."""
        est = self._estimator
        env0 = self.envs[0]
        take = est.from_data & est.ls_consistent
        np.copyto(self._estimate, est.pi, where=take[:, None])
        changed = take.copy()
        solve = est.from_data & ~est.ls_consistent & (last | (self._steps % env0.solve_every == 0))
        for i in np.flatnonzero(solve).tolist():
            pi = est.consistent_estimate(i, self._estimate[i])
            if pi is not None:
                self._estimate[i] = pi
                changed[i] = True
        self._from_data |= changed
        r_est = np.zeros(self.num_envs)
        if changed.any():
            idx = np.flatnonzero(changed)
            errs = batch_normalised_errors(
                self._estimate[idx], self._truth[idx], env0.com_floor_m, self._truth_terms[idx]
            )
            log_e = batch_log_errors(errs, env0.error_floor, env0.error_ceiling)
            self._errors[idx] = errs
            r_est[idx] = env0.estimate_weight * (self._log_error[idx] - log_e)
            self._log_error[idx] = log_e
        return r_est

    def _update_summary(self) -> None:
        self._update_eig()
        self._est = batch_estimate_features(self._estimate, self._prior, self._inertia_norm, self._from_data)

    def _update_eig(self) -> None:
        """The information features of the robots due (every ``solve_every`` steps, with rows)."""
        est = self._estimator
        due = (est.n_rows > 0) & (self._steps % self.envs[0].solve_every == 0)
        if due.any():
            idx = np.flatnonzero(due)
            sv = est.information_singular_values(self._eig_scale[idx], idx)
            self._eig[idx] = np.log10(1.0 + (sv * sv)[:, ::-1]) / 10.0

    def _infos(self, terms: tuple[FloatArray, ...]) -> dict[str, Any]:
        B = self.num_envs
        e = self._errors
        infos: dict[str, Any] = {}
        values: dict[str, Any] = dict(zip(EXCITATION_REWARD_TERMS, terms, strict=True))
        values.update(
            {
                "error": (e[:, 0] + e[:, 1] + e[:, 2]) / 3.0,
                "error_inertia": e[:, 0].copy(),
                "error_com": e[:, 1].copy(),
                "error_mass": e[:, 2].copy(),
                "estimate_pi": self._estimate.copy(),
                "outside_workspace": self._outside,
                "over_speed": self._over_speed,
                "time": self._steps * self.dt,
                "elapsed_steps": self._steps.copy(),
            }
        )
        mask = np.ones(B, dtype=bool)
        for key, value in values.items():
            infos[key] = value
            infos[f"_{key}"] = mask
        return infos

    def _autoreset(self, idx: NDArray[np.intp], infos: dict[str, Any]) -> dict[str, Any]:
        """Same-step autoreset of the sub-envs ``idx``: their final observation and info go to
        ``final_obs`` / ``final_info``; their entries of the step's arrays become the reset's."""
        B = self.num_envs
        final_obs = np.full(B, None, dtype=object)
        final_info: dict[str, Any] = {}
        mask = np.zeros(B, dtype=bool)
        mask[idx] = True
        for key in list(infos):
            if key.startswith("_"):
                continue
            value = infos[key]
            final_info[key] = value.copy()
            final_info[f"_{key}"] = mask.copy()
        for i in idx.tolist():
            final_obs[i] = self._obs[i].copy()
            reset_info = self._reset_one(i, None, None)
            for key in ("error", "error_inertia", "error_com", "error_mass", "estimate_pi"):
                infos[key][i] = reset_info[key]
            for key in EXCITATION_REWARD_TERMS:
                infos[key][i] = 0.0
            infos["outside_workspace"][i] = infos["over_speed"][i] = False
            infos["time"][i] = 0.0
            infos["elapsed_steps"][i] = 0
        infos["final_obs"], infos["_final_obs"] = final_obs, mask
        infos["final_info"], infos["_final_info"] = final_info, mask.copy()
        return infos

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()


class _NoiseStreams:
    """Each sub-env's per-step standard normals, drawn ``chunk`` steps ahead in one call per
    sub-env: a Generator's ``standard_normal`` keeps no state between calls, so one draw of
    ``chunk · n`` numbers is the same stream as ``chunk`` draws of n, which is what the single env
    draws.  The generator is then ahead of the single env's; :meth:`sync` (before a reset, which
    draws from it) puts it back where the single env's is: the state at the chunk's start, and the
    draws of the steps taken."""

    def __init__(self, B: int, n: int, chunk: int) -> None:
        self.n, self.chunk = n, chunk
        self.buf = np.empty((B, chunk, n))
        self.pos = np.full(B, chunk)  # next unused step of each chunk (chunk: none left)
        self.start: list[dict[str, Any] | None] = [None] * B  # generator state at the chunk's start
        self.rngs: list[np.random.Generator | None] = [None] * B
        self.rows = np.arange(B)

    def attach(self, i: int, rng: np.random.Generator) -> None:
        """Sub-env i draws from ``rng`` from now on (after its reset)."""
        self.rngs[i] = rng
        self.start[i] = None
        self.pos[i] = self.chunk

    def sync(self, i: int) -> None:
        """Put sub-env i's generator where the single env's is (before its reset draws)."""
        state, used = self.start[i], int(self.pos[i])
        rng = self.rngs[i]
        if rng is not None and state is not None and used < self.chunk:
            rng.bit_generator.state = state
            if used:
                rng.standard_normal(used * self.n)
        self.start[i] = None
        self.pos[i] = self.chunk

    def draw(self, out: FloatArray) -> None:
        """This step's n numbers of every sub-env into ``out`` (B, n)."""
        if self.n == 0:
            return
        pos = self.pos
        for i in np.flatnonzero(pos >= self.chunk).tolist():
            rng = self.rngs[i]
            self.start[i] = rng.bit_generator.state
            rng.standard_normal(out=self.buf[i])
            pos[i] = 0
        np.copyto(out, self.buf[self.rows, pos])
        pos += 1


class _CompiledStep:
    """The vector env's step with its per-robot arithmetic in the compiled kernels of
    :mod:`freeflyer_env.envs.vector_kernels` (numba imported on the first compiled env): the same
    quantities in the same order as the numpy step (the information summary's singular values by
    one-sided Jacobi instead of LAPACK's SVD, equal to rounding), with the SDP reads, the infos and
    the autoresets shared with it."""

    def __init__(self, B: int) -> None:
        from freeflyer_env.envs import vector_kernels

        self.k = vector_kernels
        # (step-internal masks, reused; the arrays that reach the infos are made per step)
        self.last = np.zeros(B, dtype=bool)
        self.changed = np.zeros(B, dtype=bool)
        self.solve = np.zeros(B, dtype=bool)

    def step(
        self, env: FreeFlyerExcitationVectorEnv, wrench_cmd: FloatArray
    ) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray, dict[str, Any]]:
        k = self.k
        e0 = env.envs[0]
        wrench, dist = env._actuate(wrench_cmd)
        env._states = integrate_intervals(env._states, env._models, wrench, env.dt, dist, "numba")
        env._steps += 1
        steps, obs, B = env._steps, env._obs, env.num_envs
        terminated, last = np.empty(B, dtype=bool), self.last
        ws, sp = np.empty(B), np.empty(B)
        env._outside, env._over_speed = np.empty(B, dtype=bool), np.empty(B, dtype=bool)
        k.observe_and_penalise(
            env._states, env._reference, steps, env.episode_steps, e0._max_pos_sq, e0._max_omega_sq,
            e0.workspace_half_width, e0.workspace_margin, e0.workspace_weight, e0.max_angular_speed,
            e0.max_linear_speed, e0.speed_weight, obs, terminated, last, ws, sp, env._outside,
            env._over_speed,
        )  # fmt: skip
        if env._twist_noisy:
            env._measure_twists(obs)
        est = env._estimator
        est.update(env._last_pose, wrench_cmd)
        env._last_pose[:] = obs[:, OBS_POSE]
        changed, solve = self.changed, self.solve
        k.take_estimates(
            est.from_data, est.ls_consistent, est.pi, env._estimate, last, steps, e0.solve_every, changed,
            solve,
        )  # fmt: skip
        if solve.any():
            for i in np.flatnonzero(solve).tolist():
                pi = est.consistent_estimate(i, env._estimate[i])
                if pi is not None:
                    env._estimate[i] = pi
                    changed[i] = True
        r_est, r_term, rewards, truncated = np.empty(B), np.empty(B), np.empty(B), np.empty(B, dtype=bool)
        k.score_and_reward(
            changed, env._estimate, env._truth, env._truth_terms, e0.com_floor_m, e0.error_floor,
            e0.error_ceiling, e0.estimate_weight, env._errors, env._log_error, env._from_data, env._prior,
            env._inertia_norm, env._est, steps, env.episode_steps, ws, sp, terminated,
            e0.termination_penalty, e0.workspace_weight + 2.0 * e0.speed_weight, obs, r_est, r_term,
            rewards, truncated,
        )  # fmt: skip
        est = env._estimator
        k.information_features(est.r_aug, env._eig_scale, est.n_rows, steps, e0.solve_every, env._eig)
        obs[:, 14:24] = env._eig
        infos = env._infos((r_est, ws, sp, r_term))
        done = terminated | truncated
        if done.any():
            infos = env._autoreset(np.flatnonzero(done), infos)
        return obs.copy(), rewards, terminated, truncated, infos
