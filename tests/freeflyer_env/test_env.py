"""FreeFlyer-v0: Gymnasium conventions, info contract, payload events in the env, noise, bad input."""

from __future__ import annotations

import math
import pickle
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import freeflyer_env  # noqa: F401  (registers the env)
from adaptive.dualquat import quat_from_rotation_vector, quat_to_rotation_matrix
from adaptive.inertia import InertialParameters
from adaptive.robots import ASTROBEE, PAPER_MAIN
from freeflyer_env import DOCKING_ID, EXCITATION_ID, FREEFLYER_ID, dynamics
from freeflyer_env.dynamics import initial_state
from freeflyer_env.envs.docking import FreeFlyerDockingEnv
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv
from freeflyer_env.envs.freeflyer import OBSERVATION_LABELS, REWARD_TERMS, FreeFlyerEnv
from freeflyer_env.payload import Payload, RandomPayloads, grasp, release
from freeflyer_env.validation import MAX_STATE_MAGNITUDE

CONTRACT_INFO_KEYS = {"pose_I", "twist_B", "wrench_B", "params", "event"}
SOON = RandomPayloads(grasp_time_s=(0.1, 0.2), release_probability=1.0, release_delay_s=(0.2, 0.3))
NOISY = dict(
    position_noise_std=1e-3,
    attitude_noise_std=1e-3,
    angular_velocity_noise_std=1e-3,
    linear_velocity_noise_std=1e-3,
    torque_noise_std=0.01,
    force_noise_std=0.01,
    angular_accel_disturbance_std=1e-3,
    linear_accel_disturbance_std=1e-3,
)


def box(mass=1.0, com_B=(0.4, 0.0, 0.0), **kw):
    return Payload.box(mass, [0.2, 0.2, 0.2], com_B, **kw)


def rest_state(p_I=(0.0, 0.0, 0.0), q_IB=(1.0, 0.0, 0.0, 0.0), twist=(0.0,) * 6):
    return np.concatenate([q_IB, p_I, twist])


def test_registered_with_time_limit():
    spec = gym.spec(FREEFLYER_ID)
    assert spec.max_episode_steps == 400
    env = gym.make(FREEFLYER_ID)
    assert isinstance(env.unwrapped, FreeFlyerEnv)
    assert env.unwrapped.control_dt == 0.05
    assert env.unwrapped.robot == PAPER_MAIN


@pytest.mark.parametrize(
    "kwargs", [{}, {"payloads": SOON, **NOISY}, {"robot": "astrobee", "payloads": "random"}]
)
def test_gymnasium_check_env(kwargs):
    env = FreeFlyerEnv(**kwargs)
    with pytest.warns(UserWarning, match="infinity"):  # unbounded positions/velocities are documented
        check_env(env, skip_render_check=True)


def test_gymnasium_check_env_with_render():
    env = gym.make(FREEFLYER_ID, render_mode="rgb_array", payloads=SOON, render_width=64, render_height=48)
    with pytest.warns(UserWarning, match="infinity"):
        check_env(env.unwrapped)  # also tries render_mode="human" (off-screen without a display)


def test_stable_baselines3_check_env():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_checker.check_env(FreeFlyerEnv(payloads=SOON, **NOISY), warn=True)


def test_observation_table_and_spaces():
    env = FreeFlyerEnv()
    assert env.observation_space.shape == (20,) == (len(OBSERVATION_LABELS),)
    assert env.observation_space.dtype == np.float64
    assert env.action_space.shape == (6,)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)


def test_info_contract_at_reset_and_step():
    env = FreeFlyerEnv(payloads=[grasp(0.05, box())])
    _, info = env.reset(seed=0)
    for i in (info, env.step(np.zeros(6))[4]):
        assert CONTRACT_INFO_KEYS <= set(i)
        assert set(REWARD_TERMS) <= set(i)
        assert i["pose_I"].shape == (7,)
        assert i["twist_B"].shape == (6,)
        assert i["wrench_B"].shape == (6,)
        assert i["params"].shape == (10,)
        assert "wrench_commanded_B" in i and "time" in i
    assert info["event"] is None
    assert all(info[k] == 0.0 for k in REWARD_TERMS)
    assert i["event"]["kind"] == "grasp"


