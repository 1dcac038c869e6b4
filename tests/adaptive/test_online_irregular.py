"""The streaming estimator on irregular and asynchronous time stamps (docs/irregular.md): its rows
against the batch rows of adaptive.irregular, the uniform fast path, accuracy on simulated logs
with timing defects against the same motion logged uniformly, gaps, duplicates and bad input.

Logs are simulated with :func:`freeflyer_env.dynamics.integrate_interval` over the merged time
axis of the pose samples and the command stamps (each command held from its stamp until the next),
main parameter set and multisine of docs/experiments.md#excitation, exact poses.
"""

from __future__ import annotations

import pickle
import warnings
from functools import cache

import numpy as np
import pytest

from adaptive.estimator import (
    GAP_FACTOR_ASYNC,
    GAP_FACTOR_SYNC,
    DuplicateSampleWarning,
    GapWarning,
    OnlineEstimator,
    Status,
    estimate_from_log,
)
from adaptive.inertia import group_errors
from adaptive.irregular import dqvi4_regressor_irregular, dqvi_regressor_irregular
from adaptive.logs import RobotLog
from adaptive.robots import PAPER_MAIN
from adaptive.signals import PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD, sinusoid_wrenches
from adaptive.streams import TYPICAL_STEP_COUNT
from freeflyer_env.dynamics import RigidBodyModel, initial_state, integrate_interval
from freeflyer_env.state import pose_from_state, twist_from_state
from freeflyer_env.timed import simulate_at

H = 0.05
DURATION = 30.0
SEEDS = range(5)


# -------------------------------------------------------------------------------- helpers
def excitation(t: np.ndarray) -> np.ndarray:
    return sinusoid_wrenches(t, PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD)


def simulate(pose_t: np.ndarray, command_t: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """Poses (N, 7) at ``pose_t`` under the commands held from their stamps (zero before the first)."""
    return pose_from_state(simulate_at(PAPER_MAIN, initial_state(), command_t, commands, pose_t))



def jittered(n: int, rel: float, rng: np.random.Generator, offset: float = 0.0) -> np.ndarray:
    j = np.clip(rng.normal(0.0, rel, n), -0.3, 0.3) if rel else np.zeros(n)
    return (np.arange(n) + offset + j) * H


@cache
def motion(case: str, seed: int) -> tuple:
    """``(pose_t, poses, command_t, commands)`` of one timing case; command_t None: synchronous."""
    rng = np.random.default_rng(seed)
    n = round(DURATION / H) + 1
    if case in ("uniform", "flipped", "missing rows"):
        t = np.arange(n) * H
        W = excitation(t)
        P = simulate(t, t, W)
        if case == "flipped":  # q and −q are the same attitude: flip a random half
            P = P.copy()
            P[rng.random(n) < 0.5, 3:] *= -1.0
        if case == "missing rows":  # 2 % of the rows lost: the commands there are unknown
            keep = np.ones(n, dtype=bool)
            keep[rng.choice(np.arange(5, n - 5), size=n // 50, replace=False)] = False
            return t[keep], P[keep], None, W[keep]
        return t, P, None, W
    if case == "jitter":
        t = jittered(n, 0.1, rng)
        W = excitation(t)
        return t, simulate(t, t, W), None, W
    command_t = np.arange(n) * H
    W = excitation(command_t)
    pose_t = jittered(n, 0.1 if case in ("async jitter", "jitter lost") else 0.0, rng, 0.5)
    P = simulate(pose_t, command_t, W)
    if case in ("lost poses", "jitter lost"):  # 2 % lost poses (and a 0.5 s outage)
        keep = rng.random(n) >= 0.02
        if case == "lost poses":
            keep &= ~((pose_t > 12.0) & (pose_t < 12.5))
        keep[0] = keep[-1] = True
        pose_t, P = pose_t[keep], P[keep]
    return pose_t, P, command_t, W


def feed_iter(est: OnlineEstimator, pose_t, P, command_t, W, twists=None):
    """Synchronous: update per row; asynchronous: add_command / add_pose in merged time order.
    Yields the result of each pose sample."""
    if command_t is None:
        for k in range(len(pose_t)):
            yield est.update(pose_t[k], P[k], W[k], None if twists is None else twists[k])
        return
    events = sorted([(c, 0, i) for i, c in enumerate(command_t)] + [(t, 1, i) for i, t in enumerate(pose_t)])
    for t, kind, i in events:
        if kind == 0:
            est.add_command(t, W[i])
        else:
            yield est.add_pose(t, P[i], None if twists is None else twists[i])


def feed(est: OnlineEstimator, pose_t, P, command_t, W, twists=None) -> list:
    """The results of :func:`feed_iter`."""
    return list(feed_iter(est, pose_t, P, command_t, W, twists))


def online_rows(method: str, data: tuple, **kw) -> tuple[np.ndarray, np.ndarray, np.ndarray, OnlineEstimator]:
    est = OnlineEstimator(method, H, smooth="none", consistency="none", keep_rows=True, **kw)
    feed(est, *data)
    rows = est.rows
    return (
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]),
        est,
    )


def final_errors(method: str, data: tuple) -> np.ndarray:
    est = OnlineEstimator(method, H, smooth="none")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GapWarning)
        feed(est, *data)
    e = group_errors(est.estimate.params, PAPER_MAIN)
    return np.array([e["inertia"], e["com"], e["mass"]])


