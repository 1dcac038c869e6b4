"""Robot log CSV (docs/contracts.md#robot-logs): round trip and every bad-input rule."""

from __future__ import annotations

import csv
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest

from adaptive.logs import (
    POSE_COLUMNS,
    QUAT_NORM_TOL,
    REQUIRED_COLUMNS,
    TIME_STEP_RTOL,
    TWIST_COLUMNS,
    WRENCH_COLUMNS,
    log_from_samples,
    read_log_csv,
    validate_log_arrays,
    write_async_log_csv,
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


def _decimal_relative(t: np.ndarray) -> np.ndarray:
    return np.array([float(Decimal(repr(float(x))) - Decimal(repr(float(t[0])))) for x in t])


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
    # times relative to the first row (t0 keeps it), from the decimal text: 100.05 - 100 reads 0.05
    np.testing.assert_array_equal(log.t, _decimal_relative(t))
    assert log.t0 == t[0] and log.t0_ns == round(t[0] * 1e9)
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


def test_time_going_backwards_names_the_line(tmp_path):
    header, rows = _table()
    rows[5][0] = rows[3][0]
    with pytest.raises(ValueError, match=r"line 7 \(data row 6\), column 't': time goes backwards"):
        read_log_csv(_write(tmp_path / "a.csv", header, rows))


def test_two_rows_at_one_stamp_keep_the_first_with_a_warning(tmp_path):
    # formerly test_non_increasing_time (an error): the contract keeps the first row
    header, rows = _table()
    rows[5][0] = rows[4][0]
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert log.n_samples == len(rows) - 1
    assert float(rows[4][header.index("px")]) == log.poses[4, 0]
    assert any("line 7 (data row 6)" in w and "kept the first" in w for w in log.warnings)


def test_exact_duplicate_rows_are_dropped_and_counted(tmp_path):
    header, rows = _table()
    rows = [*rows[:3], rows[2], rows[2], *rows[3:]]
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    ref = read_log_csv(_write(tmp_path / "b.csv", *_table()))
    np.testing.assert_array_equal(log.t, ref.t)
    np.testing.assert_array_equal(log.poses, ref.poses)
    assert log.warnings == ("dropped 2 exact duplicate row(s)",)


def test_jittered_time_is_accepted_with_the_median_step(tmp_path):
    # formerly test_non_uniform_time (an error): any increasing t is a log now
    header, rows = _table()
    rows[2][0] = repr(float(rows[2][0]) + 0.01 * H)  # 1 % jitter: steps 1→2 and 2→3 are off
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert not log.uniform and log.gaps == ()
    assert log.h == pytest.approx(H, rel=1e-12)  # the median step
    assert log.h == float(np.median(np.diff(log.t)))


def test_time_jitter_within_tolerance_is_accepted(tmp_path):
    header, rows = _table()
    rows[2][0] = repr(float(rows[2][0]) + 0.2 * TIME_STEP_RTOL * H)
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert log.uniform
    assert log.h == (log.t[-1] - log.t[0]) / (log.n_samples - 1)  # uniform: the mean step, as before
    assert log.h == pytest.approx(H, rel=TIME_STEP_RTOL)


def test_missing_sample_is_a_gap(tmp_path):
    # formerly test_missing_sample_is_non_uniform (an error): now reported, not rejected
    header, rows = _table()
    del rows[4]
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert log.synchronous and log.h == pytest.approx(H, rel=1e-12)
    assert log.gaps == ((log.t[3], log.t[4]),)
    assert log.t[4] - log.t[3] == pytest.approx(2 * H)


def test_absolute_stamps_keep_their_sub_microsecond_digits(tmp_path):
    header, rows = _table(4)
    stamps = ["1700000000.000000001", "1700000000.016000002", "1700000000.032000003", "1700000000.048000004"]
    for r, s in zip(rows, stamps, strict=True):
        r[0] = s
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    np.testing.assert_array_equal(log.t, [0.0, 0.016000001, 0.032000002, 0.048000003])
    assert log.t0_ns == 1700000000000000001 and log.t0 == 1700000000.0
    # the naive float difference loses them
    assert float(stamps[1]) - float(stamps[0]) != 0.016000001


def test_csv_starting_at_zero_reads_the_floats_it_holds(tmp_path):
    t, poses, wrenches, twists = _arrays()
    t = t - t[0] + 0.0
    t = H * np.arange(len(t))
    write_log_csv(tmp_path / "a.csv", t, poses, wrenches, twists)
    log = read_log_csv(tmp_path / "a.csv")
    np.testing.assert_array_equal(log.t, t)
    assert (log.t0, log.t0_ns) == (0.0, 0)
    assert log.h == (t[-1] - t[0]) / (len(t) - 1)


def test_sign_flipped_quaternions_are_accepted(tmp_path):
    header, rows = _table()
    for c in ("qw", "qx", "qy", "qz"):
        j = header.index(c)
        rows[3][j] = repr(-float(rows[3][j]))
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    ref = read_log_csv(_write(tmp_path / "b.csv", *_table()))
    np.testing.assert_array_equal(log.poses[3, 3:], -ref.poses[3, 3:])


def _async_rows(n: int = 8):
    """A merged asynchronous table: poses at 100 + k H, commands at 100 + (k + 1/2) H, one shared row."""
    t, poses, wrenches, twists = _arrays(n)
    header = ["t", *POSE_COLUMNS, *TWIST_COLUMNS, *WRENCH_COLUMNS]

    def r(x) -> list[str]:
        return [repr(float(v)) for v in x]

    rows = []
    for k in range(n):
        rows.append([*r([t[k]]), *r(poses[k]), *r(twists[k]), *[""] * 6])
        rows.append([*r([t[k] + H / 2]), *[""] * 13, *r(wrenches[k])])
    rows[0][14:] = r(wrenches[-1])  # the first row is both a pose and a command
    return header, rows, (t, poses, wrenches, twists)


def test_merged_asynchronous_csv(tmp_path):
    header, rows, (t, poses, wrenches, twists) = _async_rows()
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert not log.synchronous and log.n_samples == len(t)
    np.testing.assert_array_equal(log.t, _decimal_relative(t))
    np.testing.assert_array_equal(log.twists, twists)
    np.testing.assert_allclose(log.poses, poses, atol=1e-15)
    assert log.command_t is not None and log.command_wrenches is not None
    np.testing.assert_allclose(log.command_t, np.r_[0.0, H * (np.arange(len(t)) + 0.5)], rtol=1e-12)
    np.testing.assert_array_equal(log.command_wrenches, np.vstack([wrenches[-1], wrenches]))
    # the sampled view: the command in effect at each pose time
    np.testing.assert_array_equal(log.wrenches, np.vstack([wrenches[-1], wrenches[:-1]]))
    assert log.h == pytest.approx(H, rel=1e-12) and log.t0 == t[0]


def test_merged_asynchronous_csv_before_the_first_command_and_outages(tmp_path):
    header, rows, _ = _async_rows(12)
    rows[0][14:] = [""] * 6
    del rows[8:14:2]  # three poses lost in a row: a 4 H outage (> 3 H); the commands stay
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert np.isnan(log.wrenches[0]).all() and np.isfinite(log.wrenches[1:]).all()
    assert log.gaps == ((log.t[3], log.t[4]),)
    assert log.t[4] - log.t[3] == pytest.approx(4 * H)


def test_merged_asynchronous_csv_bad_input(tmp_path):
    header, rows, _ = _async_rows()
    bad = [r.copy() for r in rows]
    bad[3] = [bad[3][0], *[""] * 19]
    with pytest.raises(ValueError, match=r"line 5 \(data row 4\): expected pose fields, wrench fields or"):
        read_log_csv(_write(tmp_path / "a.csv", header, bad))
    bad = [r.copy() for r in rows]
    bad[3][16] = ""  # a partly empty wrench group
    with pytest.raises(ValueError, match=r"line 5 \(data row 4\), column 'tz': expected a number, got ''"):
        read_log_csv(_write(tmp_path / "b.csv", header, bad))
    bad = [r.copy() for r in rows]
    bad[4][0], bad[5][0] = bad[5][0], bad[4][0]  # a command row before an earlier pose row
    with pytest.raises(ValueError, match=r"line 7 \(data row 6\), column 't': time goes backwards"):
        read_log_csv(_write(tmp_path / "c.csv", header, bad))
    late = [r for r in rows if r[1]]  # poses only ...
    late[0][14:] = [""] * 6
    late.append([repr(float(late[-1][0]) + H), *[""] * 13, *["1.0"] * 6])  # ... and one late command
    with pytest.raises(ValueError, match="streams do not overlap in time"):
        read_log_csv(_write(tmp_path / "d.csv", header, late))


def test_asynchronous_duplicates(tmp_path):
    header, rows, (t, *_r) = _async_rows()
    # rows: 2 pose 1, 3 command 1, 4 pose 2, 5 command 2
    other_pose, other_cmd = rows[4].copy(), rows[5].copy()
    other_pose[1] = "123.0"  # a different pose at the stamp of pose 2: the first is kept
    other_cmd[14] = "7.5"  # a different command at the stamp of command 2: the later one holds
    rows = [*rows[:3], rows[2], rows[3], rows[3], rows[4], other_pose, rows[5], other_cmd, *rows[6:]]
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert log.n_samples == len(t)
    assert 123.0 not in log.poses[:, 0]
    assert log.command_wrenches is not None and log.command_wrenches[3, 0] == 7.5
    assert log.command_wrenches.shape == (len(t) + 1, 6)
    text = " | ".join(log.warnings)
    assert "dropped 1 exact duplicate pose sample(s)" in text
    assert "dropped 1 exact duplicate command(s)" in text
    assert "kept the first" in text and "kept the last" in text


def test_write_async_log_csv_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    n = 6
    t = H * np.arange(n)
    q = rng.normal(size=(n, 4))
    poses = np.hstack([rng.normal(size=(n, 3)), q / np.linalg.norm(q, axis=1, keepdims=True)])
    tc, wc = np.r_[0.0, t[1:] + H / 4], rng.normal(size=(n, 6))
    write_async_log_csv(tmp_path / "a.csv", t, poses, tc, wc)
    log = read_log_csv(tmp_path / "a.csv")
    np.testing.assert_array_equal(log.t, t)
    np.testing.assert_array_equal(log.command_t, tc)
    np.testing.assert_array_equal(log.command_wrenches, wc)
    arr = validate_log_arrays(t, poses, None, command_t=tc, command_wrenches=wc)
    np.testing.assert_array_equal(arr.wrenches, log.wrenches)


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


@pytest.mark.parametrize(
    ("col", "text"), [("px", "2e6"), ("pz", "-1e300"), ("fx", "1e300"), ("tz", "-3e6"), ("wy", "1e7")]
)
def test_values_beyond_the_physical_range_name_the_row_and_column(tmp_path, col, text):
    from adaptive.logs import PHYSICAL_RANGE

    header, rows = _table()
    rows[5][header.index(col)] = text
    with pytest.raises(ValueError) as info:
        read_log_csv(_write(tmp_path / "a.csv", header, rows))
    msg = str(info.value)
    assert msg.startswith(f"a.csv: line 7 (data row 6), column {col!r}: value {float(text):.6g} is beyond")
    assert f"|x| <= {PHYSICAL_RANGE:g}" in msg


def test_values_within_the_range_are_data(tmp_path):
    """A 1e4 N spike is an outlier for the estimator, not bad input; bag stamps of ~1.7e9 s are times;
    an asynchronous command beyond the range names its line."""
    header, rows = _table()
    rows[3][header.index("fy")] = "1e4"
    for r in rows:
        r[0] = repr(1.7e9 + float(r[0]))
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert log.wrenches[3, 4] == 1e4 and log.t0 == pytest.approx(1.7e9)
    header, rows = _table(6, twists=False)
    async_rows = [r[:8] + [""] * 6 for r in rows] + [[rows[2][0], *[""] * 7, "0", "0", "0", "5e6", "0", "0"]]
    async_rows.sort(key=lambda r: float(r[0]))
    with pytest.raises(ValueError, match=r"line 5 \(data row 4\), column 'fx': value 5e\+06 is beyond"):
        read_log_csv(_write(tmp_path / "b.csv", header, async_rows))


def test_arrays_beyond_the_physical_range_name_the_sample_and_field():
    t, poses, wrenches, twists = _arrays()
    poses[4, 1] = 1e300
    with pytest.raises(ValueError, match=r"^log: sample 4, poses\[1\] \(py\): value 1e\+300 is beyond"):
        validate_log_arrays(t, poses, wrenches)
    t, poses, wrenches, twists = _arrays()
    twists[2, 5] = -2e6
    with pytest.raises(ValueError, match=r"^log: sample 2, twists\[5\] \(vz\): value -2e\+06"):
        validate_log_arrays(t, poses, wrenches, twists)


def test_messages_print_plain_numbers():
    """Numbers in the messages are plain floats, never numpy reprs (np.float64(...))."""
    t, poses, wrenches, _ = _arrays()
    wrenches[3, 2] = np.nan
    with pytest.raises(ValueError) as info:
        validate_log_arrays(t, poses, wrenches)
    assert str(info.value) == "log: sample 3, wrenches[2]: non-finite value nan"
    t, poses, wrenches, _ = _arrays()
    t[5] = t[4]
    with pytest.raises(ValueError) as info:
        validate_log_arrays(t, poses, wrenches)
    assert "np." not in str(info.value) and f"(t = {float(t[5])!r} after {float(t[4])!r})" in str(info.value)


def test_a_dropped_row_in_a_short_log_is_a_gap_at_its_place(tmp_path):
    """Far below 1e4 rows, one missing row moves the mean step by more than TIME_STEP_RTOL: the
    median step is the reference, and the one gap is the missing row's (not the first step)."""
    header, rows = _table(30)
    del rows[17]
    log = read_log_csv(_write(tmp_path / "a.csv", header, rows))
    assert log.h == pytest.approx(H, rel=1e-12)
    assert log.gaps == ((log.t[16], log.t[17]),)
