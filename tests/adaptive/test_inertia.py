"""InertialParameters, pseudo-inertia, parallel-axis composition and validators."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adaptive.dualquat import quat_from_rotation_vector, quat_to_rotation_matrix
from adaptive.inertia import (
    InertialParameters,
    attach_payload,
    box_inertia_C,
    detach_payload,
    group_errors,
    inertia_from_vector6,
    inertia_to_vector6,
    is_pd_pseudo_inertia,
    pseudo_inertia,
    pseudo_inertia_basis,
    pseudo_inertia_lambda_min,
)
from adaptive.robots import PRESETS


def point_cloud_params(points: np.ndarray, masses: np.ndarray) -> InertialParameters:
    """Parameters of point masses at ``points`` (body coordinates, about B), computed directly."""
    m = masses.sum()
    c = (masses[:, None] * points).sum(0)
    J = sum(mi * (p @ p * np.eye(3) - np.outer(p, p)) for mi, p in zip(masses, points, strict=True))
    return InertialParameters(m, c / m, J)


@st.composite
def point_clouds(draw):
    n = draw(st.integers(4, 8))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    return rng.normal(scale=0.3, size=(n, 3)), rng.uniform(0.1, 3.0, size=n)


def test_pi_roundtrip_and_order():
    p = PRESETS["paper"]
    assert np.allclose(p.pi, [1.5, 2.0, 3.0, 0.1, 0.2, 0.3, 0.25, 0.5, 0.25, 5.0])
    q = InertialParameters.from_pi(p.pi)
    assert q == p
    assert np.allclose(inertia_from_vector6(inertia_to_vector6(p.inertia_B)), p.inertia_B)


@given(point_clouds())
@settings(max_examples=40, deadline=None)
def test_pseudo_inertia_is_second_moment_of_mass(cloud):
    """P(π) = Σ m [ρ;1][ρ;1]ᵀ for point masses: checks the sign conventions of J entries and r."""
    pts, ms = cloud
    params = point_cloud_params(pts, ms)
    rho1 = np.hstack([pts, np.ones((len(pts), 1))])
    direct = (ms[:, None, None] * rho1[:, :, None] * rho1[:, None, :]).sum(0)
    assert np.allclose(params.pseudo_inertia(), direct, atol=1e-12)
    assert params.is_physically_consistent()


@given(point_clouds())
@settings(max_examples=40, deadline=None)
def test_spatial_inertia_gives_kinetic_energy(cloud):
    pts, ms = cloud
    params = point_cloud_params(pts, ms)
    rng = np.random.default_rng(len(pts))
    omega, v = rng.normal(size=3), rng.normal(size=3)
    direct = 0.5 * sum(mi * np.sum((v + np.cross(omega, p)) ** 2) for mi, p in zip(ms, pts, strict=True))
    V = np.concatenate([omega, v])
    assert 0.5 * V @ params.spatial_inertia() @ V == pytest.approx(direct, rel=1e-12)


def test_parallel_axis_and_inertia_about_com():
    J_C = box_inertia_C(2.0, [0.1, 0.2, 0.3])
    r = np.array([0.3, -0.2, 0.15])
    p = InertialParameters.from_com_inertia(2.0, r, J_C)
    assert np.allclose(p.inertia_C, J_C)
    # J_B = J_C + m S(r) S(r)^T
    S = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    assert np.allclose(p.inertia_B, J_C + 2.0 * S @ S.T)


def test_attach_detach_roundtrip():
    body = PRESETS["paper"]
    payload = InertialParameters.from_com_inertia(2.0, [0.3, -0.2, 0.15], box_inertia_C(2.0, [0.1] * 3))
    comp = attach_payload(body, payload)
    assert comp.mass == pytest.approx(7.0)
    assert np.allclose(comp.com_B, (5.0 * body.com_B + 2.0 * payload.com_B) / 7.0)
    back = detach_payload(comp, payload)
    assert np.allclose(back.pi, body.pi, atol=1e-13)


def test_composition_equals_union_of_point_masses():
    rng = np.random.default_rng(3)
    a_pts, a_m = rng.normal(size=(5, 3)), rng.uniform(0.5, 1.0, 5)
    b_pts, b_m = rng.normal(size=(4, 3)) + 1.0, rng.uniform(0.5, 1.0, 4)
    comp = attach_payload(point_cloud_params(a_pts, a_m), point_cloud_params(b_pts, b_m))
    union = point_cloud_params(np.vstack([a_pts, b_pts]), np.concatenate([a_m, b_m]))
    assert np.allclose(comp.pi, union.pi, atol=1e-12)


def test_rotated_body_frame_transforms_pseudo_inertia():
    """Expressing the same body in rotated axes is P → T P Tᵀ: eigenvalues unchanged."""
    p = PRESETS["paper_i"]
    R = quat_to_rotation_matrix(quat_from_rotation_vector([0.3, -0.7, 1.1]))
    rotated = InertialParameters(p.mass, R @ p.com_B, R @ p.inertia_B @ R.T)
    assert np.allclose(np.linalg.eigvalsh(rotated.pseudo_inertia()), np.linalg.eigvalsh(p.pseudo_inertia()))


def test_inconsistent_parameters_detected_and_refused():
    # triangle inequality violated about the CoM: Jzz > Jxx + Jyy
    bad = InertialParameters(1.0, np.zeros(3), np.diag([0.1, 0.1, 0.3]))
    assert not bad.is_physically_consistent()
    assert bad.min_pseudo_inertia_eigenvalue() < 0
    with pytest.raises(ValueError, match="payload: not physically consistent"):
        attach_payload(PRESETS["paper"], bad)
    negative_mass = InertialParameters(-1.0, np.zeros(3), np.eye(3))
    assert not negative_mass.is_physically_consistent()
    body = PRESETS["paper"]
    heavy = InertialParameters.from_com_inertia(6.0, np.zeros(3), 0.1 * np.eye(3))
    with pytest.raises(ValueError, match="payload: mass"):
        detach_payload(body, heavy)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mass": np.nan, "com_B": np.zeros(3), "inertia_B": np.eye(3)}, "mass"),
        ({"mass": 1.0, "com_B": np.zeros(2), "inertia_B": np.eye(3)}, r"com_B: expected shape \(3,\)"),
        ({"mass": 1.0, "com_B": np.zeros(3), "inertia_B": np.eye(2)}, "inertia_B: expected shape"),
        ({"mass": 1.0, "com_B": np.zeros(3), "inertia_B": np.triu(np.ones((3, 3)))}, "symmetric"),
        ({"mass": 1.0, "com_B": [0, np.inf, 0], "inertia_B": np.eye(3)}, "com_B: contains non-finite"),
    ],
)
def test_validators_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        InertialParameters(**kwargs)


def test_coerce_accepts_mapping_vector6_and_pi():
    p = PRESETS["paper"]
    assert InertialParameters.coerce(p) is p
    m = {"mass": 5.0, "com_B": [0.05, 0.1, 0.05], "inertia_B": [1.5, 2.0, 3.0, 0.1, 0.2, 0.3]}
    assert InertialParameters.coerce(m) == p
    assert InertialParameters.coerce(p.pi) == p
    with pytest.raises(ValueError, match="robot: mapping is missing keys"):
        InertialParameters.coerce({"mass": 1.0})
    with pytest.raises(ValueError, match="robot: expected"):
        InertialParameters.coerce("astrobee")
    with pytest.raises(ValueError, match="pi: mass"):
        InertialParameters.from_pi(np.zeros(10))


def test_pseudo_inertia_shape_error():
    with pytest.raises(ValueError, match=r"pi: expected shape \(10,\)"):
        pseudo_inertia(np.zeros(9))
    with pytest.raises(ValueError, match="pi: contains non-finite"):
        pseudo_inertia([np.nan] + [1.0] * 9)


def test_pseudo_inertia_basis_is_the_linear_map_of_pseudo_inertia():
    E = pseudo_inertia_basis()
    assert E.shape == (10, 4, 4) and not np.any(np.signbit(E[E == 0.0]))
    rng = np.random.default_rng(3)
    for _ in range(20):
        pi = rng.standard_normal(10)
        P = pseudo_inertia(pi)
        np.testing.assert_allclose(np.tensordot(pi, E, axes=1), P, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(pseudo_inertia(pi, check=False), P)
        np.testing.assert_array_equal(pseudo_inertia(pi.tolist(), check=False), P)
        assert np.array_equal(P, P.T)


def lapack_cholesky_ok(P: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return True


@pytest.mark.parametrize("eps", [0.0, 1e-6, 1e-2])
def test_is_pd_pseudo_inertia_is_the_cholesky_test_of_p_minus_eps_i(eps):
    """Same verdict as LAPACK's Cholesky factorisation wherever λ_min(P − εI) is not within
    rounding of 0; strict (P = εI exactly is not positive definite); NaN is never consistent."""
    rng = np.random.default_rng(4)
    n_true = n_checked = 0
    for i in range(4000):
        pi = rng.normal(0.0, 1.0, 10) * rng.choice([1.0, 0.01, 100.0])
        if i % 2:
            pi[:3] = np.abs(pi[:3]) * 5.0
            pi[9] = abs(pi[9]) * 10.0
        P = pseudo_inertia(pi) - eps * np.eye(4)
        lam = np.linalg.eigvalsh(P)
        if abs(lam[0]) <= 1e-12 * max(1.0, abs(lam[-1])):
            continue  # on the boundary: both verdicts are right
        expected = lapack_cholesky_ok(P)
        assert is_pd_pseudo_inertia(pi.tolist(), eps) is expected
        assert is_pd_pseudo_inertia(pi, eps) == expected  # any sequence of 10 numbers (np.bool_)
        n_true += expected
        n_checked += 1
    assert 100 < n_true < n_checked - 100  # both outcomes exercised
    identity = [2.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # P(π) = I
    assert is_pd_pseudo_inertia(identity, 0.999) and not is_pd_pseudo_inertia(identity, 1.0)
    bad = PRESETS["paper"].pi.tolist()
    assert is_pd_pseudo_inertia(bad, eps)
    bad[4] = float("nan")
    assert not is_pd_pseudo_inertia(bad, eps)


def test_is_physically_consistent_uses_the_margin():
    thin = InertialParameters.from_com_inertia(1.0, np.zeros(3), np.diag([1e-7, 1.0, 1.0]))
    assert 0.0 < thin.min_pseudo_inertia_eigenvalue() < 1e-6
    assert thin.min_pseudo_inertia_eigenvalue() == pseudo_inertia_lambda_min(thin.pi)
    assert pseudo_inertia_lambda_min([2.0, 2.0, 2.0, 0, 0, 0, 0, 0, 0, 1.0]) == pytest.approx(1.0, abs=1e-15)
    with pytest.raises(ValueError, match="pi"):
        pseudo_inertia_lambda_min(np.zeros(3))
    assert thin.is_physically_consistent() and not thin.is_physically_consistent(1e-6)


def test_group_errors():
    p = PRESETS["paper"]
    q = InertialParameters(5.5, p.com_B * 1.1, p.inertia_B * 1.2)
    e = group_errors(q, p)
    assert e["mass"] == pytest.approx(0.1)
    assert e["com"] == pytest.approx(0.1)
    assert e["inertia"] == pytest.approx(0.2)
    # r = 0: absolute CoM error in metres
    z = PRESETS["paper_iii"]
    e0 = group_errors(InertialParameters(z.mass, [0.003, 0.004, 0.0], z.inertia_B), z)
    assert e0["com"] == pytest.approx(0.005)
    assert all(v.is_physically_consistent() for v in PRESETS.values())
