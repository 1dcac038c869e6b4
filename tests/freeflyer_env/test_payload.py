"""Payload events: composition, momentum-conserving grasp/release, schedules."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive.dualquat import quat_from_rotation_vector, quat_to_rotation_matrix
from adaptive.inertia import InertialParameters
from adaptive.robots import ASTROBEE, PAPER_MAIN
from freeflyer_env.payload import (
    Payload,
    PayloadEvent,
    RandomPayloads,
    coerce_payload_spec,
    event_step_index,
    grasp,
    grasp_twist_B,
    release,
    release_twist_B,
    resolve_schedule,
)


def momentum_I(params: InertialParameters, q_IB, p_I, twist_B) -> np.ndarray:
    """[H_O; P] of a rigid body, computed from first principles (independent of the code under test):
    P = m R (v + ω×r), H_O = (p + R r) × P + R J_C ω."""
    R = quat_to_rotation_matrix(q_IB)
    omega, v = np.asarray(twist_B[:3]), np.asarray(twist_B[3:])
    r = params.com_B
    P = params.mass * R @ (v + np.cross(omega, r))
    H = np.cross(p_I + R @ r, P) + R @ params.inertia_C @ omega
    return np.concatenate([H, P])


def free_payload_momentum_I(payload: Payload, q_IB, p_I, velocity_I, angular_velocity_I) -> np.ndarray:
    """[H_O; P] of a free payload whose CoM is at p_I + R com_B."""
    R = quat_to_rotation_matrix(q_IB)
    P = payload.mass * np.asarray(velocity_I)
    J_I = R @ payload.inertia_C @ R.T
    H = np.cross(p_I + R @ payload.com_B, P) + J_I @ np.asarray(angular_velocity_I)
    return np.concatenate([H, P])


def random_case(rng: np.random.Generator):
    q = quat_from_rotation_vector(rng.uniform(-2, 2, 3))
    p = rng.uniform(-3, 3, 3)
    twist = rng.uniform(-1, 1, 6)
    payload = Payload.box(
        rng.uniform(0.3, 4.0),
        rng.uniform(0.05, 0.5, 3),
        rng.uniform(-0.6, 0.6, 3),
        velocity_I=rng.uniform(-0.5, 0.5, 3),
        angular_velocity_I=rng.uniform(-0.5, 0.5, 3),
    )
    return q, p, twist, payload


def test_momentum_reference_matches_spatial_inertia():
    """The test's first-principles momentum equals M V mapped to I (checks the helper itself)."""
    rng = np.random.default_rng(0)
    q, p, twist, _ = random_case(rng)
    h_B = PAPER_MAIN.spatial_inertia() @ twist
    R = quat_to_rotation_matrix(q)
    expected = np.concatenate([R @ h_B[:3] + np.cross(p, R @ h_B[3:]), R @ h_B[3:]])
    np.testing.assert_allclose(momentum_I(PAPER_MAIN, q, p, twist), expected, rtol=0, atol=1e-13)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("robot", [PAPER_MAIN, ASTROBEE])
def test_grasp_conserves_linear_and_angular_momentum(seed, robot):
    rng = np.random.default_rng(seed)
    q, p, twist, payload = random_case(rng)
    before = momentum_I(robot, q, p, twist) + free_payload_momentum_I(
        payload, q, p, payload.velocity_I, payload.angular_velocity_I
    )
    composite, twist_after = grasp_twist_B(robot, twist, q, payload)
    after = momentum_I(composite, q, p, twist_after)
    scale = np.abs(before).max()
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-12 * scale)
    # the twist really jumps (the payload moves differently from its attachment point)
    assert np.abs(twist_after - twist).max() > 1e-3


def test_grasp_of_payload_comoving_with_its_attachment_leaves_twist_unchanged():
    rng = np.random.default_rng(1)
    q, _p, twist, payload = random_case(rng)
    R = quat_to_rotation_matrix(q)
    omega, v = twist[:3], twist[3:]
    comoving = Payload(
        payload.mass,
        payload.com_B,
        payload.inertia_C,
        payload.size,
        velocity_I=R @ (v + np.cross(omega, payload.com_B)),
        angular_velocity_I=R @ omega,
    )
    _, twist_after = grasp_twist_B(PAPER_MAIN, twist, q, comoving)
    np.testing.assert_allclose(twist_after, twist, rtol=0, atol=1e-12)


