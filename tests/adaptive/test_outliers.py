"""The outlier screen (adaptive.outliers, OnlineEstimator(outliers="hold_out"), docs/outliers.md).

Data: the paper experiment through ``FreeFlyer-v0`` (freeflyer_env.experiments, main set,
h = 0.05 s) and, for irregular stamps, :func:`freeflyer_env.timed.simulate_at`.  One outlier per
log: a 1 cm position glitch, a 0.5 deg attitude glitch (out at one sample and back), or a 1e4 N
force spike at one sample.  The reference of every comparison is the same log without the outlier
through an estimator with the same options.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from adaptive.cli import main
from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters, group_errors
from adaptive.logs import write_log_csv
from adaptive.outliers import BlockHoldOut, OutlierScreen, hold_offsets, is_spike, lagrange_weights
from adaptive.robots import PAPER_MAIN
from adaptive.signals import PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD, sinusoid_wrenches
from freeflyer_env.dynamics import initial_state
from freeflyer_env.experiments import run_paper_experiment
from freeflyer_env.payload import Payload, grasp, release
from freeflyer_env.state import pose_from_state
from freeflyer_env.timed import simulate_at

H = 0.05
DURATION = 20.0
KINDS = ("position", "attitude", "force")
PAYLOAD = Payload.box(mass=2.0, size=[0.1, 0.1, 0.1], com_B=[0.3, -0.2, 0.15])


# ------------------------------------------------------------------------------ helpers
def with_outlier(P: np.ndarray, W: np.ndarray, kind: str, k: int) -> tuple[np.ndarray, np.ndarray]:
    P, W = P.copy(), W.copy()
    if kind == "position":
        P[k, 0] += 0.01
    elif kind == "attitude":  # q ⊗ a rotation of 0.5 deg about the body y axis
        half = np.deg2rad(0.5) / 2.0
        w0, x0, y0, z0 = P[k, 3:]
        c, s = np.cos(half), np.sin(half)
        P[k, 3:] = [w0 * c - y0 * s, x0 * c + z0 * s, y0 * c + w0 * s, z0 * c - x0 * s]
    else:
        W[k, 3] += 1e4
    return P, W


def feed(t, P, W, twists=None, method: str = "dqvi4", **kw) -> tuple[OnlineEstimator, list]:
    est = OnlineEstimator(method, H, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = [est.update(t[k], P[k], W[k], None if twists is None else twists[k]) for k in range(len(W))]
    return est, out


def errors(result, truth: InertialParameters) -> np.ndarray:
    e = group_errors(InertialParameters.from_pi(result.pi), truth)
    return np.array([e["inertia"], e["com"], e["mass"]])


def experiment(seed: int = 0, duration: float = DURATION, **kw) -> dict:
    return vars(run_paper_experiment(seed, duration, h=H, **kw))


@pytest.fixture(scope="module")
def clean() -> dict:
    """Noise-free run (no wrench noise, no disturbance): the goal's 1e-4 case."""
    return experiment(noise_scale=0.0)


def excitation(t: np.ndarray) -> np.ndarray:
    return sinusoid_wrenches(t, PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD)


def jittered_times(n: int, rng: np.random.Generator, rel: float = 0.1) -> np.ndarray:
    return (np.arange(n) + np.clip(rng.normal(0.0, rel, n), -0.3, 0.3)) * H


# ------------------------------------------------------------------------------ noise-free goal
@pytest.mark.parametrize("detect", [False, True])
@pytest.mark.parametrize("method", ["dqvi4", "dqvi"])
@pytest.mark.parametrize("t_out", [1.0, 10.0, 18.5])  # inside the first seconds, middle, late
@pytest.mark.parametrize("kind", KINDS)
def test_one_outlier_moves_no_group_error_by_more_than_1e_4(clean, kind, t_out, method, detect):
    """Issue 14's goal on a noise-free log: the outlier is found at its time, its rows are held
    out, every group error moves by at most 1e-4, and no change is reported."""
    truth = InertialParameters.from_pi(clean["params"][-1])
    t, P, W = clean["t"], clean["poses"], clean["wrenches"]
    k = round(t_out / H)
    est_ref, ref = feed(t, P, W, method=method, detect_changes=detect)
    P2, W2 = with_outlier(P, W, kind, k)
    est, res = feed(t, P2, W2, method=method, detect_changes=detect)
    expected = "wrench" if kind == "force" else "pose"
    assert est.outliers == [(t[k], expected)]
    # no change the clean log does not have (DQVI's bias-limited residual raises one CUSUM alarm on
    # this noise-free log, outlier or not; DQVI4 none)
    assert len(est.changes) == len(est_ref.changes) == (1 if detect and method == "dqvi" else 0)
    # the blocks that use the sample: its pose in 5 DQVI4 / 3 DQVI stencils, its wrench in 4 / 2
    assert est.n_outlier_blocks == {"dqvi4": 5, "dqvi": 3}[method] - (kind == "force")
    assert np.max(np.abs(errors(res[-1], truth) - errors(ref[-1], truth))) <= 1e-4
    # reported once, with its time, in the result of the sample that decided it
    flagged = [r for r in res if r.outliers]
    assert len(flagged) == 1 and flagged[0].outliers == (t[k],) and flagged[0].t == t[k + 1]
    assert any("outlier at t = " in w for w in flagged[0].warnings)


