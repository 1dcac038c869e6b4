"""Online detection of abrupt parameter changes (payload grasps / releases), ESTIMATOR_SPEC §10.

Test.  Before a new regressor block ``(H̄_k, T̄_k)`` (k rows, 6 for a body wrench) enters the
recursive least squares it is tested against the current fit.  The statistic is the *normalised
innovation*

    s_k = Δrss_k / (k σ̂²),     Δrss_k = rss(with the block) − λ·rss(without),
    σ̂² = rss / (rows_eff − 10),

where ``Δrss_k = eᵀ(I + H̄ (RᵀR)⁻¹ H̄ᵀ)⁻¹ e`` (``e = T̄_k − H̄_k π̂``) is the increase of the LS cost,
i.e. the innovation whitened by the parameter uncertainty of the fit; under "no change" and white
residuals ``s_k ≈ χ²_k / k`` (mean 1).  A block with ``s_k > threshold`` **fails**: it is held out
of the fit (and stays out: §10's pitfall — a block straddling the momentum jump of a physical grasp
has ``s ≈ 10⁵`` and, if fitted, inflates rss enough to mask every later failure).  A change is
**confirmed** when ``confirm`` consecutive blocks fail; a single failing block followed by a
passing one is an outlier (counted, still held out).

The estimator (:class:`adaptive.estimator.OnlineEstimator` with ``detect_changes=True``) then
restarts the fit: the QR is emptied, the last good estimate is kept as the prior until the new
data determine π again (and, with ``max_relative_std``, until they do so precisely), and every
block whose stencil may straddle the event is dropped: the new fit takes only blocks whose stencil
lies entirely after the stencil of the first failing block.

Why this statistic and threshold (measured, benchmarks/bench_changes.py, main set, DQVI4): with
no event the largest ``s`` over 60 s runs stays in the single digits at the §7 noise and at 10×
(the residuals are noise-limited for DQVI4; DQVI's truncation residual varies with the motion and
raises the tail), while the first blocks after a 2 kg grasp give ``s`` of 10³–10⁶.  The default
threshold 30 (the spec's) leaves a wide margin on both sides.  Testing starts only once the fit
has ``min_dof`` residual degrees of freedom (σ̂² is then known within ≈ ±25 %).

Limits.  A change too small to move the residual by ``√threshold`` noise standard deviations is
not seen (it is left to forgetting, ``forgetting < 1``); a second change within the warm-up after
a restart (``min_dof`` + 10 rows, ≈ 0.35 s with DQVI4 at h = 0.05 s) is not tested for.  FD
forward's own O(h) residual is large and motion-dependent, which hides changes (ESTIMATOR_SPEC §10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

__all__ = [
    "DEFAULT_CONFIRM",
    "DEFAULT_MIN_DOF",
    "DEFAULT_THRESHOLD",
    "ChangeEvent",
    "ResidualChangeDetector",
    "Verdict",
]

#: Default threshold on the normalised innovation ``s_k`` (ESTIMATOR_SPEC §10: 30).
DEFAULT_THRESHOLD = 30.0
#: Consecutive failing blocks that confirm a change.
DEFAULT_CONFIRM = 2
#: Residual degrees of freedom (rows − 10) the fit needs before blocks are tested.
DEFAULT_MIN_DOF = 30


class Verdict(str, Enum):
    """Outcome of :meth:`ResidualChangeDetector.test` for one block."""

    #: Not tested (the fit is too young): add the block.
    UNTESTED = "untested"
    #: Consistent with the fit: add the block.
    PASS = "pass"
    #: Failed, not (yet) confirmed: hold the block out.
    FAIL = "fail"
    #: Failed and confirms a change: hold it out and restart the fit.
    CHANGE = "change"


@dataclass(frozen=True)
class ChangeEvent:
    """A detected parameter change.

    Attributes:
        t_detected: time [s] of the sample at which the change was confirmed.
        t_change: estimated time [s] of the change: the start of the newest interval in the stencil
            of the first failing block (exact for a grasp whose twist jump is seen at once; at most
            a few samples late otherwise).
        t_first_failure: node time [s] of the first failing block.
        statistics: the normalised innovations ``s`` of the failing blocks (first one first).
        n_held_out: blocks held out of the fit for this change (the failing ones).
    """

    t_detected: float
    t_change: float
    t_first_failure: float
    statistics: tuple[float, ...]
    n_held_out: int

    def to_dict(self) -> dict[str, object]:
        return {
            "t_detected": self.t_detected,
            "t_change": self.t_change,
            "t_first_failure": self.t_first_failure,
            "statistics": list(self.statistics),
            "n_held_out": self.n_held_out,
        }


class ResidualChangeDetector:
    """Normalised-innovation test with ``confirm``-consecutive-block confirmation (module doc).

    Stateless about the fit: the caller passes, per block, the increase of the LS cost the block
    would cause, the cost before it and the fit's residual degrees of freedom.  The detector keeps
    only the run of consecutive failures.

    Arguments:
        threshold: a block fails when ``s > threshold`` (> 1).
        confirm: consecutive failures that confirm a change (≥ 1).
        min_dof: residual degrees of freedom of the fit before testing starts (≥ 1).
    """

    def __init__(
        self,
        threshold: float = DEFAULT_THRESHOLD,
        confirm: int = DEFAULT_CONFIRM,
        min_dof: float = DEFAULT_MIN_DOF,
    ) -> None:
        threshold = float(threshold)
        if not (math.isfinite(threshold) and threshold > 1.0):
            raise ValueError(f"threshold: expected a finite number > 1, got {threshold!r}")
        if isinstance(confirm, bool) or not isinstance(confirm, int) or confirm < 1:
            raise ValueError(f"confirm: expected an integer >= 1, got {confirm!r}")
        min_dof = float(min_dof)
        if not (math.isfinite(min_dof) and min_dof >= 1.0):
            raise ValueError(f"min_dof: expected a number >= 1, got {min_dof!r}")
        self.threshold = threshold
        self.confirm = confirm
        self.min_dof = min_dof
        #: statistics of the current run of consecutive failures
        self.run: list[float] = []
        #: node time of the first block of the current run (None without a run)
        self.run_start_t: float | None = None
        #: blocks tested / failed (all time) and single-block outliers (runs shorter than confirm)
        self.n_tested = 0
        self.n_failed = 0
        self.n_outliers = 0
        #: the largest statistic of a passing block (all time): the margin below the threshold
        self.max_passing_statistic = 0.0

    def statistic(self, delta_rss: float, rss: float, dof: float, n_rows_block: int) -> float:
        """``s = Δrss / (k σ̂²)`` with ``σ̂² = rss/dof``; inf when rss is 0 and Δrss > 0."""
        if rss > 0.0:
            return delta_rss * dof / (n_rows_block * rss)
        return math.inf if delta_rss > 0.0 else 0.0

    def test(self, delta_rss: float, rss: float, dof: float, n_rows_block: int, t_node: float) -> Verdict:
        """Verdict on one block (see :class:`Verdict`); updates the run of failures."""
        if dof < self.min_dof:
            self.clear()
            return Verdict.UNTESTED
        s = self.statistic(delta_rss, rss, dof, n_rows_block)
        self.n_tested += 1
        if s <= self.threshold:  # NaN fails
            if self.run:
                self.n_outliers += 1
            self.clear()
            if s > self.max_passing_statistic:
                self.max_passing_statistic = s
            return Verdict.PASS
        self.n_failed += 1
        if not self.run:
            self.run_start_t = t_node
        self.run.append(s)
        return Verdict.CHANGE if len(self.run) >= self.confirm else Verdict.FAIL

    def clear(self) -> None:
        """Forget the current run of failures (after a restart of the fit)."""
        self.run = []
        self.run_start_t = None