# ------------------------------------------------------------ rows against the batch rows
CASES = ["jitter", "async", "async jitter", "lost poses", "jitter lost", "missing rows"]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("method", ["dqvi", "dqvi4"])
def test_online_rows_equal_the_batch_irregular_rows(method: str, case: str) -> None:
    """keep_rows gives the rows of adaptive.irregular at the same nodes (1e-12 relative) times their
    residual-variance weights, with the gap rules of the estimator (1.5 h synchronous, 3 h
    asynchronous) as ``max_step``."""
    pose_t, P, command_t, W = data = motion(case, 0)
    factor = GAP_FACTOR_SYNC if command_t is None else GAP_FACTOR_ASYNC
    batch = dqvi_regressor_irregular if method == "dqvi" else dqvi4_regressor_irregular
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GapWarning)
        ref = batch(pose_t, P, command_t, W, max_step=factor * H)
        t_node, Hs, Ts, _ = online_rows(method, data)
    np.testing.assert_allclose(t_node, pose_t[ref.nodes], rtol=0.0, atol=1e-12)  # uniform: t − lag·h
    # each row is the batch row times its residual-variance weight (docs/irregular.md#row-weights)
    rows = np.concatenate([Hs.reshape(len(Hs), -1), Ts], axis=1)
    rows_ref = np.concatenate([ref.H.reshape(len(Hs), -1), ref.T], axis=1)
    scale = np.einsum("ij,ij->i", rows, rows_ref) / np.einsum("ij,ij->i", rows_ref, rows_ref)
    assert np.all(scale > 0.0)
    first = est_first_weighted(method, data)
    # (the online rows equal the batch rows up to rounding, so the ratio is 1 within 1e-12)
    assert np.all(np.abs(scale[:first] - 1.0) <= 1e-12)  # before the first fit of the variance model
    if case in ("jitter", "async jitter", "lost poses", "jitter lost"):  # steps of different lengths
        assert np.ptp(scale[first:]) > 0.1
    else:  # equal steps (up to rounding): weight 1
        assert np.all(np.abs(scale - 1.0) <= 1e-12)
    assert np.max(np.abs(Hs - scale[:, None, None] * ref.H)) <= 1e-12 * np.max(np.abs(ref.H))
    assert np.max(np.abs(Ts - scale[:, None] * ref.T)) <= 1e-12 * np.max(np.abs(ref.T))


def est_first_weighted(method: str, data: tuple) -> int:
    """The number of rows before the residual-variance model's first fit (their weight is 1)."""
    est = OnlineEstimator(method, H, smooth="none", consistency="none", keep_rows=True)
    model = est._stencil.row_variance
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GapWarning)
        for _ in feed_iter(est, *data):
            if model.lam > 0.0:
                return len(est.rows) - 1
    return len(est.rows)


