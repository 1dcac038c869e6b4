"""Fuzz suite (issue 14, item 5): hostile inputs against ``freeflyer-estimate``, ``OnlineEstimator``
and the envs, as a careless user or logger would produce them.

The promise checked on every path:

* CLI (``adaptive.cli.main`` with capsys): exit 2 with ONE line on stderr, no traceback and plain
  numbers (never ``np.float64(...)``); or exit 0 with a finite estimate (physically consistent
  when consistency is on) or none, and an honest status (``converged`` only with an estimate);
* ``OnlineEstimator``: a ValueError whose message starts with the argument's name, or a result
  whose estimate is None or finite (and consistent with consistency on);
* envs (``gym.make`` of each id): a ValueError naming ``options`` / ``action``, gymnasium's
  reset-needed error before the first reset, or finite observations and rewards.

Table-driven cases name each hostile input of the issue; hypothesis adds random cell corruptions,
option values and actions (``derandomize=True``: the same examples on every run).  The only
``xfail`` (strict) is gymnasium's own env checker after a refused first reset (see its reason).
Glitch cases (a 1 cm / 0.5 deg pose glitch, a 1e4 N spike) assert only "finite and consistent":
the outlier handling decides their status.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import freeflyer_env
from adaptive.cli import TRACE_COLUMNS, main
from adaptive.estimator import OnlineEstimator, estimate_from_log
from adaptive.inertia import is_pd_pseudo_inertia
from adaptive.logs import PHYSICAL_RANGE, validate_log_arrays, write_log_csv
from adaptive.results import Status
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state, simulate
from freeflyer_env.state import log_from_states

#: A RuntimeWarning (overflow, invalid value) would be a second stderr line of the CLI: an error here.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

H = 0.05
N = 120  # 6 s: a small log keeps the suite fast
STATUSES = {s.value for s in Status}
FUZZ = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


# ----------------------------------------------------------------------------------------------
# the base log and the promises
# ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def base(tmp_path_factory) -> dict:
    """The main set under the paper's excitation, N samples: the log and its CSV rows as text."""
    W = paper_excitation(N, H, PAPER_MAIN)
    log = log_from_states(simulate(initial_state(), PAPER_MAIN, W, H), W, H)
    path = tmp_path_factory.mktemp("fuzz") / "base.csv"
    write_log_csv(path, log.t, log.poses, log.wrenches)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return {"log": log, "header": rows[0], "rows": rows[1:]}


def _write(path: Path, header: list[str], rows: list[list[str]]) -> Path:
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def _mutated(base: dict, edits: list[tuple[int, str, str]]) -> list[list[str]]:
    rows = [list(r) for r in base["rows"]]
    for i, col, text in edits:
        rows[i][base["header"].index(col)] = text
    return rows


def cli_promise(capsys, argv: list[str]) -> tuple[int, dict | str]:
    """Run the CLI; check the promise; return (exit code, the JSON object or the error line)."""
    code = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if code == 2:
        lines = captured.err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("freeflyer-estimate: error: "), captured.err
        assert not re.search(r"np\.(float|int)\d*\(", lines[0]), lines[0]
        return code, lines[0]
    assert code == 0, captured.err
    out = json.loads(captured.out)
    assert out["status"] in STATUSES
    est = out["estimate"]
    if est is None:
        assert out["status"] != "converged"
    else:
        pi = np.asarray(est["pi"], dtype=float)
        assert np.isfinite(pi).all() and pi[9] > 0.0
        if "--no-consistency" not in argv:
            assert out["physically_consistent"] and is_pd_pseudo_inertia(pi.tolist(), 0.0)
    for w in out["warnings"]:
        assert "nan" not in w.lower().split() and not re.search(r"np\.(float|int)\d*\(", w)
    return code, out


