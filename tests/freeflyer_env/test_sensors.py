"""Sensor, actuator and disturbance models: defaults off, statistics, saturation, validation."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive.dualquat import (
    quat_conjugate,
    quat_from_rotation_vector,
    quat_multiply,
    quat_to_rotation_vector,
)
from freeflyer_env.sensors import (
    ActuatorModel,
    ProcessDisturbance,
    SensorNoise,
    actuate,
    measure_pose,
    measure_twist,
    perturb_attitude,
    sample_disturbance,
    saturate_wrench,
)

N = 8000  # samples for the statistics below; rel. std of a sample std ≈ 1/sqrt(2N) = 0.8 %


def _rng_untouched(rng: np.random.Generator, seed: int) -> bool:
    return rng.bit_generator.state == np.random.default_rng(seed).bit_generator.state


def test_everything_off_by_default_and_draws_nothing():
    rng = np.random.default_rng(3)
    p, q = np.array([1.0, 2.0, 3.0]), quat_from_rotation_vector([0.1, -0.2, 0.3])
    p_m, q_m = measure_pose(p, q, SensorNoise(), rng)
    assert np.array_equal(p_m, p) and np.array_equal(q_m, q)
    V = np.arange(6.0)
    assert np.array_equal(measure_twist(V, SensorNoise(), rng), V)
    W = np.array([0.5, -0.5, 1.0, 1.0, -2.0, 0.0])
    assert np.array_equal(actuate(W, ActuatorModel(), rng), W)
    assert sample_disturbance(ProcessDisturbance(), rng) is None
    assert _rng_untouched(rng, 3)
    # returned copies, not views of the inputs
    p_m[0] = 99.0
    assert p[0] == 1.0


def test_position_noise_statistics():
    rng = np.random.default_rng(0)
    noise = SensorNoise(position_std=0.01)
    p = np.array([1.0, -1.0, 0.5])
    q = np.array([1.0, 0.0, 0.0, 0.0])
    errs = np.array([measure_pose(p, q, noise, rng)[0] - p for _ in range(N)])
    np.testing.assert_allclose(errs.std(axis=0), 0.01, rtol=0.03)
    np.testing.assert_allclose(errs.mean(axis=0), 0.0, atol=4 * 0.01 / np.sqrt(N))


def test_attitude_noise_is_a_small_body_rotation_of_the_given_std():
    rng = np.random.default_rng(1)
    sigma = np.deg2rad(0.5)
    noise = SensorNoise(attitude_std=sigma)
    q = quat_from_rotation_vector([0.4, -1.0, 2.0])
    p = np.zeros(3)
    errs = []
    for _ in range(N):
        _, q_m = measure_pose(p, q, noise, rng)
        assert abs(np.linalg.norm(q_m) - 1.0) < 1e-14
        errs.append(quat_to_rotation_vector(quat_multiply(quat_conjugate(q), q_m)))  # body-frame error
    errs = np.array(errs)
    np.testing.assert_allclose(errs.std(axis=0), sigma, rtol=0.03)
    np.testing.assert_allclose(errs.mean(axis=0), 0.0, atol=4 * sigma / np.sqrt(N))


def test_perturb_attitude_applies_the_rotation_in_body_axes():
    q = quat_from_rotation_vector([0.0, 0.0, np.pi / 2])  # yaw 90°
    q_m = perturb_attitude(q, [0.1, 0.0, 0.0])  # small roll about the *body* x axis
    expected = quat_multiply(q, quat_from_rotation_vector([0.1, 0.0, 0.0]))
    np.testing.assert_allclose(q_m, expected, atol=1e-15)


def test_twist_noise_statistics():
    rng = np.random.default_rng(2)
    noise = SensorNoise(angular_velocity_std=0.002, linear_velocity_std=0.005)
    V = np.array([0.1, 0.2, -0.3, 0.0, 1.0, 0.0])
    errs = np.array([measure_twist(V, noise, rng) - V for _ in range(N)])
    np.testing.assert_allclose(errs.std(axis=0), [0.002] * 3 + [0.005] * 3, rtol=0.03)


def test_actuation_noise_statistics_per_axis():
    rng = np.random.default_rng(4)
    act = ActuatorModel(
        torque_limit=10.0, force_limit=10.0, torque_noise_std=[0.01, 0.02, 0.03], force_noise_std=0.05
    )
    W = np.array([0.5, -0.5, 1.0, 1.0, -2.0, 0.0])
    errs = np.array([actuate(W, act, rng) - W for _ in range(N)])
    np.testing.assert_allclose(errs.std(axis=0), [0.01, 0.02, 0.03, 0.05, 0.05, 0.05], rtol=0.03)
    np.testing.assert_allclose(errs.mean(axis=0), 0.0, atol=4 * 0.05 / np.sqrt(N))


def test_saturation_per_axis():
    limits = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    W = np.array([5.0, -5.0, 1.0, -4.5, 5.0, -100.0])
    np.testing.assert_array_equal(saturate_wrench(W, limits), [1.0, -2.0, 1.0, -4.0, 5.0, -6.0])


def test_noisy_wrench_never_exceeds_the_limits():
    rng = np.random.default_rng(5)
    act = ActuatorModel(
        torque_limit=[1.0, 2.0, 3.0], force_limit=[4.0, 5.0, 6.0], torque_noise_std=0.5, force_noise_std=0.5
    )
    W = act.limits.copy()  # commanding the limit: noise pushes half of the draws beyond it
    applied = np.array([actuate(W, act, rng) for _ in range(2000)])
    assert np.all(np.abs(applied) <= act.limits)
    assert np.mean(applied == act.limits) == pytest.approx(0.5, abs=0.05)


def test_disturbance_statistics():
    rng = np.random.default_rng(6)
    d = ProcessDisturbance(angular_accel_std=4.47e-5, linear_accel_std=[1e-4, 2e-4, 3e-4])
    draws = np.array([sample_disturbance(d, rng) for _ in range(N)])
    np.testing.assert_allclose(draws.std(axis=0), [4.47e-5] * 3 + [1e-4, 2e-4, 3e-4], rtol=0.03)


def test_same_seed_same_draws():
    noise = SensorNoise(position_std=0.1, attitude_std=0.1)
    a = measure_pose(np.zeros(3), [1.0, 0, 0, 0], noise, np.random.default_rng(9))
    b = measure_pose(np.zeros(3), [1.0, 0, 0, 0], noise, np.random.default_rng(9))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: SensorNoise(position_std=-1.0), "position_std"),
        (lambda: SensorNoise(attitude_std=float("nan")), "attitude_std"),
        (lambda: ActuatorModel(torque_limit=0.0), "torque_limit"),
        (lambda: ActuatorModel(force_limit=[1.0, 2.0]), "force_limit"),
        (lambda: ActuatorModel(force_noise_std=-0.1), "force_noise_std"),
        (lambda: ActuatorModel(torque_noise_std="loud"), "torque_noise_std"),
        (lambda: ProcessDisturbance(linear_accel_std=float("inf")), "linear_accel_std"),
    ],
)
def test_validation_names_the_field(factory, field):
    with pytest.raises(ValueError, match=field):
        factory()
