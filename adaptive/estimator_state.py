"""The read-only state of :class:`adaptive.estimator.OnlineEstimator`: what its change manager, solver
and smoothing front end hold, as properties (a mixin, so that the estimator's class stays one job:
validation, wiring and results)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.changes import ChangeEvent
from adaptive.results import DetectorStatistics, SolverStats

FloatArray = NDArray[np.float64]

__all__ = ["EstimatorState"]


class EstimatorState:
    """Read-only properties over the estimator's ``_changes``
    (:class:`~adaptive.change_manager.ChangeManager`), ``_solver``
    (:class:`~adaptive.consistent_solve.ConsistentSolve`) and ``_front`` (the smoothing front end)."""

    _changes: Any
    _solver: Any
    _front: Any

    @property
    def solver_stats(self) -> SolverStats:
        """Counts and total time of the SDP solves so far."""
        return self._solver.sdp.stats()

    @property
    def detector_statistics(self) -> DetectorStatistics | None:
        """The change detector's statistics; None without ``detect_changes``."""
        return self._changes.statistics()

    @property
    def changes(self) -> list[ChangeEvent]:
        """Confirmed and declared parameter changes, oldest first."""
        return self._changes.changes

    @property
    def recalls(self) -> list[tuple[float, float]]:
        """``(t, t_change of the stored fit)`` for every resumed earlier fit."""
        return self._changes.recalls

    @property
    def rows(self) -> list[tuple[float, FloatArray, FloatArray]]:
        """With ``keep_rows``: every block added to the fit, ``(node_time, H̄ (6, 10), T̄ (6,))``."""
        return self._changes.rows

    @property
    def n_held_out(self) -> int:
        """Blocks held out of the fit by the change test."""
        return self._changes.n_held_out

    @property
    def n_dropped(self) -> int:
        """Blocks dropped after a change (their stencils may straddle it)."""
        return self._changes.n_dropped

    @property
    def n_banked_fits(self) -> int:
        """Fits of earlier parameter states kept for recall (at most 4)."""
        return len(self._changes.bank)

    @property
    def n_recall_candidates(self) -> int:
        """Stored fits currently being tested against the new data after a change."""
        return len(self._changes.candidates)

    @property
    def n_pending_declared(self) -> int:
        """Declared changes not yet applied in the (possibly delayed) sample stream."""
        return len(self._changes.declared)

    @property
    def n_buffered_samples(self) -> int:
        """Samples held by the smoothing front end (the delay line and the ``smooth="auto"`` buffer)."""
        return self._front.n_buffered

    @property
    def smoothing_window(self) -> int | None:
        """The smoothing window in use (None: poses as given, or ``smooth="auto"`` still deciding)."""
        return self._front.window

    @property
    def smoothing_delay(self) -> int:
        """Samples by which rows (hence estimates) lag the input: ``window // 2``."""
        return self._front.delay

    @property
    def smoothing_messages(self) -> list[str]:
        """The ``smooth="auto"`` decision, as a message."""
        return self._front.messages