def test_without_the_screen_the_same_outliers_ruin_the_fit_and_fake_a_change(clean):
    """The screen off (the behaviour before): the same outliers move a group error by far more
    than 1e-4 and, with change detection, are confirmed as a change.  A 1e4 N spike may instead
    make the fits after it fail the mass-significance rule
    (docs/estimation.md#identifiability-from-the-data), so they are ``insufficient_excitation``
    with the last good estimate kept: either way not a silently wrong converged answer."""
    truth = InertialParameters.from_pi(clean["params"][-1])
    t, P, W = clean["t"], clean["poses"], clean["wrenches"]
    _, ref = feed(t, P, W, outliers="off")
    for kind in KINDS:
        P2, W2 = with_outlier(P, W, kind, 200)
        _, res = feed(t, P2, W2, outliers="off")
        moved = np.max(np.abs(errors(res[-1], truth) - errors(ref[-1], truth))) > 1e-2
        assert moved or (kind == "force" and res[-1].status != "converged")
        est, _ = feed(t, P2, W2, outliers="off", detect_changes=True)
        assert len(est.changes) >= 1


def test_clean_logs_are_bit_identical_with_and_without_the_screen(clean):
    """No sample flagged and none held: every result of a clean log is the same with the screen
    on and off (paper noise, smoothing decided by the auto rule)."""
    run = experiment(1)
    for data in (clean, run):
        t, P, W = data["t"], data["poses"], data["wrenches"]
        est_on, on = feed(t, P, W)
        _, off = feed(t, P, W, outliers="off")
        assert est_on.outliers == [] and est_on.n_outlier_blocks == 0
        assert all(a.status == b.status and np.array_equal(a.pi, b.pi) for a, b in zip(on, off, strict=True))


# ------------------------------------------------------------------------------ noisy logs
@pytest.mark.parametrize("k", [100, 300])  # inside the auto rule's buffer (replayed), after it
@pytest.mark.parametrize("kind", KINDS)
def test_noisy_poses_through_smoothing(kind, k):
    """Paper noise plus 0.1 mm / 0.01 deg pose noise, smoothed (smooth="auto" picks a window): the
    glitch is found on the raw samples, no change is reported, and the estimate moves by at most
    what holding out its blocks can do: m held-out blocks of N move a least-squares estimate by
    about sqrt(m/N) standard errors, so 4 sqrt(m/N) is a four-sigma bound (the goal, below 0.1
    standard error in the median over seeds, is measured by benchmarks/bench_outliers.py)."""
    run = experiment(2, 30.0, position_noise_std=1e-4, attitude_noise_std=np.deg2rad(0.01))
    truth = InertialParameters.from_pi(run["params"][-1])
    t, P, W = run["t"], run["poses"], run["wrenches"]
    _, ref = feed(t, P, W)
    P2, W2 = with_outlier(P, W, kind, k)
    est, _ = feed(t, P2, W2, detect_changes=True)
    assert est.smoothing_window is not None
    assert [o[0] for o in est.outliers] == [t[k]] and est.changes == []
    assert est.n_outlier_blocks == (4 if kind == "force" else 5)  # once, also when replayed
    _, res_nd = feed(t, P2, W2)
    rel = ref[-1].relative_std
    se = np.array([rel["inertia"], rel["com_m"] / np.linalg.norm(truth.com_B), rel["mass"]])
    n_blocks = ref[-1].n_rows / 6
    bound = 4.0 * np.sqrt(est.n_outlier_blocks / n_blocks)
    assert np.max(np.abs(errors(res_nd[-1], truth) - errors(ref[-1], truth)) / se) <= bound


