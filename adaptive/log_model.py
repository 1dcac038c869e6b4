"""The validated robot log (docs/contracts.md#robot-logs): :class:`RobotLog`, the checks every
reader shares (time order, duplicates, quaternions, physical range), the typical step and gaps,
:func:`assemble_log` and :func:`validate_log_arrays`.  The CSV reader and writers are in
:mod:`adaptive.log_csv`; :mod:`adaptive.logs` re-exports both.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import QUAT_NORM_TOL

FloatArray = NDArray[np.float64]

__all__ = [
    "GAP_FACTOR",
    "OUTAGE_FACTOR",
    "PHYSICAL_RANGE",
    "POSE_COLUMNS",
    "QUAT_NORM_TOL",
    "REQUIRED_COLUMNS",
    "TIME_STEP_RTOL",
    "TWIST_COLUMNS",
    "WRENCH_COLUMNS",
    "RobotLog",
    "assemble_log",
    "find_gaps",
    "log_from_samples",
    "sampled_commands",
    "typical_step",
    "validate_log_arrays",
]

#: Pose columns in the order of a pose 7-vector ``[p_I, q_IB]``.
POSE_COLUMNS = ("px", "py", "pz", "qw", "qx", "qy", "qz")
#: Body twist ``[ω; v]`` columns (optional).
TWIST_COLUMNS = ("wx", "wy", "wz", "vx", "vy", "vz")
#: Commanded body wrench ``[τ; F]`` columns.
WRENCH_COLUMNS = ("tx", "ty", "tz", "fx", "fy", "fz")
#: Columns every log must have.
REQUIRED_COLUMNS = ("t", *POSE_COLUMNS, *WRENCH_COLUMNS)
#: A quaternion whose norm differs from 1 by more than this is an error; below, it is renormalised.
#: A log is *uniform* when every step lies within this fraction of the mean step (time stamps
#: printed with 6 decimals at h = 0.05 s up to t ≈ 10⁵ s); its typical step is then the mean.
TIME_STEP_RTOL = 1e-4


#: Bound on the magnitude of every logged position [m], wrench component [N, N m] and twist
#: component [rad/s, m/s]: a value beyond it is a logging error (far outside any free-flyer's
#: workspace or actuators), rejected with its row and column, not data to fit until the rows
#: overflow.  A spike well inside it (say 1e4 N) is an outlier for the estimator, not bad input.
#: Times are not bounded (bag stamps of ~1.7e9 s are valid).
PHYSICAL_RANGE = 1e6


#: In a synchronous log a step longer than this many median steps is a missing row (a gap).
GAP_FACTOR = 1.5
#: In an asynchronous log a pose interval longer than this many median steps is an outage (a gap).
OUTAGE_FACTOR = 3.0


def typical_step(t: ArrayLike, rtol: float = TIME_STEP_RTOL) -> float:
    """The typical time step [s] of increasing times ``t`` (N >= 2,).

    The median step; when every step lies within ``rtol`` of the mean step
    ``(t_last − t_first)/(N − 1)`` (a uniform log), that mean, so that uniform logs keep the
    step they always had to the last bit.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f"t: expected an increasing array of at least 2 times, got shape {t.shape}")
    dt = np.diff(t)
    mean = float((t[-1] - t[0]) / (t.shape[0] - 1))
    if np.all(np.abs(dt - mean) <= rtol * mean):
        return mean
    return float(np.median(dt))


def find_gaps(t: ArrayLike, h: float, factor: float) -> tuple[tuple[float, float], ...]:
    """The intervals ``(t_k, t_{k+1})`` of ``t`` longer than ``factor · h``."""
    t = np.asarray(t, dtype=float)
    idx = np.flatnonzero(np.diff(t) > factor * h)
    return tuple((float(t[i]), float(t[i + 1])) for i in idx)


