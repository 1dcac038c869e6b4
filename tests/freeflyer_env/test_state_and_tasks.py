"""freeflyer_env.state (the simulator's layout, one place) and freeflyer_env.tasks (the envs' pure cores)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adaptive.dualquat import quat_from_rotation_vector, rotation_angle_between
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state, simulate
from freeflyer_env.state import (
    IDX_OMEGA,
    IDX_P,
    IDX_Q,
    IDX_V,
    log_from_states,
    pose_from_state,
    state_from_pose_twist,
    twist_from_state,
)
from freeflyer_env.tasks import (
    attitude_angle,
    clip_action,
    docking_outcome,
    is_captured,
    is_lost,
    require_finite,
)
from freeflyer_env.validation import finite_range


def test_pose_and_twist_round_trip_through_the_state():
    q = quat_from_rotation_vector([0.1, -0.2, 0.3])
    x = initial_state(q, [1.0, 2.0, 3.0], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9])
    pose, twist = pose_from_state(x), twist_from_state(x)
    np.testing.assert_array_equal(pose, [1.0, 2.0, 3.0, *x[IDX_Q]])
    np.testing.assert_array_equal(twist, [0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
    np.testing.assert_array_equal(state_from_pose_twist(pose, twist), x)
    np.testing.assert_array_equal(x[IDX_P], pose[:3])
    np.testing.assert_array_equal(np.concatenate([x[IDX_OMEGA], x[IDX_V]]), twist)
    batch = np.stack([x, 2 * x])
    back = state_from_pose_twist(pose_from_state(batch), twist_from_state(batch))
    np.testing.assert_array_equal(back, batch)


def test_log_from_states_pairs_state_k_with_wrench_k_and_matches_the_compat_name():
    h = 0.05
    W = paper_excitation(40, h)
    X = simulate(initial_state(), PAPER_MAIN, W, h)
    log = log_from_states(X, W, h, t0=1.0)
    poses = pose_from_state(X[:40])
    np.testing.assert_array_equal(log.poses[:, :3], poses[:, :3])
    np.testing.assert_allclose(log.poses[:, 3:], poses[:, 3:], rtol=0, atol=1e-15)  # renormalised
    np.testing.assert_array_equal(log.twists, twist_from_state(X[:40]))
    np.testing.assert_array_equal(log.t, 1.0 + h * np.arange(40))
    assert log_from_states(X, W, h, with_twist=False).twists is None
    with pytest.raises(ValueError, match="states"):
        log_from_states(X[:, :7], W, h)
    with pytest.raises(ValueError, match="wrenches_B"):
        log_from_states(X, W[:-1], h)


def test_attitude_angle_matches_the_quaternion_formula():
    rng = np.random.default_rng(3)
    for _ in range(20):
        qa, qb = (quat_from_rotation_vector(rng.uniform(-2, 2, 3)) for _ in range(2))
        angle = attitude_angle(float(qa @ qb))
        assert angle == pytest.approx(float(rotation_angle_between(qa, qb)), abs=1e-7)
        assert attitude_angle(float(qa @ -qb)) == angle  # q and -q: the same rotation
    assert attitude_angle(1.0 + 1e-15) == 0.0


def test_require_finite_and_is_lost():
    s = np.arange(13.0)
    require_finite(float(s @ s), s, 1.0)
    s[5] = math.nan
    with pytest.raises(RuntimeError, match=r"non-finite at t = 1\.5 s"):
        require_finite(float(s @ s), s, 1.5)
    assert not is_lost(1.0, 1.0, 4.0, 4.0)
    assert is_lost(5.0, 1.0, 4.0, 4.0) and is_lost(1.0, 5.0, 4.0, 4.0)
    assert not is_lost(1e300, 1e300, math.inf, math.inf)


def test_clip_action():
    scale = np.array([2.0, 2, 2, 3, 3, 3])
    a, w = clip_action([0.5, -2.0, 0, 0, 1.5, 0], scale)
    np.testing.assert_array_equal(a, [0.5, -1.0, 0, 0, 1.0, 0])
    np.testing.assert_array_equal(w, a * scale)
    for bad in ([0.0] * 5, [math.nan] * 6, "abc"):
        with pytest.raises(ValueError, match="action"):
            clip_action(bad, scale)


def test_capture_needs_close_and_slow():
    pickup = np.array([1.0, 0.0, 0.0])
    x = initial_state(p_I=[1.03, 0.0, 0.0])
    assert is_captured(x, pickup, 0.05, 0.02, 0.1)
    assert not is_captured(initial_state(p_I=[1.06, 0.0, 0.0]), pickup, 0.05, 0.02, 0.1)
    assert not is_captured(initial_state(p_I=[1.0, 0, 0], v_B=[0.03, 0, 0]), pickup, 0.05, 0.02, 0.1)
    assert not is_captured(initial_state(p_I=[1.0, 0, 0], omega_B=[0, 0.2, 0]), pickup, 0.05, 0.02, 0.1)


@pytest.mark.parametrize(
    ("kwargs", "outcome"),
    [
        ({}, "docked"),
        ({"holding": False}, ""),
        ({"holding": False, "speed": 0.06}, "collision"),
        ({"position_error": 0.5, "axial": -0.03}, "collision"),
        ({"position_error": 6.0, "axial": 6.0}, "left_workspace"),
        ({"position_error": 1.0, "axial": 1.0, "omega_sq": 101.0}, "tumbling"),
        ({"position_error": 1.0, "axial": 1.0}, ""),
    ],
)
def test_docking_outcome(kwargs, outcome):
    args = dict(
        holding=True, position_error=0.005, attitude_error=0.01, speed=0.01, axial=0.005, omega_sq=0.0,
        dock_position_tolerance=0.01, dock_attitude_tolerance=math.radians(1.0), max_dock_speed=0.02,
        contact_radius=0.02, collision_speed=0.05, workspace_radius=5.0, max_omega_sq=100.0,
    )  # fmt: skip
    assert docking_outcome(**{**args, **kwargs}) == outcome


def test_finite_range():
    assert finite_range((0.0, 1.0), "r") == (0.0, 1.0)
    assert finite_range([0.2, 0.2], "r", positive=True) == (0.2, 0.2)
    assert finite_range((0.1, 1.0), "r", upper=1.0) == (0.1, 1.0)
    bad_cases = [((0.0, 1.0), {"positive": True}), ((2.0, 1.0), {}), ((-1.0, 1.0), {}), ((0.0, math.inf), {}),
                 ((0.1, 1.5), {"upper": 1.0}), ((1.0,), {}), ("ab", {}), (3.0, {})]  # fmt: skip
    for bad, kw in bad_cases:
        with pytest.raises(ValueError, match=r"^r: expected"):
            finite_range(bad, "r", **kw)