def test_noise_free_observation_is_the_true_state_and_reference():
    ref = np.concatenate([[0.3, -0.2, 0.1], quat_from_rotation_vector([0.1, 0.2, -0.3])])
    env = FreeFlyerEnv(reference_pose_I=ref)
    obs, info = env.reset(seed=1)
    for _ in range(3):
        np.testing.assert_array_equal(obs[:7], info["pose_I"])
        np.testing.assert_array_equal(obs[7:13], info["twist_B"])
        np.testing.assert_array_equal(obs[13:], ref)
        obs, _, _, _, info = env.step(np.full(6, 0.3))


def test_truth_does_not_leak_with_noise():
    env = FreeFlyerEnv(position_noise_std=1e-3, attitude_noise_std=1e-3, angular_velocity_noise_std=1e-3)
    obs, info = env.reset(seed=2)
    for _ in range(5):
        assert not np.array_equal(obs[:3], info["pose_I"][:3])
        assert not np.array_equal(obs[3:7], info["pose_I"][3:])
        assert not np.array_equal(obs[7:10], info["twist_B"][:3])
        assert np.array_equal(obs[10:13], info["twist_B"][3:])  # linear-velocity noise left off
        assert np.abs(obs[:3] - info["pose_I"][:3]).max() < 6e-3
        assert abs(np.linalg.norm(obs[3:7]) - 1.0) < 1e-14
        obs, _, _, _, info = env.step(np.zeros(6))


def test_action_scaling_clipping_and_commanded_vs_applied():
    env = FreeFlyerEnv(torque_limit=[1.0, 2.0, 3.0], force_limit=4.0)
    env.reset(seed=0)
    *_, info = env.step(np.array([0.5, -0.5, 1.0, 7.0, -3.0, 0.25]))
    np.testing.assert_array_equal(info["wrench_commanded_B"], [0.5, -1.0, 3.0, 4.0, -4.0, 1.0])
    np.testing.assert_array_equal(
        info["wrench_B"], info["wrench_commanded_B"]
    )  # no noise: applied == commanded
    assert info["reward_action"] == pytest.approx(-0.01 * (0.25 + 0.25 + 1 + 1 + 1 + 0.0625), rel=1e-15)

    noisy = FreeFlyerEnv(torque_noise_std=0.3, force_noise_std=0.3)
    noisy.reset(seed=0)
    *_, info = noisy.step(np.ones(6))
    np.testing.assert_array_equal(info["wrench_commanded_B"], [2, 2, 2, 3, 3, 3])
    assert not np.array_equal(info["wrench_B"], info["wrench_commanded_B"])
    assert np.all(np.abs(info["wrench_B"]) <= [2, 2, 2, 3, 3, 3])  # saturated at the limits


def test_applied_wrench_drives_the_dynamics():
    """The env's step equals integrate_interval with the applied wrench (independent call)."""
    env = FreeFlyerEnv(force_noise_std=0.2)
    env.reset(seed=3)
    x0 = env.state
    *_, info = env.step(np.array([0.1, 0.2, 0.3, -0.4, 0.5, -0.6]))
    model = dynamics.RigidBodyModel.from_params(PAPER_MAIN)
    expected = dynamics.integrate_interval(x0, model, info["wrench_B"], 0.05)
    np.testing.assert_array_equal(env.state, expected)


