"""One step of the single ``FreeFlyerExcitation-v0`` as one compiled call (numba;
docs/vector_env.md#the-single-env-on-the-compiled-kernels).

:func:`excitation_step` runs, for the env's one robot, the vector env's compiled kernels in the
order of the single env's step: the action's check and clip, the actuation noise and disturbance
(from draws made in Python by the env's generator), the simulator's interval
(:func:`~freeflyer_env.envs.vector_kernels.advance_rows`), the observation, termination and
penalties, the estimator's sample and recursive QR (:func:`adaptive.batch_kernels.sample_rows_qr`),
the estimate refresh, the errors, rewards and features.  The one-robot arrays are 1-row views of
the env's packed buffers (:mod:`freeflyer_env.envs._excitation_fast` lays them out), so that a
call passes a few arrays: the dispatch of a compiled call costs per argument.

Two things stay in Python and split the call: the excitation test's rcond (LAPACK's ``dtrcon``,
until it first passes) and the SDP read of an inconsistent fit.  The kernel then returns
:data:`NEED_EXCITATION_TEST` or :data:`NEED_SDP` and the caller resumes it at the next phase.

This module imports numba: import it only through :mod:`freeflyer_env.envs._excitation_fast`.
"""

from __future__ import annotations

import math

from numba import njit

from adaptive.batch_kernels import sample_rows_qr
from freeflyer_env.envs._excitation_fast import BOOL_OFFSETS as _BO
from freeflyer_env.envs._excitation_fast import FLOAT_OFFSETS as _FO
from freeflyer_env.envs._excitation_fast import PARAM_INDEX as _PI
from freeflyer_env.envs.vector_kernels import (
    _B_IDX,
    _B_VAL,
    _BBAR_IDX,
    _BBAR_VAL,
    _COLS,
    _NNZ,
    _VALS,
    advance_rows,
    information_features,
    observe_and_penalise,
    score_and_reward,
    take_estimates,
)

__all__ = ["DONE", "NEED_EXCITATION_TEST", "NEED_SDP", "PHASE_ESTIMATE", "PHASE_SCORE", "excitation_step"]

#: Return codes of :func:`excitation_step` (errors: ``BAD_ACTION``, ``TOO_MANY_SUBSTEPS``,
#: ``NON_FINITE_STATE``, or ``ESTIMATOR_ERROR + code`` of ``sample_rows_qr``).
DONE, NEED_EXCITATION_TEST, NEED_SDP = 0, 1, 2
BAD_ACTION, TOO_MANY_SUBSTEPS, NON_FINITE_STATE, ESTIMATOR_ERROR = 10, 11, 12, 20
#: Where :func:`excitation_step` starts: the whole step, after the excitation test, after the SDP.
PHASE_START, PHASE_ESTIMATE, PHASE_SCORE = 0, 1, 2

# float buffer offsets (compile-time constants)
_STATE, _OUT, _TABLE = _FO["state"], _FO["out"], _FO["table"]
_ACTION, _WCMD, _WRENCH, _DIST = _FO["action"], _FO["wrench_cmd"], _FO["wrench"], _FO["dist"]
_REF, _OBS, _LAST_POSE = _FO["reference"], _FO["obs"], _FO["last_pose"]
_TRUTH, _TRUTH_TERMS, _PRIOR, _ESTIMATE = _FO["truth"], _FO["truth_terms"], _FO["prior"], _FO["estimate"]
_ERRORS, _LOG_ERROR, _EIG_SCALE, _INERTIA_NORM = (
    _FO["errors"],
    _FO["log_error"],
    _FO["eig_scale"],
    _FO["inertia_norm"],
)
_EIG, _EST, _TERMS, _REWARD = _FO["eig"], _FO["est"], _FO["terms"], _FO["reward"]
_SCALE, _LIMITS, _NOISE_STD, _DIST_STD, _PARAMS = (
    _FO["scale"],
    _FO["limits"],
    _FO["noise_std"],
    _FO["dist_std"],
    _FO["params"],
)
# bool buffer offsets
_TERMINATED, _LAST, _OUTSIDE = _BO["terminated"], _BO["last"], _BO["outside"]
_OVER_SPEED, _CHANGED, _SOLVE = _BO["over_speed"], _BO["changed"], _BO["solve"]
_TRUNCATED, _FROM_DATA_ENV = _BO["truncated"], _BO["from_data"]


def _p(name: str) -> int:
    """Offset of the env constant ``name`` in the float buffer."""
    return _PARAMS + _PI[name]


