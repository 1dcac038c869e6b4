"""The single-robot estimator's two backends (docs/estimation.md#the-compiled-path): the choice,
the compiled kernels against the numpy path they replace (the stencil's register bit for bit, its
blocks and the QR factor to rounding), and whole estimator runs on both backends (the same
statuses, row counts and detected changes; estimates within 1e-9 relative, the factor within
1e-12)."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

from adaptive.accelerate import BACKEND_ENV_VAR, numba_available
from adaptive.consistent_solve import ConsistentSolve
from adaptive.dualquat import quat_from_rotation_vector, quat_multiply
from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters
from adaptive.recursive import RecursiveQR
from adaptive.results import RejectedStepWarning
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation, paper_noise
from adaptive.stencil import Stencil
from adaptive.stencil_tables import _GATHER, _ZERO8, _relative_pose_z
from freeflyer_env.dynamics import initial_state, simulate

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba not installed")
H = 0.05
PAYLOAD = InertialParameters.from_com_inertia(
    8.0, np.array([0.12, -0.05, 0.08]), np.diag([0.6, 0.5, 0.7])
)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest entry of |a − b| relative to the largest entry of |a|."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(a)))


def test_backend_choice(monkeypatch):
    monkeypatch.delenv(BACKEND_ENV_VAR, raising=False)
    with pytest.raises(ValueError, match="backend"):
        OnlineEstimator(backend="cuda")
    est = OnlineEstimator(backend="numpy")
    assert est.backend == "numpy" and est._stencil._kernel is None
    assert not est._changes.fit.qr.compiled and type(est._solver) is ConsistentSolve
    monkeypatch.setenv(BACKEND_ENV_VAR, "numpy")
    assert OnlineEstimator().backend == "numpy"  # the variable decides "auto"
    if numba_available():
        est = OnlineEstimator(backend="numba")  # an explicit argument wins over the variable
        assert est.backend == "numba" and est._stencil._kernel is not None
        assert est._changes.fit.qr.compiled and type(est._solver) is not ConsistentSolve
        assert OnlineEstimator("dqvi", backend="numba")._stencil._kernel is None  # DQVI4 only


@needs_numba
@pytest.mark.parametrize("forgetting", [1.0, 0.95])
def test_compiled_qr_update_matches_lapack(forgetting):
    rng = np.random.default_rng(3)
    fast, slow = RecursiveQR(10, forgetting), RecursiveQR(10, forgetting)
    fast.use_kernels()
    for _ in range(200):
        block = rng.normal(0.0, 1.0, (6, 11)) * rng.uniform(0.1, 10.0, 11)
        kept = block.copy()
        fast.update_unchecked(block)
        slow.update_unchecked(block)
        assert np.array_equal(block, kept)  # the caller's block is not changed
    assert fast.n_rows == slow.n_rows and fast.effective_rows == slow.effective_rows
    assert _rel(slow.R, fast.R) < 1e-12 and _rel(slow.z, fast.z) < 1e-12
    assert abs(fast.rss - slow.rss) <= 1e-12 * slow.rss
    assert np.all(np.tril(fast.R, -1) == 0.0)
    state = fast.snapshot()
    copy = pickle.loads(pickle.dumps(fast))
    assert copy.compiled and fast.copy().compiled
    bad = np.full((6, 11), np.nan)
    with pytest.raises(ValueError, match="non-finite"):
        fast.update_unchecked(bad)
    assert np.array_equal(fast.R, copy.R) and fast.n_rows == copy.n_rows  # state unchanged
    fast.update_unchecked(kept)
    fast.restore(state)
    assert np.array_equal(fast.R, copy.R)


def _poses(rng: np.random.Generator, n: int) -> list[list[float]]:
    p = np.cumsum(rng.normal(0.0, 0.02, (n, 3)), axis=0)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    out = []
    for k in range(n):
        q = quat_multiply(q, quat_from_rotation_vector(rng.normal(0.0, 0.05, 3)))
        out.append([*p[k].tolist(), *(-q if k % 3 == 0 else q).tolist()])
    return out


@needs_numba
def test_compiled_stencil_register_bit_for_bit_and_blocks_to_rounding():
    """Uniform and jittered steps, one rejected rotation: the same blocks (None or not, node) as
    the numpy stencil; the register slots equal to the reference relative poses' products."""
    rng = np.random.default_rng(5)
    n = 120
    poses = _poses(rng, n)
    big = quat_from_rotation_vector(np.array([0.0, 0.0, 0.8]))
    for k in range(60, n):  # a rotation of 0.8 rad between samples 59 and 60
        poses[k][3:] = quat_multiply(big, np.array(poses[k][3:])).tolist()
    times = np.arange(n) * H
    times[30:40] += rng.uniform(-0.1, 0.1, 10) * H  # variable-step rows
    wrenches = rng.normal(0.0, 1.0, (n, 6)).tolist()
    fast, slow = Stencil("dqvi4", H, 0.5), Stencil("dqvi4", H, 0.5)
    fast.use_kernels()
    g0, g1 = _GATHER["dqvi4"]
    n_blocks = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RejectedStepWarning)
        for j in range(n):
            b_fast = fast.push(float(times[j]), poses[j], wrenches[j], None, [])
            b_slow = slow.push(float(times[j]), poses[j], wrenches[j], None, [])
            assert (b_fast is None) == (b_slow is None) and fast.node == slow.node
            assert fast.missed == slow.missed
            if j >= 1:
                z_g = _relative_pose_z(poses[j - 2], poses[j]) if j >= 2 else _ZERO8
                u = np.array([*_relative_pose_z(poses[j - 1], poses[j]), *z_g, *wrenches[j - 1], 1.0])
                assert np.array_equal(fast._register[j % 4], u[g0] * u[g1])
            if b_fast is not None:
                n_blocks += 1
                assert _rel(b_slow, b_fast) < 1e-12
    assert n_blocks > 80 and fast.n_rejected_steps == slow.n_rejected_steps == 1
    again = pickle.loads(pickle.dumps(fast))  # the work buffer's views survive a round trip
    assert again._kernel is not None and np.shares_memory(again._register, again._work)


