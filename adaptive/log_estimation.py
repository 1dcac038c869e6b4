"""A whole log through the streaming estimator: :func:`estimate_from_log` and its
:class:`EstimationRun` (re-exported by :mod:`adaptive.estimator`).

Synchronous logs (one row per control step) go through ``OnlineEstimator.update``; asynchronous
ones (a pose stream and a command stream with their own stamps, docs/contracts.md#robot-logs)
through ``add_command`` / ``add_pose`` in merged time order.  The Python warnings the estimator
issues per event (rejected steps, gaps, duplicates) are collected into summary lines.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from adaptive.changes import ChangeEvent
from adaptive.results import (
    DuplicateSampleWarning,
    EstimateResult,
    GapWarning,
    RejectedStep,
    RejectedStepWarning,
    Status,
)

if TYPE_CHECKING:
    from adaptive.stencil import RejectedRun

__all__ = ["MAX_GAP_LINES", "EstimationRun", "estimate_from_log"]


@dataclass(frozen=True, eq=False)
class EstimationRun:
    """Result of :func:`estimate_from_log`: the final result, one result per pose sample
    (``trace``), the rejected steps, a de-duplicated list of warnings (runs of rejected steps
    summarised, gaps, dropped duplicates), the detected parameter changes, the resumed earlier fits
    (``(t, t_change)``, change detection), the smoothing window, the gaps ``(t_start, t_end)`` [s]
    no row crosses, ``h`` the typical step [s] the estimator used, and the outlier samples
    ``(t, kind)`` whose rows were held out (docs/outliers.md)."""

    final: EstimateResult
    trace: list[EstimateResult]
    rejected_steps: list[RejectedStep]
    warnings: list[str]
    method: str
    h: float
    changes: list[ChangeEvent] = field(default_factory=list)
    recalls: list[tuple[float, float]] = field(default_factory=list)
    smoothing_window: int | None = None
    gaps: list[tuple[float, float]] = field(default_factory=list)
    outliers: list[tuple[float, str]] = field(default_factory=list)


def _summarise_rejections(runs: Sequence[RejectedRun], n_runs: int) -> list[str]:
    """One line per run of rejected steps (steps starting within h/2 of the previous one's end join
    its run; h the typical step, so the rule holds on irregular steps too), from the per-run
    aggregates the stencil keeps: the count and span are exact however many steps were rejected.
    Runs older than the most recent ones kept are counted in one line."""
    out: list[str] = []
    if n_runs > len(runs):
        out.append(f"{n_runs - len(runs)} earlier run(s) of rejected steps not listed ({n_runs} in all)")
    for run in runs:
        out.append(
            f"rejected {run.count} step(s) between t = {run.t_start:.6g} and {run.t_end:.6g} s "
            f"(first: {run.first_reason}; largest pose rotation {run.worst_angle_rad:.3g} rad per "
            "sample); rows touching them were not formed"
        )
    return out


#: Gaps listed one per line in :attr:`EstimationRun.warnings` (more are counted in one line).
MAX_GAP_LINES = 20


def _summarise_gaps(gaps: list[tuple[float, float]], n_gaps: int) -> list[str]:
    listed = gaps[:MAX_GAP_LINES]
    out = [f"gap t = {a:.6g} .. {b:.6g} s ({b - a:.4g} s): no row crosses it" for a, b in listed]
    if n_gaps > MAX_GAP_LINES:
        out.append(f"{n_gaps - MAX_GAP_LINES} more gap(s) not listed ({n_gaps} in all)")
    return out


_OUTLIER_KINDS = {
    "pose": "pose glitch",
    "wrench": "wrench spike",
    "pose+wrench": "pose glitch and wrench spike",
    "command": "command spike",
}


def _summarise_outliers(outliers: list[tuple[float, str]]) -> list[str]:
    """One line per outlier sample (the first :data:`MAX_GAP_LINES`; more are counted in one line)."""
    out = [
        f"outlier at t = {t:.6g} s ({_OUTLIER_KINDS.get(kind, kind)}): its rows were held out"
        for t, kind in outliers[:MAX_GAP_LINES]
    ]
    if len(outliers) > MAX_GAP_LINES:
        out.append(f"{len(outliers) - MAX_GAP_LINES} more outlier(s) not listed ({len(outliers)} in all)")
    return out


def _merged_events(log: Any) -> list[tuple[float, int, int]]:
    """``(t, kind, index)`` of an asynchronous log's commands (kind 0) and poses (kind 1) in time
    order; at one stamp the command comes first (the order does not change the rows)."""
    events = [(float(c), 0, i) for i, c in enumerate(log.command_t)]
    events += [(float(t), 1, i) for i, t in enumerate(log.t)]
    events.sort()
    return events


def estimate_from_log(log: Any, method: str = "dqvi4", **kwargs: Any) -> EstimationRun:
    """Stream a :class:`~adaptive.logs.RobotLog` (or anything with ``t``, ``poses``, ``wrenches``,
    ``twists``, ``h``) through an :class:`OnlineEstimator` built with ``method``, ``h = log.h`` (its
    typical step) and ``kwargs``.

    A synchronous log (``command_t`` None or absent) goes through :meth:`OnlineEstimator.update`
    row by row; an asynchronous one (``command_t``, ``command_wrenches``) through
    :meth:`~OnlineEstimator.add_command` and :meth:`~OnlineEstimator.add_pose` in merged time order
    (``trace`` has one result per pose).  Twists are passed when the log has them (FD needs them;
    DQVI uses them for the aliasing test).  Python warnings of rejected steps, gaps and duplicates
    are suppressed here and summarised in ``warnings``.
    """
    from adaptive.estimator import OnlineEstimator  # (late: adaptive.estimator re-exports this module)

    est = OnlineEstimator(method, log.h, **kwargs)
    twists = log.twists
    if method == "fd" and twists is None:
        raise ValueError("twists: method 'fd' needs the twist columns wx,wy,wz,vx,vy,vz in the log")
    command_t = getattr(log, "command_t", None)
    trace: list[EstimateResult] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RejectedStepWarning)
        warnings.simplefilter("ignore", GapWarning)
        warnings.simplefilter("ignore", DuplicateSampleWarning)
        if command_t is None:
            for k in range(len(log.t)):
                trace.append(
                    est.update(log.t[k], log.poses[k], log.wrenches[k], None if twists is None else twists[k])
                )
        else:
            commands = log.command_wrenches
            for t, kind, i in _merged_events(log):
                if kind == 0:
                    est.add_command(t, commands[i])
                else:
                    trace.append(est.add_pose(t, log.poses[i], None if twists is None else twists[i]))
        if trace:  # a last sample the outlier screen still holds: released as it is
            trace[-1] = est.flush()
    h = est.h if est.h is not None else log.h
    messages = _summarise_rejections(est.rejected_runs, est.n_rejected_runs)
    messages += _summarise_gaps(est.gaps, est.n_gaps)
    messages += _summarise_outliers(est.outliers)
    if est.n_duplicates:
        messages.append(f"dropped {est.n_duplicates} exact duplicate sample(s) or command(s)")
    if est.n_conflicting:
        messages.append(f"ignored {est.n_conflicting} sample(s) or command(s) at an earlier one's stamp")
    if trace and trace[-1].status == Status.SOLVER_FAILURE:
        messages.append("the SDP failed at the last sample; the last good estimate was kept")
    return EstimationRun(
        trace[-1] if trace else est.estimate,
        trace,
        list(est.rejected_steps),
        messages,
        method,
        h,
        list(est.changes),
        list(est.recalls),
        est.smoothing_window,
        est.gaps,
        est.outliers,
    )
