"""What :class:`~adaptive.estimator.OnlineEstimator` returns: :class:`EstimateResult` (one per
update, read-only), its :class:`Status`, the records of rejected steps, and read-only views of the
estimator's SDP counters (:class:`SolverStats`) and change detector (:class:`DetectorStatistics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from adaptive.changes import ChangeEvent
from adaptive.inertia import InertialParameters, pseudo_inertia_lambda_min

FloatArray = NDArray[np.float64]

__all__ = [
    "BETTER_MODEL_LEVEL",
    "DetectorStatistics",
    "DuplicateSampleWarning",
    "EstimateResult",
    "GapWarning",
    "RejectedStep",
    "RejectedStepWarning",
    "SolverStats",
    "Status",
    "better_model_threshold",
    "residual_reduction",
    "restamp",
    "with_fields",
]


class Status(str, Enum):
    """Status of an :class:`EstimateResult` (the value is the lower-case name, used in traces)."""

    #: Fewer rows than ``min_rows`` so far: the prior (or None) is returned.
    WARMING_UP = "warming_up"
    #: Rows are rank deficient / ill-conditioned (e.g. a robot at rest, or rotating about one axis):
    #: the last good estimate or the prior is returned, never the fit.
    INSUFFICIENT_EXCITATION = "insufficient_excitation"
    #: The data determine π; the returned estimate is this step's fit (consistent if requested).
    CONVERGED = "converged"
    #: The SDP did not return a consistent solution: the last good estimate or the prior is kept.
    SOLVER_FAILURE = "solver_failure"
    #: The newest sample completed no row because a step in the stencil was rejected (aliasing /
    #: rotation per sample above the threshold); the estimate is the previous one.
    REJECTED_STEP = "rejected_step"


class RejectedStepWarning(UserWarning):
    """A sample step rotated too far to be represented or fitted; its rows were not formed."""


class GapWarning(UserWarning):
    """A gap in the samples (a missing row, a pose outage): no row crosses it, the fit goes on."""


class DuplicateSampleWarning(UserWarning):
    """A sample repeated a time stamp: an exact duplicate was dropped, a different one ignored."""


@dataclass(frozen=True)
class RejectedStep:
    """A rejected step ``[t_start, t_end]``: rotation angle ``angle_rad`` of the poses, the larger
    ``|ω| h`` of the two ends (None without twists) and the reason."""

    t_start: float
    t_end: float
    angle_rad: float
    omega_h_rad: float | None
    reason: str


@dataclass(eq=False)
class EstimateResult:
    """One estimate.  Read-only: the estimator never changes a result after returning it (the class
    is not frozen only because a frozen dataclass is several times slower to build, in the hot path).

    Attributes:
        t: time [s] of the newest sample (None before the first update).
        pi: the estimate's π (10,) or None (no prior and no estimate yet).
        status: see :class:`Status`.
        n_samples: samples received; ``n_rows``: regressor rows (6 per block) in the fit.
        rss: residual sum of squares of the LS fit (wrench units², with forgetting).
        lambda_min_P: ``λ_min(P(pi))`` of the returned estimate (None if ``pi`` is None).
        excitation_rcond: reciprocal condition estimate of the column-equilibrated R (0 … 1); with
            ``forgetting = 1`` and once excited it is re-evaluated every 20 samples only (the last
            value is repeated in between), because the test can then no longer fail.
        constraint_active: True when this step's estimate came from the SDP (LS was inconsistent).
        from_data: True when ``pi`` is this step's fit; False when it is the prior / last good one.
        warnings: messages issued during this update (e.g. a rejected step).
        R: the fit's triangular factor (10×10) when ``from_data`` (else None); used by
            :attr:`standard_errors`.
        noise_inflation: the factor c of :attr:`standard_errors` for the method's correlated row
            noise (:func:`~adaptive.stencil.row_noise_inflation`; 1 for white rows).
        change: the :class:`~adaptive.changes.ChangeEvent` confirmed at this update (change
            detection), else None.
        ls_consistent: for a fit from data with ``consistency`` "always" or "lazy": whether the
            least-squares π passed the Cholesky test of ``P(π) − εI`` (None when not tested).
        outliers: times [s] of the samples found to be outliers at this update (a pose glitch or a
            wrench spike, docs/outliers.md; their rows are held out); all of them:
            :attr:`OnlineEstimator.outliers <adaptive.estimator.OnlineEstimator.outliers>`.

    CONVERGED means "the data determine π and the answer is consistent", not "accurate": right
    after the excitation starts the fit rests on few rows.  :attr:`relative_std` quantifies it.
    """

    t: float | None
    pi: FloatArray | None
    status: Status
    n_samples: int
    n_rows: int
    rss: float
    excitation_rcond: float
    constraint_active: bool
    from_data: bool
    warnings: tuple[str, ...] = ()
    R: FloatArray | None = None
    change: ChangeEvent | None = None
    noise_inflation: float = 1.0
    ls_consistent: bool | None = None
    outliers: tuple[float, ...] = ()

    @cached_property
    def standard_errors(self) -> FloatArray | None:
        """Standard errors of the LS fit's π (10,): ``c σ̂ ‖row_i(R⁻¹)‖`` with
        ``σ̂² = rss/(n_rows − 10)`` and ``c`` = :attr:`noise_inflation`; None without a fit from data.

        ``σ̂ ‖row_i(R⁻¹)‖`` is the OLS standard error for white rows.  The rows' wrench noise is
        not white: the node wrench of neighbouring nodes shares samples, and for regressors that
        vary slowly against the sample rate the OLS covariance is then ``c²`` times the white-row
        one, ``c = |Σw| / ‖w‖`` (:func:`~adaptive.stencil.row_noise_inflation`; see
        docs/estimation.md#standard-errors, which also gives the check against the exact sandwich
        covariance).  Valid for wrench noise; not calibrated for pose noise (errors in the
        regressors, or smoothed poses) or for bias-limited fits (DQVI and FD at the paper's noise,
        docs/table1.md).
        """
        if self.R is None or self.n_rows <= 10:
            return None
        R_inv, info = lapack.dtrtri(self.R, lower=0)
        if info != 0:
            return None
        sigma = self.noise_inflation * math.sqrt(self.rss / (self.n_rows - 10))
        return sigma * np.sqrt(np.einsum("ij,ij->i", R_inv, R_inv))

    @cached_property
    def relative_std(self) -> dict[str, float] | None:
        """Group uncertainties from :attr:`standard_errors`: ``inertia`` ‖se(J₆)‖/‖Ĵ₆‖, ``mass``
        se(m)/m̂ (relative) and ``com_m`` ‖se(m r)‖/m̂ [m] (absolute, as r may be 0)."""
        se = self.standard_errors
        if se is None or self.pi is None:
            return None
        pi = self.pi
        m = abs(float(pi[9]))
        return {
            "inertia": float(np.linalg.norm(se[:6]) / np.linalg.norm(pi[:6])),
            "mass": float(se[9] / m),
            "com_m": float(np.linalg.norm(se[6:9]) / m),
        }

    @cached_property
    def lambda_min_P(self) -> float | None:
        """``λ_min(P(pi))`` of the returned estimate (None if ``pi`` is None); computed on access."""
        return None if self.pi is None else pseudo_inertia_lambda_min(self.pi, check=False)

    @cached_property
    def params(self) -> InertialParameters | None:
        """The estimate as :class:`InertialParameters` (None if there is none)."""
        return None if self.pi is None else InertialParameters.from_pi(self.pi)

    @property
    def physically_consistent(self) -> bool:
        """True iff there is an estimate and ``P(π) ≻ 0``."""
        return self.lambda_min_P is not None and self.lambda_min_P > 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            "t": self.t,
            "status": self.status.value,
            "estimate": None if self.params is None else self.params.to_dict(),
            "physically_consistent": self.physically_consistent,
            "n_samples": self.n_samples,
            "n_rows": self.n_rows,
            "rss": self.rss,
            "lambda_min_P": self.lambda_min_P,
            "excitation_rcond": self.excitation_rcond,
            "constraint_active": self.constraint_active,
            "from_data": self.from_data,
            "relative_std": self.relative_std,
            "warnings": list(self.warnings),
            "change": None if self.change is None else self.change.to_dict(),
            "outliers": list(self.outliers),
        }


def restamp(
    prev: EstimateResult, t: float, status: Status | None, n_samples: int, messages: Any
) -> EstimateResult:
    """A new result: ``prev`` at time ``t`` with ``n_samples``, this update's ``messages`` and, if
    given, a new ``status`` (a sample that added no rows; ``change`` is not carried over)."""
    return EstimateResult(
        t,
        prev.pi,
        prev.status if status is None else status,
        n_samples,
        prev.n_rows,
        prev.rss,
        prev.excitation_rcond,
        prev.constraint_active,
        prev.from_data,
        tuple(messages),
        prev.R,
        None,
        prev.noise_inflation,
        prev.ls_consistent,
    )


def with_fields(
    r: EstimateResult,
    t: float | None = None,
    warnings: tuple[str, ...] | None = None,
    change: ChangeEvent | None = None,
    outliers: tuple[float, ...] | None = None,
) -> EstimateResult:
    """A copy of ``r`` with a new time, warnings, change or outliers (positional: cheaper than
    :func:`dataclasses.replace`, which the smoothing path would pay at every sample)."""
    return EstimateResult(
        r.t if t is None else t,
        r.pi,
        r.status,
        r.n_samples,
        r.n_rows,
        r.rss,
        r.excitation_rcond,
        r.constraint_active,
        r.from_data,
        r.warnings if warnings is None else warnings,
        r.R,
        r.change if change is None else change,
        r.noise_inflation,
        r.ls_consistent,
        r.outliers if outliers is None else outliers,
    )


@dataclass(frozen=True)
class SolverStats:
    """Counts of the estimator's SDP solves: ``n_solves``, their total wall time ``time_s`` [s] and
    how they were answered (``solved_by``: ``{"ls" | "active_set" | "sdp" | "none": count}``)."""

    n_solves: int
    time_s: float
    solved_by: dict[str, int]


@dataclass(frozen=True)
class DetectorStatistics:
    """Read-only view of the change detector (:class:`adaptive.changes.ResidualChangeDetector`):
    its threshold, the largest statistic of a passing block, the statistic of the last tested
    block (None before any), the current run of failing statistics, the CUSUM and its largest
    value that raised no alarm, and the counts of tested / failed blocks and single outliers."""

    threshold: float
    max_passing_statistic: float
    last_statistic: float | None
    run: tuple[float, ...]
    cusum: float
    max_cusum: float
    n_tested: int
    n_failed: int
    n_outliers: int


# ============================================================ adoption test
# Adoption tests of the adaptive agent: is a candidate model better than the model in force?
#
# The precision gate of :class:`~adaptive.adaptive_control.AdaptiveTrackingAgent` asks whether an
# estimate is precise *by itself* (relative standard errors ≤ 5 %).  After a grasp the model in force
# is the body without the payload, often half the new mass, and it costs more than a biased but
# better estimate (docs/docking.md#better-than-the-model-in-force).  The test here asks the data
# which of the two explains the fit's rows better.
#
# For a least-squares fit with factors ``(R, z)`` and minimum ``rss``, the residual sum of squares
# of the fit's rows at any π is ``S(π) = rss + ‖R(π − π̂)‖²`` (π̂ the fit).  The residual reduction
# from the model in force ``π_m`` to a candidate ``π_c``, in units of the rows' noise variance
# ``s² = (c σ̂)²`` (σ̂² = rss/(n − 10), c the method's row-noise inflation, as in the standard errors),
#
#     D = (S(π_m) − S(π_c)) / s² = (‖R(π_m − π̂)‖² − ‖R(π_c − π̂)‖²) / s²,
#
# is at most ``‖R(π_m − π̂)‖² / s²``, which is χ²₁₀-distributed when the model in force is the true
# body (Gaussian rows of that variance).  So ``D > χ²₁₀(1 − α)`` happens with probability at most
# α under the model in force: a false switch once in 1/α tests, whatever the candidate.

#: Default level α of the better-than-the-model test (a false switch once in 1000 tests, as the
#: inertia test of the agent).
BETTER_MODEL_LEVEL = 1e-3


def better_model_threshold(level: float = BETTER_MODEL_LEVEL, n_params: int = 10) -> float:
    """``χ²_n(1 − level)``: the threshold of :func:`residual_reduction` at that level (``n_params``
    the fit's parameters, 10 for π)."""
    level = float(level)
    if not 0.0 < level < 1.0:
        raise ValueError(f"level: expected a probability in (0, 1), got {level!r}")
    from scipy.stats import chi2

    return float(chi2.isf(level, n_params))


def residual_reduction(result: EstimateResult, model_pi: ArrayLike, candidate_pi: ArrayLike) -> float:
    """``D = (S(model) − S(candidate)) / s²``: how much better (positive) the candidate π explains
    the fit's rows than the model's π, in units of the rows' noise variance (the comment above).
    NaN without a least-squares fit from data with residual degrees of freedom (a result whose π
    came from the SDP, ``constraint_active``, is not the minimiser of ``S``)."""
    R, pi = result.R, result.pi
    if R is None or pi is None or result.constraint_active or result.n_rows <= 10 or not result.rss > 0.0:
        return math.nan
    s2 = result.noise_inflation**2 * result.rss / (result.n_rows - 10)
    dm = R.dot(np.asarray(model_pi, dtype=float) - pi)
    dc = R.dot(np.asarray(candidate_pi, dtype=float) - pi)
    return float((dm.dot(dm) - dc.dot(dc)) / s2)