def test_grasp_composes_by_parallel_axis():
    payload = Payload.box(2.0, [0.2, 0.3, 0.4], [0.5, -0.2, 0.1])
    composite, _ = grasp_twist_B(PAPER_MAIN, np.zeros(6), [1.0, 0, 0, 0], payload)
    m = PAPER_MAIN.mass + 2.0
    assert composite.mass == pytest.approx(m, rel=1e-15)
    np.testing.assert_allclose(
        composite.com_B, (PAPER_MAIN.mass * PAPER_MAIN.com_B + 2.0 * payload.com_B) / m, atol=1e-15
    )
    c = payload.com_B
    J_P_B = payload.inertia_C + 2.0 * (c @ c * np.eye(3) - np.outer(c, c))
    np.testing.assert_allclose(composite.inertia_B, PAPER_MAIN.inertia_B + J_P_B, atol=1e-14)
    assert composite.is_physically_consistent()


@pytest.mark.parametrize("seed", range(6))
def test_release_with_separation_velocity_conserves_momentum(seed):
    rng = np.random.default_rng(100 + seed)
    q, p, twist, payload = random_case(rng)
    composite, _ = grasp_twist_B(ASTROBEE, np.zeros(6), q, payload)
    sep_v, sep_w = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3)
    before = momentum_I(composite, q, p, twist)
    robot, twist_after, v_P_B, w_P_B = release_twist_B(composite, twist, payload, sep_v, sep_w)
    # the payload's motion after release, from its definition (independent of the return values)
    omega, v = twist[:3], twist[3:]
    np.testing.assert_allclose(v_P_B, v + np.cross(omega, payload.com_B) + sep_v, atol=1e-15)
    np.testing.assert_allclose(w_P_B, omega + sep_w, atol=1e-15)
    R = quat_to_rotation_matrix(q)
    after = momentum_I(robot, q, p, twist_after) + free_payload_momentum_I(
        payload, q, p, R @ v_P_B, R @ w_P_B
    )
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-12 * np.abs(before).max())
    assert robot.mass == pytest.approx(ASTROBEE.mass, rel=1e-14)


def test_release_with_zero_relative_velocity_leaves_twist_unchanged():
    rng = np.random.default_rng(7)
    q, p, twist, payload = random_case(rng)
    composite, _ = grasp_twist_B(PAPER_MAIN, twist, q, payload)
    robot, twist_after, _, _ = release_twist_B(composite, twist, payload)
    assert np.array_equal(twist_after, twist)
    np.testing.assert_allclose(robot.pi, PAPER_MAIN.pi, atol=1e-13)
    # and it is momentum-consistent: the payload leaves with exactly its attachment's motion
    R = quat_to_rotation_matrix(q)
    omega, v = twist[:3], twist[3:]
    before = momentum_I(composite, q, p, twist)
    after = momentum_I(robot, q, p, twist) + free_payload_momentum_I(
        payload, q, p, R @ (v + np.cross(omega, payload.com_B)), R @ omega
    )
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-12 * np.abs(before).max())


def test_release_of_payload_not_part_of_body_raises():
    heavy = Payload.box(50.0, [0.2, 0.2, 0.2], [0.3, 0, 0])
    with pytest.raises(ValueError, match="payload"):
        release_twist_B(PAPER_MAIN, np.zeros(6), heavy)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mass": 0.0, "com_B": [0, 0, 0], "size": [0.1, 0.1, 0.1]}, "mass"),
        ({"mass": -1.0, "com_B": [0, 0, 0], "size": [0.1, 0.1, 0.1]}, "mass"),
        ({"mass": 1.0, "com_B": [0, 0], "size": [0.1, 0.1, 0.1]}, "com_B"),
        ({"mass": 1.0, "com_B": [0, 0, np.nan], "size": [0.1, 0.1, 0.1]}, "com_B"),
        ({"mass": 1.0, "com_B": [0, 0, 0], "size": [0.1, -0.1, 0.1]}, "size"),
        ({"mass": 1.0, "com_B": [0, 0, 0]}, "inertia_C"),
        # triangle inequality violated (J1 > J2 + J3): not a physical body
        ({"mass": 1.0, "com_B": [0, 0, 0], "inertia_C": np.diag([1.0, 0.1, 0.1])}, "consistent"),
        ({"mass": 1.0, "com_B": [0, 0, 0], "size": [0.1] * 3, "velocity_I": [1, 2]}, "velocity_I"),
    ],
)
def test_payload_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Payload(**kwargs)


def test_payload_from_mapping_and_box_inertia():
    p = Payload.coerce({"mass": 1.2, "com_B": [0.1, 0, 0], "size": [0.3, 0.2, 0.1]})
    a, b, c = 0.3, 0.2, 0.1
    np.testing.assert_allclose(
        np.diag(p.inertia_C), 1.2 / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    )
    with pytest.raises(ValueError, match="unknown keys"):
        Payload.coerce({"mass": 1.0, "com_B": [0, 0, 0], "colour": "red"})