@dataclass(frozen=True, eq=False)
class RobotLog:
    """A validated robot log (docs/contracts.md#robot-logs).

    * ``t`` (N,) [s] pose sample times, increasing; file readers make them seconds since the first
      sample of either stream (the first CSV row, the earlier of a bag's two first stamps; exact
      from the decimal text or the integer nanoseconds), arrays passed to
      :func:`validate_log_arrays` keep the caller's clock;
    * ``poses`` (N, 7) ``[p_I, q_IB]`` with unit quaternions (the sign may flip between samples);
    * ``wrenches`` (N, 6) commanded ``[τ_B; F_B]`` (torque about B).  Synchronous log: held over
      ``[t_k, t_{k+1})``.  Asynchronous log: the command in effect at ``t_k`` (NaN before the
      first command), a sampled view for callers that ignore the command stream;
    * ``twists`` (N, 6) ``[ω_B; v_B]`` or None;
    * ``h`` the typical step [s] (:func:`typical_step`: the median step, the mean on uniform logs);
    * ``source`` a file name or None;
    * ``command_t`` (M,) [s], ``command_wrenches`` (M, 6): an asynchronous command stream on the
      same clock as ``t``, each command held from its stamp until the next; None for a synchronous
      log;
    * ``t0`` [s], ``t0_ns`` [ns]: the time of that first sample in the log's clock (0 for arrays);
    * ``warnings``: what the reader changed or noticed (dropped duplicates, …), one line each.
    """

    t: FloatArray
    poses: FloatArray
    wrenches: FloatArray
    twists: FloatArray | None
    h: float
    source: str | None = None
    command_t: FloatArray | None = None
    command_wrenches: FloatArray | None = None
    t0: float = 0.0
    t0_ns: int = 0
    warnings: tuple[str, ...] = ()

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def synchronous(self) -> bool:
        """True when pose and command share the rows (no separate command stream)."""
        return self.command_t is None

    @property
    def uniform(self) -> bool:
        """True when every pose step lies within ``TIME_STEP_RTOL`` of ``h``."""
        dt = np.diff(self.t)
        return bool(np.all(np.abs(dt - self.h) <= TIME_STEP_RTOL * self.h))

    @cached_property
    def gaps(self) -> tuple[tuple[float, float], ...]:
        """Intervals ``(t_start, t_end)`` [s] with no data: in a synchronous log a step longer than
        ``GAP_FACTOR · h`` (a missing row: the command there is unknown); in an asynchronous log a
        pose interval longer than ``OUTAGE_FACTOR · h`` (an outage: the commands stay known)."""
        return find_gaps(self.t, self.h, GAP_FACTOR if self.synchronous else OUTAGE_FACTOR)


def _where(source: str | None, lines: Sequence[int] | None, i: int) -> str:
    """``"name: line L (data row i+1)"`` for file input, ``"name: sample i"`` for arrays."""
    if lines is None:
        return f"{source or 'log'}: sample {i}"
    return f"{source or 'log'}: line {lines[i]} (data row {i + 1})"


Where = Callable[[int], str]


def _check_quaternions(poses: FloatArray, where: Where, tol: float) -> FloatArray:
    with np.errstate(over="ignore"):  # an absurd entry gives an inf norm, reported below
        norms = np.linalg.norm(poses[:, 3:7], axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > tol)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{where(i)}, columns 'qw,qx,qy,qz': quaternion norm {norms[i]:.6g} "
            f"differs from 1 by more than {tol:g} (expected a unit quaternion [w, x, y, z])"
        )
    out = poses.copy()
    out[:, 3:7] /= norms[:, None]
    return out