_DT, _MAX_POS_SQ, _MAX_OMEGA_SQ = _p("dt"), _p("max_pos_sq"), _p("max_omega_sq")
_HALF_WIDTH, _MARGIN, _WS_WEIGHT = _p("half_width"), _p("margin"), _p("workspace_weight")
_MAX_ANG, _MAX_LIN, _SP_WEIGHT = _p("max_angular_speed"), _p("max_linear_speed"), _p("speed_weight")
_COM_FLOOR, _ERR_FLOOR, _ERR_CEIL = _p("com_floor_m"), _p("error_floor"), _p("error_ceiling")
_EST_WEIGHT, _TERM_PEN, _PER_STEP_MAX = _p("estimate_weight"), _p("termination_penalty"), _p("per_step_max")
_EPISODE_STEPS, _SOLVE_EVERY = _p("episode_steps"), _p("solve_every")
_ACT_NOISY, _DISTURBED = _p("actuation_noisy"), _p("disturbed")
_MAX_ROT, _MIN_ROWS, _EPS, _MASS_Z2 = _p("max_step_rotation_rad"), _p("min_rows"), _p("eps"), _p("mass_z2")


@njit(cache=True, error_model="numpy")
def _rows(F, start, n):
    """``F[start:start + n]`` as a (1, n) array (one robot's row of a batched kernel)."""
    return F[start : start + n].reshape((1, n))


@njit(cache=True, error_model="numpy")
def _physics(F, Bv, steps, action, draws):
    """The step up to the estimator: the action's check and clip, the applied wrench and the
    disturbance, the interval, the observation's pose and twist, termination and penalties."""
    for t in range(6):
        if not math.isfinite(action[t]):
            return BAD_ACTION
    act = F[_ACT_NOISY] != 0.0
    dist = F[_DISTURBED] != 0.0
    for t in range(6):  # clip_action, then actuate (commanded + noise, saturated), as the single env
        a = action[t]
        if a > 1.0:
            a = 1.0
        elif a < -1.0:
            a = -1.0
        F[_ACTION + t] = a
        wc = a * F[_SCALE + t]
        F[_WCMD + t] = wc
        if act:
            w = wc + F[_NOISE_STD + t] * draws[t]
            lim = F[_LIMITS + t]
            w = max(w, -lim)
            F[_WRENCH + t] = min(w, lim)
        else:
            F[_WRENCH + t] = wc
    n_draw = 6 * (int(act) + int(dist))
    if dist:
        for t in range(6):
            F[_DIST + t] = F[_DIST_STD + t] * draws[n_draw - 6 + t]
    code = advance_rows(
        _rows(F, _STATE, 13), _rows(F, _TABLE, 30), _rows(F, _WRENCH, 6), _rows(F, _DIST, 6), dist,
        F[_DT], _rows(F, _OUT, 13), _NNZ, _COLS, _VALS, _B_IDX, _B_VAL, _BBAR_IDX, _BBAR_VAL,
    )  # fmt: skip
    if code == 0:
        return TOO_MANY_SUBSTEPS
    for t in range(13):
        F[_STATE + t] = F[_OUT + t]
    steps[0] += 1
    if code > 0:
        return NON_FINITE_STATE
    observe_and_penalise(
        _rows(F, _STATE, 13), _rows(F, _REF, 7), steps, int(F[_EPISODE_STEPS]), F[_MAX_POS_SQ],
        F[_MAX_OMEGA_SQ], F[_HALF_WIDTH], F[_MARGIN], F[_WS_WEIGHT], F[_MAX_ANG], F[_MAX_LIN],
        F[_SP_WEIGHT], _rows(F, _OBS, 35), Bv[_TERMINATED : _TERMINATED + 1], Bv[_LAST : _LAST + 1],
        F[_TERMS + 1 : _TERMS + 2], F[_TERMS + 2 : _TERMS + 3], Bv[_OUTSIDE : _OUTSIDE + 1],
        Bv[_OVER_SPEED : _OVER_SPEED + 1],
    )  # fmt: skip
    return DONE


@njit(cache=True, error_model="numpy")
def _view(buf, OFF, k):
    """The k-th packed array of ``buf`` (flat): ``buf[OFF[2k] : OFF[2k] + OFF[2k + 1]]``."""
    o = OFF[2 * k]
    return buf[o : o + OFF[2 * k + 1]]