@pytest.mark.parametrize(
    "action",
    [np.zeros(5), np.zeros((6, 1)), np.zeros((2, 6)), [np.nan, 0, 0, 0, 0, 0], [0, 0, np.inf, 0, 0, 0], "go"],
)
def test_bad_actions_raise(action):
    env = FreeFlyerEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"robot": "hubble"}, "robot"),
        ({"robot": {"mass": 1.0}}, "robot"),
        ({"robot": InertialParameters(1.0, np.zeros(3), np.diag([1.0, 0.1, 0.1]))}, "robot"),
        ({"payloads": "lots"}, "payloads"),
        ({"payloads": [release(1.0)]}, "payloads"),
        ({"control_dt": 0.0}, "control_dt"),
        ({"control_dt": -0.05}, "control_dt"),
        ({"control_dt": float("nan")}, "control_dt"),
        ({"torque_limit": -1.0}, "torque_limit"),
        ({"force_limit": [1.0, 2.0]}, "force_limit"),
        ({"position_noise_std": -1e-3}, "position_noise_std"),
        ({"attitude_noise_std": "big"}, "attitude_noise_std"),
        ({"force_noise_std": -1.0}, "force_noise_std"),
        ({"linear_accel_disturbance_std": -1.0}, "linear_accel_disturbance_std"),
        ({"reference_pose_I": [0, 0, 0, 2, 0, 0, 0]}, "reference_pose_I"),
        ({"reference_pose_I": [0, 0, 0]}, "reference_pose_I"),
        ({"initial_position_range": -1.0}, "initial_position_range"),
        ({"position_weight": float("inf")}, "position_weight"),
        ({"max_position_error": 0.0}, "max_position_error"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"render_mode": "rgb_array", "render_width": 4}, "render_width"),
        ({"render_height": 10.5}, "render_height"),
        ({"render_extent": -1.0}, "render_extent"),
    ],
)
def test_invalid_constructor_arguments_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        FreeFlyerEnv(**kwargs)


def test_robot_forms_and_presets():
    assert FreeFlyerEnv(robot="astrobee").robot == ASTROBEE
    mapping = {"mass": 5.0, "com_B": [0.05, 0.1, 0.05], "inertia_B": [1.5, 2.0, 3.0, 0.1, 0.2, 0.3]}
    assert FreeFlyerEnv(robot=mapping).robot == PAPER_MAIN
    assert FreeFlyerEnv(robot=PAPER_MAIN).robot is PAPER_MAIN
    env = gym.make(FREEFLYER_ID, robot="astrobee")
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["params"], ASTROBEE.pi)


def test_reset_options():
    env = FreeFlyerEnv()
    x0 = rest_state(p_I=(0.1, 0.2, 0.3), twist=(0.01, 0, 0, 0, 0.02, 0))
    ref = [1.0, 0, 0, 1, 0, 0, 0]
    obs, info = env.reset(
        seed=0, options={"state": x0, "reference_pose_I": ref, "payloads": [grasp(0.0, box())]}
    )
    np.testing.assert_array_equal(env.state[:7], x0[:7])  # pose is kept, the twist jumps at the t = 0 grasp
    np.testing.assert_array_equal(obs[13:], ref)
    assert info["event"]["kind"] == "grasp" and info["event"]["time"] == 0.0
    assert info["params"][9] == pytest.approx(PAPER_MAIN.mass + 1.0)
    # the next plain reset goes back to the constructor's settings
    obs, info = env.reset(seed=0)
    assert info["event"] is None and info["params"][9] == PAPER_MAIN.mass
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"sate": x0})
    with pytest.raises(ValueError, match="state"):
        env.reset(options={"state": np.zeros(13)})


