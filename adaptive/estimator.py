"""Online inertial-parameter estimation from a stream of poses and commanded wrenches.

:class:`OnlineEstimator` takes one sample per control step, ``update(t, pose, wrench_B, twist_B)``,
forms the regressor rows that the new sample completes (Richardson DQVI4,
docs/richardson.md#richardson-rows; DQVI, docs/dqvi.md#regressor-rows; or FD forward,
docs/fd.md#fd-schemes), adds them to a recursive QR (docs/estimation.md#recursive-qr) and returns
an :class:`~adaptive.results.EstimateResult`: the current estimate of π and a
:class:`~adaptive.results.Status`.  With ``consistency="always"`` every estimate it returns
satisfies ``P(π) ≻ 0`` (docs/consistency.md#the-sdp); with ``"lazy"`` the consistent estimate is
computed when read (:meth:`OnlineEstimator.consistent_estimate`).

Sample convention (docs/conventions.md#state-layouts, docs/contracts.md#robot-logs):
``pose = [p_I (3), q_IB (4, w first)]`` (q and −q alike), the commanded body wrench ``[τ_B; F_B]``
(torque about B) held from its stamp until the next command, the optional body twist ``[ω_B; v_B]``.
Synchronous samples (pose and command together) go through ``update``; separate pose and command
streams through ``add_pose`` / ``add_command`` in merged time order (:mod:`adaptive.streams`).

Time stamps (docs/irregular.md).  Any increasing ``t`` [s], best relative to the first sample.
``h`` is the typical step (``h=None``: the median of the first ``TYPICAL_STEP_COUNT`` pose steps,
the estimates warming up until then).  Steps within ``TIME_STEP_RTOL`` of h keep the precomputed
uniform rows; other stencils get the variable-step rows (DQVI; DQVI4 as the step-ratio rows of
docs/irregular.md#fourth-order-on-irregular-grids; FD's difference quotient over each step's own
length).  What else uses h, and its rule on irregular steps:

* gaps: a step longer than ``GAP_FACTOR_SYNC`` h (``update``: a missing row) or a pose interval
  longer than ``GAP_FACTOR_ASYNC`` h (``add_pose``: an outage) forms no row (:attr:`OnlineEstimator.gaps`);
* smoothing works in samples: ``smooth="auto"`` turns it off at the first irregular step (and for
  asynchronous streams); a fixed window restarts at a gap and refuses other irregular steps;
* IV lags, change detection, recall and the dropped blocks after a change count blocks, not
  seconds; change times are the recorded sample times;
* the row-noise inflation of the standard errors uses the uniform node-wrench weights of the
  method (the variable-step weights differ from them at first order in the jitter);
* rejected steps: ``|ω|`` times the step's own length; runs of rejections are joined within h/2.

The estimator is the public face of collaborators with one job each:

* :class:`adaptive.smoothing_frontend.SmoothingFrontEnd`: poses as given, the ``smooth="auto"``
  decision, or a streaming smoother (rows, hence estimates, delayed by ``window // 2`` samples);
* :class:`adaptive.stencil.Stencil`: the rings, the shift register, the step guard, and the block
  ``[H̄ | T̄]`` a sample completes;
* :class:`adaptive.change_manager.ChangeManager`: the current :class:`adaptive.fit.Fit`, declared
  and detected changes, the bank of earlier fits and their recall;
* :class:`adaptive.consistent_solve.ConsistentSolve`: excitation test, LS or IV solution, the
  Cholesky test and the SDP, the fallback result.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.accelerate import resolve_backend
from adaptive.change_manager import FIT, WARM, ChangeManager
from adaptive.changes import (
    DEFAULT_CONFIRM,
    DEFAULT_CUSUM_THRESHOLD,
    DEFAULT_RELATIVE_FLOOR,
    DEFAULT_THRESHOLD,
    ChangeEvent,
    ResidualChangeDetector,
)
from adaptive.consistent_solve import CONSISTENCY_MODES, SDP_SOLVERS, ConsistentSolve, consistency_mode
from adaptive.dualquat import QUAT_NORM_TOL
from adaptive.estimator_state import EstimatorState
from adaptive.inertia import CONSISTENCY_EPS, InertialParameters
from adaptive.log_estimation import EstimationRun, estimate_from_log
from adaptive.log_model import PHYSICAL_RANGE
from adaptive.outliers import OUTLIER_MODES, CommandScreen, OutlierScreen, ScreenMethods, hold_offsets
from adaptive.regressors import DEFAULT_MAX_STEP_ANGLE, dqvi_half_blocks
from adaptive.results import (
    DetectorStatistics,
    DuplicateSampleWarning,
    EstimateResult,
    GapWarning,
    RejectedStep,
    RejectedStepWarning,
    SolverStats,
    Status,
    restamp,
    with_fields,
)
from adaptive.smoothing.auto import FirstFit, auto_max_window, auto_smooth_samples
from adaptive.smoothing_frontend import SmoothingFrontEnd, validate_smooth
from adaptive.stencil import (
    GAP_FACTOR_ASYNC,
    GAP_FACTOR_SYNC,
    NODE_LAG,
    TIME_STEP_RTOL,
    Stencil,
    row_noise_inflation,
)
from adaptive.streams import _F64, MIN_STEP, StreamInput, StreamMethods, _pose_list, _sample_list, _time

FloatArray = NDArray[np.float64]

__all__ = [
    "CONSISTENCY_MODES",
    "GAP_FACTOR_ASYNC",
    "GAP_FACTOR_SYNC",
    "METHODS",
    "SDP_SOLVERS",
    "TIME_STEP_RTOL",
    "ChangeEvent",
    "DetectorStatistics",
    "DuplicateSampleWarning",
    "EstimateResult",
    "EstimationRun",
    "GapWarning",
    "OnlineEstimator",
    "RejectedStep",
    "RejectedStepWarning",
    "SolverStats",
    "Status",
    "auto_max_window",
    "auto_smooth_samples",
    "dqvi_half_blocks",
    "estimate_from_log",
    "row_noise_inflation",
]

#: Regressor methods: Richardson DQVI4 (default), DQVI, FD forward (needs twists).
METHODS = ("dqvi4", "dqvi", "fd")
_NDARRAY = np.ndarray
_POSE_SHAPE, _WRENCH_SHAPE = (7,), (6,)


def _pose_wrench_lists(pose: ArrayLike, wrench_B: ArrayLike) -> tuple[list[float], list[float]]:
    """``update``'s pose (quaternion normalised) and wrench as lists (copies of the caller's values).
    One call: float64 arrays of the right shapes, finite values within ``PHYSICAL_RANGE`` and a
    unit quaternion are checked here; anything else goes to ``_pose_list`` and ``_sample_list``,
    which raise in that order."""
    if (
        type(pose) is _NDARRAY
        and type(wrench_B) is _NDARRAY
        and pose.dtype is _F64
        and wrench_B.dtype is _F64
        and pose.shape == _POSE_SHAPE
        and wrench_B.shape == _WRENCH_SHAPE
    ):
        p, wrench = pose.tolist(), wrench_B.tolist()
        # One C call: the norm of all 13 entries is NaN or inf for a non-finite entry, and within
        # the range only if every entry is; a finite sample beyond it takes the exact checks below.
        if math.hypot(*p, *wrench) <= PHYSICAL_RANGE:
            qn = math.sqrt(p[3] * p[3] + p[4] * p[4] + p[5] * p[5] + p[6] * p[6])
            if abs(qn - 1.0) <= QUAT_NORM_TOL:
                if qn != 1.0:
                    p[3:] = [p[3] / qn, p[4] / qn, p[5] / qn, p[6] / qn]  # (as _pose_list)
                return p, wrench
    return _pose_list(pose), _sample_list(wrench_B, 6, "wrench_B")


@functools.lru_cache(maxsize=1)
def _compiled_kernels() -> None:
    """Compile (or load from numba's cache) the estimator's kernels once per process."""
    from adaptive._estimator_kernels import warm_up

    warm_up()


def _check_options(o: dict[str, Any]) -> dict[str, Any]:
    """Validated constructor options (ValueError naming the argument and the expected form)."""
    if o["method"] not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {o['method']!r}")
    if o["h"] is not None:
        bad = f"h: expected a positive sample period in seconds (>= {MIN_STEP:g}) or None, got {o['h']!r}"
        try:
            h = o["h"] = float(o["h"])
        except (TypeError, ValueError):
            raise ValueError(bad) from None
        if not (math.isfinite(h) and h >= MIN_STEP):
            raise ValueError(bad)
    if o["outliers"] not in OUTLIER_MODES:
        raise ValueError(f"outliers: expected one of {', '.join(OUTLIER_MODES)}, got {o['outliers']!r}")
    lam = o["forgetting"] = float(o["forgetting"])
    if not (0.0 < lam <= 1.0):
        raise ValueError(f"forgetting: expected a factor lambda in (0, 1], got {lam!r}")
    if not isinstance(o["detect_changes"], (bool, np.bool_)):
        raise ValueError(f"detect_changes: expected a bool, got {o['detect_changes']!r}")
    iv = o["instruments"]
    if iv is not None and (isinstance(iv, bool) or not isinstance(iv, (int, np.integer)) or iv < 4):
        raise ValueError(f"instruments: expected None or a lag of at least 4 blocks, got {iv!r}")
    o["instruments"] = None if iv is None else int(iv)
    o["smooth"] = validate_smooth(o["smooth"])
    if isinstance(o["smooth"], int) and o["method"] == "fd":
        raise ValueError(
            f"smooth: method 'fd' uses the given twists, not the poses, so smooth={o['smooth']} does "
            "nothing; differentiate noisy poses with adaptive.smoothing.twists_from_poses instead"
        )
    rot = o["max_step_rotation_rad"] = float(o["max_step_rotation_rad"])
    if not (0.0 < rot <= math.pi / 2):
        raise ValueError(f"max_step_rotation_rad: expected a value in (0, pi/2], got {rot!r}")
    if not isinstance(o["min_rows"], (int, np.integer)) or o["min_rows"] < 10:
        raise ValueError(f"min_rows: expected an integer >= 10, got {o['min_rows']!r}")
    rc = o["excitation_rcond"] = float(o["excitation_rcond"])
    if not (0.0 <= rc < 1.0):
        raise ValueError(f"excitation_rcond: expected a value in [0, 1), got {rc!r}")
    eps = o["eps"] = float(o["eps"])
    if not (eps >= 0.0 and math.isfinite(eps)):
        raise ValueError(f"eps: expected a non-negative margin, got {eps!r}")
    mrs = o["max_relative_std"]
    if mrs is not None:
        mrs = o["max_relative_std"] = float(mrs)
        if not (mrs > 0.0 and math.isfinite(mrs)):
            raise ValueError(f"max_relative_std: expected a positive number or None, got {mrs!r}")
    o["consistency"] = consistency_mode(o["consistency"])
    if o["sdp_solver"] not in SDP_SOLVERS:
        raise ValueError(f"sdp_solver: expected one of {', '.join(SDP_SOLVERS)}, got {o['sdp_solver']!r}")
    return o


def _scaled(R: FloatArray, scale: ArrayLike | None) -> FloatArray:
    """``R S`` with ``S = diag(scale)`` (R itself without a scale)."""
    if scale is None:
        return R
    s = np.asarray(scale, dtype=float)
    if s.shape != (10,) or not np.all(np.isfinite(s)):
        raise ValueError(f"scale: expected 10 finite column scales (one per entry of pi), got {s.shape}")
    return R * s


def _detector(
    threshold: float, confirm: int, cusum: float | None, relative_floor: float
) -> ResidualChangeDetector:
    """The change detector of the estimator's ``change_*`` options."""
    cusum_threshold = math.inf if cusum is None else cusum
    return ResidualChangeDetector(
        threshold, confirm, cusum_threshold=cusum_threshold, relative_floor=relative_floor
    )


def _iv_memory(instruments: int | None, smooth: str | int, h: float) -> int | None:
    """Blocks the IV sums remember: the lag plus twice the largest smoothing delay (None: no IV)."""
    if instruments is None:
        return None
    widest = smooth if isinstance(smooth, int) else auto_max_window(h)
    return instruments + 2 * (widest // 2) + 1


def _first_fit(buffer: list[Any], method: str, h: float, max_rot: float) -> FirstFit:
    """The auto rule's first fit (:data:`~adaptive.smoothing.auto.FirstFit`): a nested estimator
    over the buffered samples smoothed with the window, with the given changes declared."""

    def first_fit(window: int, change_times: list[float]) -> tuple[float, float] | None:
        trial = OnlineEstimator(method, h, smooth=window, max_step_rotation_rad=max_rot)
        pending = list(change_times)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RejectedStepWarning)
            for sample in buffer:
                trial.update(sample[0], sample[1], sample[2], sample[3])
                while pending and pending[0] <= sample[0] + 1e-9 * h:
                    trial.declare_change(pending.pop(0))
        first = trial.estimate
        params, rel = first.params, first.relative_std
        if params is None or rel is None:
            return None
        return float(np.linalg.norm(params.com_B)), rel["com_m"]

    return first_fit


class OnlineEstimator(StreamMethods, ScreenMethods, EstimatorState):
    """Streaming inertial-parameter estimator (DQVI4 / DQVI / FD rows, recursive QR, SDP).

    Arguments:
        method: ``"dqvi4"`` (Richardson DQVI; default), ``"dqvi"`` or ``"fd"`` (FD forward; needs
            ``twist_B`` at every sample).
        h: the typical sample step [s], or None to take it from the data (module doc: the rules
            for irregular steps).
        consistency: ``"always"`` (or True, default): enforce ``P(π) ⪰ εI`` at every update (every
            returned estimate is then physically consistent); ``"lazy"``: :meth:`update` returns the
            least-squares fit (its Cholesky test in ``ls_consistent``) and :meth:`consistent_estimate`
            solves the SDP when it is read; ``"none"`` (or False): no constraint.
        prior: parameters returned until the data determine π (and kept when they stop doing so);
            an :class:`InertialParameters`, a mapping or a π 10-vector.  A fallback only (no
            regularisation).  Must be physically consistent unless ``consistency`` is "none".
        forgetting: exponential forgetting factor λ ∈ (0, 1] of the recursive QR (1 = none); a
            block j steps old has weight λ^j.
        detect_changes: test every new block against the fit before it enters it
            (docs/changes.md#residual-test): a failing block is held out; ``change_confirm``
            consecutive failures confirm a change, which restarts the fit (the last good estimate
            is kept until the new data determine π; blocks whose stencils may straddle the change
            are dropped).  Confirmed changes are in :attr:`changes` and in the result's ``change``.
        change_threshold, change_confirm, change_cusum, change_relative_floor: the detector's
            threshold on the normalised innovation (default 30), the consecutive failures that confirm
            a change (2), the CUSUM's alarm level (30; None = off; docs/changes.md#cusum) and its
            model-error floor δ (1e-3; 0 = off); see :class:`adaptive.changes.ResidualChangeDetector`.
        recall_fits: with change detection, keep the fits of the last parameter states (up to 4)
            and, after a change, test the first new blocks against them as well; a fit that explains
            8 new blocks (e.g. the robot without its payload after a release) is resumed with the new
            blocks added (:attr:`recalls`; docs/changes.md#restart-and-recall).  Default True.
        smooth: pose smoothing, ``"auto"`` (default; docs/smoothing.md#auto-rule) | ``"none"`` | an
            odd window ≥ 5 (cubic biweight fit; rows delayed by ``window // 2`` samples).
            :attr:`smoothing_window`, :attr:`smoothing_delay`, :attr:`smoothing_messages` report it.
            ``"auto"`` returns WARMING_UP with the prior until it has decided.  Not with ``"fd"``.
        max_step_rotation_rad: reject steps whose rotation per sample exceeds this (0, π/2]
            (docs/dqvi.md#step-rejection); default :data:`adaptive.regressors.DEFAULT_MAX_STEP_ANGLE`.
        min_rows: rows needed before the first estimate from data (default 30, i.e. 5 blocks).
        excitation_rcond: the fit is used only while the reciprocal condition number of the
            column-equilibrated R is at least this (default 1e-6; docs/estimation.md#excitation-test);
            without forgetting the test is sticky once passed (information only grows).
        eps: the margin ε of ``P(π) ⪰ εI`` (default 1e-6, units of π).
        keep_rows: keep every block added to the fit in :attr:`rows` as ``(node_time, H̄, T̄)``.
        max_relative_std: if set, a fit is used (CONVERGED) only once the
            :attr:`EstimateResult.relative_std` of the inertia and of the mass are both at most this.
        instruments: None (least squares) or a lag L ≥ 4 [blocks]: instrumental variables with the
            block ``L + 2·d`` blocks earlier as the instrument (d: the smoothing delay), for noisy
            applied wrenches (docs/estimation.md#instrumental-variables).  The detector still tests
            the least-squares fit; the IV sums belong to the fit (banked and resumed with it).
        sdp_solver: ``"auto"`` (the certified active-set Newton, clarabel as its fallback) or
            ``"clarabel"`` (every constrained solve by clarabel); counts: :attr:`solver_stats`.
        outliers: ``"hold_out"`` (default): screen the raw samples for isolated pose glitches and
            wrench spikes and hold out the rows that touch them (:attr:`outliers`, the result's
            ``outliers``; docs/outliers.md); ``"off"``: every sample is fitted.
        backend: ``"auto"`` (default: numba when installed, overridden by ``FREEFLYER_BACKEND``),
            ``"numba"`` or ``"numpy"`` (:func:`adaptive.accelerate.resolve_backend`): with numba the
            DQVI4 register and uniform blocks and the QR update run as compiled kernels
            (docs/estimation.md#the-compiled-path; equal to the numpy path to rounding).
    """

    def __init__(
        self,
        method: str = "dqvi4",
        h: float = 0.05,
        *,
        consistency: bool | str = True,
        prior: Any = None,
        forgetting: float = 1.0,
        detect_changes: bool = False,
        smooth: str | int = "auto",
        max_step_rotation_rad: float = DEFAULT_MAX_STEP_ANGLE,
        min_rows: int = 30,
        excitation_rcond: float = 1e-6,
        eps: float = CONSISTENCY_EPS,
        keep_rows: bool = False,
        max_relative_std: float | None = None,
        change_threshold: float = DEFAULT_THRESHOLD,
        change_confirm: int = DEFAULT_CONFIRM,
        recall_fits: bool = True,
        change_cusum: float | None = DEFAULT_CUSUM_THRESHOLD,
        change_relative_floor: float = DEFAULT_RELATIVE_FLOOR,
        instruments: int | None = None,
        sdp_solver: str = "auto",
        outliers: str = "hold_out",
        backend: str | None = "auto",
    ) -> None:
        o = _check_options(dict(locals()))
        self.backend = resolve_backend(backend)
        self.outlier_mode = outliers
        self.method, self.forgetting = o["method"], o["forgetting"]
        self.h: float | None = o["h"]
        self.consistency, self.sdp_solver, self.eps = o["consistency"], sdp_solver, o["eps"]
        self.detect_changes, self.smooth, self.instruments = (
            bool(detect_changes),
            o["smooth"],
            o["instruments"],
        )
        self.max_step_rotation_rad, self.min_rows = o["max_step_rotation_rad"], int(min_rows)
        self.excitation_rcond, self.max_relative_std = o["excitation_rcond"], o["max_relative_std"]
        self.keep_rows, self.recall_fits = bool(keep_rows), bool(recall_fits)
        self.prior: InertialParameters | None = None
        if prior is not None:
            self.prior = InertialParameters.coerce(prior, "prior")
            if self.consistency != "none":
                self.prior.require_consistent("prior")
        self._options = (change_threshold, change_confirm, change_cusum, change_relative_floor, sdp_solver)
        self._input = StreamInput()
        self._fusion = None  # the gyro's attitude fusion (set_gyro_model)
        self._position_fusion = None  # the accelerometer's position fusion (set_accel_model)
        self._raw_poses: dict[float, list[float]] = {}  # measured poses while smooth="auto" decides
        self._pose_noise_model = None  # the declared pose error (set_pose_noise_model)
        self._build(0.05 if self.h is None else self.h)

    def _build(self, h: float) -> None:
        """The collaborators for the typical step h [s] (again once ``h=None`` has found it)."""
        prior_pi = None if self.prior is None else self.prior.pi
        detector = _detector(*self._options[:4]) if self.detect_changes else None
        iv_memory = _iv_memory(self.instruments, self.smooth, h)
        self._stencil = Stencil(self.method, h, self.max_step_rotation_rad)  # add_pose: the async gap
        self._tol = TIME_STEP_RTOL * h
        com = None if self.prior is None else float(np.linalg.norm(self.prior.com_B))
        self._front = SmoothingFrontEnd(self.smooth, self.method, h, prior_pi, com, self.backend)
        self._front.noise_model = self._pose_noise_model
        self._changes = ChangeManager(
            self.method, h, self.forgetting, detector, self.recall_fits, self.keep_rows,
            self.instruments, iv_memory, self._stencil, self._front,
        )  # fmt: skip
        solver_class = ConsistentSolve
        if self.backend == "numba":  # docs/estimation.md#the-compiled-path
            _compiled_kernels()
            from adaptive._estimator_kernels import CompiledSolve

            solver_class = CompiledSolve
        self._solver = solver_class(
            self.consistency, self.eps, self.min_rows, self.forgetting, self.excitation_rcond,
            self.max_relative_std, row_noise_inflation(self.method), self._options[4], prior_pi,
        )  # fmt: skip
        if self.backend == "numba":
            self._stencil.use_kernels()
            self._changes.fit.qr.use_kernels()
        self._screen = OutlierScreen(h, TIME_STEP_RTOL) if self.outlier_mode == "hold_out" else None
        self._held = None  # a suspicious sample held back one sample by the screen
        self._held_command = None  # a suspicious command (and the poses after it) until the next one
        self._command_screen = CommandScreen()
        self._outliers: list[tuple[float, str]] = []
        self._n_raw = 0  # samples received
        self._t_prev: float | None = None
        self._latest = self._solver.fallback(self._changes.fit, None, Status.WARMING_UP, (), 0)

    # ------------------------------------------------------------------ state
    def _restart(self, keep_estimate: bool, replay: bool = False) -> None:
        """The one reset routine.  ``replay=False`` (:meth:`reset`): a new stream; ``replay=True``
        (the auto smoothing decision): forget everything the provisional fit produced, keep the
        sample count and time, and apply the declared changes again in the replay."""
        t_prev, n_raw = self._t_prev, self._n_raw
        if not keep_estimate:
            self._solver.forget()
        self._changes.clear(replay)
        if replay:
            self._stencil.clear_records()
        self._stencil.clear()
        self._front.clear()
        if replay:  # the replayed samples are the screened ones: hold out the outliers' rows again
            pending = self._changes.hold.pending
            for t_o, kind in self._outliers:
                offsets = hold_offsets(self.method, kind)
                if offsets is not None and kind != "command":
                    pending.append((t_o, offsets))
        else:
            self._input.clear()
            if self._fusion is not None:
                self._fusion.clear()
            if self._position_fusion is not None:
                self._position_fusion.clear()
            self._raw_poses.clear()
            if self._screen is not None:
                self._screen.clear()
            self._held = self._held_command = None
        self._n_raw, self._t_prev = (n_raw, t_prev) if replay else (0, None)
        t = t_prev if replay else self._latest.t
        self._latest = self._solver.fallback(self._changes.fit, t, Status.WARMING_UP, (), self._n_raw)

    def reset(self, keep_estimate: bool = True) -> None:
        """Forget every row and the sample history (the next sample starts a new stream); with
        ``keep_estimate`` the last good estimate (else the prior) is returned until the new data
        determine π again, otherwise the prior.  Rejected-step records are kept."""
        self._restart(keep_estimate)

    @property
    def n_samples(self) -> int:
        return self._n_raw

    @property
    def n_rows(self) -> int:
        return self._changes.fit.n_rows

    @property
    def estimate(self) -> EstimateResult:
        """The latest :class:`EstimateResult` (also returned by :meth:`update`)."""
        return self._latest

    # ------------------------------------------------------------------ update
    def update(
        self, t: float, pose: ArrayLike, wrench_B: ArrayLike, twist_B: ArrayLike | None = None
    ) -> EstimateResult:
        """Add the synchronous sample at time ``t`` [s]: ``pose = [p_I, q_IB]`` (7,), the commanded
        body wrench ``[τ_B; F_B]`` (6,) held from t until the next sample, and optionally the body
        twist ``[ω_B; v_B]`` (6,).  The same rows as ``add_pose(t, pose, twist_B)`` followed by
        ``add_command(t, wrench_B)``, but a step longer than ``GAP_FACTOR_SYNC`` typical steps is a
        missing row (its command is unknown: no stencil crosses it; :attr:`gaps`).

        Any increasing ``t``: steps within ``TIME_STEP_RTOL`` of h use the precomputed uniform rows,
        others the variable-step rows (docs/irregular.md#variable-step-rows).  A repeated stamp drops
        the sample (exact duplicates counted in :attr:`n_duplicates`, a different sample ignored with
        a :class:`~adaptive.results.DuplicateSampleWarning`).  Returns the new
        :class:`EstimateResult`.  Raises ValueError (state unchanged) for a bad shape, a non-finite
        value, a quaternion norm off by more than ``QUAT_NORM_TOL``, a missing twist for
        ``method="fd"``, time going backwards, or a non-uniform step while poses are smoothed.
        """
        if type(t) is not float or not math.isfinite(t):  # (a finite float passes as it is)
            t = _time(t)
        p, wrench = _pose_wrench_lists(pose, wrench_B)
        twist = None if twist_B is None else _sample_list(twist_B, 6, "twist_B")
        if twist is None and self.method == "fd":
            raise ValueError("twist_B: method 'fd' needs the body twist [omega_B; v_B] (6,) at every sample")
        if self._fusion is not None:  # IMU samples (set_gyro_model): the fused attitude (and position)
            p = self._fuse_pose(t, p)
        t_prev = self._t_prev
        if t_prev is None or not abs(t - t_prev - self.h) <= self._tol:  # type: ignore[operator]
            if t_prev is None or t <= t_prev or self._tol < 0.0 or self._front.state is not None:
                return self._update_general(t, p, wrench, twist)
            # (an irregular step, smoothing off: the stencil forms variable-step rows or a gap)
        # ---- accepted
        self._t_prev = t
        self._n_raw += 1
        screen = self._screen
        if screen is not None:
            if self._held is not None or self._changes.declared:
                return self._screened(t, p, wrench, twist, None)
            if screen.observe(t, p, wrench):
                return self._hold(t, p, wrench, twist, None)
        front = self._front
        state = front.state
        if state is None:
            return self._ingest(t, p, wrench, twist, t)
        if state == "on":  # (the smoothing window is set: one call less than front.push)
            return front.push_smoothed(self, t, p, wrench, twist, t)
        return front.push(self, t, p, wrench, twist)

    def _ingest(
        self, t: float, p: list[float], wrench: list[float], twist: list[float] | None, t_out: float
    ) -> EstimateResult:
        """Add a validated sample (after smoothing, if any: then ``t`` lags the newest input time
        ``t_out``, which the result carries) to the stencil and the fit."""
        messages: list[str] = []
        st = self._stencil
        cm = self._changes
        hold = cm.hold
        if hold.pending:  # an outlier sample reaches the stencil (after any smoothing delay)
            hold.index_pending(t, st.n)
        block = st.push(t, p, wrench, twist, messages)
        if block is None:
            if st.n == 1:
                self._latest = self._solver.fallback(
                    self._changes.fit, t_out, Status.WARMING_UP, (), self._n_raw
                )
            else:
                self._latest = self._restamp(t_out, Status.REJECTED_STEP if st.missed else None, messages)
            return self._latest
        node = st.node
        if hold.ranges and hold.is_held(node):  # its stencil touches an outlier sample
            cm.n_outlier_blocks += 1
            self._latest = self._restamp(t_out, None, messages)
            return self._latest
        if cm.declared:
            event = cm.apply_declared(t, node, messages)
            if event is not None:
                self._latest = self._solver.fallback(
                    cm.fit, t_out, Status.WARMING_UP, messages, self._n_raw, change=event
                )
                return self._latest
        if cm.detector is not None:
            action, event = cm.detect(t, node, messages)
            if action is FIT:
                result = self._solver.solve(
                    cm.fit, t, messages, self._n_raw, st.n, self._latest.excitation_rcond, t_out
                )
                self._latest = result if event is None else with_fields(result, change=event)
            elif action is WARM:
                self._latest = self._solver.fallback(
                    cm.fit, t_out, Status.WARMING_UP, messages, self._n_raw, change=event
                )
            else:
                self._latest = self._restamp(t_out, None, messages)
            return self._latest
        fit = cm.fit
        if node <= hold.until:  # may straddle a declared change
            cm.n_dropped += 1
            self._latest = self._restamp(t_out, None, messages)
        elif not fit.add_block(block, st.block_flat, t, messages):
            self._latest = self._restamp(t_out, None, messages)
        else:
            if fit.iv is not None:
                fit.iv.add(st.block_H, st.block_T, cm.iv_lag)
            if self.keep_rows:
                t_node = t - NODE_LAG[self.method] * self.h if st.irregular_from is None else st.node_time()  # type: ignore[operator]
                cm.rows.append((t_node, st.block_H.copy(), st.block_T.copy()))
            self._latest = self._solver.solve(  # (not via _solve: one call less in the hot path)
                fit, t, messages, self._n_raw, st.n, self._latest.excitation_rcond, t_out
            )
        return self._latest

    def _restamp(self, t: float, status: Status | None, messages: Any) -> EstimateResult:
        """The previous result re-stamped with time t (no new rows this sample)."""
        return restamp(self._latest, t, status, self._n_raw, messages)

    def _publish(self, result: EstimateResult, message: str) -> EstimateResult:
        """``result`` with ``message`` appended (the auto smoothing decision): a new object (results
        are never changed), which replaces the latest if it was."""
        out = with_fields(result, warnings=(*result.warnings, message))
        if result is self._latest:
            self._latest = out
        return out

    def _auto_decision(self, final: bool) -> tuple[int | str | None, str]:
        """The ``smooth="auto"`` rule on the front end's buffer, with the declared changes and, when
        there is no prior, a first fit of the buffer for the CoM offset."""
        front = self._front
        buffer = front.buffer
        if self._raw_poses:  # IMU fusion: the rule's noise model is the measured poses' (streams.py)
            front.buffer = self._measured_buffer(buffer)
        try:
            first_fit = _first_fit(front.buffer, self.method, self.h, self.max_step_rotation_rad)
            return front.decide(final, self._changes.declared_all, first_fit)
        finally:
            front.buffer = buffer

    def declare_change(self, t_change: float | None = None) -> None:
        """Tell the estimator that the body changed at ``t_change`` [s] (default: the time of the
        latest sample), e.g. from a gripper's contact switch (docs/changes.md#declared-changes).

        Applied in the sample stream (after any smoothing delay): blocks whose stencils end by
        ``t_change`` stay in the fit, blocks that straddle it are dropped, and the first block that
        sees the new body starts a new fit, as for a detected change (in :attr:`changes` with
        ``test="declared"``).  Declare promptly: blocks fitted before are not taken back.
        """
        if self._t_prev is None:
            raise ValueError("declare_change: no sample yet (declare a change after the first update)")
        t_c = self._t_prev if t_change is None else float(t_change)
        if not math.isfinite(t_c):
            raise ValueError(f"t_change: expected a finite time in seconds, got {t_change!r}")
        self._changes.declare(t_c)

    # ------------------------------------------------------------------ information and consistency
    def fit_factors(self) -> tuple[FloatArray, FloatArray]:
        """Copies of the least-squares fit's ``(R, z)`` (R 10×10 upper triangular, z (10,)): the
        fit's cost is ``‖Rπ − z‖² + rss`` (docs/estimation.md#recursive-qr)."""
        qr = self._changes.fit.qr
        return qr.R, qr.z

    def information_matrix(self, scale: ArrayLike | None = None) -> FloatArray:
        """``S RᵀR S`` (10×10): the forgetting-weighted Gram matrix ``Σ λ^j H̄ᵀH̄`` of the rows in the
        fit (wrench units), with ``S = diag(scale)`` if given (e.g. typical sizes of π's entries);
        zeros before any row (docs/information.md#fisher-information)."""
        R = _scaled(self._changes.fit.qr.R, scale)
        return R.T @ R

    def information_singular_values(self, scale: ArrayLike | None = None) -> FloatArray:
        """Singular values (10,, descending) of ``R S``: their squares are the eigenvalues of
        :meth:`information_matrix` with the same ``scale``."""
        return np.linalg.svd(_scaled(self._changes.fit.qr.R, scale), compute_uv=False)

    @property
    def row_noise_span(self) -> tuple[int, float]:
        """``(window, τ)``: the pose smoothing window in samples (1 unsmoothed) and the rows' noise
        correlation time τ (docs/changes.md#correlated-rows): how far the rows' errors correlate."""
        return self._front.window or 1, self._front.correlation_time

    def consistent_estimate(self, prior: ArrayLike | None = None) -> EstimateResult:
        """A physically consistent estimate of the current fit, computed when read and cached until
        the next :meth:`update` (the point of ``consistency="lazy"``; works in every mode).

        The latest result if it passes the Cholesky test of ``P(π) − εI``, else the SDP on the fit's
        (R, z) (docs/consistency.md#the-sdp) with ``prior`` as its pull in unexcited directions and
        the fallback (default: the last consistent estimate, else the prior), which is returned
        (``from_data`` False) without a fit from data or when the solve fails (SOLVER_FAILURE).
        """
        return self._solver.consistent_estimate(self._latest, self._changes.fit, _prior_vector(prior))


def _prior_vector(prior: ArrayLike | None) -> FloatArray | None:
    """``prior`` of :meth:`OnlineEstimator.consistent_estimate` as a π 10-vector.

    A float π vector is taken as it is (finite entries and a non-zero mass checked): the
    excitation env passes its last estimate at every solve, and the round trip through
    :class:`InertialParameters` would cost far more than the check.  Anything else goes through
    :meth:`InertialParameters.coerce`."""
    if prior is None:
        return None
    if isinstance(prior, np.ndarray) and prior.shape == (10,) and prior.dtype == np.float64:
        if not (np.isfinite(prior).all() and prior[9] != 0.0):
            raise ValueError(f"prior: expected a finite pi 10-vector with a non-zero mass, got {prior!r}")
        return prior
    return InertialParameters.coerce(prior, "prior").pi