def _changing_log(duration: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, poses, wrenches)``: the paper robot, then at half time the robot with a payload
    (:data:`PAYLOAD` added), with the paper's wrench noise on the commands."""
    rng = np.random.default_rng(seed)
    n = round(duration / H)
    half = n // 2
    carried = InertialParameters.from_pi(PAPER_MAIN.pi + PAYLOAD.pi)
    W = paper_excitation(n, H, PAPER_MAIN)
    X1 = simulate(initial_state(), PAPER_MAIN, W[:half], H)
    X2 = simulate(X1[-1], carried, W[half:], H)
    X = np.concatenate([X1, X2[1:]])
    poses = np.concatenate([X[:, 4:7], X[:, 0:4]], axis=1)[:n]
    noisy_w = W + rng.normal(0.0, paper_noise(H).wrench, W.shape)
    return np.arange(n) * H, poses, noisy_w


def _run(backend: str, options: dict, log) -> tuple[OnlineEstimator, list]:
    est = OnlineEstimator("dqvi4", H, prior=PAPER_MAIN, backend=backend, **options)
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for t, p, w in zip(*log, strict=True):
            r = est.update(float(t), p, w)
            lazy = est.consistent_estimate() if r.from_data and r.ls_consistent is False else None
            out.append((r, lazy))
    return est, out


@needs_numba
@pytest.mark.parametrize(
    "options",
    [
        {"detect_changes": True, "consistency": "lazy"},
        {"detect_changes": True, "consistency": "always"},
        {"consistency": "none", "forgetting": 0.995},
        {"detect_changes": True, "consistency": "lazy", "max_relative_std": 0.05},
    ],
    ids=["detect-lazy", "detect-always", "forgetting", "precision-gate"],
)
def test_estimator_backends_agree(options):
    log = _changing_log(30.0, 1)
    fast, a = _run("numba", options, log)
    slow, b = _run("numpy", options, log)
    n_data = 0
    for (ra, la), (rb, lb) in zip(a, b, strict=True):
        assert (ra.status, ra.n_rows, ra.from_data, ra.ls_consistent) == (
            rb.status, rb.n_rows, rb.from_data, rb.ls_consistent
        )  # fmt: skip
        assert (ra.change is None) == (rb.change is None)
        if ra.change is not None:
            assert ra.change.t_change == rb.change.t_change
        if ra.from_data:
            n_data += 1
            assert _rel(rb.pi, ra.pi) < 1e-9
            assert _rel(rb.R, ra.R) < 1e-12
            assert abs(ra.rss - rb.rss) <= 1e-9 * rb.rss
        if lb is not None:
            assert _rel(lb.pi, la.pi) < 1e-9
    assert n_data > 300
    if options.get("detect_changes"):
        assert len(fast.changes) == len(slow.changes) >= 1
    R_fast, z_fast = fast.fit_factors()
    R_slow, z_slow = slow.fit_factors()
    assert _rel(R_slow, R_fast) < 1e-12 and _rel(z_slow, z_fast) < 1e-12


@needs_numba
def test_compiled_estimator_pickles_mid_stream():
    log = _changing_log(12.0, 2)
    est = OnlineEstimator("dqvi4", H, prior=PAPER_MAIN, backend="numba", detect_changes=True)
    t, poses, wrenches = log
    for k in range(120):
        est.update(float(t[k]), poses[k], wrenches[k])
    copy = pickle.loads(pickle.dumps(est))
    for k in range(120, len(t)):
        a = est.update(float(t[k]), poses[k], wrenches[k])
        b = copy.update(float(t[k]), poses[k], wrenches[k])
        assert a.status == b.status and a.n_rows == b.n_rows
        if a.pi is not None:
            assert np.array_equal(a.pi, b.pi)  # the same backend: bit for bit


@needs_numba
@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_compiled_fit_handles_unusable_blocks_as_the_numpy_fit():
    """Fit.add_block on both QR backends: a NaN block is not fitted (False, a message, the factor
    unchanged); a block whose squares overflow takes LAPACK's checked (scaled) update on both."""
    from adaptive.fit import Fit

    rng = np.random.default_rng(8)
    fits = [Fit(1.0), Fit(1.0)]
    fits[0].qr.use_kernels()
    good = rng.normal(0.0, 1.0, (6, 11))
    nan = np.full((6, 11), np.nan)
    huge = rng.normal(0.0, 1.0, (6, 11)) * 1e200
    for fit in fits:
        assert fit.add_block(good, good.reshape(-1), 0.0, [])
        before = fit.qr.R
        messages: list[str] = []
        assert not fit.add_block(nan, nan.reshape(-1), 1.0, messages)
        assert len(messages) == 1 and "not fitted" in messages[0]
        assert np.array_equal(fit.qr.R, before) and fit.qr.n_rows == 6
        assert fit.add_block(huge, huge.reshape(-1), 2.0, messages) and len(messages) == 1
    assert np.all(np.isfinite(fits[0].qr.R)) and _rel(fits[1].qr.R, fits[0].qr.R) < 1e-12