def test_reward_terms_sum_exactly_and_match_the_definition():
    ref_q = quat_from_rotation_vector([0.0, 0.0, 0.2])
    env = FreeFlyerEnv(reference_pose_I=np.concatenate([[1.0, 2.0, 3.0], ref_q]))
    env.reset(seed=0, options={"state": rest_state(p_I=(1.0, 2.0, 3.0))})
    for k in range(5):
        action = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6]) * (k - 2)
        _, reward, _, _, info = env.step(action)
        assert reward == sum(info[t] for t in REWARD_TERMS)
        x = env.state
        p_err = np.linalg.norm(x[4:7] - [1.0, 2.0, 3.0])
        angle = 2 * math.acos(min(1.0, abs(float(x[:4] @ ref_q))))
        assert info["reward_position"] == pytest.approx(-1.0 * p_err, rel=1e-12, abs=1e-300)
        assert info["reward_attitude"] == pytest.approx(-0.5 * angle, rel=1e-9)
        assert info["reward_velocity"] == pytest.approx(-0.1 * float(x[7:] @ x[7:]), rel=1e-12)
        a = np.clip(action, -1, 1)
        assert info["reward_action"] == pytest.approx(-0.01 * float(a @ a), rel=1e-12)
        assert info["reward_termination"] == 0.0
    # first step from rest at the reference position: attitude error is the reference's 0.2 rad
    env.reset(seed=0, options={"state": rest_state(p_I=(1.0, 2.0, 3.0))})
    _, _, _, _, info = env.step(np.zeros(6))
    assert info["reward_attitude"] == pytest.approx(-0.5 * 0.2, rel=1e-9)
    assert info["reward_position"] == 0.0


def test_termination_far_from_reference():
    env = FreeFlyerEnv(max_position_error=1.0, termination_penalty=7.0)
    env.reset(seed=0, options={"state": rest_state(p_I=(1.5, 0.0, 0.0))})
    _, reward, terminated, truncated, info = env.step(np.zeros(6))
    assert terminated and not truncated
    assert info["reward_termination"] == -7.0
    assert reward == sum(info[t] for t in REWARD_TERMS)
    env.reset(seed=0, options={"state": rest_state(p_I=(0.5, 0.0, 0.0))})
    assert not env.step(np.zeros(6))[2]


def test_time_limit_truncates():
    env = gym.make(FREEFLYER_ID, max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(6))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_events_at_step_boundaries_and_params_change():
    p = box(mass=2.0)
    env = FreeFlyerEnv(payloads=[grasp(0.12, p), release(0.25)])  # 0.12 → boundary 0.15 (step 3)
    _, info = env.reset(seed=0)
    events, masses = [], []
    for _ in range(7):
        *_, info = env.step(np.zeros(6))
        events.append(None if info["event"] is None else (info["event"]["kind"], round(info["time"], 12)))
        masses.append(info["params"][9])
    assert events == [None, None, ("grasp", 0.15), None, ("release", 0.25), None, None]
    assert masses == [5.0, 5.0, 7.0, 7.0, 5.0, 5.0, 5.0]
    grasp_info = env.reset(seed=0)[1]
    assert grasp_info["event"] is None