def _trace_has_no_nan(path: Path) -> list[list[str]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRACE_COLUMNS
    for row in rows[1:]:
        for cell in row[1:-1]:
            assert cell == "" or math.isfinite(float(cell)), row
        if row[-1] == "converged":
            assert all(cell != "" for cell in row[1:-1])
    return rows[1:]


# ----------------------------------------------------------------------------------------------
# CLI: the named hostile cases of the issue
# ----------------------------------------------------------------------------------------------
def _zero_wrench(base):
    return [r[:8] + ["0.0"] * 6 for r in base["rows"]]


def _constant_wrench(base):
    return [r[:8] + base["rows"][40][8:] for r in base["rows"]]


@pytest.mark.parametrize(
    "rows_of", [_zero_wrench, _constant_wrench], ids=["all-zero wrench", "constant wrench"]
)
@pytest.mark.parametrize(
    "extra", [[], ["--no-consistency"], ["--smooth", "7"]], ids=["default", "no-consistency", "smooth 7"]
)
def test_unexcited_wrench_is_insufficient_excitation(capsys, tmp_path, base, rows_of, extra):
    path = _write(tmp_path / "log.csv", base["header"], rows_of(base))
    trace = tmp_path / "trace.csv"
    code, out = cli_promise(capsys, [str(path), "--json", "--trace", str(trace), *extra])
    assert code == 0 and out["status"] == "insufficient_excitation" and out["estimate"] is None
    assert any("commanded wrench columns are" in w for w in out["warnings"])
    assert all(row[-1] != "converged" for row in _trace_has_no_nan(trace))


def _glitch(base, col, delta, i=N // 2):
    j = base["header"].index(col)
    value = float(base["rows"][i][j]) + delta
    return [(i, col, repr(value))]


def _attitude_glitch(base, i=N // 2):
    """Rotate sample i by 0.5 deg about x (q ∘ [cos, sin, 0, 0])."""
    h = base["header"]
    q = np.array([float(base["rows"][i][h.index(c)]) for c in ("qw", "qx", "qy", "qz")])
    a = math.radians(0.5) / 2
    w, x, y, z = q
    r = np.array([w * math.cos(a) - x * math.sin(a), x * math.cos(a) + w * math.sin(a),
                  y * math.cos(a) + z * math.sin(a), z * math.cos(a) - y * math.sin(a)])  # fmt: skip
    return [(i, c, repr(float(v))) for c, v in zip(("qw", "qx", "qy", "qz"), r, strict=True)]


GLITCHES = {
    "1 cm position glitch": lambda b: _glitch(b, "px", 0.01),
    "0.5 deg attitude glitch": _attitude_glitch,
    "1e4 N force spike": lambda b: _glitch(b, "fy", 1e4),
    "1e4 N spike at the last row": lambda b: _glitch(b, "fx", 1e4, i=N - 1),
}


@pytest.mark.parametrize("name", list(GLITCHES))
@pytest.mark.parametrize(
    "extra", [[], ["--detect-changes"], ["--smooth", "7"]], ids=["default", "detect", "smooth"]
)
def test_glitches_give_a_finite_consistent_estimate(capsys, tmp_path, base, name, extra):
    path = _write(tmp_path / "log.csv", base["header"], _mutated(base, GLITCHES[name](base)))
    code, out = cli_promise(capsys, [str(path), "--json", *extra])
    assert code == 0 and out["estimate"] is not None  # the status is the outlier handling's


BAD_CELLS = {
    "1e300 position": (10, "px", "1e300", "column 'px': value 1e+300 is beyond the physical range"),
    "1e300 wrench": (10, "fx", "1e300", "column 'fx': value 1e+300 is beyond the physical range"),
    "-1e300 torque": (3, "tz", "-1e300", "column 'tz'"),
    "position beyond 1e6 m": (5, "py", "2e6", "column 'py'"),
    "NaN": (7, "pz", "nan", "expected a finite number"),
    "inf": (7, "ty", "inf", "expected a finite number"),
    "text": (7, "qw", "abc", "expected a number, got 'abc'"),
    "empty cell in a pose": (7, "qx", "", "column 'qx'"),
    "unnormalised quaternion": (9, "qw", "3.0", "quaternion norm"),
    "time backwards": (20, "t", "0.5", "goes backwards"),
}


@pytest.mark.parametrize("name", list(BAD_CELLS))
def test_bad_cells_exit_2_with_the_row_and_column(capsys, tmp_path, base, name):
    i, col, text, match = BAD_CELLS[name]
    path = _write(tmp_path / "log.csv", base["header"], _mutated(base, [(i, col, text)]))
    code, line = cli_promise(capsys, [str(path), "--json"])
    assert code == 2 and match in line
    assert f"line {i + 2} (data row {i + 1})" in line  # the header is line 1


def test_the_physical_range_keeps_spikes_and_bag_stamps(capsys, tmp_path, base):
    """A wrench within the range (1e4 N) is data; bag stamps of ~1.7e9 s are valid times."""
    assert PHYSICAL_RANGE >= 1e6
    shifted = [[repr(1.7e9 + float(r[0])), *r[1:]] for r in base["rows"]]
    code, out = cli_promise(capsys, [str(_write(tmp_path / "bag.csv", base["header"], shifted)), "--json"])
    assert code == 0 and out["t0"] == pytest.approx(1.7e9) and out["status"] == "converged"
    _, ref = cli_promise(capsys, [str(_write(tmp_path / "ref.csv", base["header"], base["rows"])), "--json"])
    np.testing.assert_allclose(out["estimate"]["pi"], ref["estimate"]["pi"], rtol=1e-5)


def test_dropped_sample_is_a_gap_at_its_time_not_at_line_3(capsys, tmp_path, base):
    """A short log (N rows, far below 1e4) with one row missing: h is the median step and the gap
    is the missing row's, the only one."""
    rows = base["rows"][:50] + base["rows"][51:]
    code, out = cli_promise(capsys, [str(_write(tmp_path / "drop.csv", base["header"], rows)), "--json"])
    assert code == 0 and out["h"] == pytest.approx(H, rel=1e-12)
    t49, t51 = float(base["rows"][49][0]), float(base["rows"][51][0])
    assert out["gaps"] == [[pytest.approx(t49), pytest.approx(t51)]]


SMOOTH_CASES = {
    "window longer than the log": (
        ["--smooth", "10001"],
        "--smooth 10001: the window is longer than the log",
    ),
    "window beyond the bound": (["--smooth", "100001"], "at most 10001 samples"),
    "even window": (["--smooth", "8"], "expected an odd window"),
    "tiny window": (["--smooth", "3"], "expected an odd window"),
    "not a window": (["--smooth", "1e3"], "expected auto, none or an odd window"),
    "forgetting 0": (["--forgetting", "0"], "expected a factor lambda in (0, 1]"),
    "forgetting nan": (["--forgetting", "nan"], "(0, 1]"),
    "instruments 1": (["--instruments", "1"], "at least 4 blocks"),
    "torque point nan": (["--torque-about", "nan,0,0"], "--torque-about"),
    "fd with smoothing": (["--method", "fd", "--smooth", "7"], "--method fd uses the logged twists"),
}


@pytest.mark.parametrize("name", list(SMOOTH_CASES))
def test_bad_options_exit_2(capsys, tmp_path, base, name):
    argv, match = SMOOTH_CASES[name]
    path = _write(tmp_path / "log.csv", base["header"], base["rows"])
    code, line = cli_promise(capsys, [str(path), "--json", *argv])
    assert code == 2 and match in line, line


FILES = {
    "empty file": "",
    "header only": "t,px,py,pz,qw,qx,qy,qz,tx,ty,tz,fx,fy,fz\n",
    "one row": "t,px,py,pz,qw,qx,qy,qz,tx,ty,tz,fx,fy,fz\n0,0,0,0,1,0,0,0,0,0,0,0,0,0\n",
    "wrong header": "a,b,c\n1,2,3\n",
    "short row": "t,px,py,pz,qw,qx,qy,qz,tx,ty,tz,fx,fy,fz\n0,0,0\n",
    "binary": "\x00\x01\x02\x03",
}


@pytest.mark.parametrize("name", list(FILES))
def test_broken_files_exit_2(capsys, tmp_path, name):
    path = tmp_path / "log.csv"
    path.write_text(FILES[name], encoding="utf-8")
    code, _ = cli_promise(capsys, [str(path), "--json"])
    assert code == 2


def test_missing_file_and_unwritable_trace_exit_2(capsys, tmp_path, base):
    assert cli_promise(capsys, [str(tmp_path / "none.csv"), "--json"])[0] == 2
    path = _write(tmp_path / "log.csv", base["header"], base["rows"])
    assert cli_promise(capsys, [str(path), "--trace", str(tmp_path / "no" / "dir.csv")])[0] == 2


HOSTILE_TEXT = ["", " ", "nan", "-nan", "inf", "-inf", "1e300", "-1e308", "1e6", "1e-320", "0", "-0", "abc",
                "0x10", "1,5", "1e4", "12345678901234567890", "1_0", "∞", "+"]  # fmt: skip


@FUZZ
@given(
    edits=st.lists(
        st.tuples(
            st.integers(0, N - 1),
            st.sampled_from(
                ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "tx", "ty", "tz", "fx", "fy", "fz"]
            ),
            st.one_of(st.sampled_from(HOSTILE_TEXT), st.floats(width=64).map(repr)),
        ),
        min_size=1,
        max_size=3,
    ),
    extra=st.sampled_from(
        [[], ["--no-consistency"], ["--smooth", "5"], ["--detect-changes"], ["--forgetting", "0.98"]]
    ),
)
def test_random_cell_corruptions_keep_the_promise(capsys, tmp_path_factory, base, edits, extra):
    path = _write(tmp_path_factory.mktemp("rand") / "log.csv", base["header"], _mutated(base, edits))
    cli_promise(capsys, [str(path), "--json", *extra])


def test_summary_of_many_rejected_steps_has_the_true_count_and_span():
    n = 10_300  # more than the records the estimator keeps
    angle = 2.0  # rad per sample: every step is rejected
    half = 0.5 * angle * np.arange(n)
    poses = np.zeros((n, 7))
    poses[:, 3], poses[:, 6] = np.cos(half), np.sin(half)
    log = validate_log_arrays(H * np.arange(n), poses, np.ones((n, 6)))
    run = estimate_from_log(log, "dqvi4", smooth="none")
    lines = [w for w in run.warnings if w.startswith("rejected ")]
    assert len(lines) == 1
    assert lines[0].startswith(f"rejected {n - 1} step(s) between t = 0 and {H * (n - 1):.6g} s")
    assert "largest pose rotation 2 rad per sample" in lines[0]


def test_rejected_runs_are_summarised_one_line_each_with_their_own_counts():
    """Two runs of rejected steps (3 and 5 steps, separated by calm samples): two lines, each with
    its own count, span and worst angle."""
    n = 80
    rate = np.full(n - 1, 0.01)  # rad per sample
    rate[10:13], rate[40:45] = 1.0, [1.0, 1.2, 1.5, 1.2, 1.0]
    half = 0.5 * np.concatenate([[0.0], np.cumsum(rate)])
    poses = np.zeros((n, 7))
    poses[:, 3], poses[:, 6] = np.cos(half), np.sin(half)
    log = validate_log_arrays(H * np.arange(n), poses, np.ones((n, 6)))
    run = estimate_from_log(log, "dqvi4", smooth="none")
    lines = [w for w in run.warnings if w.startswith("rejected ")]
    assert len(lines) == 2
    assert lines[0].startswith(f"rejected 3 step(s) between t = {10 * H:.6g} and {13 * H:.6g} s")
    assert lines[1].startswith(f"rejected 5 step(s) between t = {40 * H:.6g} and {45 * H:.6g} s")
    assert "largest pose rotation 1 rad" in lines[0] and "largest pose rotation 1.5 rad" in lines[1]


# ----------------------------------------------------------------------------------------------
# OnlineEstimator
# ----------------------------------------------------------------------------------------------
def _named_value_error(exc: BaseException, name: str) -> None:
    assert isinstance(exc, ValueError), f"{type(exc).__name__}: {exc}"
    assert str(exc).startswith(f"{name}:"), str(exc)
    assert not re.search(r"np\.(float|int)\d*\(", str(exc)), str(exc)


OPTION_CASES = [
    pytest.param("h", 0.0),
    pytest.param("h", -0.05),
    pytest.param("h", math.nan),
    pytest.param("h", math.inf),
    pytest.param("h", 1e-300),
    pytest.param("h", "abc"),
    pytest.param("forgetting", 0.0),
    pytest.param("forgetting", 1.5),
    pytest.param("forgetting", np.float64(math.nan)),
    pytest.param("eps", -1.0),
    pytest.param("min_rows", -1),
    pytest.param("smooth", 4),
    pytest.param("smooth", "wide"),
    pytest.param("smooth", 100_001),
    pytest.param("smooth", np.int64(4)),
    pytest.param("instruments", 2),
    pytest.param("max_relative_std", -1.0),
    pytest.param("prior", [1.0] * 9),
    pytest.param("max_step_rotation_rad", 4.0),
    pytest.param("consistency", "sometimes"),
]


@pytest.mark.parametrize(("name", "value"), OPTION_CASES)
def test_bad_options_are_value_errors_naming_the_option(name, value):
    with pytest.raises(Exception) as info:
        OnlineEstimator("dqvi4", **{"h": H, name: value})
    _named_value_error(info.value, name)


_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
UPDATE_CASES = [
    pytest.param("pose", (0.0, None, np.zeros(6))),
    pytest.param("wrench_B", (0.0, _POSE, None)),
    pytest.param("pose", (0.0, _POSE[:6], np.zeros(6))),
    pytest.param("pose", (0.0, [math.nan] * 7, np.zeros(6))),
    pytest.param("wrench_B", (0.0, _POSE, "abc")),
    pytest.param("t", (math.nan, _POSE, np.zeros(6))),
    pytest.param("t", (None, _POSE, np.zeros(6))),
    pytest.param("t", ("a", _POSE, np.zeros(6))),
    pytest.param("pose", (0.0, [1e300, 0, 0, 1, 0, 0, 0], np.zeros(6))),
    pytest.param("pose", (0.0, np.array([0.0, -2e6, 0, 1, 0, 0, 0]), np.zeros(6))),  # the fast path
    pytest.param("wrench_B", (0.0, _POSE, [1e300] * 6)),
    pytest.param("wrench_B", (0.0, _POSE, np.array([0.0, 0, 0, 0, 0, 1.5e6]))),  # the fast path
    pytest.param("twist_B", (0.0, _POSE, np.zeros(6), [0.0, 0, 1e7, 0, 0, 0])),
]


@pytest.mark.parametrize(("name", "args"), UPDATE_CASES)
def test_bad_samples_are_value_errors_naming_the_argument(name, args):
    est = OnlineEstimator("dqvi4", H)
    with pytest.raises(Exception) as info:
        est.update(*args)
    _named_value_error(info.value, name)


def test_the_physical_range_names_the_entry_and_bounds_each_entry_not_the_norm():
    """Each entry is bounded by PHYSICAL_RANGE (not the sample's norm, which the fast path tests
    first): 13 entries of 0.9e6 are accepted; one beyond is named ``name[j]``, on every input."""
    big = 0.9 * PHYSICAL_RANGE
    OnlineEstimator("dqvi4", H).update(0.0, np.array([big, -big, big, 1.0, 0, 0, 0]), np.full(6, big))
    streams = OnlineEstimator("dqvi4", H)
    streams.add_command(0.0, [-big] * 6)
    streams.add_pose(H, [big, big, big, 1.0, 0, 0, 0])
    with pytest.raises(ValueError, match=r"^wrench_B: wrench_B\[4\] = -2e\+06 is beyond the physical range"):
        OnlineEstimator("dqvi4", H).update(0.0, _POSE, np.array([0.0, 0, 0, 0, -2e6, 0]))
    with pytest.raises(ValueError, match=r"^pose: pose\[2\] = 1e\+07 is beyond the physical range"):
        OnlineEstimator("dqvi4", H).add_pose(0.0, [0.0, 0, 1e7, 1, 0, 0, 0])
    with pytest.raises(ValueError, match=r"^wrench_B: wrench_B\[0\] = 1e\+300 is beyond"):
        OnlineEstimator("dqvi4", H).add_command(0.0, [1e300] + [0.0] * 5)


def _result_promise(res, consistent: bool) -> None:
    if res.pi is None:
        assert res.status is not Status.CONVERGED
        return
    assert np.isfinite(res.pi).all()
    if consistent:
        assert is_pd_pseudo_inertia(res.pi.tolist(), 0.0)
    if res.status is Status.CONVERGED:
        assert res.pi[9] > 0.0


@FUZZ
@given(
    i=st.integers(5, N - 5),
    target=st.sampled_from(["position", "attitude", "force", "torque"]),
    size=st.sampled_from([1e-6, 1e-3, 1e-2, 1.0, 1e2, 1e4, 1e5]),
    consistency=st.sampled_from([True, False, "lazy"]),
    smooth=st.sampled_from(["none", "auto", 5]),
)
def test_finite_glitches_through_the_api_keep_the_promise(base, i, target, size, consistency, smooth):
    """Any finite glitch within the physical range: a finite estimate (consistent when asked) or
    none, whatever the status; never an exception."""
    log = base["log"]
    poses, wrenches = log.poses.copy(), log.wrenches.copy()
    if target == "position":
        poses[i, 0] += size
    elif target == "attitude":
        a = min(size, 1.0) / 2
        q = poses[i, 3:].copy()
        c, s = math.cos(a), math.sin(a)  # q ∘ [c, 0, 0, s]: a rotation by 2a about z
        poses[i, 3:] = [q[0] * c - q[3] * s, q[1] * c + q[2] * s, q[2] * c - q[1] * s, q[3] * c + q[0] * s]
    else:
        wrenches[i, 4 if target == "force" else 1] += size
    est = OnlineEstimator("dqvi4", H, consistency=consistency, smooth=smooth)
    for k in range(log.n_samples):
        res = est.update(log.t[k], poses[k], wrenches[k])
        _result_promise(res, consistency is True)
    if consistency == "lazy":
        _result_promise(est.consistent_estimate(), True)


def test_zero_wrench_through_the_api_is_never_converged(base):
    log = base["log"]
    for consistency in (True, False):
        est = OnlineEstimator("dqvi4", H, consistency=consistency, smooth="none")
        results = [est.update(log.t[k], log.poses[k], np.zeros(6)) for k in range(log.n_samples)]
        assert all(r.status is not Status.CONVERGED and r.pi is None for r in results)


# ----------------------------------------------------------------------------------------------
# envs
# ----------------------------------------------------------------------------------------------
@pytest.fixture(params=freeflyer_env.ENV_IDS)
def env(request):
    """A fresh env per test (a refused first reset upsets gymnasium's checker: see below)."""
    e = gym.make(request.param)
    yield e
    e.close()


@pytest.mark.xfail(
    reason="gymnasium 1.4's PassiveEnvChecker (on by default in gym.make) sets checked_reset before "
    "its first reset returns, so when that reset raises it keeps _previous_data = None, and the "
    "first step after a later good reset fails inside env_data_reuse_passive_checker (TypeError: "
    "cannot unpack None); any env whose first reset raises does this (the minimal env below), so it "
    "is gymnasium's, not ours: see the tests below",
    raises=TypeError,
    strict=True,
)
def test_a_refused_first_reset_leaves_the_env_usable(env):
    with pytest.raises(ValueError):
        env.reset(options={"state": [1, 0, 0]})
    env.reset(seed=0)
    obs, reward, *_ = env.step(np.zeros(6))
    assert np.isfinite(obs).all() and math.isfinite(reward)


class _RefusingEnv(gym.Env):
    """The smallest env whose reset refuses bad options (as ours do)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,))
    action_space = gym.spaces.Box(-1.0, 1.0, (2,))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options:
            raise ValueError("options: refused")
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, False, False, {}


@pytest.mark.xfail(
    reason="gymnasium's PassiveEnvChecker after a raising first reset (above)", raises=TypeError, strict=True
)
def test_gymnasiums_checker_fails_after_any_refused_first_reset():
    from gymnasium.wrappers.common import PassiveEnvChecker

    checked = PassiveEnvChecker(_RefusingEnv())
    with pytest.raises(ValueError):
        checked.reset(options={"x": 1})
    checked.reset(seed=0)
    checked.step(np.zeros(2, np.float32))


def test_a_refused_first_reset_leaves_the_env_usable_without_gymnasiums_checker(env):
    """The env itself is usable after a refused first reset (the failure above is the checker's)."""
    fresh = gym.make(env.spec.id, disable_env_checker=True)
    with pytest.raises(ValueError):
        fresh.reset(options={"state": [1, 0, 0]})
    fresh.reset(seed=0)
    obs, reward, *_ = fresh.step(np.zeros(6))
    assert np.isfinite(obs).all() and math.isfinite(reward)
    fresh.close()


def test_step_before_reset_names_the_problem(env):
    fresh = gym.make(env.spec.id)
    with pytest.raises(Exception, match="reset"):
        fresh.step(np.zeros(6))
    with pytest.raises(Exception, match="reset"):
        fresh.unwrapped.step(np.zeros(6))
    fresh.close()


BAD_OPTIONS = {
    "a string": ("abc", "options:"),
    "a list": ([1, 2], "options:"),
    "an unknown key": ({"speed": 1.0}, "options: unknown keys"),
    "a 1e300 state": ({"state": [1, 0, 0, 0, 1e300, 0, 0, 0, 0, 0, 0, 0, 0]}, "options['state']"),
    "a NaN state": ({"state": [math.nan] * 13}, "options['state']"),
    "a short state": ({"state": [1, 0, 0]}, "options['state']"),
    "a non-unit quaternion": ({"state": [2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]}, "options['state']"),
    "a NaN reference pose": ({"reference_pose_I": [math.nan] * 7}, "options['reference_pose_I']"),
}


@pytest.mark.parametrize("name", list(BAD_OPTIONS))
def test_bad_reset_options_are_value_errors(env, name):
    options, prefix = BAD_OPTIONS[name]
    with pytest.raises(ValueError) as info:
        env.reset(seed=0, options=options)
    assert str(info.value).startswith(prefix), str(info.value)


BAD_ACTIONS = {
    "NaN": np.full(6, math.nan),
    "inf": np.full(6, math.inf),
    "-inf entry": np.array([0, 0, 0, -math.inf, 0, 0.0]),
    "wrong shape": np.zeros(3),
    "matrix": np.zeros((2, 6)),
    "None": None,
    "text": "abc",
}


@pytest.mark.parametrize("name", list(BAD_ACTIONS))
def test_bad_actions_are_value_errors_and_the_env_goes_on(env, name):
    env.reset(seed=1)
    with pytest.raises(ValueError) as info:
        env.step(BAD_ACTIONS[name])
    assert str(info.value).startswith("action:"), str(info.value)
    obs, reward, *_ = env.step(np.zeros(6))  # the refused action changed nothing
    assert np.isfinite(obs).all() and math.isfinite(reward)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(action=st.lists(st.floats(width=64), min_size=6, max_size=6))
def test_random_actions_keep_the_promise(action):
    e = gym.make(freeflyer_env.FREEFLYER_ID)
    e.reset(seed=2)
    a = np.array(action)
    try:
        obs, reward, *_ = e.step(a)
    except ValueError as exc:
        assert not np.isfinite(a).all() and str(exc).startswith("action:")
    else:
        assert np.isfinite(a).all() and np.isfinite(obs).all() and math.isfinite(reward)
    e.close()


@pytest.mark.parametrize("col", ["fz", "qw"])
def test_a_1e300_entry_gives_one_clean_line_from_the_real_interpreter(tmp_path, base, col):
    """As a user runs it (no pytest warning capture): exactly one stderr line, exit 2."""
    import subprocess
    import sys

    path = _write(tmp_path / "log.csv", base["header"], _mutated(base, [(30, col, "1e300")]))
    proc = subprocess.run(
        [sys.executable, "-m", "adaptive", str(path), "--json"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "line 32 (data row 31)" in lines[0], proc.stderr
