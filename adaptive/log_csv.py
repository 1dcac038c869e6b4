"""Robot log CSV files (docs/contracts.md#robot-logs): :func:`read_log_csv` (parsing, file lines in
the messages) and :func:`write_log_csv` / :func:`write_async_log_csv`; the rules are in
:mod:`adaptive.logs`, the validated log and the shared checks in :mod:`adaptive.log_model`.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import replace
from decimal import ROUND_HALF_EVEN, Decimal, localcontext

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.log_model import (
    POSE_COLUMNS,
    REQUIRED_COLUMNS,
    TIME_STEP_RTOL,
    TWIST_COLUMNS,
    WRENCH_COLUMNS,
    RobotLog,
    Where,
    _check_not_backwards,
    _where,
    assemble_log,
    typical_step,
    validate_log_arrays,
)

FloatArray = NDArray[np.float64]

__all__ = ["read_log_csv", "relative_times", "write_async_log_csv", "write_log_csv"]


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