def test_env_grasp_and_release_conserve_momentum():
    """No external wrench: total momentum of robot + free payload is the same before and after
    (the integrator conserves momentum to ~1e-14 over a step)."""
    rng = np.random.default_rng(11)
    q0 = quat_from_rotation_vector(rng.uniform(-1, 1, 3))
    payload = box(
        mass=1.5, com_B=(0.3, -0.4, 0.2), velocity_I=(0.05, -0.02, 0.01), angular_velocity_I=(0, 0.1, 0)
    )
    env = FreeFlyerEnv(payloads=[grasp(0.1, payload), release(0.2, separation_velocity_B=(0.05, 0.0, 0.0))])
    x0 = rest_state(p_I=(0.5, -0.3, 0.2), q_IB=q0, twist=(0.2, -0.1, 0.3, 0.05, 0.02, -0.04))
    env.reset(seed=0, options={"state": x0})
    env.step(np.zeros(6))
    x1 = env.state
    *_, info = env.step(np.zeros(6))  # grasp at the end of this step
    assert info["event"]["kind"] == "grasp"
    # robot momentum just before the grasp = robot momentum at x1 (torque-free), plus the payload's
    h_robot = dynamics.spatial_momentum_I(x1, PAPER_MAIN)
    x2 = env.state
    R2 = quat_to_rotation_matrix(x2[:4])
    P_payload = payload.mass * payload.velocity_I
    H_payload = (
        np.cross(x2[4:7] + R2 @ payload.com_B, P_payload)
        + R2 @ payload.inertia_C @ R2.T @ payload.angular_velocity_I
    )
    before = h_robot + np.concatenate([H_payload, P_payload])
    after = dynamics.spatial_momentum_I(x2, env.params)
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-12 * np.abs(before).max())
    # release two steps later with a separation velocity: composite momentum = robot + payload
    env.step(np.zeros(6))
    x3 = env.state
    *_, info = env.step(np.zeros(6))
    assert info["event"]["kind"] == "release"
    composite = InertialParameters.from_pi(env.robot.pi + payload.params.pi)
    # the composite's state at the boundary, integrated independently (torque-free, momentum-conserving)
    xb = dynamics.integrate_interval(x3, dynamics.RigidBodyModel.from_params(composite), np.zeros(6), 0.05)
    h_before = dynamics.spatial_momentum_I(xb, composite)
    x4 = env.state
    np.testing.assert_allclose(x4[:7], xb[:7], rtol=0, atol=1e-15)  # the pose does not jump
    np.testing.assert_allclose(env.params.pi, env.robot.pi, rtol=0, atol=1e-13)
    R = quat_to_rotation_matrix(xb[:4])
    omega_c, v_c = xb[7:10], xb[10:13]
    v_P_I = R @ (v_c + np.cross(omega_c, payload.com_B) + np.array([0.05, 0.0, 0.0]))
    w_P_I = R @ omega_c
    P_p = payload.mass * v_P_I
    H_p = np.cross(xb[4:7] + R @ payload.com_B, P_p) + R @ payload.inertia_C @ R.T @ w_P_I
    after = dynamics.spatial_momentum_I(x4, env.params) + np.concatenate([H_p, P_p])
    np.testing.assert_allclose(after, h_before, rtol=0, atol=1e-12 * np.abs(h_before).max())


def test_model_built_only_at_events(monkeypatch):
    calls = []
    real = dynamics.RigidBodyModel.from_params.__func__

    def counting(cls, params):
        calls.append(params)
        return real(cls, params)

    monkeypatch.setattr(dynamics.RigidBodyModel, "from_params", classmethod(counting))
    env = FreeFlyerEnv(payloads=[grasp(0.1, box()), release(0.3)])
    assert len(calls) == 1  # the base robot, once
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(6))
    env.reset(seed=1)
    assert len(calls) == 3  # one per event, none per step or per reset


def rollout(env: gym.Env, seed: int, n: int):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [(obs, 0.0, info["pose_I"], info["twist_B"], info["params"], info["event"])]
    for _ in range(n):
        obs, r, _, _, info = env.step(env.action_space.sample())
        out.append((obs, r, info["pose_I"], info["twist_B"], info["params"], info["event"]))
    return out


def assert_rollouts_identical(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        for xa, xb in zip(ra[:5], rb[:5], strict=True):
            assert np.array_equal(xa, xb)
        assert (ra[5] is None) == (rb[5] is None)
        if ra[5] is not None:
            assert ra[5]["kind"] == rb[5]["kind"] and ra[5]["time"] == rb[5]["time"]


def test_same_seed_bit_identical_rollouts_through_grasp_and_release():
    kwargs = {"payloads": SOON, **NOISY}
    a = rollout(gym.make(FREEFLYER_ID, **kwargs), 42, 12)
    b = rollout(gym.make(FREEFLYER_ID, **kwargs), 42, 12)
    kinds = [r[5]["kind"] for r in a if r[5] is not None]
    assert kinds == ["grasp", "release"]
    assert_rollouts_identical(a, b)
    c = rollout(gym.make(FREEFLYER_ID, **kwargs), 43, 12)
    assert not np.array_equal(a[-1][0], c[-1][0])


def test_pickle_mid_episode_continues_identically():
    env = FreeFlyerEnv(payloads=SOON, **NOISY)
    env.reset(seed=5)
    for _ in range(3):
        env.step(np.full(6, 0.2))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(6):  # through the grasp and the release
        a = env.step(np.full(6, -0.3))
        b = clone.step(np.full(6, -0.3))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]
        assert np.array_equal(a[4]["params"], b[4]["params"])