def test_event_validation():
    with pytest.raises(ValueError, match="time"):
        grasp(-1.0, Payload.box(1, [0.1] * 3, [0, 0, 0]))
    with pytest.raises(ValueError, match="kind"):
        PayloadEvent(1.0, "drop")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="payload"):
        PayloadEvent(1.0, "grasp")


@pytest.mark.parametrize(
    ("time", "dt", "expected"),
    [
        (0.0, 0.05, 0),
        (0.1, 0.05, 2),  # exactly on a boundary (0.1 / 0.05 is 2.0000000000000004 in floats)
        (0.3, 0.1, 3),  # 0.3 / 0.1 = 2.9999999999999996
        (0.12, 0.05, 3),  # between boundaries: rounded up
        (0.1000001, 0.05, 3),
    ],
)
def test_event_step_index_rounds_up_to_the_next_boundary(time, dt, expected):
    assert event_step_index(time, dt) == expected


def test_resolve_schedule_rejects_bad_schedules():
    p = Payload.box(1.0, [0.1] * 3, [0.3, 0, 0])
    q = Payload.box(1.0, [0.1] * 3, [-0.3, 0, 0], name="other")
    with pytest.raises(ValueError, match=r"payloads\[1\].*same control-step"):
        resolve_schedule([grasp(0.11, p), release(0.14)], PAPER_MAIN, 0.05)
    with pytest.raises(ValueError, match="no payload is held"):
        resolve_schedule([release(1.0)], PAPER_MAIN, 0.05)
    with pytest.raises(ValueError, match="not held"):
        resolve_schedule([grasp(1.0, p), release(2.0, q)], PAPER_MAIN, 0.05)
    # a value-equal copy of the held payload identifies it
    copy = Payload.box(1.0, [0.1] * 3, [0.3, 0, 0])
    out = resolve_schedule([grasp(1.0, p), grasp(1.5, q), release(2.0, copy)], PAPER_MAIN, 0.05)
    assert [s for s, _, _ in out] == [20, 30, 40]
    assert out[2][2] is p


def test_coerce_payload_spec_forms():
    assert coerce_payload_spec(None) == ()
    assert coerce_payload_spec([]) == ()
    assert isinstance(coerce_payload_spec("random"), RandomPayloads)
    events = coerce_payload_spec(
        [
            {"time": 3.0, "kind": "release"},
            {"time": 1.0, "kind": "grasp", "payload": {"mass": 1.0, "com_B": [0.2, 0, 0], "size": [0.1] * 3}},
        ]
    )
    assert [e.kind for e in events] == ["grasp", "release"]  # sorted by time
    with pytest.raises(ValueError, match="payloads"):
        coerce_payload_spec("sometimes")
    with pytest.raises(ValueError, match="payloads"):
        coerce_payload_spec(grasp(1.0, Payload.box(1.0, [0.1] * 3, [0, 0, 0])))


def test_random_payloads_within_documented_ranges_and_seeded():
    spec = RandomPayloads()
    n_release = 0
    for seed in range(200):
        events = spec.sample(np.random.default_rng(seed), PAPER_MAIN)
        g = events[0]
        assert g.kind == "grasp"
        assert 1.0 <= g.time <= 6.0
        assert 0.1 * PAPER_MAIN.mass <= g.payload.mass <= 1.0 * PAPER_MAIN.mass
        assert 0.2 <= np.linalg.norm(g.payload.com_B) <= 0.6
        assert np.all((g.payload.size >= 0.1) & (g.payload.size <= 0.5))
        assert np.array_equal(g.payload.velocity_I, np.zeros(3))
        if len(events) == 2:
            n_release += 1
            assert events[1].kind == "release"
            assert 2.0 <= events[1].time - g.time <= 8.0
        resolve_schedule(events, PAPER_MAIN, 0.05)  # always consistent
    assert 60 < n_release < 140  # release probability 0.5
    a = spec.sample(np.random.default_rng(5), PAPER_MAIN)
    b = spec.sample(np.random.default_rng(5), PAPER_MAIN)
    assert a[0].payload.same_as(b[0].payload) and a[0].time == b[0].time


def test_random_payload_ranges_validated():
    with pytest.raises(ValueError, match="mass_fraction"):
        RandomPayloads(mass_fraction=(1.0, 0.5))
    with pytest.raises(ValueError, match="release_probability"):
        RandomPayloads(release_probability=1.5)
