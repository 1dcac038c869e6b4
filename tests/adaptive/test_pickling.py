"""Pickle / deepcopy round trips of the stateful estimator classes continue bit-for-bit.

These classes keep preallocated views into their own work arrays for the hot path; a naive pickle
turns the views into independent copies and the restored object silently computes garbage.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from adaptive.estimator import OnlineEstimator
from adaptive.recursive import RecursiveQR
from adaptive.robots import PAPER_MAIN
from adaptive.sdp import ConsistentLeastSquares
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state, simulate

H = 0.05


@pytest.fixture(scope="module")
def run():
    W = paper_excitation(400, H, PAPER_MAIN)
    X = simulate(initial_state(), PAPER_MAIN, W, H)
    poses = np.concatenate([X[:, 4:7], X[:, :4]], axis=1)
    return poses, W, X[:, 7:]


def _noisy(poses: np.ndarray, seed: int, sigma_p: float = 1e-4, sigma_q: float = 1e-4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = poses.copy()
    out[:, :3] += rng.normal(scale=sigma_p, size=(len(poses), 3))
    out[:, 3:] += rng.normal(scale=sigma_q, size=(len(poses), 4))
    out[:, 3:] /= np.linalg.norm(out[:, 3:], axis=1, keepdims=True)
    return out


@pytest.mark.parametrize("clone", [lambda o: pickle.loads(pickle.dumps(o)), copy.deepcopy])
def test_recursive_qr_round_trip_continues_identically(clone):
    rng = np.random.default_rng(0)
    qr = RecursiveQR(forgetting=0.99)
    for _ in range(5):
        qr.update(rng.normal(size=(6, 10)), rng.normal(size=6))
    other = clone(qr)
    for _ in range(5):
        block = rng.normal(size=(6, 11))
        qr.update_unchecked(block)
        other.update_unchecked(block)
    assert np.array_equal(qr.R, other.R) and np.array_equal(qr.z, other.z)
    assert qr.rss == other.rss and qr.n_rows == other.n_rows


def test_consistent_least_squares_round_trip():
    rng = np.random.default_rng(1)
    R = np.triu(rng.normal(size=(10, 10))) + 5 * np.eye(10)
    z = rng.normal(size=10) * 10  # LS solution far from consistent: the SDP is active
    solver = ConsistentLeastSquares()
    first = solver.solve(R, z)
    other = pickle.loads(pickle.dumps(solver))
    a, b = solver.solve(R, z * 1.01), other.solve(R, z * 1.01)
    assert first.ok and a.ok and b.ok
    np.testing.assert_allclose(a.pi, b.pi, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("method", "kwargs", "noisy"),
    [
        ("dqvi4", {"detect_changes": True}, False),
        ("dqvi", {}, False),
        ("fd", {}, False),
        ("dqvi4", {"smooth": 13, "detect_changes": True}, True),
    ],
)
def test_online_estimator_round_trip_continues_identically(run, method, kwargs, noisy):
    poses, W, twists = run
    if noisy:
        poses = _noisy(poses, seed=3)
    est = OnlineEstimator(method, H, **kwargs)
    for k in range(200):
        est.update(k * H, poses[k], W[k], twists[k])
    other = pickle.loads(pickle.dumps(est))
    for k in range(200, 400):
        ra = est.update(k * H, poses[k], W[k], twists[k])
        rb = other.update(k * H, poses[k], W[k], twists[k])
    assert ra.status == rb.status
    assert np.array_equal(ra.pi, rb.pi)