def test_make_vec_sync():
    venv = gym.make_vec(FREEFLYER_ID, num_envs=3, vectorization_mode="sync", payloads=SOON)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (3, 20)
    for _ in range(6):
        obs, rew, _, _, info = venv.step(venv.action_space.sample())
    assert rew.shape == (3,) and info["params"].shape == (3, 10)
    assert not np.array_equal(obs[0], obs[1])  # seeds 0, 1, 2
    venv.close()


def test_make_vec_async():
    venv = gym.make_vec(FREEFLYER_ID, num_envs=2, vectorization_mode="async", robot="astrobee")
    obs, _ = venv.reset(seed=0)
    obs, *_ = venv.step(np.zeros((2, 6), dtype=np.float32))
    assert obs.shape == (2, 20)
    venv.close()


def test_disturbance_changes_trajectory_deterministically():
    x0 = rest_state()
    plain = FreeFlyerEnv()
    plain.reset(seed=0, options={"state": x0})
    disturbed = FreeFlyerEnv(linear_accel_disturbance_std=0.01)
    disturbed.reset(seed=0, options={"state": x0})
    for _ in range(3):
        plain.step(np.zeros(6))
        disturbed.step(np.zeros(6))
    np.testing.assert_allclose(plain.state, x0, rtol=0, atol=1e-15)  # nothing acts on a body at rest
    assert np.abs(disturbed.state[10:13]).max() > 1e-4


def test_subclass_can_replace_the_task():
    class Spin(FreeFlyerEnv):
        reward_terms = ("reward_spin",)

        def _task_step(self, obs, action, wrench_commanded_B, wrench_B):
            assert np.array_equal(wrench_commanded_B, action * self.actuators.limits)
            return {"reward_spin": float(obs[9])}, False

    env = Spin()
    _, info = env.reset(seed=0)
    assert info["reward_spin"] == 0.0
    _, r, _, _, info = env.step(np.array([0, 0, 1.0, 0, 0, 0]))
    assert r == info["reward_spin"] > 0


def test_every_constructor_argument_is_documented():
    import inspect

    doc = FreeFlyerEnv.__doc__ + sys.modules[FreeFlyerEnv.__module__].__doc__  # class + module docs
    for section in ("## Description", "## Action Space", "## Observation Space", "## Rewards",
                    "## Starting State", "## Episode End", "## Arguments", "## Version History"):  # fmt: skip
        assert section in doc
    for name in inspect.signature(FreeFlyerEnv.__init__).parameters:
        if name != "self":
            assert f"``{name}" in doc, name
    for term in REWARD_TERMS:
        assert term in doc


def test_random_payloads_in_the_env():
    env = FreeFlyerEnv(payloads="random")
    seen = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(120):  # 6 s: the random grasp happens in [1, 6] s
            *_, info = env.step(np.zeros(6))
            if info["event"] is not None:
                assert info["event"]["kind"] == "grasp"
                assert 1.0 <= info["time"] <= 6.0 + 0.05
                assert info["params"][9] > PAPER_MAIN.mass
                seen += 1
                break
    assert seen == 3


