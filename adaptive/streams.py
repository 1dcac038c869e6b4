"""The input side of the streaming estimator on real logs: time order, duplicate stamps, the typical
step of a stream whose ``h`` is not given, and the held command of asynchronous streams.

* :class:`CommandHold`: commands with their own stamps (``add_command``) held until the next one;
  for each pose interval the mean and the first moment of the held wrench, exact wherever the
  switches fall (docs/irregular.md#node-impulse; the same sums as
  :func:`adaptive.irregular.interval_wrench_moments`).
* :class:`StreamInput`: the input mode (synchronous ``update`` or asynchronous ``add_pose`` /
  ``add_command``; one per stream), exact duplicates (dropped, counted, one
  :class:`~adaptive.results.DuplicateSampleWarning`), different samples at one stamp (the first
  kept, a warning each), time going backwards (ValueError naming ``t``), and the events buffered
  until the typical step is known (``h=None``: the median of the first :data:`TYPICAL_STEP_COUNT`
  pose steps).
"""

from __future__ import annotations

import itertools
import math
import statistics
import warnings
from typing import Any

from adaptive.results import DuplicateSampleWarning

__all__ = ["ASYNC", "SYNC", "TYPICAL_STEP_COUNT", "CommandHold", "StreamInput"]

SYNC, ASYNC = "synchronous", "asynchronous"
#: ``h=None``: the typical step is the median of this many first pose steps.
TYPICAL_STEP_COUNT = 8


class CommandHold:
    """A piecewise-constant command (each held from its stamp until the next) cut at the pose
    stamps: :meth:`pose` returns the moments of the interval it closes."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.wrench: list[float] | None = None  # the command in force (None: none yet)
        self.t_pose: float | None = None  # start of the open pose interval
        self.t_break = 0.0  # start of its current piece
        self.pieces: list[tuple[float, float, list[float] | None]] = []

    def command(self, t: float, wrench: list[float]) -> None:
        """Command ``wrench`` from ``t`` on (t not before the last pose or command)."""
        if self.t_pose is not None and t > self.t_break:
            self.pieces.append((self.t_break, t, self.wrench))
            self.t_break = t
        self.wrench = wrench

    def pose(self, t: float) -> tuple[list[float] | None, list[float] | None]:
        """Close the pose interval at ``t``: ``(mean, first)`` of the held wrench over it with
        ``u = (t' − t_start)/(t − t_start)``, ``mean = ∫₀¹ W du``, ``first = ∫₀¹ u W du``; ``first``
        None when one command held over the whole interval (then first = mean/2 exactly), ``mean``
        None when the wrench is unknown on part of it (before the first command) or at the first pose."""
        start = self.t_pose
        if start is not None and t > self.t_break:
            self.pieces.append((self.t_break, t, self.wrench))
        pieces = self.pieces
        self.t_pose, self.t_break, self.pieces = t, t, []
        if start is None or not pieces or any(w is None for _, _, w in pieces):
            return None, None
        if len(pieces) == 1:
            return pieces[0][2], None
        h = t - start
        mean = [0.0] * 6
        first = [0.0] * 6
        for a, b, w in pieces:
            ua, ub = (a - start) / h, (b - start) / h
            dm, df = ub - ua, 0.5 * (ub * ub - ua * ua)
            for i in range(6):
                mean[i] += dm * w[i]  # type: ignore[index]
                first[i] += df * w[i]  # type: ignore[index]
        return mean, first


class StreamInput:
    """Mode, order and duplicates of one input stream (module doc)."""

    def __init__(self) -> None:
        self.mode: str | None = None
        self.hold = CommandHold()
        self.n_duplicates = 0  # exact duplicates dropped
        self.n_conflicting = 0  # different samples at an earlier sample's stamp, ignored
        self.pending: list[tuple[str, tuple[Any, ...]]] = []  # events before h is known
        self.pending_pose_times: list[float] = []
        self.clear()

    def clear(self) -> None:
        """A new stream (the mode stays)."""
        self.hold.clear()
        self.t_pose: float | None = None  # last accepted pose time
        self.t_event: float | None = None  # last event time (either stream)
        self.last: tuple[Any, ...] | None = None  # last accepted pose sample (for duplicates)
        self.last_command: tuple[float, list[float]] | None = None

    def set_mode(self, mode: str) -> None:
        """Fix the mode at the first sample; a ValueError if the other API was used."""
        if self.mode is None:
            self.mode = mode
        elif self.mode != mode:
            other = "update()" if self.mode == SYNC else "add_pose()/add_command()"
            raise ValueError(
                f"t: this estimator takes {self.mode} samples through {other}; use one API per stream "
                "(reset() does not change it: make a new estimator)"
            )

    def typical_step(self, t: float) -> float | None:
        """``h=None``: record pose time ``t``; the median of the first pose steps once there are
        :data:`TYPICAL_STEP_COUNT` of them, else None."""
        times = self.pending_pose_times
        if not times or t > times[-1]:
            times.append(t)
        if len(times) <= TYPICAL_STEP_COUNT:
            return None
        steps = [b - a for a, b in itertools.pairwise(times)]
        return float(statistics.median(steps))

    def check_order(self, t: float, name: str = "t") -> None:
        """Merged time order: ``t`` not before the last event (ValueError naming ``t``)."""
        if not math.isfinite(t):
            raise ValueError(f"{name}: expected a finite time in seconds, got {t!r}")
        if self.t_event is not None and t < self.t_event:
            raise ValueError(
                f"{name}: time went backwards ({t!r} s after {self.t_event!r} s); samples and commands "
                "must come in increasing time order"
            )

    def repeated(self, t: float, sample: Any, last: Any, what: str) -> None:
        """A ``what`` ("sample", "pose", "command") at the stamp of the previous one, which is
        dropped: an exact duplicate is counted (a warning at the first); a different one is ignored
        with a warning each (the first is kept)."""
        if sample == last:
            self.n_duplicates += 1
            if self.n_duplicates == 1:
                warnings.warn(
                    f"t = {t:.9g} s: exact duplicate {what} dropped (further ones are counted in "
                    "n_duplicates)",
                    DuplicateSampleWarning,
                    stacklevel=4,
                )
        else:
            self.n_conflicting += 1
            warnings.warn(
                f"t = {t:.9g} s: a different {what} at the stamp of the previous one; the first is kept "
                f"({self.n_conflicting} so far)",
                DuplicateSampleWarning,
                stacklevel=4,
            )

    def accept_pose(self, t: float, sample: tuple[Any, ...]) -> None:
        self.t_pose = self.t_event = t
        self.last = sample

    def accept_command(self, t: float, wrench: list[float]) -> None:
        self.t_event = t
        self.last_command = (t, wrench)
        self.hold.command(t, wrench)
