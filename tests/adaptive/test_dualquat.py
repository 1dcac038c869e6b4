"""Quaternion and dual-quaternion algebra against independent computations (rotation matrices,
scipy, the explicit pose composition), docs/conventions.md#quaternions-and-dual-quaternions."""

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
    make_sign_continuous,
    pose_to_dq,
    quat_conjugate,
    quat_exp,
    quat_exp_fast,
    quat_from_rotation_vector,
    quat_from_scipy,
    quat_left_matrix,
    quat_log,
    quat_log_continuous,
    quat_multiply,
    quat_to_rotation_matrix,
    quat_to_rotation_vector,
    quat_to_scipy,
    rotation_angle_between,
    skew,
    so3_right_jacobian_times,
)

RNG = np.random.default_rng(20200601)


def random_unit_quaternions(n: int) -> np.ndarray:
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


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
    R_closed = (
        (q0**2 - np.sum(qv**2, axis=1))[:, None, None] * np.eye(3)
        + 2.0 * qv[:, :, None] * qv[:, None, :]
        + 2.0 * q0[:, None, None] * skew(qv)
    )
    np.testing.assert_allclose(R, R_closed, atol=1e-14)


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
    with pytest.raises(ValueError, match="skew"):
        skew(np.zeros(4))


# --------------------------------------------------------------------------- dual quaternions
def test_dq_product_matches_the_spec_formula_not_the_printed_one() -> None:
    d1, d2 = RNG.normal(size=8), RNG.normal(size=8)
    a1, b1, a2, b2 = d1[:4], d1[4:], d2[:4], d2[4:]
    expected = np.concatenate([quat_multiply(a1, a2), quat_multiply(a1, b2) + quat_multiply(b1, a2)])
    np.testing.assert_allclose(dq_multiply(d1, d2), expected, atol=1e-15)
    # the paper's printed "d1a∘d1a + ε(d1a∘d2b + d2a∘d1b)" is a different product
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
    expected = pose_to_dq(l_a + quat_to_rotation_matrix(q_a) @ l_b, quat_multiply(q_a, q_b))
    np.testing.assert_allclose(dq_multiply(pa, pb), expected, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(l=vec3, q=quat4)
def test_pose_round_trip_unit_condition_and_inverse(l: np.ndarray, q: np.ndarray) -> None:
    d = pose_to_dq(l, q)
    # l = 2 vec(d_b ∘ d_a*), d_a = q
    np.testing.assert_allclose(2.0 * quat_multiply(d[4:], quat_conjugate(d[:4]))[1:], l, atol=1e-13)
    np.testing.assert_array_equal(d[:4], q)
    # unit dual quaternion: |a| = 1 and a·b = 0; the conjugate (of both parts) is the inverse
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


# ------------------------------------------------------------------ batch helpers of the filters
def test_left_matrix_is_the_hamilton_product() -> None:
    q, x = random_unit_quaternions(20), RNG.normal(size=(20, 4))
    L = quat_left_matrix(q)
    assert L.shape == (20, 4, 4)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", L, x), quat_multiply(q, x), atol=1e-15)
    np.testing.assert_array_equal(quat_left_matrix(q[3]), L[3])
    # L(q)ᵀ = L(q*)
    np.testing.assert_array_equal(np.transpose(L, (0, 2, 1)), quat_left_matrix(quat_conjugate(q)))


def test_sign_continuous_sequence() -> None:
    q = random_unit_quaternions(30)
    flips = np.where(RNG.random(30) < 0.5, -1.0, 1.0)
    sc = make_sign_continuous(q * flips[:, None])
    np.testing.assert_array_equal(sc[0], q[0] * flips[0])  # the first sample is kept
    assert np.all(np.einsum("ij,ij->i", sc[1:], sc[:-1]) >= 0.0)
    np.testing.assert_array_equal(np.abs(sc), np.abs(q))  # only signs change
    with pytest.raises(ValueError, match=r"q: expected quaternions of shape \(N, 4\)"):
        make_sign_continuous(np.zeros(4))


def test_fast_exp_and_continuous_log_agree_with_the_reference() -> None:
    u = RNG.normal(size=(200, 3)) * np.array([[1e-9], [1e-3], [0.5], [1.5]]).repeat(50, axis=0)
    np.testing.assert_allclose(quat_exp_fast(u), quat_exp(u), rtol=0, atol=1e-15)
    q = quat_exp(u)
    np.testing.assert_allclose(quat_log_continuous(q), quat_log(q), rtol=0, atol=1e-15)
    # no sign flip: past a half turn (w < 0) the log continues beyond |u| = π/2
    axis = np.array([0.0, 0.6, 0.8])
    half_angles = np.linspace(0.0, 0.95 * np.pi, 20)
    np.testing.assert_allclose(quat_log_continuous(quat_exp(half_angles[:, None] * axis)),
                               half_angles[:, None] * axis, atol=1e-13)  # fmt: skip


def test_right_jacobian_maps_the_rotation_vector_rate_to_the_body_rate() -> None:
    """``q(t) = exp(φ(t)/2)``: ``ω_B = 2 vec(q* ∘ q̇) = J_r(φ) φ̇`` (central difference in t)."""
    for scale in (1e-6, 1e-3, 0.5, 2.5):
        phi = RNG.normal(size=(10, 3))
        phi *= scale / np.linalg.norm(phi, axis=1, keepdims=True)
        phi_dot = RNG.normal(size=(10, 3))
        dt = 1e-6
        q = quat_from_rotation_vector(phi)
        q_dot = (
            quat_from_rotation_vector(phi + dt * phi_dot) - quat_from_rotation_vector(phi - dt * phi_dot)
        ) / (2 * dt)
        omega = 2.0 * quat_multiply(quat_conjugate(q), q_dot)[:, 1:]
        np.testing.assert_allclose(so3_right_jacobian_times(phi, phi_dot), omega, atol=1e-8)