def _forbid_global_randomness(monkeypatch) -> None:
    """Make every draw from a global or unseeded generator raise: all of ``numpy.random``'s
    module-level functions (the legacy global ``RandomState``), ``numpy.random.default_rng()``
    without a seed, and every function of Python's ``random`` module."""
    import random

    def forbidden(*args, **kwargs):
        raise AssertionError("global random state used")

    legacy = np.random.mtrand._rand  # the global RandomState behind np.random.<function>
    for name in dir(np.random):
        value = getattr(np.random, name)
        if getattr(value, "__self__", None) is legacy or name in ("seed", "set_state", "get_state"):
            monkeypatch.setattr(np.random, name, forbidden)
    real_default_rng = np.random.default_rng

    def seeded_only(seed=None, *args, **kwargs):
        if seed is None:
            raise AssertionError("unseeded numpy.random.default_rng() used")
        return real_default_rng(seed, *args, **kwargs)

    monkeypatch.setattr(np.random, "default_rng", seeded_only)
    for name in random.__all__:
        if getattr(getattr(random, name), "__self__", None) is random._inst:
            monkeypatch.setattr(random, name, forbidden)


def test_forbid_global_randomness_covers_the_global_generators(monkeypatch):
    """The guard below can fail: it catches legacy functions, unseeded generators and ``random``."""
    import random

    _forbid_global_randomness(monkeypatch)
    for draw in (
        lambda: np.random.uniform(),  # noqa: NPY002
        lambda: np.random.randint(3),  # noqa: NPY002
        lambda: np.random.permutation(3),  # noqa: NPY002
        lambda: np.random.seed(0),  # noqa: NPY002
        lambda: np.random.default_rng().integers(3),
        lambda: random.random(),
        lambda: random.randint(0, 3),
        lambda: random.shuffle([1, 2]),
    ):
        with pytest.raises(AssertionError):
            draw()
    np.random.default_rng(0).integers(3)  # seeded generators stay allowed


@pytest.mark.parametrize(
    "make",
    [
        lambda: FreeFlyerEnv(payloads="random", **NOISY),
        lambda: FreeFlyerDockingEnv(position_noise_std=1e-3, torque_noise_std=1e-3),
        lambda: FreeFlyerExcitationEnv(payloads="random", position_noise_std=1e-4),
    ],
)
def test_all_randomness_from_np_random(monkeypatch, make):
    """No draws from numpy's global generator, unseeded generators or Python's random module:
    every env's randomness comes from its seeded ``np_random``."""
    _forbid_global_randomness(monkeypatch)
    env = make()
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(6))


@pytest.mark.parametrize("env_id", [FREEFLYER_ID, DOCKING_ID, EXCITATION_ID])
def test_step_before_reset_is_a_named_error(env_id):
    """Constructed directly (no gym.make order wrapper), the envs refuse a step before reset."""
    env = gym.make(env_id).unwrapped
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(np.zeros(6, dtype=np.float32))
    env.reset(seed=0)
    env.step(np.zeros(6, dtype=np.float32))  # fine after reset


@pytest.mark.parametrize("env_id", [FREEFLYER_ID, DOCKING_ID, EXCITATION_ID])
@pytest.mark.parametrize("options", ["abc", 3, ["state"], ("payloads", "none")])
def test_reset_options_must_be_a_mapping(env_id, options):
    env = gym.make(env_id).unwrapped
    with pytest.raises(ValueError, match=r"^options: expected None or a mapping"):
        env.reset(options=options)


@pytest.mark.parametrize("env_id", [FREEFLYER_ID, DOCKING_ID, EXCITATION_ID])
@pytest.mark.parametrize(("index", "part"), [(4, "p_I"), (8, "omega_B"), (12, "v_B")])
def test_reset_refuses_a_state_beyond_the_physical_range(env_id, index, part):
    """A finite but absurd start state (1e300) is an input error at reset, not an overflow later."""
    env = gym.make(env_id).unwrapped
    x = initial_state()
    x[index] = 1e300
    with pytest.raises(ValueError, match=rf"options\['state'\]: {part} component 1e\+300"):
        env.reset(options={"state": x})
    x[index] = 0.5 * MAX_STATE_MAGNITUDE * (1e-6 if part == "omega_B" else 1e-3)  # large but physical
    env.reset(options={"state": x})