# ------------------------------------------------------------------------------ irregular, async, fd
@pytest.mark.parametrize("kind", KINDS)
def test_jittered_stamps(kind):
    """Jittered stamps (10 % of h): the screen uses the stamps' own weights."""
    rng = np.random.default_rng(3)
    t = jittered_times(round(DURATION / H) + 1, rng)
    W = excitation(t)
    P = pose_from_state(simulate_at(PAPER_MAIN, initial_state(), t, W, t))
    k = 150
    _, ref = feed(t, P, W, smooth="none", detect_changes=True)
    P2, W2 = with_outlier(P, W, kind, k)
    est, res = feed(t, P2, W2, smooth="none", detect_changes=True)
    assert [o[0] for o in est.outliers] == [t[k]] and est.changes == []
    assert np.max(np.abs(errors(res[-1], PAPER_MAIN) - errors(ref[-1], PAPER_MAIN))) <= 1e-4


@pytest.mark.parametrize("kind", ["position", "attitude", "command"])
def test_asynchronous_streams(kind):
    """Separate pose and command streams (add_pose / add_command): a pose glitch, or a command
    spike (its interval then has no known command, as a missing row)."""
    rng = np.random.default_rng(4)
    n = round(DURATION / H) + 1
    command_t = np.arange(n) * H
    W = excitation(command_t)
    pose_t = (np.arange(n) + 0.5 + np.clip(rng.normal(0.0, 0.1, n), -0.3, 0.3)) * H
    P = pose_from_state(simulate_at(PAPER_MAIN, initial_state(), command_t, W, pose_t))

    def run(P, W):
        est = OnlineEstimator("dqvi4", H, detect_changes=True)
        events = sorted(
            [(c, 0, i) for i, c in enumerate(command_t)] + [(p, 1, i) for i, p in enumerate(pose_t)]
        )
        for tt, what, i in events:
            r = est.add_command(tt, W[i]) if what == 0 else est.add_pose(tt, P[i])
        return est, r

    _, ref = run(P, W)
    k = 200
    P2, W2 = with_outlier(P, W, "force" if kind == "command" else kind, k)
    est, res = run(P2, W2)
    stamp = command_t[k] if kind == "command" else pose_t[k]
    assert [o[0] for o in est.outliers] == [stamp] and est.changes == []
    assert np.max(np.abs(errors(res, PAPER_MAIN) - errors(ref, PAPER_MAIN))) <= 1e-4


def test_fd_with_a_wrench_spike(run_factory):
    """FD forward (rows from the twists): the spike's one block is held out, and the estimate is
    the clean log's with that block held out (to rounding).  FD is bias-limited (its O(h)
    residual, docs/fd.md): one block less moves its CoM error by about 1e-4 on this 20 s log, which
    is FD's own sensitivity, not the spike's."""
    run = run_factory(PAPER_MAIN, H, DURATION)
    n = len(run.wrenches)
    t, P, W, V = np.arange(n) * H, run.poses[:n], run.wrenches, run.twists[:n]
    P2, W2 = with_outlier(P, W, "force", 200)
    est, res = feed(t, P2, W2, V, method="fd")
    assert est.outliers == [(t[200], "wrench")] and est.n_outlier_blocks == 1
    ref = OnlineEstimator("fd", H)
    ref._changes.hold.pending.append((t[200], hold_offsets("fd", "wrench")))  # the same block out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(n):
            r = ref.update(t[k], P[k], W[k], V[k])
    np.testing.assert_allclose(res[-1].pi, r.pi, rtol=1e-9, atol=0.0)
    _, off = feed(t, P2, W2, V, method="fd", outliers="off")  # not converged, or ruined
    moved = np.max(np.abs(errors(off[-1], PAPER_MAIN) - errors(r, PAPER_MAIN))) > 1e-2
    assert moved or off[-1].status != "converged"


