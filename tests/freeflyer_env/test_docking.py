"""FreeFlyerDocking-v0: Gymnasium conventions, task geometry, capture, outcomes, bad input, closed loop."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from adaptive.dualquat import quat_from_rotation_vector, quat_multiply
from adaptive.inertia import InertialParameters
from adaptive.robots import PAPER_MAIN
from freeflyer_env import DOCKING_ID
from freeflyer_env.docking_runs import run_docking_episode
from freeflyer_env.envs.docking import (
    DOCKING_INFO_KEYS,
    DOCKING_REWARD_TERMS,
    FreeFlyerDockingEnv,
)
from freeflyer_env.payload import Payload

CONTRACT_INFO_KEYS = {"pose_I", "twist_B", "wrench_B", "params", "event"}
PORT_Q = quat_from_rotation_vector([0.0, 0.0, 0.7])  # a turned port: normal n = -R(q) e_x
PORT = np.concatenate([[0.5, -0.2, 0.1], PORT_Q])
BOX = Payload.box(3.0, [0.2, 0.3, 0.2], [0.3, 0.1, 0.0], name="box")


def normal(q_port=PORT_Q):
    from adaptive.dualquat import quat_to_rotation_matrix

    return -quat_to_rotation_matrix(q_port)[:, 0]


def state(p_I, q_IB=PORT_Q, twist=(0.0,) * 6):
    return np.concatenate([q_IB, p_I, twist])


def test_check_env_and_make():
    check_env(FreeFlyerDockingEnv(), skip_render_check=True)
    env = gym.make(DOCKING_ID, port_pose_I=PORT)
    assert env.spec.max_episode_steps == 1200
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (24,) and obs.dtype == np.float64
    assert CONTRACT_INFO_KEYS | set(DOCKING_REWARD_TERMS) | set(DOCKING_INFO_KEYS) <= set(info)
    np.testing.assert_allclose(obs[13:20], PORT)
    assert obs[23] == 0.0 and info["outcome"] == "" and not info["success"]


def test_rgb_render_frame():
    env = FreeFlyerDockingEnv(render_mode="rgb_array", render_width=64, render_height=64)
    env.reset(seed=1)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8


def test_determinism_same_seed_same_episode():
    a, b = FreeFlyerDockingEnv(), FreeFlyerDockingEnv()
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    np.testing.assert_array_equal(oa, ob)
    assert a.episode_payload.same_as(b.episode_payload)
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.uniform(-1, 1, 6)
        ra, rb = a.step(act), b.step(act)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1] == rb[1]
    oc, _ = a.reset(seed=8)
    assert not np.array_equal(oc, oa)


def test_start_pickup_and_payload_ranges():
    env = FreeFlyerDockingEnv(port_pose_I=PORT)
    n = normal()
    for seed in range(40):
        obs, info = env.reset(seed=seed)
        d = obs[0:3] - PORT[:3]
        dist = np.linalg.norm(d)
        assert 1.0 - 1e-12 <= dist <= 3.0 + 1e-12
        assert d @ n >= dist * math.cos(math.radians(60.0)) - 1e-9  # within the 60° cone
        assert (obs[20:23] - PORT[:3]) @ n >= 0.5 - 1e-9  # pick-up point in front of the wall
        p = env.episode_payload
        assert 0.3 * PAPER_MAIN.mass <= p.mass <= 1.5 * PAPER_MAIN.mass
        assert 0.1 - 1e-12 <= np.linalg.norm(p.com_B) <= 0.4 + 1e-12
        np.testing.assert_array_equal(info["params"], PAPER_MAIN.pi)  # nothing held at the start


def test_reward_terms_sum_and_info_errors_match_the_state():
    env = FreeFlyerDockingEnv(port_pose_I=PORT)
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(20):
        _, reward, _, _, info = env.step(rng.uniform(-1, 1, 6))
        assert reward == pytest.approx(sum(info[k] for k in DOCKING_REWARD_TERMS), abs=1e-12)
        pose = info["pose_I"]
        assert info["position_error"] == pytest.approx(np.linalg.norm(pose[:3] - PORT[:3]))
        cos_half = abs(pose[3:] @ PORT[3:])
        assert info["attitude_error"] == pytest.approx(2 * math.acos(min(1.0, cos_half)), abs=1e-9)
        assert info["approach_speed"] == pytest.approx(np.linalg.norm(info["twist_B"][3:]))


def test_capture_conserves_momentum_and_docks_on_a_scripted_case():
    """B 5 mm in front of the port, at rest, with the pick-up point there: the first step captures
    the payload (momentum conserved: the payload is at rest, so M V is unchanged) and docks."""
    n = normal()
    pick = PORT[:3] + 0.005 * n
    env = FreeFlyerDockingEnv(port_pose_I=PORT, payload=BOX, pickup_position_I=pick)
    slow = (0.0, 0.0, 0.002, 0.003, 0.0, 0.0)  # slow enough for both the capture and the dock
    env.reset(seed=0, options={"state": state(pick, twist=slow)})
    h_before = PAPER_MAIN.spatial_inertia() @ np.array(slow)
    obs, _, terminated, truncated, info = env.step(np.zeros(6))
    assert info["event"] is not None and info["event"]["kind"] == "grasp"
    assert info["holding"] and obs[23] == 1.0
    composite = InertialParameters.from_pi(PAPER_MAIN.pi + BOX.params.pi)
    np.testing.assert_allclose(info["params"], composite.pi, rtol=1e-12)
    h_after = composite.spatial_inertia() @ info["twist_B"]
    # ZOH step with zero wrench conserves momentum too (torque-free); compare in inertial coordinates
    np.testing.assert_allclose(np.linalg.norm(h_after[3:]), np.linalg.norm(h_before[3:]), rtol=1e-9)
    assert info["reward_grasp"] == env.grasp_bonus
    assert terminated and not truncated and info["success"] and info["outcome"] == "docked"
    assert info["reward_success"] == env.success_bonus and info["reward_termination"] == 0.0
    assert info["position_error"] <= 0.01 and info["approach_speed"] <= 0.02


def test_no_dock_without_the_payload_nor_too_fast_and_misaligned():
    n = normal()
    env = FreeFlyerDockingEnv(port_pose_I=PORT, payload=BOX, pickup_position_I=PORT[:3] + 1.0 * n)
    env.reset(seed=0, options={"state": state(PORT[:3])})
    _, _, terminated, _, info = env.step(np.zeros(6))
    assert not terminated and not info["success"] and not info["holding"]
    # holding, at the port, but 2° off: not docked
    env2 = FreeFlyerDockingEnv(port_pose_I=PORT, payload=BOX, pickup_position_I=PORT[:3])
    q_off = quat_multiply(PORT_Q, quat_from_rotation_vector([0.0, math.radians(2.0), 0.0]))
    env2.reset(seed=0, options={"state": state(PORT[:3], q_off)})
    _, _, terminated, _, info = env2.step(np.zeros(6))
    assert info["holding"] and not terminated and not info["success"]
    assert info["attitude_error"] == pytest.approx(math.radians(2.0), rel=1e-6)


def test_collision_at_the_port_and_with_the_wall():
    n = normal()
    pick = PORT[:3] + 2.0 * n
    env = FreeFlyerDockingEnv(port_pose_I=PORT, payload=BOX, pickup_position_I=pick)
    # 1.5 cm out, moving in along -n at 0.1 m/s (body axes = port axes here: v_B = R^T v_I)
    from adaptive.dualquat import quat_to_rotation_matrix

    v_B = quat_to_rotation_matrix(PORT_Q).T @ (-0.1 * n)
    env.reset(seed=0, options={"state": state(PORT[:3] + 0.015 * n, twist=(0, 0, 0, *v_B))})
    _, _, terminated, _, info = env.step(np.zeros(6))
    assert terminated and info["outcome"] == "collision" and not info["success"]
    assert info["reward_termination"] == -env.termination_penalty
    # far from the port, flying slowly into the wall: collision once behind the port plane
    lateral = np.cross(n, [0.0, 0.0, 1.0])
    v_B = quat_to_rotation_matrix(PORT_Q).T @ (-0.2 * n)
    env.reset(seed=0, options={"state": state(PORT[:3] + 1.0 * lateral + 0.005 * n, twist=(0, 0, 0, *v_B))})
    outcomes = []
    for _ in range(5):
        _, _, terminated, _, info = env.step(np.zeros(6))
        outcomes.append(info["outcome"])
        if terminated:
            break
    # axial distance 0.005 - 0.01 k after k steps: first below -contact_radius = -0.02 m at k = 3
    assert outcomes == ["", "", "collision"]


def test_leaving_the_workspace_terminates():
    env = FreeFlyerDockingEnv(payload=BOX, workspace_radius=5.0)
    n = normal(np.array([1.0, 0, 0, 0]))
    env.reset(seed=0, options={"state": state(4.97 * n, np.array([1.0, 0, 0, 0]), (0, 0, 0, *(1.0 * n)))})
    _, _, terminated, _, info = env.step(np.zeros(6))
    assert terminated and info["outcome"] == "left_workspace"
    assert info["position_error"] > 5.0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"payload_mass_ratio": (1.5, 0.3)}, "payload_mass_ratio"),
        ({"payload_offset_range": (-0.1, 0.4)}, "payload_offset_range"),
        ({"payload": "heavy"}, "payload"),
        ({"payload": {"mass": -1.0, "com_B": [0, 0, 0], "size": [0.1, 0.1, 0.1]}}, "payload.mass"),
        ({"capture_radius": 0.0}, "capture_radius"),
        ({"start_cone_deg": 120.0}, "start_cone_deg"),
        ({"start_distance_range": (3.0, 1.0)}, "start_distance_range"),
        ({"workspace_radius": 2.0}, "workspace_radius"),
        ({"collision_speed": 0.01}, "collision_speed"),
        ({"pickup_position_I": [0.0, 1.0]}, "pickup_position_I"),
        ({"pickup_fraction": (0.5, 1.5)}, "pickup_fraction"),
        ({"port_pose_I": [0, 0, 0, 2.0, 0, 0, 0]}, "port_pose_I"),
        ({"payloads": "random"}, "payloads"),
        ({"max_position_error": 3.0}, "max_position_error"),
        ({"dock_attitude_tolerance_deg": float("nan")}, "dock_attitude_tolerance_deg"),
    ],
)
def test_bad_arguments_raise_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FreeFlyerDockingEnv(**kwargs)


def test_bad_reset_options_and_actions():
    env = FreeFlyerDockingEnv()
    with pytest.raises(ValueError, match="payloads"):
        env.reset(seed=0, options={"payloads": []})
    with pytest.raises(ValueError, match="state"):
        env.reset(seed=0, options={"state": [1.0, 0.0]})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.nan, 0, 0, 0, 0, 0]))


# ---------------------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def episodes():
    return {c: run_docking_episode(FreeFlyerDockingEnv(), c, seed=0) for c in ("oracle", "adaptive-dqvi4")}


def test_oracle_docks(episodes):
    ep = episodes["oracle"]
    assert ep.success and ep.outcome == "docked"
    assert ep.t_grasp is not None and ep.t_grasp < ep.plan.t_excitation[0]
    assert ep.final_position_error <= 0.01 and ep.final_speed <= 0.02
    assert ep.final_attitude_error <= math.radians(1.0)
    # the oracle's model is the truth at every step
    np.testing.assert_allclose(ep.model_mass, ep.true_mass, rtol=1e-12)


def test_adaptive_model_moves_to_the_truth_after_the_grasp(episodes):
    ep = episodes["adaptive-dqvi4"]
    assert ep.success
    after = ep.t > ep.t_grasp
    m_true = ep.true_mass[after][-1]
    assert ep.model_mass[~after][-1] == pytest.approx(PAPER_MAIN.mass)  # before: the prior
    assert abs(ep.model_mass[-1] - m_true) < 0.01 * m_true  # after: the new body (payload unknown)
    com_err = np.linalg.norm(ep.model_com_B[-1] - ep.true_com_B[-1])
    assert com_err < 0.01 * np.linalg.norm(ep.true_com_B[-1] - PAPER_MAIN.com_B) + 1e-4
    # tracking over the transfer (after identification) as good as the oracle's within 1.5x
    oracle = episodes["oracle"]
    window = (ep.plan.t_excitation[1], ep.plan.t_standoff)
    assert ep.rms_after(*window)[0] <= 1.5 * oracle.rms_after(*window)[0]


def test_late_oracle_keeps_the_model_of_before_the_grasp_until_told(episodes):
    """``oracle_truth_at``: the oracle's model stays the pre-grasp truth until that time, then is
    the truth; before the grasp the episode is the oracle's, bit for bit."""
    oracle = episodes["oracle"]
    t_at = oracle.t_grasp + 1.0
    late = run_docking_episode(
        FreeFlyerDockingEnv(), "oracle", seed=0, plan=oracle.plan, oracle_truth_at=t_at
    )
    before = late.t <= oracle.t_grasp
    np.testing.assert_array_equal(late.p_I[before], oracle.p_I[before])
    held = (late.t > oracle.t_grasp - 1e-9) & (late.t < t_at - 1e-9)
    assert held.sum() == round(1.0 / FreeFlyerDockingEnv().control_dt)
    assert np.all(late.model_mass[held] == oracle.model_mass[0])
    assert np.all(late.true_mass[held] > late.model_mass[held])  # the payload's mass is withheld
    told = late.t >= t_at - 1e-9
    np.testing.assert_allclose(late.model_mass[told], late.true_mass[told], rtol=1e-12)
    never = run_docking_episode(
        FreeFlyerDockingEnv(), "oracle", seed=0, plan=oracle.plan, oracle_truth_at=math.inf, max_time=t_at
    )
    assert np.all(never.model_mass == oracle.model_mass[0])
    for bad in (-1.0, math.nan, True, "1"):
        with pytest.raises(ValueError, match="oracle_truth_at"):
            run_docking_episode(FreeFlyerDockingEnv(), "oracle", seed=0, oracle_truth_at=bad)
    with pytest.raises(ValueError, match="oracle_truth_at"):
        run_docking_episode(FreeFlyerDockingEnv(), "nominal", seed=0, oracle_truth_at=1.0)


