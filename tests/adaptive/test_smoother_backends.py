"""The compiled streaming pose smoother (docs/estimation.md#the-compiled-path) against the numpy
:class:`~adaptive.smoothing.PoseSmoother` it replaces (outputs to rounding, the same delay and
validation), and the estimator's smoothing path on both backends (the same statuses, row counts
and changes; estimates within 1e-9 relative)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from adaptive.accelerate import numba_available
from adaptive.dualquat import quat_from_rotation_vector, quat_multiply
from adaptive.estimator import OnlineEstimator
from adaptive.robots import PAPER_MAIN
from adaptive.smoothing import PoseSmoother

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba not installed")
H = 0.05


def _noisy_poses(rng: np.random.Generator, n: int, sigma_p: float, sigma_q: float) -> np.ndarray:
    """A smooth rotating, translating path with white pose noise; quaternion signs flipped at
    random (the smoother must make them continuous)."""
    t = np.arange(n) * H
    out = np.empty((n, 7))
    for k, tk in enumerate(t):
        phi = np.array([0.3 * np.sin(0.4 * tk), 0.2 * tk, -0.5 * np.cos(0.3 * tk)])
        noise = quat_from_rotation_vector(rng.normal(0, sigma_q, 3))
        q = quat_multiply(quat_from_rotation_vector(phi), noise)
        q = q / np.linalg.norm(q)
        out[k, :3] = np.array([0.1 * tk, np.sin(tk), 0.02 * tk * tk]) + rng.normal(0, sigma_p, 3)
        out[k, 3:] = q if rng.random() < 0.8 else -q
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@needs_numba
@pytest.mark.parametrize("window", [5, 7, 21, 41])
def test_compiled_smoother_matches_numpy(window):
    from adaptive._smoother_kernels import CompiledPoseSmoother

    poses = _noisy_poses(np.random.default_rng(window), 300, 1e-3, np.radians(0.5))
    slow, fast = PoseSmoother(window), CompiledPoseSmoother(window)
    assert fast.delay == slow.delay == window // 2
    n_out = 0
    for p in poses:
        a, b = slow.push(p), fast.push(p)
        assert (a is None) == (b is None)
        if a is not None:
            n_out += 1
            assert _rel(b, a) < 1e-12
    assert n_out == len(poses) - window + 1
    fast.reset()
    assert fast.push(poses[0]) is None and fast.n_pushed == 1


@needs_numba
def test_compiled_smoother_validates_as_numpy():
    from adaptive._smoother_kernels import CompiledPoseSmoother

    s = CompiledPoseSmoother(5)
    with pytest.raises(ValueError, match="pose"):
        s.push([0.0, 0.0, np.nan, 1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="pose"):
        s.push([0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="pose"):
        s.push([0.0] * 6)
    assert s.n_pushed == 0
    with pytest.raises(ValueError, match="window"):
        CompiledPoseSmoother(None)  # type: ignore[arg-type]


def _run(backend: str, smooth, poses, wrenches):
    est = OnlineEstimator("dqvi4", H, prior=PAPER_MAIN, backend=backend, detect_changes=True, smooth=smooth)
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, (p, w) in enumerate(zip(poses, wrenches, strict=True)):
            out.append(est.update(k * H, p, w))
    return est, out


@needs_numba
@pytest.mark.parametrize("smooth", [9, "auto"])
def test_estimator_smoothing_backends_agree(smooth):
    from adaptive.signals import paper_excitation
    from freeflyer_env.dynamics import initial_state, simulate

    n = 600
    W = paper_excitation(n, H, PAPER_MAIN)
    X = simulate(initial_state(), PAPER_MAIN, W, H)
    rng = np.random.default_rng(3)
    poses = np.concatenate([X[:n, 4:7], X[:n, 0:4]], axis=1)
    poses[:, :3] += rng.normal(0, 1e-3, (n, 3))
    for k in range(n):
        q = quat_multiply(poses[k, 3:], quat_from_rotation_vector(rng.normal(0, np.radians(0.1), 3)))
        poses[k, 3:] = q / np.linalg.norm(q)
    fast, a = _run("numba", smooth, poses, W)
    slow, b = _run("numpy", smooth, poses, W)
    assert fast.smoothing_window == slow.smoothing_window and slow.smoothing_window not in (None, 1)
    n_data = 0
    for ra, rb in zip(a, b, strict=True):
        assert (ra.status, ra.n_rows, ra.from_data, ra.ls_consistent) == (
            rb.status, rb.n_rows, rb.from_data, rb.ls_consistent
        )  # fmt: skip
        assert (ra.change is None) == (rb.change is None)
        if ra.from_data:
            n_data += 1
            assert _rel(ra.pi, rb.pi) < 1e-9
    assert n_data > 300


@needs_numba
def test_compiled_smoother_pickles_mid_stream():
    import pickle

    from adaptive._smoother_kernels import CompiledPoseSmoother

    poses = _noisy_poses(np.random.default_rng(9), 80, 1e-3, np.radians(0.2))
    s = CompiledPoseSmoother(9)
    for p in poses[:30]:
        s.push(p)
    again = pickle.loads(pickle.dumps(s))
    for p in poses[30:]:
        a, b = s.push(p), again.push(p)
        assert np.array_equal(a, b)
