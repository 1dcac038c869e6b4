"""Quaternion and dual-quaternion algebra against independent computations (rotation matrices,
scipy, the explicit pose composition), ESTIMATOR_SPEC §1."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from adaptive.dualquat import (
    as_dual_quaternion,
    as_quaternion,
    dq_conjugate,
    dq_multiply,
    dq_to_pose,
    pose_to_dq,
    quat_conjugate,
    quat_from_rotation_vector,
    quat_from_scipy,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_to_rotation_matrix,
    quat_to_rotation_vector,
    quat_to_scipy,
    rotation_angle_between,
    skew,
)

RNG = np.random.default_rng(20200601)


def random_unit_quaternions(n: int) -> np.ndarray:
    return quat_normalize(RNG.normal(size=(n, 4)))


finite = st.floats(-10.0, 10.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
quat4 = (
    st.tuples(finite, finite, finite, finite)
    .filter(lambda q: np.linalg.norm(q) > 1e-3)
    .map(lambda q: np.array(q) / np.linalg.norm(q))
)


# ------------------------------------------------------------------------------- quaternions
def test_rotation_matrix_matches_scipy_and_spec_formula() -> None:
    q = random_unit_quaternions(50)
    R = quat_to_rotation_matrix(q)
    R_scipy = Rotation.from_quat(quat_to_scipy(q)).as_matrix()
    np.testing.assert_allclose(R, R_scipy, atol=1e-14)
    # R(q) = (q0² − |qv|²) I + 2 qv qvᵀ + 2 q0 S(qv)
    q0, qv = q[:, 0], q[:, 1:]
    R_spec = (
        (q0**2 - np.sum(qv**2, axis=1))[:, None, None] * np.eye(3)
        + 2.0 * qv[:, :, None] * qv[:, None, :]
        + 2.0 * q0[:, None, None] * skew(qv)
    )
    np.testing.assert_allclose(R, R_spec, atol=1e-14)


def test_hamilton_product_composes_rotations() -> None:
    a, b = random_unit_quaternions(20), random_unit_quaternions(20)
    np.testing.assert_allclose(
        quat_to_rotation_matrix(quat_multiply(a, b)),
        quat_to_rotation_matrix(a) @ quat_to_rotation_matrix(b),
        atol=1e-14,
    )


def test_rotating_a_pure_quaternion_is_the_rotation_matrix() -> None:
    q = random_unit_quaternions(10)
    x = RNG.normal(size=(10, 3))
    x_hat = np.concatenate([np.zeros((10, 1)), x], axis=1)
    rotated = quat_multiply(quat_multiply(q, x_hat), quat_conjugate(q))
    np.testing.assert_allclose(rotated[:, 0], 0.0, atol=1e-14)
    np.testing.assert_allclose(
        rotated[:, 1:], np.einsum("kij,kj->ki", quat_to_rotation_matrix(q), x), atol=1e-14
    )


def test_scipy_round_trip_and_rotation_vector() -> None:
    q = random_unit_quaternions(10)
    np.testing.assert_array_equal(quat_from_scipy(quat_to_scipy(q)), q)
    rv = RNG.normal(size=(10, 3))
    rv *= (np.pi * 0.9 / np.linalg.norm(rv, axis=1))[:, None]
    q_rv = quat_from_rotation_vector(rv)
    np.testing.assert_allclose(
        quat_to_rotation_matrix(q_rv), Rotation.from_rotvec(rv).as_matrix(), atol=1e-14
    )
    np.testing.assert_allclose(quat_to_rotation_vector(q_rv), rv, atol=1e-13)
    np.testing.assert_allclose(quat_to_rotation_vector(-q_rv), rv, atol=1e-13)
    np.testing.assert_allclose(2.0 * quat_log(q_rv), rv, atol=1e-13)


def test_rotation_angle_between() -> None:
    axis = np.array([0.0, 0.6, 0.8])
    for theta in (0.0, 0.3, 2.0, 3.0):
        q = quat_from_rotation_vector(theta * axis)
        assert rotation_angle_between(np.array([1.0, 0, 0, 0]), q) == pytest.approx(theta, abs=1e-12)
    # a rotation by 2π − 0.1 is the rotation by 0.1 the other way
    q = quat_from_rotation_vector((2 * np.pi - 0.1) * axis)
    assert rotation_angle_between(np.array([1.0, 0, 0, 0]), q) == pytest.approx(0.1, abs=1e-12)


def test_quaternion_validators() -> None:
    with pytest.raises(ValueError, match="shape"):
        as_quaternion(np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        as_quaternion([1.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="zero quaternion"):
        quat_normalize(np.zeros(4))
    with pytest.raises(ValueError, match="skew"):
        skew(np.zeros(4))


# --------------------------------------------------------------------------- dual quaternions
def test_dq_product_matches_the_spec_formula_not_the_printed_one() -> None:
    d1, d2 = RNG.normal(size=8), RNG.normal(size=8)
    a1, b1, a2, b2 = d1[:4], d1[4:], d2[:4], d2[4:]
    expected = np.concatenate([quat_multiply(a1, a2), quat_multiply(a1, b2) + quat_multiply(b1, a2)])
    np.testing.assert_allclose(dq_multiply(d1, d2), expected, atol=1e-15)
    # D4: the printed "d1a∘d1a + ε(d1a∘d2b + d2a∘d1b)" is a different product
    printed = np.concatenate([quat_multiply(a1, a1), quat_multiply(a1, b2) + quat_multiply(a2, b1)])
    assert np.abs(dq_multiply(d1, d2) - printed).max() > 0.1


def test_dq_product_is_associative_and_distributes_over_batches() -> None:
    d = RNG.normal(size=(3, 5, 8))
    left = dq_multiply(dq_multiply(d[0], d[1]), d[2])
    right = dq_multiply(d[0], dq_multiply(d[1], d[2]))
    np.testing.assert_allclose(left, right, atol=1e-13)
    np.testing.assert_allclose(dq_multiply(d[0], d[1])[3], dq_multiply(d[0, 3], d[1, 3]), atol=0)


@settings(max_examples=60, deadline=None)
@given(l_a=vec3, q_a=quat4, l_b=vec3, q_b=quat4)
def test_dq_product_composes_poses(
    l_a: np.ndarray, q_a: np.ndarray, l_b: np.ndarray, q_b: np.ndarray
) -> None:
    """``p_a ⊗ p_b`` is the pose ``(l_a + R_a l_b, q_a∘q_b)``: B in frame a, then a in I."""
    pa, pb = pose_to_dq(l_a, q_a), pose_to_dq(l_b, q_b)
    l, q = dq_to_pose(dq_multiply(pa, pb))
    np.testing.assert_allclose(l, l_a + quat_to_rotation_matrix(q_a) @ l_b, atol=1e-12)
    np.testing.assert_allclose(q, quat_multiply(q_a, q_b), atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(l=vec3, q=quat4)
def test_pose_round_trip_unit_condition_and_inverse(l: np.ndarray, q: np.ndarray) -> None:
    d = pose_to_dq(l, q)
    l_back, q_back = dq_to_pose(d)
    np.testing.assert_allclose(l_back, l, atol=1e-13)
    np.testing.assert_array_equal(q_back, q)
    # unit dual quaternion: |a| = 1 and a·b = 0; the conjugate (both parts, D8) is the inverse
    assert np.dot(d[:4], d[4:]) == pytest.approx(0.0, abs=1e-13)
    identity = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(dq_multiply(dq_conjugate(d), d), identity, atol=1e-13)
    np.testing.assert_allclose(dq_multiply(d, dq_conjugate(d)), identity, atol=1e-13)


def test_relative_pose_dual_part_is_half_body_displacement() -> None:
    """``f = p_k* ⊗ p_{k+1}``: ``f_a = q_k*∘q_{k+1}``, ``f_b = ½ t̂∘f_a``, ``t = R_kᵀ (l_{k+1} − l_k)``."""
    q = random_unit_quaternions(2)
    l = RNG.normal(size=(2, 3))
    f = dq_multiply(dq_conjugate(pose_to_dq(l[0], q[0])), pose_to_dq(l[1], q[1]))
    f_a = quat_multiply(quat_conjugate(q[0]), q[1])
    t = quat_to_rotation_matrix(q[0]).T @ (l[1] - l[0])
    np.testing.assert_allclose(f[:4], f_a, atol=1e-15)
    np.testing.assert_allclose(f[4:], 0.5 * quat_multiply(np.concatenate([[0.0], t]), f_a), atol=1e-14)


def test_dq_validators() -> None:
    with pytest.raises(ValueError, match=r"dual quaternion .* shape \(\.\.\., 8\), got \(7,\)"):
        as_dual_quaternion(np.zeros(7))
    with pytest.raises(ValueError, match="non-finite"):
        dq_conjugate(np.full(8, np.inf))
    with pytest.raises(ValueError, match="p_I"):
        pose_to_dq(np.zeros(4), np.array([1.0, 0, 0, 0]))
    with pytest.raises(ValueError, match="q_IB"):
        pose_to_dq(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="d2"):
        dq_multiply(np.zeros(8), np.zeros(4))