def test_asynchronous_api_on_synchronous_data_is_update_bit_for_bit() -> None:
    """update(t, pose, w) is add_pose(t, pose) then add_command(t, w): on a uniform log both take the
    precomputed uniform rows, so every estimate is the same to the last bit."""
    t, P, _, W = motion("uniform", 0)
    a = OnlineEstimator("dqvi4", H, smooth="none")
    b = OnlineEstimator("dqvi4", H, smooth="none")
    for k in range(len(t)):
        ra = a.update(t[k], P[k], W[k])
        b.add_pose(t[k], P[k])
        rb = b.add_command(t[k], W[k])
        assert ra.n_rows == rb.n_rows
        if ra.pi is not None:
            np.testing.assert_array_equal(ra.pi, rb.pi)
    assert a.n_rows == b.n_rows > 0


def test_sign_flipped_quaternions_give_the_same_rows() -> None:
    """q and −q are one attitude: the relative poses take the sign with c ≥ 0, so the rows and the
    estimate are unchanged bit for bit."""
    for method in ("dqvi", "dqvi4"):
        _, H1, T1, e1 = online_rows(method, motion("uniform", 1))
        _, H2, T2, e2 = online_rows(method, motion("flipped", 1))
        np.testing.assert_array_equal(H1, H2)
        np.testing.assert_array_equal(T1, T2)
        np.testing.assert_array_equal(e1.estimate.pi, e2.estimate.pi)


# ----------------------------------------------------------------------- accuracy per defect
@pytest.mark.parametrize("case", CASES)
def test_timing_defects_keep_the_uniform_accuracy(case: str) -> None:
    """Final group errors (inertia, CoM, mass; docs/experiments.md#error-metrics) of variable-step
    DQVI within 1.5× of the uniform log's DQVI, median over 5 seeds; the step-ratio DQVI4 rows are
    never worse than variable-step DQVI.  "jitter lost" (jittered poses with 2 % lost) needs the
    residual-variance weights (docs/irregular.md#row-weights): unweighted rows miss the goal there."""
    uniform = final_errors("dqvi", motion("uniform", 0))
    dqvi = np.median([final_errors("dqvi", motion(case, s)) for s in SEEDS], axis=0)
    dqvi4 = np.median([final_errors("dqvi4", motion(case, s)) for s in SEEDS], axis=0)
    assert np.all(dqvi <= 1.5 * uniform), (dqvi, uniform)
    assert np.all(dqvi4 <= dqvi), (dqvi4, dqvi)


# ------------------------------------------------------------------------------------- gaps
def test_gaps_are_reported_and_the_fit_goes_on() -> None:
    """Missing rows (synchronous) and an outage (asynchronous) are gaps: a GapWarning each, in
    ``gaps``, no stencil crosses them, and rows are formed after them."""
    t, P, _, W = motion("missing rows", 0)
    est = OnlineEstimator("dqvi", H, smooth="none", keep_rows=True)
    with pytest.warns(GapWarning):
        feed(est, t, P, None, W)
    missing = np.diff(t) > GAP_FACTOR_SYNC * H
    assert est.n_gaps == len(est.gaps) == int(np.sum(missing)) > 0
    assert [g[0] for g in est.gaps] == pytest.approx(list(t[:-1][missing]))
    node_t = np.array([r[0] for r in est.rows])
    for a, b in est.gaps:  # no node next to a gap: its stencil would cross it
        assert not np.any(np.isclose(node_t, a) | np.isclose(node_t, b))
    assert node_t[-1] > est.gaps[-1][1]
    pose_t, P, command_t, W = motion("lost poses", 0)
    est = OnlineEstimator("dqvi", H, smooth="none")
    with pytest.warns(GapWarning):
        feed(est, pose_t, P, command_t, W)
    assert any(a < 12.0 and b > 12.5 for a, b in est.gaps)
    assert all(b - a > GAP_FACTOR_ASYNC * H for a, b in est.gaps)
    assert est.estimate.status == Status.CONVERGED


