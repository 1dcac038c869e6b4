"""Robot log CSV files (docs/contracts.md#robot-logs): reading with validation, and writing.

A log has a header row and one row per sample at a uniform time step:
``t,px,py,pz,qw,qx,qy,qz,wx,wy,wz,vx,vy,vz,tx,ty,tz,fx,fy,fz``

* ``t`` [s]; ``p*`` position of B in I [m]; ``q*`` attitude ``q_IB`` (scalar first, body → inertial);
* ``w*``, ``v*`` the body twist ``[ω; v]`` [rad/s, m/s] (optional: only the FD method needs them);
* ``t*``, ``f*`` the commanded body wrench ``[τ; F]`` [Nm, N] (torque about B), held over
  ``[t_k, t_{k+1})``.

Columns are read by name (order free, extra columns ignored).  :func:`read_log_csv` raises
``ValueError`` naming the file line (1-based, the header is line 1) and the column for: a missing
required column, a duplicated column, a row with the wrong number of fields, an empty / non-numeric /
non-finite (NaN, inf) entry, a non-increasing ``t``, a non-uniform ``t`` (a step differing from the
mean step ``h = (t_last − t_first)/(N − 1)`` by more than ``TIME_STEP_RTOL · h``), and a quaternion
whose norm differs from 1 by more than ``QUAT_NORM_TOL``.  Quaternions within that tolerance are
renormalised.  Twist columns must be all present or all absent.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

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
#: Relative tolerance on each time step against the mean step h.  1e-4 admits timestamps printed
#: with 6 decimals up to t ≈ 10⁵ s at h = 0.05 s, and rejects any real jitter or dropped sample.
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
      sample (``t[0] == 0``; computed from integer nanoseconds where the source has them), arrays
      passed to :func:`validate_log_arrays` keep the caller's clock;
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
    * ``t0`` [s], ``t0_ns`` [ns]: the first sample's time in the log's clock (0 for arrays);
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


def _check_time(t: FloatArray, source: str | None, lines: Sequence[int] | None, rtol: float) -> float:
    """Return the uniform step h of ``t`` or raise ValueError naming the offending line."""

    if t.shape[0] < 2:
        raise ValueError(
            f"{source or 'log'}: expected at least 2 samples to define the time step, got {len(t)}"
        )
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(
            f"{_where(source, lines, i)}, column 't': time is not increasing "
            f"(t = {t[i]!r} after {t[i - 1]!r})"
        )
    h = float((t[-1] - t[0]) / (t.shape[0] - 1))
    bad = np.flatnonzero(np.abs(dt - h) > rtol * h)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(
            f"{_where(source, lines, i)}, column 't': non-uniform time step {dt[i - 1]!r} s "
            f"(mean step h = {h!r} s, relative tolerance {rtol:g})"
        )
    return h


def _check_quaternions(
    poses: FloatArray, source: str | None, lines: Sequence[int] | None, tol: float
) -> FloatArray:
    norms = np.linalg.norm(poses[:, 3:7], axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > tol)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{_where(source, lines, i)}, columns 'qw,qx,qy,qz': quaternion norm {norms[i]:.6g} "
            f"differs from 1 by more than {tol:g} (expected a unit quaternion [w, x, y, z])"
        )
    out = poses.copy()
    out[:, 3:7] /= norms[:, None]
    return out


def validate_log_arrays(
    t: ArrayLike,
    poses: ArrayLike,
    wrenches: ArrayLike,
    twists: ArrayLike | None = None,
    *,
    source: str | None = None,
    time_rtol: float = TIME_STEP_RTOL,
) -> RobotLog:
    """Validate in-memory arrays by the rules of docs/contracts.md#robot-logs and return a :class:`RobotLog`.

    Shapes: ``t`` (N,), ``poses`` (N, 7) ``[p_I, q_IB]``, ``wrenches`` (N, 6), ``twists`` (N, 6) or
    None.  Errors name the sample index (0-based) and the field.
    """
    t = np.array(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t: expected shape (N,), got {t.shape}")
    n = t.shape[0]
    fields = {"poses": (poses, 7), "wrenches": (wrenches, 6)}
    if twists is not None:
        fields["twists"] = (twists, 6)
    arrays: dict[str, FloatArray] = {}
    for name, (value, width) in fields.items():
        arr = np.array(value, dtype=float)
        if arr.shape != (n, width):
            raise ValueError(f"{name}: expected shape ({n}, {width}), got {arr.shape}")
        arrays[name] = arr
    for name, arr in [("t", t[:, None]), *arrays.items()]:
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            i, j = (int(x) for x in bad[0])
            raise ValueError(f"{source or 'log'}: sample {i}, {name}[{j}]: non-finite value {arr[i, j]!r}")
    h = _check_time(t, source, None, time_rtol)
    poses_n = _check_quaternions(arrays["poses"], source, None, QUAT_NORM_TOL)
    return RobotLog(t, poses_n, arrays["wrenches"], arrays.get("twists"), h, source)


def read_log_csv(path: str | os.PathLike[str], *, time_rtol: float = TIME_STEP_RTOL) -> RobotLog:
    """Read and validate a robot log CSV (docs/contracts.md#robot-logs; rules in the module docstring).

    Errors are ``ValueError`` messages of the form
    ``"run.csv: line 7 (data row 6), column 'qx': expected a number, got 'abc'"`` where *line*
    counts file lines from 1 (the header is line 1).  A missing file raises ``FileNotFoundError``.
    """
    source = os.fspath(path)
    name = os.path.basename(source)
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
    idx = [seen[c] for c in wanted]
    if not rows:
        raise ValueError(f"{name}: no data rows after the header")
    data = np.empty((len(rows), len(wanted)))
    n_fields = len(header)
    for i, row in enumerate(rows):
        if len(row) != n_fields:
            raise ValueError(
                f"{name}: line {lines[i]} (data row {i + 1}): expected {n_fields} fields as in the header, "
                f"got {len(row)}"
            )
        for j, (col, k) in enumerate(zip(wanted, idx, strict=True)):
            text = row[k].strip()
            try:
                value = float(text)
            except ValueError:
                raise ValueError(
                    f"{name}: line {lines[i]} (data row {i + 1}), column {col!r}: expected a number, "
                    f"got {text!r}"
                ) from None
            if not math.isfinite(value):
                raise ValueError(
                    f"{name}: line {lines[i]} (data row {i + 1}), column {col!r}: expected a finite number, "
                    f"got {text!r}"
                )
            data[i, j] = value
    t = data[:, 0]
    h = _check_time(t, name, lines, time_rtol)
    poses = _check_quaternions(data[:, 1:8], name, lines, QUAT_NORM_TOL)
    wrenches = data[:, 8:14].copy()
    twists = data[:, 14:20].copy() if twist_present else None
    return RobotLog(t.copy(), poses, wrenches, twists, h, source)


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