def test_contact_switch_declares_the_grasp_to_the_estimator():
    """With ``contact_switch`` the adaptive agent tells its estimator of the grasp at the step the
    holding flag rises: one declared change at the capture time, none detected, and the model ends
    at the new body as with detection (noise-free)."""
    captured = {}

    def on_step(env, agent, obs, info):
        captured["estimator"] = agent.estimator

    ep = run_docking_episode(
        FreeFlyerDockingEnv(), "adaptive-dqvi4", seed=0, contact_switch=True, on_step=on_step
    )
    est = captured["estimator"]
    assert ep.success
    assert [(c.test, c.t_change) for c in est.changes] == [("declared", pytest.approx(ep.t_grasp))]
    m_true = ep.true_mass[-1]
    assert abs(ep.model_mass[-1] - m_true) < 0.01 * m_true


def test_vector_env_and_pickle():
    envs = gym.make_vec(DOCKING_ID, num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=0)
    obs, _, _, _, info = envs.step(np.zeros((2, 6)))
    assert obs.shape == (2, 24) and list(info["outcome"]) == ["", ""]
    envs.close()
    import pickle

    env = FreeFlyerDockingEnv()
    env.reset(seed=1)
    env.step(np.zeros(6))
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.step(np.ones(6))[0], env.step(np.ones(6))[0])