def test_no_row_before_the_first_command() -> None:
    """Poses before the first command form no row; the first row's stencil starts at or after it."""
    pose_t, P, command_t, W = motion("async", 0)
    est = OnlineEstimator("dqvi", H, smooth="none", consistency="none", keep_rows=True)
    feed(est, pose_t, P, command_t[40:], W[40:])
    first_node = est.rows[0][0]
    assert pose_t[np.searchsorted(pose_t, first_node) - 1] >= command_t[40]
    assert est.gaps == []


# ------------------------------------------------------------------------------ time stamps
def test_h_none_takes_the_median_of_the_first_steps() -> None:
    """h=None: the median of the first TYPICAL_STEP_COUNT pose steps; the estimates are then those
    of an estimator built with that h."""
    t, P, _, W = motion("jitter", 2)
    est = OnlineEstimator("dqvi", None, smooth="none")
    results = feed(est, t, P, None, W)
    h = float(np.median(np.diff(t[: TYPICAL_STEP_COUNT + 1])))
    assert est.h == h
    ref = OnlineEstimator("dqvi", h, smooth="none")
    expected = feed(ref, t, P, None, W)
    np.testing.assert_array_equal(results[-1].pi, expected[-1].pi)
    assert all(r.status == Status.WARMING_UP for r in results[:TYPICAL_STEP_COUNT])


def test_duplicates_and_backwards_time() -> None:
    """Exact duplicates are dropped and counted (one warning); a different sample at a stamp is
    ignored with a warning (the first kept); time going backwards is a ValueError naming t."""
    t, P, _, W = motion("jitter", 0)
    est = OnlineEstimator("dqvi", H, smooth="none")
    ref = OnlineEstimator("dqvi", H, smooth="none")
    with pytest.warns(DuplicateSampleWarning) as record:
        for k in range(100):
            r = est.update(t[k], P[k], W[k])
            est.update(t[k], P[k], W[k])  # exact duplicate
            if k == 50:
                est.update(t[k], P[k + 1], W[k])  # another pose at the same stamp
            expected = ref.update(t[k], P[k], W[k])
            assert r.n_rows == expected.n_rows
            if r.pi is not None:
                np.testing.assert_array_equal(r.pi, expected.pi)
    assert est.n_duplicates == 100 and est.n_conflicting == 1
    assert len(record) == 2
    u, Pu, _, Wu = motion("uniform", 0)
    for smooth in (7, "auto"):  # the smoothing front end keeps the newest sample for the check
        sm = OnlineEstimator("dqvi4", H, smooth=smooth)
        with pytest.warns(DuplicateSampleWarning):
            for k in range(20):
                sm.update(u[k], Pu[k], Wu[k])
                sm.update(u[k], Pu[k], Wu[k])
        assert sm.n_duplicates == 20 and sm.n_conflicting == 0
    before = est.estimate
    with pytest.raises(ValueError, match="t: time went backwards"):
        est.update(t[90], P[100], W[100])
    assert est.estimate is before and est.n_samples == 100
    a = OnlineEstimator("dqvi", H, smooth="none")
    a.add_command(0.0, W[0])
    a.add_pose(0.01, P[0])
    with pytest.raises(ValueError, match="t: time went backwards"):
        a.add_command(0.005, W[1])
    with pytest.raises(ValueError, match="t: time went backwards"):
        a.add_pose(0.0, P[1])
    with pytest.warns(DuplicateSampleWarning):
        a.add_pose(0.01, P[0])
    assert a.n_duplicates == 1


