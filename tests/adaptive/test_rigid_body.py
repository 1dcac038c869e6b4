"""Newton–Euler about B: the regressor identity Y(ω, v, ω̇, v̇) π = M V̇ + bias, against the simulator's
state_derivative and against a point mass worked out by hand."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from adaptive.dualquat import quat_from_rotation_vector, quat_to_rotation_matrix
from adaptive.inertia import InertialParameters, box_inertia_C
from adaptive.rigid_body import G_matrix, newton_euler_bias, newton_euler_regressor, newton_euler_wrench
from freeflyer_env.dynamics import initial_state, state_derivative


@st.composite
def consistent_params(draw) -> InertialParameters:
    """A solid box of random size and mass, rotated, with its centre offset from B: always
    physically consistent, with products of inertia and a CoM offset."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    mass = rng.uniform(0.2, 20.0)
    J_box = box_inertia_C(mass, rng.uniform(0.05, 1.0, size=3))
    Rot = quat_to_rotation_matrix(quat_from_rotation_vector(rng.normal(size=3)))
    params = InertialParameters.from_com_inertia(mass, rng.normal(scale=0.2, size=3), Rot @ J_box @ Rot.T)
    assert params.is_physically_consistent()
    return params


vectors3 = st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3).map(np.array)


@settings(max_examples=60, deadline=None)
@given(consistent_params(), vectors3, vectors3, vectors3, vectors3)
def test_regressor_times_pi_equals_newton_euler_wrench(params, omega, v, omega_dot, v_dot):
    Y = newton_euler_regressor(omega, v, omega_dot, v_dot)
    W = newton_euler_wrench(params, np.r_[omega, v], np.r_[omega_dot, v_dot])
    scale = 1.0 + np.abs(Y).max() * np.abs(params.pi).max()
    np.testing.assert_allclose(Y @ params.pi, W, rtol=0, atol=1e-12 * scale)


@settings(max_examples=40, deadline=None)
@given(consistent_params(), vectors3, vectors3, st.lists(st.floats(-10.0, 10.0), min_size=6, max_size=6))
def test_wrench_and_regressor_reproduce_the_simulators_acceleration(params, omega, v, wrench):
    """state_derivative solves M V̇ = W − bias; the inverse dynamics of that V̇ must give back W."""
    W = np.array(wrench)
    x = initial_state(q_IB=(0.9, 0.1, -0.2, 0.3), p_I=(1.0, -2.0, 0.5), omega_B=omega, v_B=v)
    V_dot = state_derivative(x, params, W)[7:13]
    scale = 1.0 + np.abs(W).max() + np.abs(newton_euler_bias(params, x[7:13])).max()
    np.testing.assert_allclose(newton_euler_wrench(params, x[7:13], V_dot), W, rtol=0, atol=1e-9 * scale)
    Y = newton_euler_regressor(omega, v, V_dot[:3], V_dot[3:])
    np.testing.assert_allclose(Y @ params.pi, W, rtol=0, atol=1e-9 * scale)


def test_point_mass_on_a_rigid_arm_by_hand():
    """A point mass m at r = (a, 0, 0), B spinning at Ω about z with angular acceleration α and B
    accelerating at b along z (v = 0): the mass's acceleration is (−Ω² a, α a, b), so
    F = m (−Ω² a, α a, b) and the torque about B is r × F = (0, −m a b, m a² α)."""
    m, a, Omega, alpha, b = 2.0, 0.3, 1.7, -0.4, 0.9
    params = InertialParameters(m, np.array([a, 0.0, 0.0]), m * np.diag([0.0, a * a, a * a]))
    omega, v, omega_dot, v_dot = (
        np.array([0, 0, Omega]),
        np.zeros(3),
        np.array([0, 0, alpha]),
        np.array([0, 0, b]),
    )
    expected = np.array([0.0, -m * a * b, m * a * a * alpha, -m * Omega**2 * a, m * alpha * a, m * b])
    np.testing.assert_allclose(
        newton_euler_wrench(params, np.r_[omega, v], np.r_[omega_dot, v_dot]), expected, atol=1e-14
    )
    np.testing.assert_allclose(
        newton_euler_regressor(omega, v, omega_dot, v_dot) @ params.pi, expected, atol=1e-14
    )


def test_G_matrix_multiplies_the_inertia_vector():
    rng = np.random.default_rng(3)
    j6 = rng.normal(size=6)
    J = np.array([[j6[0], j6[3], j6[4]], [j6[3], j6[1], j6[5]], [j6[4], j6[5], j6[2]]])
    phi = rng.normal(size=3)
    np.testing.assert_allclose(G_matrix(phi) @ j6, J @ phi, atol=1e-14)
