"""The single ``FreeFlyerExcitation-v0`` on the vector env's compiled kernels
(docs/vector_env.md#the-single-env-on-the-compiled-kernels).

With numba (the ``fast`` extra) and a configuration the batched estimator supports (exact pose
sensors, no payload events, ``estimator_method="dqvi4"``, no rendering), the single env's step is
:class:`CompiledExcitationStep`: one call of :func:`freeflyer_env.envs._single_kernels.excitation_step`
(two or three when the excitation test or an SDP read is due) and a thin Python shell (the action's
shape, the generator's draws, the info dict).  Its estimator is a one-robot
:class:`~adaptive.batch.BatchEstimator`, the vector env's: the same DQVI4 rows and recursive QR as
:class:`~adaptive.estimator.OnlineEstimator`, so the episodes are the numpy path's to rounding
(docs/vector_env.md#equivalence); :class:`BatchRobotEstimator` reads it with the estimator's read
API.

The one-robot arrays are views of two packed buffers (floats, bools) whose layout is
:data:`FLOAT_FIELDS` / :data:`BOOL_FIELDS`: a compiled call's dispatch costs per argument.  This
module does not import numba (the kernel module does, on the first compiled env).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from adaptive.accelerate import resolve_backend
from adaptive.batch import STATUS_CODES, BatchEstimator
from adaptive.results import EstimateResult, SolverStats, Status

FloatArray = NDArray[np.float64]

__all__ = [
    "BOOL_FIELDS",
    "FLOAT_FIELDS",
    "PARAMS",
    "BatchRobotEstimator",
    "CompiledExcitationStep",
    "compiled_step_for",
    "compiled_step_unsupported",
]

#: The env's constants, in the float buffer's ``params`` field (index = position).
PARAMS: tuple[str, ...] = (
    "dt",
    "max_pos_sq",
    "max_omega_sq",
    "half_width",
    "margin",
    "workspace_weight",
    "max_angular_speed",
    "max_linear_speed",
    "speed_weight",
    "com_floor_m",
    "error_floor",
    "error_ceiling",
    "estimate_weight",
    "termination_penalty",
    "per_step_max",
    "episode_steps",
    "solve_every",
    "actuation_noisy",
    "disturbed",
    "max_step_rotation_rad",
    "min_rows",
    "eps",
    "mass_z2",
)
PARAM_INDEX = {name: i for i, name in enumerate(PARAMS)}
#: The float buffer: ``(name, size)`` in order.  ``terms`` = the reward terms in
#: ``EXCITATION_REWARD_TERMS`` order; ``info`` = what the step's info copies (see ``_INFO``).
FLOAT_FIELDS: tuple[tuple[str, int], ...] = (
    ("state", 13),
    ("out", 13),
    ("table", 30),
    ("action", 6),
    ("wrench_cmd", 6),
    ("wrench", 6),
    ("dist", 6),
    ("reference", 7),
    ("obs", 35),
    ("last_pose", 7),
    ("truth", 10),
    ("truth_terms", 6),
    ("prior", 10),
    ("estimate", 10),
    ("errors", 3),
    ("log_error", 1),
    ("eig_scale", 10),
    ("inertia_norm", 1),
    ("eig", 10),
    ("est", 11),
    ("terms", 4),
    ("reward", 1),
    ("scale", 6),
    ("limits", 6),
    ("noise_std", 6),
    ("dist_std", 6),
    ("params", len(PARAMS)),
)
BOOL_FIELDS: tuple[str, ...] = (
    "terminated",
    "last",
    "outside",
    "over_speed",
    "changed",
    "solve",
    "truncated",
    "from_data",
)


def _offsets(fields: tuple[tuple[str, int], ...]) -> tuple[dict[str, int], int]:
    out, pos = {}, 0
    for name, size in fields:
        out[name] = pos
        pos += size
    return out, pos


FLOAT_OFFSETS, _N_FLOAT = _offsets(FLOAT_FIELDS)
BOOL_OFFSETS = {name: i for i, name in enumerate(BOOL_FIELDS)}
_SIZES = dict(FLOAT_FIELDS)


def compiled_step_for(env: Any, backend: str | None) -> CompiledExcitationStep | None:
    """The compiled step of ``env`` for its ``backend`` argument, or None (the numpy step):
    ``"auto"`` (:func:`adaptive.accelerate.resolve_backend`) takes the compiled step when numba
    is installed and :func:`compiled_step_unsupported` finds nothing; ``"numba"`` for an
    unsupported configuration is a ValueError naming the reason."""
    if resolve_backend(backend) != "numba":
        return None
    why = compiled_step_unsupported(env)
    if why is None:
        return CompiledExcitationStep(env)
    if backend == "numba":
        raise ValueError(f"backend: 'numba' does not support {why}; use backend='numpy'")
    return None


def compiled_step_unsupported(env: Any) -> str | None:
    """Why ``env`` (a :class:`~freeflyer_env.envs.excitation.FreeFlyerExcitationEnv`) cannot run
    on the compiled step, or None: the batched estimator's configuration (exact pose sensors, no
    payload events, ``dqvi4``) and no rendering (the trail is the numpy step's)."""
    if env.sensor_noise.pose_enabled:
        return "pose noise (the single env's estimator smooths)"
    if not (isinstance(env._payload_spec, tuple) and len(env._payload_spec) == 0):
        return "payload events"
    if env.estimator_method != "dqvi4":
        return "estimator_method"
    if env.render_mode is not None:
        return "rendering"
    return None


class BatchRobotEstimator:
    """Robot ``i`` of a :class:`~adaptive.batch.BatchEstimator` with the read API of
    :class:`~adaptive.estimator.OnlineEstimator` that the excitation env's users read:
    :attr:`estimate`, :attr:`n_rows`, :attr:`n_samples`, :meth:`information_matrix`,
    :meth:`information_singular_values`, :meth:`fit_factors`, :meth:`consistent_estimate` and
    :attr:`solver_stats`.  Read it; the env feeds it."""

    method = "dqvi4"

    def __init__(self, batch: BatchEstimator, i: int = 0) -> None:
        self._batch, self._i = batch, int(i)
        self.h = batch.h

    @property
    def n_samples(self) -> int:
        return int(self._batch.n_samples[self._i])

    @property
    def n_rows(self) -> int:
        return int(self._batch.n_rows[self._i])

    @property
    def estimate(self) -> EstimateResult:
        """The latest result (built when read): π, status, counts, ``from_data``, ``ls_consistent``."""
        b, i = self._batch, self._i
        n = self.n_samples
        from_data = bool(b.from_data[i])
        rss = float(b.r_aug[i, 10, 10] ** 2)
        return EstimateResult(
            t=None if n == 0 else (n - 1) * b.h,
            pi=b.pi[i].copy(),
            status=STATUS_CODES[int(b.status[i])],
            n_samples=n,
            n_rows=self.n_rows,
            rss=rss,
            excitation_rcond=math.nan,
            constraint_active=False,
            from_data=from_data,
            R=b.r_aug[i, :10, :10].copy() if from_data else None,
            ls_consistent=bool(b.ls_consistent[i]) if from_data else None,
        )

    def fit_factors(self) -> tuple[FloatArray, FloatArray]:
        """Copies of the fit's ``(R, z)``."""
        return self._batch.factors(self._i)

    def information_matrix(self, scale: Any = None) -> FloatArray:
        """``S RᵀR S`` (10×10), as :meth:`OnlineEstimator.information_matrix`."""
        R = self._batch.r_aug[self._i, :10, :10]
        if scale is not None:
            R = R * np.asarray(scale, dtype=float)
        return R.T @ R

    def information_singular_values(self, scale: Any = None) -> FloatArray:
        """Singular values (10,, descending) of ``R S``."""
        return self._batch.information_singular_values(scale, [self._i])[0]

    def consistent_estimate(self, prior: Any = None) -> EstimateResult:
        """The physically consistent estimate of the current fit (the SDP on an inconsistent fit,
        docs/consistency.md#the-sdp; cached until the next sample); ``from_data`` False (the
        estimate as it is) without a fit from data or when the solve fails."""
        latest = self.estimate
        prior_pi = latest.pi if prior is None else np.asarray(prior, dtype=float)
        pi = self._batch.consistent_estimate(self._i, prior_pi)
        if pi is None:
            latest.from_data = False
            return latest
        latest.pi = np.array(pi, dtype=float)
        latest.constraint_active = not bool(self._batch.ls_consistent[self._i])
        if latest.constraint_active:
            latest.status = Status.CONVERGED
        return latest

    @property
    def solver_stats(self) -> SolverStats:
        """Counts and total time of this robot's SDP solves so far."""
        return self._batch.solver_stats(self._i)


class CompiledExcitationStep:
    """The single env's step on the compiled kernels (see the module docstring): the packed
    buffers, the one-robot :class:`~adaptive.batch.BatchEstimator` and the Python shell around
    :func:`~freeflyer_env.envs._single_kernels.excitation_step`."""

    def __init__(self, env: Any) -> None:
        from freeflyer_env.envs import _single_kernels

        self._k = _single_kernels
        self.F = np.zeros(_N_FLOAT)
        self.Bv = np.zeros(len(BOOL_FIELDS), dtype=bool)
        self.I = np.zeros(1, dtype=np.int64)  # [steps, the estimator's integers]
        self.estimator = BatchEstimator(1, env.control_dt, backend="numba")
        est = self.estimator
        self._compiled = est._compiled
        params = {
            "dt": env.control_dt,
            "max_pos_sq": env._max_pos_sq,
            "max_omega_sq": env._max_omega_sq,
            "half_width": env.workspace_half_width,
            "margin": env.workspace_margin,
            "workspace_weight": env.workspace_weight,
            "max_angular_speed": env.max_angular_speed,
            "max_linear_speed": env.max_linear_speed,
            "speed_weight": env.speed_weight,
            "com_floor_m": env.com_floor_m,
            "error_floor": env.error_floor,
            "error_ceiling": env.error_ceiling,
            "estimate_weight": env.estimate_weight,
            "termination_penalty": env.termination_penalty,
            "per_step_max": env.workspace_weight + 2.0 * env.speed_weight,
            "episode_steps": env.episode_steps,
            "solve_every": env.solve_every,
            "actuation_noisy": float(env._actuation_noisy),
            "disturbed": float(env._disturbed),
            "max_step_rotation_rad": est.max_step_rotation_rad,
            "min_rows": est.min_rows,
            "eps": est.eps,
            "mass_z2": est._mass_z2,
        }
        self.field("params")[:] = [float(params[name]) for name in PARAMS]
        self.field("scale")[:] = env._action_scale
        self.field("limits")[:] = env.actuators.limits
        self.field("noise_std")[:] = env.actuators.noise_std
        self.field("dist_std")[:] = env.disturbance.std
        self.n_draw = 6 * (int(env._actuation_noisy) + int(env._disturbed))
        self.twist_noisy = env.sensor_noise.twist_enabled
        self._no_draws = np.zeros(0)
        self._views()
        self.view = BatchRobotEstimator(self.estimator)

    @staticmethod
    def check_options(options: dict[str, Any] | None) -> None:
        """ValueError for reset options the compiled step does not support (payload events); the
        env's reset checks the rest (a non-mapping is its error)."""
        if isinstance(options, Mapping) and options.get("payloads") not in (None, [], ()):
            raise ValueError(
                "options['payloads']: the compiled step has no payload events; use backend='numpy'"
            )

    def field(self, name: str) -> FloatArray:
        """The float buffer's field ``name`` (a view)."""
        o = FLOAT_OFFSETS[name]
        return self.F[o : o + _SIZES[name]]

    def _views(self) -> None:
        """Pack the estimator's arrays after the env's fields (:func:`pack_arrays`) and make the
        views the shell reads."""
        est, c = self.estimator, self._compiled
        est.status = est.status.astype(np.int64)  # (one integer buffer; the codes are the same)
        starts, inputs, values = c.sparse
        sparse = _Sparse(starts, inputs, values)
        owners = {"est": est, "cu": c, "sparse": sparse}
        self.F, f_off = pack_arrays(self.F[:_N_FLOAT], [(owners[o], a) for o, a in _EST_FLOATS])
        self.Bv, b_off = pack_arrays(self.Bv[: len(BOOL_FIELDS)], [(owners[o], a) for o, a in _EST_BOOLS])
        self.I, i_off = pack_arrays(self.I[:1], [(owners[o], a) for o, a in _EST_INTS])
        c.sparse = (sparse.starts, sparse.inputs, sparse.values)
        self.offsets = np.array(f_off + b_off + i_off, dtype=np.int64)
        self.steps = self.I[:1]
        self.state = self.field("state")
        self.obs = self.field("obs")
        self._info_block = slice(FLOAT_OFFSETS["wrench_cmd"], FLOAT_OFFSETS["wrench"] + 6)
        self._terms_errors = slice(FLOAT_OFFSETS["errors"], FLOAT_OFFSETS["errors"] + 3)
        self._terms = slice(FLOAT_OFFSETS["terms"], FLOAT_OFFSETS["terms"] + 4)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in ("_k", "state", "obs", "steps", "_compiled"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        from freeflyer_env.envs import _single_kernels

        self.__dict__.update(state)
        self._k = _single_kernels
        self._compiled = self.estimator._compiled
        self._views()  # (the unpickled arrays are copies: packed again)

    # ------------------------------------------------------------------ episode
    def start_episode(self, env: Any, obs: FloatArray) -> None:
        """Copy the env's episode (after its reset: robot, start state, prior, truth) into the
        buffers and restart the estimator with the prior."""
        f = self.field
        f("state")[:] = env._state
        f("table")[:] = env._model.constants
        f("reference")[:] = env._reference
        f("obs")[:] = obs
        f("last_pose")[:] = obs[:7]
        f("truth")[:] = env._truth_pi
        t = env._truth_pi.tolist()
        rt = [t[6] / t[9], t[7] / t[9], t[8] / t[9]]
        f("truth_terms")[:] = [
            float(np.dot(env._truth_pi[:6], env._truth_pi[:6])),
            abs(t[9]),
            *rt,
            max(math.sqrt(rt[0] * rt[0] + rt[1] * rt[1] + rt[2] * rt[2]), env.com_floor_m),
        ]
        f("prior")[:] = env._prior_pi
        f("estimate")[:] = env._prior_pi
        f("errors")[:] = env._errors
        f("log_error")[0] = env._log_error
        f("eig_scale")[:] = env._eig_scale
        f("inertia_norm")[0] = env._inertia_norm
        f("eig")[:] = 0.0
        f("est")[:] = 0.0
        self.Bv[:] = False
        self.steps[0] = 0
        self.estimator.reset([0], env._prior_pi)
        env._state = self.state  # (the compiled step advances it in place)

    # ------------------------------------------------------------------ step
    def step(self, env: Any, action: Any) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        """One env step (the single env's ``step`` on this path)."""
        if env._needs_reset:
            raise ResetNeeded("step: call reset() before the first step of the env")
        env._state = self.state  # (a copy after unpickling: the buffer's view again)
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"action: expected 6 numbers (normalised wrench [tau; F]), got {action!r}"
            ) from None
        if a.shape != (6,):
            raise ValueError(f"action: expected shape (6,) (normalised wrench [tau; F]), got {a.shape}")
        values = a.tolist()  # (checked before the draws: a bad action leaves the env unchanged)
        if not all(map(math.isfinite, values)):
            raise ValueError(f"action: contains non-finite values {values}")
        draws = env.np_random.standard_normal(self.n_draw) if self.n_draw else self._no_draws
        k = self._k
        F, Bv, steps = self.F, self.Bv, self.steps
        code = k.excitation_step(k.PHASE_START, F, Bv, self.I, a, draws, self.offsets)
        if code != k.DONE:
            code = self._resume(env, code, a, draws)
        env._steps = int(steps[0])
        if self.twist_noisy:
            from freeflyer_env.sensors import measure_twist

            self.obs[7:13] = measure_twist(self.obs[7:13], env.sensor_noise, env.np_random)
        block = F[self._info_block].copy()
        r_est, r_ws, r_sp, r_term = F[self._terms].tolist()
        e_i, e_c, e_m = F[self._terms_errors].tolist()
        terminated, _last, outside, over_speed, _c, _s, truncated = Bv[:7].tolist()
        s = self.state
        t = env._steps * env.control_dt
        info = {
            "pose_I": s[_POSE_FROM_STATE],
            "twist_B": s[7:13].copy(),
            "wrench_B": block[6:12],
            "params": env._pi.copy(),
            "event": None,
            "wrench_commanded_B": block[0:6],
            "time": t,
            "reward_estimate": r_est,
            "reward_workspace": r_ws,
            "reward_speed": r_sp,
            "reward_termination": r_term,
            "estimate_pi": F[self._estimate].copy(),
            "estimate_status": STATUS_CODES[int(self.estimator.status[0])].value,
            "error": (e_i + e_c + e_m) / 3.0,
            "error_inertia": e_i,
            "error_com": e_c,
            "error_mass": e_m,
            "outside_workspace": outside,
            "over_speed": over_speed,
            "nominal": env._nominal_name,
        }
        reward = sum((r_est, r_ws, r_sp, r_term))  # (the single env's sum of the terms)
        return self.obs.copy(), reward, terminated, truncated, info

    _estimate = slice(FLOAT_OFFSETS["estimate"], FLOAT_OFFSETS["estimate"] + 10)

    def _resume(self, env: Any, code: int, a: FloatArray, draws: FloatArray) -> int:
        """Serve the kernel's requests (the excitation test, an SDP read) and resume it; raise on
        its errors, as the numpy path."""
        k = self._k
        while True:
            if code == k.NEED_EXCITATION_TEST:
                self._compiled._excitation_tests(np.flatnonzero(self._compiled.pending))
                phase = k.PHASE_ESTIMATE
            elif code == k.NEED_SDP:
                pi = self.estimator.consistent_estimate(0, self.field("estimate").copy())
                if pi is not None:
                    self.field("estimate")[:] = pi
                    self.Bv[BOOL_OFFSETS["changed"]] = True
                phase = k.PHASE_SCORE
            else:
                self._raise(env, code, a)
            code = k.excitation_step(phase, self.F, self.Bv, self.I, a, draws, self.offsets)
            if code == k.DONE:
                return code

    def _raise(self, env: Any, code: int, a: FloatArray) -> None:
        k = self._k
        if code == k.BAD_ACTION:
            raise ValueError(f"action: contains non-finite values {a.tolist()}")
        if code == k.TOO_MANY_SUBSTEPS:
            raise ValueError(
                "state/wrench_B: the body would turn by more than the simulator allows in one step "
                "(more than MAX_SUBSTEPS substeps): check the units of the state and wrench"
            )
        if code == k.NON_FINITE_STATE:
            env._steps = int(self.steps[0])
            raise RuntimeError(
                f"simulation state became non-finite at t = {env._steps * env.control_dt:g} s: {self.state}"
            )
        raise ValueError("poses, wrenches: the estimator rejected the sample (non-finite or overflowing)")


_POSE_FROM_STATE = np.array([4, 5, 6, 0, 1, 2, 3])

#: The one-robot estimator's arrays packed after the env's fields, in the kernel's order
#: (``(owner, attribute)``: the :class:`~adaptive.batch.BatchEstimator`, its compiled update, the
#: sparse block matrix).
_EST_FLOATS = (
    ("est", "_poses"),
    ("est", "_w_prev"),
    ("est", "_register"),
    ("est", "_u"),
    ("est", "r_aug"),
    ("est", "pi"),
    ("est", "last_good"),
    ("est", "prior_pi"),
    ("cu", "blocks"),
    ("sparse", "values"),
)
_EST_BOOLS = (
    ("est", "_step_ok"),
    ("est", "excited"),
    ("est", "from_data"),
    ("est", "ls_consistent"),
    ("est", "has_last_good"),
    ("cu", "pending"),
    ("cu", "new"),
)
_EST_INTS = (
    ("est", "_I1"),
    ("est", "_I2"),
    ("sparse", "starts"),
    ("sparse", "inputs"),
    ("est", "n_samples"),
    ("est", "n_rows"),
    ("est", "status"),
)


class _Sparse:
    """The compiled update's sparse block matrix as attributes (for :func:`pack_arrays`)."""

    def __init__(self, starts: NDArray[np.int64], inputs: NDArray[np.int64], values: FloatArray) -> None:
        self.starts, self.inputs, self.values = starts, inputs, values


def pack_arrays(head: NDArray[Any], arrays: list[tuple[Any, str]]) -> tuple[NDArray[Any], list[int]]:
    """One buffer ``[head, a_1, a_2, …]`` (``head``'s dtype) for the arrays ``getattr(owner, name)``;
    each attribute is replaced by a view of the buffer with its values and shape.  Returns the
    buffer and ``[offset_1, size_1, offset_2, size_2, …]`` (the compiled kernel's views)."""
    values = [np.asarray(getattr(owner, name)) for owner, name in arrays]
    total = len(head) + sum(v.size for v in values)
    buf = np.zeros(total, dtype=head.dtype)
    buf[: len(head)] = head
    pos, offsets = len(head), []
    for (owner, name), v in zip(arrays, values, strict=True):
        view = buf[pos : pos + v.size].reshape(v.shape)
        view[...] = v
        setattr(owner, name, view)
        offsets += [pos, v.size]
        pos += v.size
    return buf, offsets