# ---------------------------------------------------------------------------------------- identification
from freeflyer_env.docking_plan import design_identification_stage  # noqa: E402
from freeflyer_env.docking_runs import payload_guess, plan_for_observation  # noqa: E402

NOISE = {"position_noise_std": 1e-3, "attitude_noise_std": math.radians(0.1)}


def test_designed_stage_is_within_the_plans_limits_and_the_actuators():
    env = FreeFlyerDockingEnv()
    obs, _ = env.reset(seed=3)
    plan = plan_for_observation(env, obs)
    body = payload_guess(env)
    assert body.mass == pytest.approx(2.5 * env.robot.mass) and body.is_physically_consistent()
    stage, design = design_identification_stage(plan.pickup_pose_I, body, env.actuators.limits)
    assert stage == (8.0, design.amplitude_rad, design.amplitude_m)
    assert 0.0 < design.amplitude_rad <= 0.2 and 0.0 < design.amplitude_m <= 0.05
    assert design.peaks["angular_accel"] <= 0.08 and design.peaks["accel"] <= 0.05
    assert design.peaks["angular_speed"] <= 0.3 and design.peaks["speed"] <= 0.25
    assert design.peaks["wrench_fraction"] <= 0.5
    staged = plan_for_observation(env, obs, excitation_stages=(stage,))
    assert staged.excitation_stages == (stage,)
    assert staged.t_excitation[1] == pytest.approx(plan.t_excitation[1] + 8.0)
    # the same reference up to the end of the first manoeuvre (a re-plan keeps the flown part)
    for t in np.linspace(0.0, plan.t_excitation[1], 50):
        np.testing.assert_array_equal(staged.trajectory(t).pose_I, plan.trajectory(t).pose_I)
    with pytest.raises(ValueError, match="excitation_stages"):
        plan_for_observation(env, obs, excitation_stages=((0.0, 0.1, 0.1),))


