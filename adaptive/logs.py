"""Robot log CSV files (docs/contracts.md#robot-logs): reading with validation, and writing.

A log has a header row and one row per sample, at any increasing time:
``t,px,py,pz,qw,qx,qy,qz,wx,wy,wz,vx,vy,vz,tx,ty,tz,fx,fy,fz``

* ``t`` [s]; ``p*`` position of B in I [m]; ``q*`` attitude ``q_IB`` (scalar first, body → inertial;
  the sign may flip between rows);
* ``w*``, ``v*`` the body twist ``[ω; v]`` [rad/s, m/s] (optional: only the FD method needs them);
* ``t*``, ``f*`` the commanded body wrench ``[τ; F]`` [Nm, N] (torque about B), held from its row's
  ``t`` until the next row's.

A *merged asynchronous* log has the same columns: a row whose pose fields are all empty is a
command event, a row whose wrench fields are all empty is a pose sample, a row with both is both.

Columns are read by name (order free, extra columns ignored).  :func:`read_log_csv` raises
``ValueError`` naming the file line (1-based, the header is line 1) and the column for: a missing
required column, a duplicated column, a row with the wrong number of fields, an empty (in a
partly filled pose, twist or wrench group) / non-numeric / non-finite (NaN, inf) entry, a time
going backwards, a quaternion whose norm differs from 1 by more than ``QUAT_NORM_TOL``, and an
asynchronous log whose command stream starts after the last pose.  Quaternions within that
tolerance are renormalised.  Twist columns must be all present or all absent.

Times are made relative to the first row (exactly, from the decimal text: a log starting at
``t = 0`` reads as the floats it holds); ``RobotLog.t0`` / ``t0_ns`` keep the first row's time.
Exact duplicate rows are dropped and counted in ``RobotLog.warnings``; two different samples at one
time stamp keep the first (for commands: the last, the one that is held), with a warning.  Steps
longer than ``GAP_FACTOR · h`` (``OUTAGE_FACTOR · h`` between asynchronous poses) are reported in
``RobotLog.gaps``; what to do with them is the estimator's decision.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from decimal import ROUND_HALF_EVEN, Decimal, localcontext
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import QUAT_NORM_TOL

FloatArray = NDArray[np.float64]

__all__ = [
    "GAP_FACTOR",
    "OUTAGE_FACTOR",
    "POSE_COLUMNS",
    "QUAT_NORM_TOL",
    "REQUIRED_COLUMNS",
    "TIME_STEP_RTOL",
    "TWIST_COLUMNS",
    "WRENCH_COLUMNS",
    "RobotLog",
    "find_gaps",
    "log_from_samples",
    "read_log_csv",
    "typical_step",
    "validate_log_arrays",
    "write_log_csv",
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
            raise ValueError(f"{source or 'log'}: sample {i}, {name}[{j}]: non-finite value {arr2[i, j]!r}")
    if n < 2:
        raise ValueError(f"{source or 'log'}: expected at least 2 samples to define the time step, got {n}")
    bad_t = np.flatnonzero(np.diff(t) <= 0.0)
    if bad_t.size:
        i = int(bad_t[0]) + 1
        raise ValueError(
            f"{_where(source, None, i)}, column 't': time is not increasing (t = {t[i]!r} after {t[i - 1]!r})"
        )
    poses_n = _check_quaternions(arrays["poses"], lambda i: _where(source, None, i), QUAT_NORM_TOL)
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


def _read_rows(source: str, name: str) -> tuple[list[str], list[list[str]], list[int]]:
    """Header, data rows and their file line numbers of a CSV file (blank lines skipped)."""
    with open(source, newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header: list[str] | None = None
        rows: list[list[str]] = []
        lines: list[int] = []
        rows_iter = iter(reader)
        while True:
            try:
                row = next(rows_iter)
            except StopIteration:
                break
            except csv.Error as exc:
                raise ValueError(f"{name}: line {reader.line_num}: malformed CSV ({exc})") from None
            if header is None:
                if not row or all(not c.strip() for c in row):
                    raise ValueError(
                        f"{name}: line {reader.line_num}: expected a header row, got an empty line"
                    )
                header = [c.strip() for c in row]
                continue
            if not row or all(not c.strip() for c in row):
                continue  # blank line (e.g. a trailing newline)
            rows.append(row)
            lines.append(reader.line_num)
    if header is None:
        raise ValueError(f"{name}: empty file, expected a header row {','.join(REQUIRED_COLUMNS)}")
    return header, rows, lines


def _column_indices(header: list[str], name: str) -> tuple[list[str], list[int]]:
    seen: dict[str, int] = {}
    for j, col in enumerate(header):
        if col in seen:
            raise ValueError(
                f"{name}: line 1: column {col!r} appears twice (columns {seen[col] + 1} and {j + 1})"
            )
        seen[col] = j
    missing = [c for c in REQUIRED_COLUMNS if c not in seen]
    if missing:
        raise ValueError(
            f"{name}: line 1: missing required column(s) {', '.join(repr(c) for c in missing)}; "
            f"expected at least {','.join(REQUIRED_COLUMNS)}"
        )
    twist_present = [c for c in TWIST_COLUMNS if c in seen]
    if twist_present and len(twist_present) != len(TWIST_COLUMNS):
        absent = [c for c in TWIST_COLUMNS if c not in seen]
        raise ValueError(
            f"{name}: line 1: twist columns must be all present or all absent; missing "
            f"{', '.join(repr(c) for c in absent)}"
        )
    wanted = list(REQUIRED_COLUMNS) + (list(TWIST_COLUMNS) if twist_present else [])
    return wanted, [seen[c] for c in wanted]


_POSE = slice(1, 8)
_WRENCH = slice(8, 14)
_TWIST = slice(14, 20)


def _parse_rows(
    rows: list[list[str]], lines: list[int], header: list[str], wanted: list[str], idx: list[int], name: str
) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_], list[str]]:
    """Numbers of the wanted columns (NaN in an empty group), which rows have a pose and a wrench,
    and the time texts."""
    data = np.full((len(rows), len(wanted)), np.nan)
    has_pose = np.ones(len(rows), dtype=bool)
    has_wrench = np.ones(len(rows), dtype=bool)
    t_text: list[str] = []
    n_fields = len(header)
    groups = [slice(0, 1), _POSE, _WRENCH] + ([_TWIST] if len(wanted) > 14 else [])
    for i, row in enumerate(rows):
        if len(row) != n_fields:
            raise ValueError(
                f"{name}: line {lines[i]} (data row {i + 1}): expected {n_fields} fields as in the header, "
                f"got {len(row)}"
            )
        try:  # the common row: every wanted cell a finite number
            values = [float(row[k]) for k in idx]
        except ValueError:
            values = None
        if values is not None and math.isfinite(sum(values)):
            data[i] = values
            t_text.append(row[idx[0]].strip())
            continue
        cells = [row[k].strip() for k in idx]
        empty = {g.start: all(not c for c in cells[g]) for g in groups}
        has_pose[i], has_wrench[i] = not empty[_POSE.start], not empty[_WRENCH.start]
        if not (has_pose[i] or has_wrench[i]):
            raise ValueError(
                f"{name}: line {lines[i]} (data row {i + 1}): expected pose fields, wrench fields or both, "
                "got neither"
            )
        for g in groups:
            if empty[g.start] and g.start != 0 and (g is not _TWIST or not has_pose[i]):
                continue  # an empty group: a command event, a pose sample, or no twist on a command
            for j in range(g.start, g.stop):
                data[i, j] = _number(cells[j], wanted[j], name, lines[i], i)
        t_text.append(cells[0])
    return data, has_pose, has_wrench, t_text


def _number(text: str, col: str, name: str, line: int, i: int) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(
            f"{name}: line {line} (data row {i + 1}), column {col!r}: expected a number, got {text!r}"
        ) from None
    if not math.isfinite(value):
        raise ValueError(
            f"{name}: line {line} (data row {i + 1}), column {col!r}: expected a finite number, got {text!r}"
        )
    return value


def relative_times(texts: Sequence[str]) -> tuple[FloatArray, float, int]:
    """Times since the first of the decimal ``texts`` [s], each rounded once from the exact
    difference (absolute stamps ~1.7e9 s keep their sub-microsecond digits), and the first time
    as ``(t0 [s], t0_ns [ns])``.  A log starting at 0 gets exactly ``float(text)``."""
    first = Decimal(texts[0])
    t0_ns = int((first * 10**9).to_integral_value(ROUND_HALF_EVEN))
    if first == 0:
        return np.array([float(x) for x in texts]), 0.0, 0
    with localcontext() as ctx:
        ctx.prec = 80
        rel = np.array([float(Decimal(x) - first) for x in texts])
    return rel, float(first), t0_ns


def read_log_csv(path: str | os.PathLike[str], *, time_rtol: float = TIME_STEP_RTOL) -> RobotLog:
    """Read and validate a robot log CSV, synchronous or merged asynchronous
    (docs/contracts.md#robot-logs; rules in the module docstring).

    Errors are ``ValueError`` messages of the form
    ``"run.csv: line 7 (data row 6), column 'qx': expected a number, got 'abc'"`` where *line*
    counts file lines from 1 (the header is line 1).  A missing file raises ``FileNotFoundError``.
    ``time_rtol`` is the uniformity tolerance of :func:`typical_step`.
    """
    source = os.fspath(path)
    name = os.path.basename(source)
    header, rows, lines = _read_rows(source, name)
    wanted, idx = _column_indices(header, name)
    if not rows:
        raise ValueError(f"{name}: no data rows after the header")
    data, has_pose, has_wrench, t_text = _parse_rows(rows, lines, header, wanted, idx, name)
    t, t0, t0_ns = relative_times(t_text)

    def where_rows(rows_idx: NDArray[np.intp]) -> Where:
        return lambda i: _where(name, lines, int(rows_idx[i]))

    all_rows = np.arange(len(rows))
    _check_not_backwards(t, where_rows(all_rows))
    twist = data[:, _TWIST] if len(wanted) > 14 else None
    if has_pose.all() and has_wrench.all():
        log = assemble_log(
            t,
            data[:, _POSE],
            twist,
            data[:, _WRENCH],
            source=source,
            t0=t0,
            t0_ns=t0_ns,
            where=where_rows(all_rows),
        )
    else:
        p, c = np.flatnonzero(has_pose), np.flatnonzero(has_wrench)
        log = assemble_log(
            t[p],
            data[p, _POSE],
            None if twist is None else twist[p],
            None,
            command_t=t[c],
            command_wrenches=data[c, _WRENCH],
            source=source,
            t0=t0,
            t0_ns=t0_ns,
            where=where_rows(p),
            command_where=where_rows(c),
        )
    if time_rtol != TIME_STEP_RTOL:
        log = replace(log, h=typical_step(log.t, time_rtol))
    return log


def write_log_csv(
    path: str | os.PathLike[str],
    t: ArrayLike,
    poses: ArrayLike,
    wrenches: ArrayLike,
    twists: ArrayLike | None = None,
    extra: dict[str, ArrayLike] | None = None,
) -> None:
    """Write a log CSV in the column order of docs/contracts.md#robot-logs (twist columns only when given).

    Values are written with ``repr`` (17 significant digits) so that reading returns the same
    floats.  ``extra`` adds further named columns (ignored by the reader).  The arrays are validated
    like :func:`validate_log_arrays` first (quaternions are written as given, not renormalised).
    """
    validate_log_arrays(t, poses, wrenches, twists)
    t = np.asarray(t, dtype=float)
    blocks = [t[:, None], np.asarray(poses, dtype=float)]
    header = ["t", *POSE_COLUMNS]
    if twists is not None:
        blocks.append(np.asarray(twists, dtype=float))
        header += TWIST_COLUMNS
    blocks.append(np.asarray(wrenches, dtype=float))
    header += WRENCH_COLUMNS
    for col, values in (extra or {}).items():
        arr = np.asarray(values, dtype=float)
        if arr.shape != t.shape:
            raise ValueError(f"extra[{col!r}]: expected shape {t.shape}, got {arr.shape}")
        blocks.append(arr[:, None])
        header.append(col)
    table = np.hstack(blocks)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in table:
            writer.writerow([repr(float(x)) for x in row])


def write_async_log_csv(
    path: str | os.PathLike[str],
    t: ArrayLike,
    poses: ArrayLike,
    command_t: ArrayLike,
    command_wrenches: ArrayLike,
    twists: ArrayLike | None = None,
) -> None:
    """Write a merged asynchronous log CSV: pose rows (empty wrench fields) and command rows (empty
    pose and twist fields) in time order; a pose and a command at one stamp share a row.  Values
    with ``repr``, so that reading returns the same floats (relative to the first row)."""
    log = validate_log_arrays(t, poses, None, twists, command_t=command_t, command_wrenches=command_wrenches)
    header = ["t", *POSE_COLUMNS, *(TWIST_COLUMNS if twists is not None else ()), *WRENCH_COLUMNS]
    n_pose = 7 + (6 if twists is not None else 0)
    merged: dict[float, list[str]] = {}
    for k, tk in enumerate(log.t):
        vals = [*np.asarray(poses, dtype=float)[k], *([] if twists is None else np.asarray(twists)[k])]
        merged[float(tk)] = [repr(float(x)) for x in vals] + [""] * 6
    assert log.command_t is not None and log.command_wrenches is not None
    for tc, wc in zip(log.command_t, log.command_wrenches, strict=True):
        row = merged.setdefault(float(tc), [""] * n_pose + [""] * 6)
        row[n_pose:] = [repr(float(x)) for x in wc]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for tk in sorted(merged):
            writer.writerow([repr(tk), *merged[tk]])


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
