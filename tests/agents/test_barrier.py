"""The box barrier (agents/barrier.py, docs/sweeps.md#the-box-barrier): zero in the interior,
braking derived from the limits when the stopping distance reaches the wall, the batched map equal
to the single one, and the design through it staying in the box."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents import evaluate
from agents.barrier import (
    BarrierConstants,
    batch_box_barrier_action,
    box_barrier_action,
    stopping_distance,
)
from agents.residual import ResidualExcitationWrapper, information_gain_term, residual_cost_term
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

#: Seeds no evaluation or selection uses (training 0…, selection 3,000,000, claims 1M and 2M).
TEST_SEED_BASE = 4_100_000


def constants(**over) -> BarrierConstants:
    base = dict(
        reference_p_I=np.zeros(3), half_width=1.0, limits=np.array([2.0, 2, 2, 3, 3, 3]),
        brake_accel=0.2, push_accel=1.0, dt=0.05, inertia=0.5, spin_threshold=2.0,
        com_B=np.zeros(3), com_uncertainty=0.0,
    )  # fmt: skip
    base.update(over)
    return BarrierConstants(**base)


def obs_at(p, v_B, w=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    return np.concatenate([p, q, w, v_B, np.zeros(22)])


def test_stopping_distance_formula():
    d = stopping_distance(np.array([0.0, -0.3]), 0.2, 1.0, 0.05)
    assert d[0] == pytest.approx(0.05**2 / 0.4 + 0.5 * 0.05**2)
    assert d[1] == pytest.approx(0.35**2 / 0.4 + 0.3 * 0.05 + 0.5 * 0.05**2)


def test_zero_in_the_interior_and_braking_near_the_wall():
    c = constants()
    a = np.array([0.3, -0.2, 0.1, 0.9, -0.5, 0.7])
    assert np.array_equal(box_barrier_action(a, obs_at([0.2, -0.3, 0.0], [0.1, 0.1, -0.1]), c), a)
    # moving at 0.3 m/s towards x = +1 with 0.1 m left (stopping distance ≈ 0.32 m): full brake on x
    out = box_barrier_action(a, obs_at([0.9, 0.0, 0.0], [0.3, 0.0, 0.0]), c)
    cap = 3.0 / math.sqrt(3.0)
    assert out[3] * 3.0 == pytest.approx(-cap)
    assert np.array_equal(out[:3], a[:3])
    assert abs(out[4] * 3.0) <= cap + 1e-12 and abs(out[5] * 3.0) <= cap + 1e-12
    # the same state moving away from the wall: untouched
    assert np.array_equal(box_barrier_action(a, obs_at([0.9, 0.0, 0.0], [-0.3, 0.0, 0.0]), c), a)
    # outside at rest: pushed back in
    out = box_barrier_action(a, obs_at([0.0, -1.1, 0.0], [0.0, 0.0, 0.0]), c)
    assert out[4] * 3.0 == pytest.approx(cap)
    # spinning above the threshold: the torque opposes the spin; below it the torque is untouched
    out = box_barrier_action(a, obs_at([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], w=[0.0, 0.0, 3.0]), c)
    assert out[2] == pytest.approx((0.1 * 2.0 - 0.5 * 1.0) / 2.0)


def test_barrier_brakes_in_the_inertial_frame_whatever_the_attitude():
    c = constants()
    q = np.array([math.cos(0.6), 0.0, 0.0, math.sin(0.6)])  # 1.2 rad about z
    from adaptive.dualquat import quat_to_rotation_matrix

    R = quat_to_rotation_matrix(q)
    v_B = R.T @ np.array([0.3, 0.0, 0.0])
    out = box_barrier_action(np.zeros(6), obs_at([0.9, 0.0, 0.0], v_B, q=q), c)
    f_I = R @ (out[3:] * 3.0)
    assert f_I == pytest.approx([-3.0 / math.sqrt(3.0), 0.0, 0.0], abs=1e-12)
    assert np.all(np.abs(out) <= 1.0)


def test_barrier_reasons_on_the_centre_of_mass():
    """B at rest in the interior but circling a CoM 0.2 m away at 1.5 rad/s: the barrier works
    on the CoM estimate p_B + R r₀ and its velocity R(v_B + ω × r₀), in the box shrunk by
    |r₀| + 2δ, with the speed raised by |ω| δ."""
    c = constants(com_B=np.array([0.2, 0.0, 0.0]), com_uncertainty=0.05)
    a = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    # C at x = 0.4 (B at 0.2), not turning: shrunk half-width 1 − 0.2 − 2·0.05 = 0.7: untouched
    assert np.array_equal(box_barrier_action(a, obs_at([0.2, 0.0, 0.0], [0.0, 0.0, 0.0]), c), a)
    # spinning at 1.5 rad/s: speed error |ω| δ = 0.075 m/s, stopping distance 0.044 m; C at
    # x = 0.62 (room 0.08 m to the shrunk wall at 0.7): untouched; at 0.67 (room 0.03 m): brakes
    # (C moves at ω × r₀ = (0, 0, −0.3) m/s: z is far from its walls)
    assert stopping_distance(0.075, 0.2, 1.0, 0.05) == pytest.approx(0.044, abs=1e-3)
    spin = obs_at([0.42, 0.0, 0.0], [0.0, 0.0, 0.0], w=[0.0, 1.5, 0.0])
    assert np.array_equal(box_barrier_action(a, spin, c), a)
    spin = obs_at([0.47, 0.0, 0.0], [0.0, 0.0, 0.0], w=[0.0, 1.5, 0.0])
    out = box_barrier_action(a, spin, c)
    assert out[3] * 3.0 == pytest.approx(-3.0 / math.sqrt(3.0))
    # the same B position without the CoM offset: untouched (0.47 m is far from the 1 m wall)
    assert np.array_equal(box_barrier_action(a, spin, constants()), a)


def test_batched_barrier_equals_the_single_map():
    rng = np.random.default_rng(1)
    n = 40
    a = rng.uniform(-1, 1, (n, 6))
    obs = np.zeros((n, 35))
    obs[:, :3] = rng.uniform(-1.2, 1.2, (n, 3))
    q = rng.standard_normal((n, 4))
    obs[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    obs[:, 7:10] = rng.uniform(-2.5, 2.5, (n, 3))
    obs[:, 10:13] = rng.uniform(-0.4, 0.4, (n, 3))
    ref = rng.uniform(-0.1, 0.1, (n, 3))
    lim = np.tile([2.0, 2, 2, 3, 3, 3], (n, 1))
    brake, push, inertia = rng.uniform(0.1, 0.5, n), rng.uniform(0.5, 2, n), rng.uniform(0.05, 3, n)
    com = rng.uniform(-0.15, 0.15, (n, 3))
    got = batch_box_barrier_action(a, obs, ref, 1.0, lim, brake, push, 0.05, inertia, 2.0, com, 0.05)
    want = np.array([
        box_barrier_action(a[i], obs[i], constants(
            reference_p_I=ref[i], brake_accel=brake[i], push_accel=push[i], inertia=inertia[i],
            com_B=com[i], com_uncertainty=0.05))
        for i in range(n)
    ])  # fmt: skip
    changed = np.any(want != a, axis=1)
    assert 0 < changed.sum() < n  # some rows braked, some untouched
    assert np.allclose(got, want, rtol=1e-13, atol=1e-13)
    assert np.array_equal(got[~changed], a[~changed])


def test_constants_from_the_env_and_bad_input():
    env = FreeFlyerExcitationEnv(robots="paper")
    env.reset(seed=0)
    c = BarrierConstants.from_env(env)
    m = env.nominal.mass
    assert c.brake_accel == pytest.approx(3.0 / (math.sqrt(3.0) * m * 1.25))
    assert c.push_accel == pytest.approx(math.sqrt(3.0) * 3.0 / (m * 0.8))
    assert c.dt == env.control_dt and c.half_width == env.workspace_half_width
    assert np.array_equal(c.com_B, env.nominal.com_B) and c.com_uncertainty == env.com_offset_m
    with pytest.raises(ValueError, match="action, obs"):
        box_barrier_action(np.zeros(5), np.zeros(35), c)
    with pytest.raises(ValueError, match="residual_cost"):
        ResidualExcitationWrapper(FreeFlyerExcitationEnv(), residual_cost=-1.0)
    assert residual_cost_term(np.array([2.0, 0, 0, 0, 0, -1.0]), 0.3) == pytest.approx(-0.1)
    with pytest.raises(ValueError, match="information_weight"):
        ResidualExcitationWrapper(FreeFlyerExcitationEnv(), information_weight=float("nan"))


def test_information_reward_sums_to_the_final_log_det():
    """The dense information reward telescopes: over an episode it is w · log10 det(I + S RᵀR S)
    at the end minus at the start, read from the env's eigenvalue entries."""
    env = ResidualExcitationWrapper(
        FreeFlyerExcitationEnv(robots="paper", duration=3.0), information_weight=0.2
    )
    obs, _ = env.reset(seed=TEST_SEED_BASE)
    first, total, done = obs[14:24].copy(), 0.0, False
    while not done:
        obs, _, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
        total += info["reward_information"]
        done = term or trunc
    want = 0.2 * 10.0 * (obs[14:24].sum() - first.sum())
    assert want > 1.0 and total == pytest.approx(want, rel=1e-12)
    assert information_gain_term(np.zeros(35), np.full(35, 0.1), 1.0) == pytest.approx(10.0)


