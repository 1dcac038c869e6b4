"""The pose-smoothing front end of the streaming estimator (docs/smoothing.md).

Three states: poses as given (``state`` None), deciding (``"pending"``: ``smooth="auto"`` buffers
its first samples, which the fit meanwhile gets as given, provisionally) and smoothing (``"on"``: a
streaming :class:`~adaptive.smoothing.PoseSmoother`, whose output, sample ``k − delay``, is paired
with that sample's own wrench and twist, so the rows equal those of the batch-smoothed poses).
The decision is :func:`adaptive.smoothing.auto.auto_rule`, the same rule as
:func:`~adaptive.smoothing.auto.auto_smoothing_window`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from adaptive.results import EstimateResult, Status
from adaptive.smoothing import MAX_WINDOW, PoseSmoother
from adaptive.smoothing._checks import plain
from adaptive.smoothing.auto import (
    ACCELERATION_STENCILS,
    AUTO_EARLY_SAMPLES,
    FirstFit,
    auto_rule,
    auto_smooth_samples,
)
from adaptive.smoothing.filters import savgol_centre_coefficients
from adaptive.smoothing.noise import row_noise_correlation_time
from adaptive.smoothing.noise_model import PoseNoiseModel

if TYPE_CHECKING:
    from adaptive.estimator import OnlineEstimator

__all__ = ["Sample", "SmoothingFrontEnd", "validate_smooth"]

#: One buffered sample: ``(t, pose (7,), wrench (6,), twist (6,) or None)`` as lists.
Sample = tuple[float, list[float], list[float], "list[float] | None"]


def validate_smooth(smooth: Any) -> str | int:
    """The ``smooth`` option as "auto", "none" or an odd window of 5 to :data:`MAX_WINDOW` samples
    (ValueError naming ``smooth`` otherwise).  The upper bound keeps the smoother's memory and
    time bounded (docs/smoothing.md#window-bound) instead of failing at allocation."""
    if isinstance(smooth, str):
        text = smooth.strip().lower()
        if text in ("auto", "none"):
            return text
        try:
            smooth = int(text)
        except ValueError:
            raise ValueError(
                f"smooth: expected 'auto', 'none' or an odd window length >= 5, got {plain(smooth)}"
            ) from None
    if isinstance(smooth, (bool, np.bool_)) or not isinstance(smooth, (int, np.integer)):
        raise ValueError(f"smooth: expected 'auto', 'none' or an odd window length >= 5, got {plain(smooth)}")
    if smooth < 5 or smooth % 2 == 0:
        raise ValueError(f"smooth: expected an odd window length >= 5, got {plain(smooth)}")
    if smooth > MAX_WINDOW:
        raise ValueError(
            f"smooth: expected an odd window length of at most MAX_WINDOW = {MAX_WINDOW} samples "
            f"(the smoothing bound, docs/smoothing.md#window-bound), got {plain(smooth)}"
        )
    return int(smooth)


class SmoothingFrontEnd:
    """Feeds the estimator's stencil: as given, deciding, or through a smoother (module doc).

    Arguments:
        smooth: the validated option ("auto", "none" or a window).
        method, h: the estimator's.
        prior_pi: returned while the auto decision is pending.
        com_offset_m: |r| of the prior (None without a prior: the rule then uses a first fit).
    """

    def __init__(
        self,
        smooth: str | int,
        method: str,
        h: float,
        prior_pi: Any,
        com_offset_m: float | None,
        backend: str = "numpy",
    ) -> None:
        self.method = method
        self.backend = backend
        self.h = h
        self.prior_pi = prior_pi
        self.com_offset_m = com_offset_m
        self.window: int | None = None
        self.delay = 0
        self.messages: list[str] = []
        self.smoother: PoseSmoother | None = None
        self.state: str | None = None
        #: correlation time [samples] of the smoothed rows' pose noise (1 without smoothing): the
        #: change detector's warm-up scales with it (docs/changes.md#correlated-rows)
        self.correlation_time = 1.0
        #: ``(t, wrench, twist, raw pose)`` of the samples in the smoother (the pose: duplicate checks)
        self.delayed: deque[tuple[float, list[float], list[float] | None, list[float]]] = deque(maxlen=1)
        self.buffer: list[Sample] = []
        #: the declared pose error the auto rule uses instead of its white estimate (None: estimate)
        self.noise_model: PoseNoiseModel | None = None
        if isinstance(smooth, int):
            self.set_window(smooth)
        elif smooth == "auto" and method != "fd":
            self.state = "pending"

    def clear(self) -> None:
        """Forget the samples in the smoother, the delay line and the auto buffer."""
        if self.smoother is not None:
            self.smoother.reset()
        self.delayed = deque(maxlen=self.delay + 1)
        self.buffer = []

    def last_sample(self) -> tuple[list[float], list[float], list[float] | None] | None:
        """``(pose, wrench, twist)`` of the newest sample pushed while smoothing (None: none)."""
        if self.state == "pending" and self.buffer:
            _, p, wrench, twist = self.buffer[-1]
            return p, wrench, twist
        if self.state == "on" and self.delayed:
            _, wrench, twist, p = self.delayed[-1]
            return p, wrench, twist
        return None

    @property
    def n_buffered(self) -> int:
        return len(self.delayed) + len(self.buffer)

    def set_window(self, window: int | None) -> None:
        self.window = window
        if window is None:
            self.state = None
            self.smoother = None
            self.delay = 0
            self.correlation_time = 1.0
        else:
            self.state = "on"
            if self.backend == "numba":  # docs/estimation.md#the-compiled-path
                from adaptive._smoother_kernels import CompiledPoseSmoother

                self.smoother = CompiledPoseSmoother(window)
            else:
                self.smoother = PoseSmoother(window)
            self.delay = self.smoother.delay
            stencil = ACCELERATION_STENCILS["dqvi4" if self.method == "dqvi4" else "dqvi"]
            weights = savgol_centre_coefficients(window, self.smoother.polyorder, self.smoother.kernel)
            self.correlation_time = row_noise_correlation_time(weights, stencil)
            self.delayed = deque(maxlen=self.delay + 1)

    def decide(
        self, final: bool, change_times: Sequence[float], first_fit: FirstFit
    ) -> tuple[int | str | None, str]:
        """:func:`~adaptive.smoothing.auto.auto_rule` on the buffered samples."""
        buf = self.buffer
        return auto_rule(
            [b[0] for b in buf],
            np.array([b[1] for b in buf]),
            self.h,
            self.method,
            final=final,
            change_times=change_times,
            com_offset_m=self.com_offset_m,
            first_fit=first_fit,
            noise_model=self.noise_model,
        )

    def push(
        self, owner: OnlineEstimator, t: float, p: list[float], wrench: list[float], twist: list[float] | None
    ) -> EstimateResult:
        """The smoothing path of ``owner.update``: the auto decision, then the streaming smoother."""
        if self.state == "pending":
            buf = self.buffer
            buf.append((t, p, wrench, twist))
            core = owner._ingest(t, p, wrench, twist, t)  # provisional: the poses as given
            n = len(buf)
            n_final = auto_smooth_samples(self.h)
            if n == AUTO_EARLY_SAMPLES or n >= n_final:
                window, reason = owner._auto_decision(n >= n_final)
                if window != "pending":
                    message = f"smooth='auto' at t = {t:.6g} s: {reason}"
                    self.messages.append(message)
                    self.buffer = []
                    if window is None:  # the fit already holds every sample, as given
                        self.set_window(None)
                        return owner._publish(core, message)
                    owner._restart(keep_estimate=False, replay=True)
                    self.set_window(window)  # type: ignore[arg-type]
                    result = core
                    for sample in buf:  # replay through the smoother (once, at the decision)
                        result = self.push_smoothed(owner, *sample, t)
                    return owner._publish(result, message)
            # undecided: the provisional fit is not returned (it may rest on noisy poses)
            return EstimateResult(
                t,
                self.prior_pi,
                Status.WARMING_UP,
                core.n_samples,
                core.n_rows,
                core.rss,
                core.excitation_rcond,
                False,
                False,
                core.warnings,
            )
        return self.push_smoothed(owner, t, p, wrench, twist, t)

    def push_smoothed(
        self,
        owner: OnlineEstimator,
        t: float,
        p: list[float],
        wrench: list[float],
        twist: list[float] | None,
        t_out: float,
    ) -> EstimateResult:
        """Sample ``t`` into the smoother; its output (sample ``t − delay``) into the stencil, the
        result at time ``t_out`` (the newest input time)."""
        smoother = self.smoother
        assert smoother is not None
        self.delayed.append((t, wrench, twist, p))  # maxlen delay + 1: samples k − delay … k
        out = smoother.push_list(p)
        if out is None:
            return owner._restamp(t_out, None, ())
        t_s, w_s, tw_s, _ = self.delayed.popleft()
        return owner._ingest(t_s, out, w_s, tw_s, t_out)
