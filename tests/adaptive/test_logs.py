"""Robot log CSV (docs/contracts.md#robot-logs): round trip and every bad-input rule."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from adaptive.logs import (
    QUAT_NORM_TOL,
    REQUIRED_COLUMNS,
    TIME_STEP_RTOL,
    TWIST_COLUMNS,
    log_from_samples,
    read_log_csv,
    validate_log_arrays,
    write_log_csv,
)
from freeflyer_env.state import log_from_states

H = 0.05


def _arrays(n: int = 8, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = 100.0 + H * np.arange(n)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    poses = np.hstack([rng.normal(size=(n, 3)), q])
    wrenches = rng.normal(size=(n, 6))
    twists = rng.normal(size=(n, 6))
    return t, poses, wrenches, twists


def _table(n: int = 8, twists: bool = True) -> tuple[list[str], list[list[str]]]:
    t, poses, wrenches, tw = _arrays(n)
    header = ["t", "px", "py", "pz", "qw", "qx", "qy", "qz"]
    blocks = [t[:, None], poses]
    if twists:
        header += list(TWIST_COLUMNS)
        blocks.append(tw)
    header += ["tx", "ty", "tz", "fx", "fy", "fz"]
    blocks.append(wrenches)
    rows = [[repr(float(x)) for x in row] for row in np.hstack(blocks)]
    return header, rows


def _write(path: Path, header: list[str], rows: list[list[str]]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def test_round_trip_is_bit_exact(tmp_path):
    t, poses, wrenches, twists = _arrays()
    path = tmp_path / "log.csv"
    write_log_csv(path, t, poses, wrenches, twists)
    log = read_log_csv(path)
    np.testing.assert_array_equal(log.t, t)
    np.testing.assert_array_equal(log.wrenches, wrenches)
    np.testing.assert_array_equal(log.twists, twists)
    # unit quaternions come back unchanged up to the renormalisation's rounding
    np.testing.assert_allclose(log.poses, poses, rtol=0, atol=1e-15)
    assert log.h == pytest.approx(H, rel=1e-12)
    assert log.n_samples == len(t)


def test_header_is_the_contract_order(tmp_path):
    t, poses, wrenches, twists = _arrays()
    path = tmp_path / "log.csv"
    write_log_csv(path, t, poses, wrenches, twists)
    header = path.read_text().splitlines()[0]
    assert header == "t,px,py,pz,qw,qx,qy,qz,wx,wy,wz,vx,vy,vz,tx,ty,tz,fx,fy,fz"


def test_columns_by_name_in_any_order_and_extras_ignored(tmp_path):
    header, rows = _table()
    ref = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    perm = np.random.default_rng(1).permutation(len(header))
    header2 = [header[i] for i in perm] + ["battery", "mode"]
    rows2 = [[row[i] for i in perm] + ["12.5", "auto"] for row in rows]
    log = read_log_csv(_write(tmp_path / "b.csv", header2, rows2))
    np.testing.assert_array_equal(log.t, ref.t)
    np.testing.assert_array_equal(log.poses, ref.poses)
    np.testing.assert_array_equal(log.wrenches, ref.wrenches)
    np.testing.assert_array_equal(log.twists, ref.twists)


def test_twist_columns_are_optional(tmp_path):
    header, rows = _table(twists=False)
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert log.twists is None
    assert log.poses.shape == (8, 7) and log.wrenches.shape == (8, 6)


def test_partial_twist_columns_are_an_error(tmp_path):
    header, rows = _table()
    j = header.index("vy")
    header = header[:j] + header[j + 1 :]
    rows = [r[:j] + r[j + 1 :] for r in rows]
    with pytest.raises(ValueError, match=r"line 1: twist columns must be all present.*'vy'"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


@pytest.mark.parametrize("column", REQUIRED_COLUMNS)
def test_missing_required_column_is_named(tmp_path, column):
    header, rows = _table()
    j = header.index(column)
    header = header[:j] + header[j + 1 :]
    rows = [r[:j] + r[j + 1 :] for r in rows]
    with pytest.raises(ValueError, match=rf"missing required column\(s\) '{column}'"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


def test_duplicated_column(tmp_path):
    header, rows = _table()
    with pytest.raises(ValueError, match="column 'fz' appears twice"):
        read_log_csv(_write(tmp_path / "a.csv", [*header, "fz"], [[*r, "0"] for r in rows]))


@pytest.mark.parametrize(
    ("text", "what"),
    [
        ("nan", "expected a finite number"),
        ("inf", "expected a finite number"),
        ("abc", "expected a number"),
        ("", "expected a number"),
    ],
)
def test_bad_cell_names_line_and_column(tmp_path, text, what):
    header, rows = _table()
    rows[3][header.index("qx")] = text  # data row 4 = file line 5
    with pytest.raises(ValueError, match=rf"a.csv: line 5 \(data row 4\), column 'qx': {what}"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


def test_row_with_wrong_field_count(tmp_path):
    header, rows = _table()
    rows[1] = rows[1][:-1]
    with pytest.raises(ValueError, match=r"line 3 \(data row 2\): expected 20 fields"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


def test_non_increasing_time(tmp_path):
    header, rows = _table()
    rows[5][0] = rows[4][0]
    with pytest.raises(ValueError, match=r"line 7 \(data row 6\), column 't': time is not increasing"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


def test_non_uniform_time(tmp_path):
    header, rows = _table()
    rows[2][0] = repr(float(rows[2][0]) + 0.01 * H)  # 1 % jitter: steps 1→2 and 2→3 are off
    with pytest.raises(ValueError, match=r"line 4 \(data row 3\), column 't': non-uniform time step"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


def test_time_jitter_within_tolerance_is_accepted(tmp_path):
    header, rows = _table()
    rows[2][0] = repr(float(rows[2][0]) + 0.2 * TIME_STEP_RTOL * H)
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert log.h == pytest.approx(H, rel=TIME_STEP_RTOL)


def test_missing_sample_is_non_uniform(tmp_path):
    header, rows = _table()
    del rows[4]
    with pytest.raises(ValueError, match="non-uniform time step"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


def test_quaternion_off_by_more_than_tolerance(tmp_path):
    header, rows = _table()
    cols = [header.index(c) for c in ("qw", "qx", "qy", "qz")]
    scale = 1.0 + 2.0 * QUAT_NORM_TOL
    for c in cols:
        rows[6][c] = repr(float(rows[6][c]) * scale)
    with pytest.raises(ValueError, match=r"line 8 \(data row 7\), columns 'qw,qx,qy,qz': quaternion norm"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


def test_quaternion_within_tolerance_is_renormalised(tmp_path):
    header, rows = _table()
    cols = [header.index(c) for c in ("qw", "qx", "qy", "qz")]
    q_in = np.array([float(rows[6][c]) for c in cols])
    for c in cols:
        rows[6][c] = repr(float(rows[6][c]) * (1.0 + 0.5 * QUAT_NORM_TOL))
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert np.linalg.norm(log.poses[6, 3:]) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(log.poses[6, 3:], q_in, atol=1e-15)


def test_empty_file_header_only_and_single_row(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty file"):
        read_log_csv(empty)
    header, rows = _table()
    with pytest.raises(ValueError, match="no data rows"):
        read_log_csv(_write(tmp_path / "h.csv", header, []))
    with pytest.raises(ValueError, match="at least 2 samples"):
        read_log_csv(_write(tmp_path / "one.csv", header, rows[:1]))


def test_blank_trailing_lines_and_bom_are_tolerated(tmp_path):
    header, rows = _table()
    path = _write(tmp_path / "a.csv", header, rows)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes() + b"\r\n\r\n")
    assert read_log_csv(path).n_samples == len(rows)


def test_missing_file_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_log_csv(tmp_path / "nope.csv")


def test_validate_log_arrays_rules():
    t, poses, wrenches, _ = _arrays()
    with pytest.raises(ValueError, match=r"poses: expected shape \(8, 7\)"):
        validate_log_arrays(t, poses[:, :6], wrenches)
    bad = wrenches.copy()
    bad[2, 4] = np.nan
    with pytest.raises(ValueError, match=r"sample 2, wrenches\[4\]: non-finite"):
        validate_log_arrays(t, poses, bad)
    with pytest.raises(ValueError, match="sample 3, column 't': time is not increasing"):
        validate_log_arrays(np.r_[t[:3], t[2], t[4:]], poses, wrenches)


def test_log_from_states_pairs_state_k_with_wrench_k():
    rng = np.random.default_rng(3)
    n = 5
    states = rng.normal(size=(n + 1, 13))
    states[:, :4] /= np.linalg.norm(states[:, :4], axis=1, keepdims=True)
    W = rng.normal(size=(n, 6))
    log = log_from_states(states, W, H, t0=2.0)
    assert log.n_samples == n
    np.testing.assert_array_equal(log.t, 2.0 + H * np.arange(n))
    np.testing.assert_array_equal(log.poses[:, :3], states[:n, 4:7])
    np.testing.assert_allclose(log.poses[:, 3:], states[:n, :4], atol=1e-15)
    np.testing.assert_array_equal(log.twists, states[:n, 7:])
    np.testing.assert_array_equal(log.wrenches, W)
    with pytest.raises(ValueError, match="wrenches_B"):
        log_from_states(states, W[:-1], H)


def test_log_from_samples_builds_the_uniform_time_axis_and_validates():
    rng = np.random.default_rng(4)
    n = 6
    poses = np.hstack([rng.normal(size=(n, 3)), np.tile([1.0, 0, 0, 0], (n, 1))])
    W, V = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    log = log_from_samples(poses, W, H, t0=1.5, twists=V)
    np.testing.assert_array_equal(log.t, 1.5 + H * np.arange(n))
    np.testing.assert_array_equal(log.poses, poses)
    np.testing.assert_array_equal(log.wrenches, W)
    np.testing.assert_array_equal(log.twists, V)
    assert log.h == pytest.approx(H) and log_from_samples(poses, W, H).twists is None
    with pytest.raises(ValueError, match="poses"):
        log_from_samples(poses[:-1], W, H)
    bad = poses.copy()
    bad[2, 3] = 2.0
    with pytest.raises(ValueError, match="quaternion norm"):
        log_from_samples(bad, W, H)