def test_noisy_adaptive_agent_flies_a_stage_and_the_oracle_replays_its_plan():
    kw = dict(contact_switch=True)
    ep = run_docking_episode(FreeFlyerDockingEnv(**NOISE), "adaptive-dqvi4", seed=1, **kw)
    assert len(ep.plan.excitation_stages) == 1  # noisy poses: the inertia never passes the gate
    oracle = run_docking_episode(FreeFlyerDockingEnv(**NOISE), "oracle", seed=1, plan=ep.plan)
    assert oracle.plan is ep.plan and oracle.success
    fixed = run_docking_episode(
        FreeFlyerDockingEnv(**NOISE), "adaptive-dqvi4", seed=1, identification="fixed", **kw
    )
    assert fixed.plan.excitation_stages == ()
    none = run_docking_episode(
        FreeFlyerDockingEnv(**NOISE), "adaptive-dqvi4", seed=1, max_identification_stages=0, **kw
    )
    assert none.plan.excitation_stages == ()
    for bad, match in (
        (dict(identification="x"), "identification"),
        (dict(plan="x"), "plan"),
        (dict(max_identification_stages=-1), "max_identification_stages"),
    ):
        with pytest.raises(ValueError, match=match):
            run_docking_episode(FreeFlyerDockingEnv(), "oracle", seed=1, **bad)


def test_noise_free_agent_is_identified_after_the_first_manoeuvre(episodes):
    assert episodes["adaptive-dqvi4"].plan.excitation_stages == ()