# ------------------------------------------------------------------------------ no false outliers
def test_no_false_outlier_on_clean_and_grasp_logs():
    """Clean logs (paper noise, uniform; 10x noise) and the grasp/release logs of
    tests/adaptive/test_changes.py: no sample is an outlier, and a grasp is detected at the same
    sample as with the screen off (the screen holds the grasp's first sample back one sample; the
    detector confirms at the second failing block, as before)."""
    for seed in (0, 1, 2):
        for scale in (1.0, 10.0):
            run = experiment(seed, 30.0, noise_scale=scale)
            est, _ = feed(run["t"], run["poses"], run["wrenches"])
            assert est.outliers == []
        run = experiment(seed, 30.0, events=(grasp(15.0, PAYLOAD), release(22.0)))
        t, P, W = run["t"], run["poses"], run["wrenches"]
        on, _ = feed(t, P, W, detect_changes=True)
        off, _ = feed(t, P, W, detect_changes=True, outliers="off")
        assert on.outliers == []
        assert [c.t_detected for c in on.changes] == [c.t_detected for c in off.changes]
        assert [c.t_change for c in on.changes] == [c.t_change for c in off.changes]
        assert len(on.changes) >= 1


def test_command_steps_and_pulses_are_not_spikes():
    """Piecewise-constant commands (steps every 0.5 s) and a bang-bang chatter (+F, -F, +F ...)
    are not outliers: a step stays, and a real pulse moves the robot."""
    n = 400
    t = np.arange(n) * H
    rng = np.random.default_rng(5)
    levels = rng.uniform(-1.0, 1.0, (n // 10 + 1, 6)) * np.array([0.8, 1.0, 1.2, 1.5, 1.2, 1.0])
    steps = np.repeat(levels, 10, axis=0)[:n]
    chatter = np.where((np.arange(n) % 2 == 0)[:, None], 1.0, -1.0) * np.array([0.5, 0.6, 0.7, 1.5, 1.2, 1.0])
    pulse = excitation(t)
    pulse[200] += [0.0, 0.0, 0.0, 30.0, 0.0, 0.0]  # a real 30 N pulse for one sample: the robot jumps
    for W in (steps, chatter, pulse):
        P = pose_from_state(simulate_at(PAPER_MAIN, initial_state(), t, W, t))
        est, _ = feed(t, P, W, smooth="none")
        assert est.outliers == []


def test_a_suspicious_last_sample_is_released_by_flush(clean):
    """The last sample has no next one to decide it: ``flush`` (called by estimate_from_log)
    releases it as it is, so the final estimate is the screen-off one."""
    t, P, W = clean["t"], clean["poses"], clean["wrenches"]
    P2, W2 = with_outlier(P, W, "position", len(W) - 1)
    est, res = feed(t, P2, W2)
    assert est.n_samples == len(W) and res[-1].n_rows < feed(t, P2, W2, outliers="off")[1][-1].n_rows
    final = est.flush()
    _, off = feed(t, P2, W2, outliers="off")
    assert final.n_rows == off[-1].n_rows and np.array_equal(final.pi, off[-1].pi)
    assert est.outliers == [] and est.flush() is final


# ------------------------------------------------------------------------------ pieces and the CLI
def test_screen_decisions_and_hold_out_ranges():
    """The pieces: Lagrange weights, the spike rule, and the hold-out ranges by stencil span."""
    assert np.allclose(lagrange_weights([-3.0, -2.0, -1.0], 0.0), [1.0, -3.0, 3.0])
    prev, nxt = [0.0] * 6, [0.1] * 6
    assert is_spike(prev, [1e4, 0, 0, 0, 0, 0], nxt, 1.0)
    assert not is_spike(prev, [1e4, 0, 0, 0, 0, 0], [1e4, 0, 0, 0, 0, 0], 1.0)  # a step stays
    assert not is_spike(prev, [5.0, 0, 0, 0, 0, 0], nxt, 1.0)  # within 10 rms
    hold = BlockHoldOut()
    hold.hold_sample(10, hold_offsets("dqvi4", "pose"))  # nodes 8 … 12 use the pose of sample 10
    assert [n for n in range(5, 15) if hold.is_held(n)] == [8, 9, 10, 11, 12]
    assert hold_offsets("dqvi4", "pose+wrench") == (-2, 2) and hold_offsets("fd", "pose") is None
    hold.drop_until(3)
    assert hold.until == 3
    screen = OutlierScreen(H)
    assert screen.observe(0.0, [0.0] * 3 + [1.0, 0.0, 0.0, 0.0], [0.0] * 6) is False


def test_cli_json_outliers_key_and_warning_line(clean, tmp_path, capsys):
    """``freeflyer-estimate --json``: the additive key ``outliers`` lists the times; the warning
    line names the time and the kind (docs/contracts.md#freeflyer-estimate)."""
    t, P, W = clean["t"], clean["poses"], clean["wrenches"]
    P2, W2 = with_outlier(P, W, "position", 120)
    path = tmp_path / "glitch.csv"
    write_log_csv(path, t[:-1], P2[:-1], W2, None)
    assert main([str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outliers"] == [pytest.approx(t[120] - t[0])]
    assert any(w.startswith("outlier at t = 6 s (pose glitch)") for w in out["warnings"])
    path = tmp_path / "clean.csv"
    write_log_csv(path, t[:-1], P[:-1], W, None)
    assert main([str(path), "--json"]) == 0
    assert "outliers" not in json.loads(capsys.readouterr().out)  # additive: only when there are any


# ------------------------------------------------------------------------------ bad arguments
def test_tiny_step_and_missing_time_are_value_errors():
    """Issue 14 item 4: ``h`` below a nanosecond and ``t=None`` are ValueErrors naming the argument."""
    for h in (1e-300, 0.0, -1.0, float("nan"), "abc"):
        with pytest.raises(ValueError, match=r"^h: expected a positive sample period"):
            OnlineEstimator("dqvi4", h)  # type: ignore[arg-type]
    OnlineEstimator("dqvi4", 1e-9)
    est = OnlineEstimator("dqvi4", H)
    pose, wrench = np.array([0.0, 0, 0, 1, 0, 0, 0]), np.zeros(6)
    for bad in (None, "x", float("inf")):
        with pytest.raises(ValueError, match=r"^t: expected a finite time"):
            est.update(bad, pose, wrench)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match=r"^t: expected a finite time"):
            est.add_pose(bad, pose)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match=r"^t: expected a finite time"):
            est.add_command(bad, wrench)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^outliers: expected one of hold_out, off"):
        OnlineEstimator("dqvi4", H, outliers="drop")


@pytest.mark.parametrize("kind", [None, *KINDS])
@pytest.mark.parametrize("noise", ["noise-free", "paper"])
def test_the_inline_test_is_only_a_shortcut_of_the_general_rule(clean, kind, noise, monkeypatch):
    """docs/outliers.md#cost: with every sample through the general path (``_observe``), the same
    outliers are found and every result is bit-identical (the inline test passes only samples the
    general rule passes too)."""
    run = clean if noise == "noise-free" else experiment(seed=1)
    k = round(10.0 / H)
    P, W = run["poses"], run["wrenches"]
    if kind is not None:
        P, W = with_outlier(P, W, kind, k)
    est_fast, out_fast = feed(run["t"], P, W, detect_changes=True)
    monkeypatch.setattr(OutlierScreen, "observe", OutlierScreen._observe)
    est_gen, out_gen = feed(run["t"], P, W, detect_changes=True)
    assert est_fast.outliers == est_gen.outliers
    assert [round(t / H) for t, _ in est_fast.outliers] == ([] if kind is None else [k])
    for a, b in zip(out_fast, out_gen, strict=True):
        assert np.array_equal(a.pi, b.pi) and a.status == b.status
    assert est_fast.changes == est_gen.changes


def test_a_wrench_step_at_the_spike_level_takes_the_general_path():
    """The inline wrench test stops a relative 1e-12 below SPIKE_FACTOR² · s²: a step just below the
    level is decided by the general (exactly rounded) test, not passed inline."""
    scr = OutlierScreen(H)
    rng = np.random.default_rng(0)
    calls = []
    general = scr._observe
    scr._observe = lambda t, p, w: calls.append(t) or general(t, p, w)  # type: ignore[method-assign]
    pose = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    for k in range(20):
        w = (1.0 + 0.1 * rng.standard_normal(6)).tolist()
        assert not scr.observe(k * H, pose, w)
    n_before = len(calls)
    prev = scr.wrenches[-1]
    d = math.sqrt(100.0 * scr.wr.s2) * (1.0 - 1e-14)  # just below the level: not a spike candidate
    w = [prev[0] + d, *prev[1:]]
    assert not scr.observe(20 * H, pose, w)
    assert len(calls) == n_before + 1  # within the margin: the general path decided
    assert not scr.observe(21 * H, pose, list(prev))
    assert len(calls) == n_before + 1  # an ordinary step: inline