def test_one_api_per_stream_and_smoothing_rules() -> None:
    t, P, _, W = motion("jitter", 0)
    a = OnlineEstimator("dqvi", H, smooth="none")
    a.update(t[0], P[0], W[0])
    with pytest.raises(ValueError, match="use one API per stream"):
        a.add_pose(t[1], P[1])
    with pytest.raises(ValueError, match="smooth: the asynchronous API takes poses as given"):
        OnlineEstimator("dqvi", H, smooth=7).add_pose(0.0, P[0])
    b = OnlineEstimator("dqvi", H, smooth=7)
    b.update(0.0, P[0], W[0])
    with pytest.raises(ValueError, match="needs uniform steps"):
        b.update(0.9 * H, P[1], W[1])
    t2, P2, _, W2 = motion("missing rows", 0)  # a fixed window restarts at each gap
    d = OnlineEstimator("dqvi4", H, smooth=7)
    with pytest.warns(GapWarning):
        feed(d, t2, P2, None, W2)
    assert d.n_gaps == int(np.sum(np.diff(t2) > GAP_FACTOR_SYNC * H))
    assert d.estimate.status == Status.CONVERGED
    c = OnlineEstimator("dqvi", H)  # smooth="auto": off at the first irregular step
    results = feed(c, t, P, None, W)
    assert c.smoothing_window is None
    assert any("the steps are not uniform" in m for m in c.smoothing_messages)
    assert any("smoothing off" in w for w in results[1].warnings)


def test_estimate_from_log_synchronous_and_asynchronous() -> None:
    """estimate_from_log streams a synchronous log through update and an asynchronous one through
    add_command/add_pose; it gives what the online API gives, and reports the gaps."""
    pose_t, P, command_t, W = motion("lost poses", 1)
    log = RobotLog(pose_t, P, np.full((len(pose_t), 6), np.nan), None, H, None, command_t, W)
    run = estimate_from_log(log, "dqvi", smooth="none")
    est = OnlineEstimator("dqvi", H, smooth="none")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GapWarning)
        feed(est, pose_t, P, command_t, W)
    np.testing.assert_array_equal(run.final.pi, est.estimate.pi)
    assert len(run.trace) == len(pose_t)
    assert run.gaps == est.gaps and len(run.gaps) > 0
    assert any(w.startswith("gap t = ") for w in run.warnings)
    t, P, _, W = motion("missing rows", 1)
    run = estimate_from_log(RobotLog(t, P, W, None, H), "dqvi4", smooth="none")
    assert len(run.gaps) > 0 and run.final.status == Status.CONVERGED


def test_fd_uses_each_steps_own_length() -> None:
    """FD forward on jittered steps: the difference quotient over each step's own interval, so a
    log whose twists are exact gives the FD rows of the true steps (the estimate as accurate as on
    the uniform log within 1.5×)."""
    model = RigidBodyModel.from_params(PAPER_MAIN)
    errs = []
    for case in ("uniform", "jitter"):
        rng = np.random.default_rng(3)
        n = round(DURATION / H) + 1
        t = jittered(n, 0.1 if case == "jitter" else 0.0, rng)
        W = excitation(t)
        x = initial_state()
        X = [x]
        for k in range(n - 1):
            x = integrate_interval(x, model, W[k], t[k + 1] - t[k])
            X.append(x)
        S = np.array(X)
        P, tw = pose_from_state(S), twist_from_state(S)
        est = OnlineEstimator("fd", H, smooth="none")
        feed(est, t, P, None, W, tw)
        e = group_errors(est.estimate.params, PAPER_MAIN)
        errs.append([e["inertia"], e["com"], e["mass"]])
    assert np.all(np.array(errs[1]) <= 1.5 * np.array(errs[0])), errs


def test_irregular_estimator_pickles() -> None:
    """An estimator in the middle of an asynchronous stream pickles and resumes identically."""
    pose_t, P, command_t, W = motion("async jitter", 0)
    a = OnlineEstimator("dqvi4", H, smooth="none")
    half = len(pose_t) // 2
    early = command_t < pose_t[half - 1]
    feed(a, pose_t[:half], P[:half], command_t[early], W[early])
    b = pickle.loads(pickle.dumps(a))
    rest = (pose_t[half:], P[half:], command_t[~early], W[~early])
    ra = feed(a, *rest)[-1]
    rb = feed(b, *rest)[-1]
    np.testing.assert_array_equal(ra.pi, rb.pi)