def check_physical_range(values: FloatArray, columns: Sequence[str], where: Where) -> None:
    """ValueError naming the first sample (``where(i)``) and column of ``values`` (N, len(columns))
    whose magnitude exceeds :data:`PHYSICAL_RANGE` (NaN entries, empty groups, are skipped).
    ``columns`` are the labels as printed (``"column 'px'"``, ``"poses[0] (px)"``)."""
    if values.size == 0:
        return
    over = np.abs(values) > PHYSICAL_RANGE
    if over.any():
        i, j = (int(x) for x in np.argwhere(over)[0])
        raise ValueError(
            f"{where(i)}, {columns[j]}: value {float(values[i, j]):.6g} is beyond the physical "
            f"range (|x| <= {PHYSICAL_RANGE:g} m, N, N m, rad/s or m/s)"
        )


def _labels(columns: Sequence[str]) -> list[str]:
    return [f"column {c!r}" for c in columns]


def _check_not_backwards(t: FloatArray, where: Where, what: str = "time") -> None:
    bad = np.flatnonzero(np.diff(t) < 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(
            f"{where(i)}, column 't': {what} goes backwards (t = {float(t[i])!r} s after "
            f"{float(t[i - 1])!r} s); expected samples in increasing time order"
        )


def _same_sample(a: FloatArray, b: FloatArray, quat: slice | None) -> bool:
    """Equal values, or equal but for the quaternion's sign (the same attitude)."""
    if np.array_equal(a, b):
        return True
    if quat is None:
        return False
    c = b.copy()
    c[quat] = -c[quat]
    return bool(np.array_equal(a, c))


def _dedupe(
    t: FloatArray, values: FloatArray, *, keep: str, what: str, where: Where, quat: slice | None
) -> tuple[NDArray[np.bool_], list[str]]:
    """Mask of the samples kept at repeated time stamps, and the warnings.

    Exact duplicates (same values; a quaternion may differ in sign) are dropped and counted; of
    different samples at one stamp the ``keep`` ("first" or "last") one is kept."""
    mask = np.ones(t.shape[0], dtype=bool)
    same = np.flatnonzero(np.diff(t) == 0.0) + 1
    n_dup = n_conflict = 0
    first_conflict = -1
    for i in same:
        if _same_sample(values[i - 1], values[i], quat):
            # drop the later copy unless its twin was already dropped as a different sample
            mask[i if mask[i - 1] or keep == "first" else i - 1] = False
            n_dup += 1
            continue
        n_conflict += 1
        first_conflict = int(i) if first_conflict < 0 else first_conflict
        if keep == "first":
            mask[i] = False
        else:
            mask[:i][t[:i] == t[i]] = False
    warnings: list[str] = []
    if n_dup:
        warnings.append(f"dropped {n_dup} exact duplicate {what}(s)")
    if n_conflict:
        warnings.append(
            f"{n_conflict} {what}(s) at an already used time stamp with different values "
            f"(first at {where(first_conflict)}): kept the {keep} of each stamp"
        )
    return mask, warnings


def sampled_commands(t: ArrayLike, command_t: ArrayLike, command_wrenches: ArrayLike) -> FloatArray:
    """The command in effect at each time ``t`` (N, 6): the last command stamped at or before it,
    NaN before the first command."""
    t = np.asarray(t, dtype=float)
    cw = np.asarray(command_wrenches, dtype=float)
    idx = np.searchsorted(np.asarray(command_t, dtype=float), t, side="right") - 1
    out = cw[np.maximum(idx, 0)].copy()
    out[idx < 0] = np.nan
    return out


def assemble_log(
    t: FloatArray,
    poses: FloatArray,
    twists: FloatArray | None,
    wrenches: FloatArray | None,
    *,
    command_t: FloatArray | None = None,
    command_wrenches: FloatArray | None = None,
    source: str | None = None,
    t0: float = 0.0,
    t0_ns: int = 0,
    where: Where | None = None,
    command_where: Where | None = None,
    warnings: Sequence[str] = (),
) -> RobotLog:
    """Build a :class:`RobotLog` from raw streams (the readers' common last step).

    Synchronous when ``command_t`` is None (``wrenches`` (N, 6) then pairs with the poses),
    asynchronous otherwise (``wrenches`` is ignored and replaced by :func:`sampled_commands`).
    Checks the order of each stream, drops duplicates (:func:`_dedupe`), checks and renormalises the
    quaternions, checks that the streams overlap, and sets ``h`` to :func:`typical_step`."""
    if where is None:

        def where(i: int) -> str:
            return _where(source, None, i)

    name = os.path.basename(source) if source else "log"
    notes = list(warnings)
    sync = command_t is None
    check_physical_range(poses[:, :3], _labels(POSE_COLUMNS[:3]), where)
    if twists is not None:
        check_physical_range(twists, _labels(TWIST_COLUMNS), where)
    if sync:
        assert wrenches is not None
        check_physical_range(wrenches, _labels(WRENCH_COLUMNS), where)
    elif command_wrenches is not None:
        check_physical_range(command_wrenches, _labels(WRENCH_COLUMNS), command_where or where)
    _check_not_backwards(t, where)
    parts = [poses] + ([] if twists is None else [twists]) + ([wrenches] if sync else [])
    mask, w = _dedupe(
        t,
        np.hstack(parts),
        keep="first",
        what="row" if sync else "pose sample",
        where=where,
        quat=slice(3, 7),
    )
    notes += w
    t, poses = t[mask], poses[mask]
    twists = None if twists is None else twists[mask]
    lines_kept = np.flatnonzero(mask)

    def where_kept(i: int) -> str:
        return where(int(lines_kept[i]))

    if t.shape[0] < 2:
        raise ValueError(
            f"{name}: expected at least 2 samples to define the time step, got {t.shape[0]} pose sample(s)"
        )
    poses = _check_quaternions(poses, where_kept, QUAT_NORM_TOL)
    if sync:
        assert wrenches is not None
        wrenches = wrenches[mask]
    else:
        assert command_t is not None and command_wrenches is not None
        cwhere = command_where or where
        _check_not_backwards(command_t, cwhere, "command time")
        cmask, w = _dedupe(command_t, command_wrenches, keep="last", what="command", where=cwhere, quat=None)
        notes += w
        command_t, command_wrenches = command_t[cmask], command_wrenches[cmask]
        if command_t.shape[0] == 0 or command_t[0] >= t[-1]:
            span = "none" if command_t.shape[0] == 0 else f"[{command_t[0]:.6g}, {command_t[-1]:.6g}] s"
            raise ValueError(
                f"{name}: the pose and command streams do not overlap in time "
                f"(poses [{t[0]:.6g}, {t[-1]:.6g}] s, commands {span}); expected a command before "
                "the last pose"
            )
        wrenches = sampled_commands(t, command_t, command_wrenches)
    return RobotLog(
        t,
        poses,
        wrenches,
        twists,
        typical_step(t),
        source,
        command_t,
        command_wrenches,
        t0,
        t0_ns,
        tuple(notes),
    )


def validate_log_arrays(
    t: ArrayLike,
    poses: ArrayLike,
    wrenches: ArrayLike | None,
    twists: ArrayLike | None = None,
    *,
    source: str | None = None,
    time_rtol: float = TIME_STEP_RTOL,
    command_t: ArrayLike | None = None,
    command_wrenches: ArrayLike | None = None,
) -> RobotLog:
    """Validate in-memory arrays by the rules of docs/contracts.md#robot-logs and return a :class:`RobotLog`.

    Shapes: ``t`` (N,) strictly increasing [s] (kept in the caller's clock), ``poses`` (N, 7)
    ``[p_I, q_IB]``, ``wrenches`` (N, 6) (None for an asynchronous log), ``twists`` (N, 6) or None;
    an asynchronous command stream ``command_t`` (M,) non-decreasing and ``command_wrenches`` (M, 6).
    ``time_rtol`` is the uniformity tolerance of :func:`typical_step`.  Errors name the sample index
    (0-based) and the field.
    """
    t = np.array(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t: expected shape (N,), got {t.shape}")
    n = t.shape[0]
    if (command_t is None) != (command_wrenches is None):
        raise ValueError("command_t, command_wrenches: expected both (an asynchronous log) or neither")
    if command_t is None and wrenches is None:
        raise ValueError("wrenches: expected an (N, 6) array for a synchronous log, got None")
    fields: dict[str, tuple[Any, tuple[int, ...]]] = {"poses": (poses, (n, 7))}
    if command_t is None:
        fields["wrenches"] = (wrenches, (n, 6))
    else:
        m = np.shape(command_t)[0] if np.ndim(command_t) == 1 else -1
        if m < 0:
            raise ValueError(f"command_t: expected shape (M,), got {np.shape(command_t)}")
        fields["command_t"] = (command_t, (m,))
        fields["command_wrenches"] = (command_wrenches, (m, 6))
    if twists is not None:
        fields["twists"] = (twists, (n, 6))
    arrays: dict[str, FloatArray] = {}
    for name, (value, shape) in fields.items():
        arr = np.array(value, dtype=float)
        if arr.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
        arrays[name] = arr
    for name, arr in [("t", t), *arrays.items()]:
        arr2 = arr.reshape(arr.shape[0], -1)
        bad = np.argwhere(~np.isfinite(arr2))
        if bad.size:
            i, j = (int(x) for x in bad[0])
            raise ValueError(
                f"{source or 'log'}: sample {i}, {name}[{j}]: non-finite value {float(arr2[i, j])!r}"
            )
    if n < 2:
        raise ValueError(f"{source or 'log'}: expected at least 2 samples to define the time step, got {n}")
    bad_t = np.flatnonzero(np.diff(t) <= 0.0)
    if bad_t.size:
        i = int(bad_t[0]) + 1
        raise ValueError(
            f"{_where(source, None, i)}, column 't': time is not increasing "
            f"(t = {float(t[i])!r} after {float(t[i - 1])!r})"
        )

    def where_sample(i: int) -> str:
        return _where(source, None, i)

    for field, columns in (
        ("poses", POSE_COLUMNS[:3]),
        ("wrenches", WRENCH_COLUMNS),
        ("twists", TWIST_COLUMNS),
        ("command_wrenches", WRENCH_COLUMNS),
    ):
        if field in arrays:
            named = [f"{field}[{j}] ({c})" for j, c in enumerate(columns)]
            check_physical_range(arrays[field][:, : len(columns)], named, where_sample)
    poses_n = _check_quaternions(arrays["poses"], where_sample, QUAT_NORM_TOL)
    h = typical_step(t, time_rtol)
    if command_t is None:
        return RobotLog(t, poses_n, arrays["wrenches"], arrays.get("twists"), h, source)
    log = assemble_log(
        t,
        poses_n,
        arrays.get("twists"),
        None,
        command_t=arrays["command_t"],
        command_wrenches=arrays["command_wrenches"],
        source=source,
    )
    return RobotLog(
        log.t,
        log.poses,
        log.wrenches,
        log.twists,
        h,
        source,
        log.command_t,
        log.command_wrenches,
        warnings=log.warnings,
    )


def log_from_samples(
    poses: ArrayLike,
    wrenches_B: ArrayLike,
    h: float,
    *,
    t0: float = 0.0,
    twists: ArrayLike | None = None,
) -> RobotLog:
    """A validated :class:`RobotLog` of N samples at the uniform step ``h`` [s] from ``t0``.

    ``poses`` (N, 7) ``[p_I, q_IB]``, ``wrenches_B`` (N, 6) ``[τ; F]`` held over ``[t_k, t_{k+1})``,
    ``twists`` (N, 6) ``[ω_B; v_B]`` or None; the times are ``t_k = t0 + k h``.
    """
    n = np.shape(wrenches_B)[0] if np.ndim(wrenches_B) >= 1 else 0
    t = t0 + h * np.arange(n)
    return validate_log_arrays(t, poses, wrenches_B, twists)