@njit(cache=True, error_model="numpy")
def excitation_step(phase, F, Bv, I, action, draws, OFF):
    """One env step from ``phase`` (:data:`PHASE_START`: the whole step; ``PHASE_ESTIMATE``: after
    the caller's excitation test; ``PHASE_SCORE``: after its SDP read); see the module docstring.
    ``F``, ``Bv``, ``I``: the env's packed float, bool and integer buffers (the env's fields, then
    the one-robot :class:`~adaptive.batch.BatchEstimator`'s arrays at the offsets ``OFF``, in the
    order of ``_excitation_fast._EST_FLOATS``, ``_EST_BOOLS``, ``_EST_INTS``); ``I[0]`` the step
    count; ``action`` (6,) float64; ``draws`` the step's standard normals (actuation, then
    disturbance).  Returns :data:`DONE`, a request to the caller (:data:`NEED_EXCITATION_TEST`,
    :data:`NEED_SDP`) or an error code (state unchanged for ``BAD_ACTION`` and
    ``TOO_MANY_SUBSTEPS``)."""
    steps = I[0:1]
    poses = _view(F, OFF, 0).reshape((1, 3, 7))
    w_prev = _view(F, OFF, 1).reshape((1, 6))
    register = _view(F, OFF, 2)
    register = register.reshape((1, register.shape[0]))
    u = _view(F, OFF, 3).reshape((1, 23))
    r_aug = _view(F, OFF, 4).reshape((1, 11, 11))
    pi = _view(F, OFF, 5).reshape((1, 10))
    last_good = _view(F, OFF, 6).reshape((1, 10))
    prior_pi = _view(F, OFF, 7).reshape((1, 10))
    blocks = _view(F, OFF, 8).reshape((1, 6, 11))
    values = _view(F, OFF, 9)
    step_ok = _view(Bv, OFF, 10).reshape((1, 4))
    excited = _view(Bv, OFF, 11)
    from_data = _view(Bv, OFF, 12)
    ls_consistent = _view(Bv, OFF, 13)
    has_last_good = _view(Bv, OFF, 14)
    pending = _view(Bv, OFF, 15)
    new = _view(Bv, OFF, 16)
    I1 = _view(I, OFF, 17)
    I2 = _view(I, OFF, 18)
    starts = _view(I, OFF, 19)
    inputs = _view(I, OFF, 20)
    n_samples = _view(I, OFF, 21)
    n_rows = _view(I, OFF, 22)
    status = _view(I, OFF, 23)
    if phase == PHASE_START:
        code = _physics(F, Bv, steps, action, draws)
        if code != DONE:
            return code
        code = sample_rows_qr(
            _rows(F, _LAST_POSE, 7), _rows(F, _WCMD, 6), poses, w_prev, step_ok, register, u, I1, I2,
            starts, inputs, values, n_samples, n_rows, r_aug, blocks, F[_MAX_ROT], int(F[_MIN_ROWS]),
            F[_EPS], F[_MASS_Z2], excited, pi, from_data, ls_consistent, status, last_good,
            has_last_good, prior_pi, pending, new,
        )  # fmt: skip
        for t in range(7):
            F[_LAST_POSE + t] = F[_OBS + t]
        if code >= 0:
            return ESTIMATOR_ERROR + code
        if pending[0]:
            return NEED_EXCITATION_TEST
        phase = PHASE_ESTIMATE
    solve_every = int(F[_SOLVE_EVERY])
    if phase == PHASE_ESTIMATE:
        take_estimates(
            from_data, ls_consistent, pi, _rows(F, _ESTIMATE, 10), Bv[_LAST : _LAST + 1], steps,
            solve_every, Bv[_CHANGED : _CHANGED + 1], Bv[_SOLVE : _SOLVE + 1],
        )  # fmt: skip
        if Bv[_SOLVE]:
            return NEED_SDP
    episode_steps = int(F[_EPISODE_STEPS])
    score_and_reward(
        Bv[_CHANGED : _CHANGED + 1], _rows(F, _ESTIMATE, 10), _rows(F, _TRUTH, 10),
        _rows(F, _TRUTH_TERMS, 6), F[_COM_FLOOR], F[_ERR_FLOOR], F[_ERR_CEIL], F[_EST_WEIGHT],
        _rows(F, _ERRORS, 3), F[_LOG_ERROR : _LOG_ERROR + 1], Bv[_FROM_DATA_ENV : _FROM_DATA_ENV + 1],
        _rows(F, _PRIOR, 10), F[_INERTIA_NORM : _INERTIA_NORM + 1], _rows(F, _EST, 11), steps,
        episode_steps, F[_TERMS + 1 : _TERMS + 2], F[_TERMS + 2 : _TERMS + 3],
        Bv[_TERMINATED : _TERMINATED + 1], F[_TERM_PEN], F[_PER_STEP_MAX], _rows(F, _OBS, 35),
        F[_TERMS : _TERMS + 1], F[_TERMS + 3 : _TERMS + 4], F[_REWARD : _REWARD + 1],
        Bv[_TRUNCATED : _TRUNCATED + 1],
    )  # fmt: skip
    information_features(r_aug, _rows(F, _EIG_SCALE, 10), n_rows, steps, solve_every, _rows(F, _EIG, 10))
    for t in range(10):
        F[_OBS + 14 + t] = F[_EIG + t]
    return DONE