def test_zero_residual_with_the_barrier_is_the_barrier_baseline():
    """The wrapper with a zero residual and the barrier runs the episode of the non-learned
    'information-optimal multisine + box barrier' strategy, step for step."""
    strat = evaluate.info_optimal_barrier_strategy()
    env = FreeFlyerExcitationEnv(robots="astrobee")
    wrapped = ResidualExcitationWrapper(FreeFlyerExcitationEnv(robots="astrobee"), box_barrier=True)
    obs, _ = env.reset(seed=TEST_SEED_BASE)
    wrapped.reset(seed=TEST_SEED_BASE)
    act = strat(env, TEST_SEED_BASE)
    t = 0.0
    for _ in range(120):
        obs, _, _, _, info = env.step(act(obs, t))
        t = info["time"]
        _, _, _, _, winfo = wrapped.step(np.zeros(6, dtype=np.float32))
        assert np.array_equal(winfo["pose_I"], info["pose_I"])


def test_the_design_through_the_barrier_stays_in_the_box():
    """One robot of each preset: the design alone leaves the box on some, through the barrier on
    none (and it is never lost)."""
    strategies = {
        "design": evaluate.info_optimal_strategy(),
        "barrier": evaluate.info_optimal_barrier_strategy(),
    }
    episodes = evaluate.held_out_episodes(robots_per_preset=1, seed_base=TEST_SEED_BASE)
    results = evaluate.run_episodes(strategies, episodes)
    assert all(r["steps_outside"] == 0 and not r["terminated"] for r in results["barrier"])
