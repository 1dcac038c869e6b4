"""FreeFlyerExcitation-v0: Gymnasium/SB3 conventions, the reward's definition, randomised robots,
the estimator inside the env."""

from __future__ import annotations

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from adaptive.accelerate import numba_available
from adaptive.inertia import InertialParameters, group_errors
from adaptive.robots import ASTROBEE, PAPER_MAIN, PRESETS
from adaptive.signals import PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD
from freeflyer_env import EXCITATION_ID
from freeflyer_env.envs.excitation import (
    EXCITATION_OBSERVATION_LABELS,
    EXCITATION_REWARD_TERMS,
    FreeFlyerExcitationEnv,
    normalised_errors,
    random_robot,
)
from freeflyer_env.payload import Payload, grasp


@pytest.fixture(autouse=True, params=["numba", "numpy"])
def backend(request, monkeypatch):
    """Every test on both steps of the env (docs/vector_env.md#the-single-env-on-the-compiled-kernels):
    the compiled one (numba, where the configuration allows it) and the Python one."""
    if request.param == "numba" and not numba_available():
        pytest.skip("numba not installed (the fast extra)")
    monkeypatch.setenv("FREEFLYER_BACKEND", request.param)
    return request.param


NOISE_FREE = dict(
    torque_noise_std=0.0,
    force_noise_std=0.0,
    angular_accel_disturbance_std=0.0,
    linear_accel_disturbance_std=0.0,
)


def paper_action(k: int, dt: float = 0.05, scale: float = 1.0) -> np.ndarray:
    """The paper's multisine of the main robot as a normalised action (limits 2 Nm, 3 N)."""
    w = PAPER_AMPLITUDES * np.sin(2 * np.pi * PAPER_FREQUENCIES_HZ * k * dt + PAPER_PHASES_RAD)
    return (scale * w / np.array([2.0, 2, 2, 3, 3, 3])).astype(np.float32)


def rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), 0.0, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.copy(), r, info))
        if term or trunc:
            break
    return out


def test_gymnasium_check_env():
    env = FreeFlyerExcitationEnv()
    with pytest.warns(UserWarning, match="infinity"):  # unbounded state entries are documented
        check_env(env, skip_render_check=True)


def test_sb3_check_env_and_vector_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    sb3_check_env(FreeFlyerExcitationEnv(), warn=False)
    venv = make_vec_env(FreeFlyerExcitationEnv, n_envs=2, seed=3, vec_env_cls=DummyVecEnv)
    obs = venv.reset()
    assert obs.shape == (2, len(EXCITATION_OBSERVATION_LABELS))
    for _ in range(5):
        obs, rew, _done, _infos = venv.step(np.zeros((2, 6), dtype=np.float32))
    assert rew.shape == (2,) and np.all(np.isfinite(obs))
    venv.close()


def _assert_same_estimate(a, b) -> None:
    """The estimators' current answers are the same bit for bit (or both have none)."""
    ea, eb = a.estimator.estimate, b.estimator.estimate
    assert ea.status == eb.status and ea.n_rows == eb.n_rows
    assert (ea.pi is None and eb.pi is None) or np.array_equal(ea.pi, eb.pi)


@pytest.mark.parametrize("clone_of", [lambda env: pickle.loads(pickle.dumps(env)), copy.deepcopy])
@pytest.mark.parametrize(
    ("kwargs", "seed", "k_pickle"),
    [
        ({}, 4, 30),  # a converging fit
        # pickled between SDP solves (the LS fit is inconsistent at k = 11..18 for this seed with
        # solve_every=1: warm-started solves on both sides), then a grasp restarts the estimator
        ({"solve_every": 1, "payloads": [grasp(3.0, Payload.box(2.0, [0.3] * 3, [0.4, 0.2, 0.0]))]}, 3, 13),
    ],
)
def test_pickles_and_continues_identically(kwargs, seed, k_pickle, clone_of):
    """An unpickled (or deep-copied) env continues bit for bit: observations (with the estimate
    features), rewards, the env's estimate and the estimator's own answer, through warm-started SDP
    solves and a payload event."""
    env = FreeFlyerExcitationEnv(robots="paper", **kwargs)
    env.reset(seed=seed)
    for k in range(k_pickle):
        env.step(paper_action(k))
    solves_before = env.estimator.solver_stats.n_solves
    clone = clone_of(env)
    _assert_same_estimate(env, clone)
    events = 0
    for k in range(k_pickle, 80):
        oa, ra, ta, tra, ia = env.step(paper_action(k))
        ob, rb, tb, trb, ib = clone.step(paper_action(k))
        np.testing.assert_array_equal(oa, ob)  # physics, noise draws and the estimate features
        assert ra == rb and (ta, tra) == (tb, trb)
        np.testing.assert_array_equal(ia["estimate_pi"], ib["estimate_pi"])
        assert ia["estimate_status"] == ib["estimate_status"] and ia["error"] == ib["error"]
        _assert_same_estimate(env, clone)
        events += ia["event"] is not None
    assert env.estimator.solver_stats.n_solves == clone.estimator.solver_stats.n_solves
    if "solve_every" in kwargs:  # the case exercises what it claims to
        assert env.estimator.solver_stats.n_solves > solves_before + 2 and events == 1


def test_async_vector_env():
    venv = gym.make_vec(EXCITATION_ID, num_envs=2, vectorization_mode="async")
    obs, _ = venv.reset(seed=0)
    obs, rew, *_ = venv.step(np.zeros((2, 6), dtype=np.float32))
    assert obs.shape == (2, 35) and np.all(np.isfinite(rew))
    venv.close()


def test_registered_and_gym_make():
    env = gym.make(EXCITATION_ID, robots="astrobee", duration=1.0)
    assert isinstance(env.unwrapped, FreeFlyerExcitationEnv)
    env.reset(seed=0)
    n = 0
    while True:
        n += 1
        _, _, term, trunc, _ = env.step(np.zeros(6, dtype=np.float32))
        if term or trunc:
            break
    assert trunc and n == 20  # the env truncates itself after duration / control_dt steps


def test_observation_layout():
    env = FreeFlyerExcitationEnv(robots="paper", randomize=False, **NOISE_FREE)
    assert env.observation_space.shape == (len(EXCITATION_OBSERVATION_LABELS),) == (35,)
    obs, info = env.reset(seed=1)
    np.testing.assert_array_equal(obs[:3], info["pose_I"][:3])
    np.testing.assert_array_equal(obs[3:7], info["pose_I"][3:])
    np.testing.assert_array_equal(obs[7:13], info["twist_B"])
    assert obs[13] == 1.0 and np.all(obs[14:35] == 0.0)  # no rows yet; estimate = prior
    for k in range(40):
        obs, _, _, _, info = env.step(paper_action(k))
    assert obs[13] == pytest.approx(1.0 - 40 / 400)
    assert obs[34] == 1.0  # estimate from data
    pi = info["estimate_pi"]
    assert obs[24] == pytest.approx(math.log(pi[9] / PAPER_MAIN.mass))
    np.testing.assert_allclose(obs[25:28], (pi[6:9] / pi[9] - PAPER_MAIN.com_B) / 0.1)
    # eigenvalue features: log10(1 + eig(S RᵀR S)) / 10, S the documented column scale
    tr = np.trace(PAPER_MAIN.inertia_B)
    S = np.diag([tr / 2] * 6 + [0.5] * 3 + [5.0])
    lam = np.linalg.eigvalsh(S @ env.estimator.information_matrix() @ S)
    np.testing.assert_allclose(obs[14:24], np.log10(1 + lam) / 10, rtol=1e-6, atol=1e-9)


def test_reward_terms_sum_and_info():
    env = FreeFlyerExcitationEnv()
    _, info = env.reset(seed=5)
    assert all(info[t] == 0.0 for t in EXCITATION_REWARD_TERMS)
    rng = np.random.default_rng(0)
    for _ in range(60):
        _obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        assert r == sum(info[t] for t in EXCITATION_REWARD_TERMS)
        for key in (
            "estimate_pi",
            "estimate_status",
            "error",
            "error_inertia",
            "error_com",
            "error_mass",
            "outside_workspace",
            "over_speed",
            "nominal",
        ):
            assert key in info
        if term or trunc:
            break


def test_determinism():
    actions = [np.full(6, 0.3 * math.sin(0.2 * k), dtype=np.float32) for k in range(80)]
    a = rollout(FreeFlyerExcitationEnv(), 11, actions)
    b = rollout(FreeFlyerExcitationEnv(), 11, actions)
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        np.testing.assert_array_equal(ia["params"], ib["params"])
    c = rollout(FreeFlyerExcitationEnv(), 12, actions)
    assert not np.array_equal(a[0][2]["params"], c[0][2]["params"])  # another seed, another robot


def test_estimate_reward_telescopes_to_log_error_decrease():
    env = FreeFlyerExcitationEnv(robots="paper")
    _, info = env.reset(seed=2)
    e0 = info["error"]
    total = 0.0
    for k in range(400):
        _obs, _r, term, trunc, info = env.step(paper_action(k, scale=0.3))
        total += info["reward_estimate"]
        if term or trunc:
            break
    clip = lambda e: math.log10(min(max(e, 1e-5), 10.0))  # noqa: E731
    assert total == pytest.approx(clip(e0) - clip(info["error"]), abs=1e-9)
    assert info["error"] < 0.05 * e0  # the excitation made the estimate much better than the prior
    # e is the documented mean of the three errors of the reported estimate against the truth
    errs = normalised_errors(info["estimate_pi"], info["params"])
    assert info["error"] == pytest.approx(sum(errs) / 3)


def test_estimator_inside_env_converges_without_noise():
    env = FreeFlyerExcitationEnv(robots="paper", randomize=False, max_position_error=1e9, **NOISE_FREE)
    env.reset(seed=0)
    for k in range(300):
        _, _, _, _, info = env.step(paper_action(k))
    truth = InertialParameters.from_pi(info["params"])
    g = group_errors(InertialParameters.from_pi(info["estimate_pi"]), truth)
    # noise-free DQVI4 on commanded = applied wrenches: bias-limited, ~1e-5 (docs/richardson.md#checks)
    assert max(g.values()) < 1e-3


def test_zero_wrench_learns_little():
    env = FreeFlyerExcitationEnv(robots="paper")
    _, _info0 = env.reset(seed=3)
    for _ in range(400):
        _, _, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
        if term or trunc:
            break
    assert info["error"] > 0.1 and not term


def test_normalised_errors_match_group_errors_when_com_is_large():
    truth = PAPER_MAIN  # |r| = 0.122 m > the 0.05 m floor
    est = InertialParameters(5.2, np.array([0.06, 0.09, 0.04]), truth.inertia_B * 1.1)
    g = group_errors(est, truth)
    e = normalised_errors(est.pi, truth.pi)
    assert e == pytest.approx((g["inertia"], g["com"], g["mass"]), rel=1e-12)
    # CoM at B: absolute error divided by the floor
    e2 = normalised_errors(
        InertialParameters(9.58, np.array([0.01, 0, 0]), ASTROBEE.inertia_B).pi, ASTROBEE.pi
    )
    assert e2[1] == pytest.approx(0.01 / 0.05)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_random_robot_ranges(name):
    nominal = PRESETS[name]
    rng = np.random.default_rng(7)
    d0 = np.linalg.eigvalsh(nominal.inertia_C)
    for _ in range(30):
        r = random_robot(rng, nominal)
        assert r.is_physically_consistent()
        assert 0.8 <= r.mass / nominal.mass <= 1.25
        assert np.linalg.norm(r.com_B - nominal.com_B) <= 0.05 + 1e-12
        d = np.linalg.eigvalsh(r.inertia_C)
        assert np.all(d >= 0.8 * d0.min() - 1e-12) and np.all(d <= 1.25 * d0.max() + 1e-12)
    a = random_robot(np.random.default_rng(1), nominal)
    b = random_robot(np.random.default_rng(1), nominal)
    np.testing.assert_array_equal(a.pi, b.pi)


def test_workspace_speed_and_termination_penalties():
    env = FreeFlyerExcitationEnv(robots="paper", randomize=False, **NOISE_FREE)
    # start 1.1 m out along x, at rest: d = 0.1 m (0.4 of the 0.25 m margin)
    state = np.array([1.0, 0, 0, 0, 1.1, 0, 0, 0, 0, 0, 0, 0, 0])
    env.reset(seed=0, options={"state": state})
    _, _r, term, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert info["outside_workspace"] and not term
    assert info["reward_workspace"] == pytest.approx(-0.4, rel=1e-6)
    # 3 rad/s about a principal axis z (1.5x the 2 rad/s limit) and 0.6 m/s (1.2x 0.5 m/s) of a
    # robot with its CoM at B: a torque-free steady motion
    env = FreeFlyerExcitationEnv(robots="astrobee", randomize=False, **NOISE_FREE)
    state = np.array([1.0, 0, 0, 0, 0, 0, 0, 0, 0, 3.0, 0.6, 0, 0])
    env.reset(seed=0, options={"state": state})
    _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert info["over_speed"]
    assert info["reward_speed"] == pytest.approx(-(0.5 + 0.2), rel=1e-3)
    # tumbling (> 10 rad/s): terminated, penalty = 10 + 3 per step left
    state = np.array([1.0, 0, 0, 0, 0, 0, 0, 11.0, 0, 0, 0, 0, 0])
    env.reset(seed=0, options={"state": state})
    _, _, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
    assert term and not trunc
    assert info["reward_termination"] == pytest.approx(-(10.0 + 3.0 * 399))


def test_payload_event_restarts_estimator_and_rebaselines():
    box = Payload.box(2.0, [0.3, 0.3, 0.3], [0.4, 0.2, 0.0])
    env = FreeFlyerExcitationEnv(
        robots="paper", randomize=False, payloads=[grasp(6.0, box)], max_position_error=1e9, **NOISE_FREE
    )
    env.reset(seed=0)
    for k in range(400):
        _, _r, _, _, info = env.step(paper_action(k, scale=0.5))
        if info["event"] is not None:
            # new baseline: the pre-grasp estimate against the new truth; no reward for the jump
            errs = normalised_errors(info["estimate_pi"], info["params"])
            assert info["error"] == pytest.approx(sum(errs) / 3)
            event_params = info["params"].copy()
    np.testing.assert_array_equal(info["params"], event_params)
    g = group_errors(
        InertialParameters.from_pi(info["estimate_pi"]), InertialParameters.from_pi(info["params"])
    )
    assert max(g.values()) < 1e-2  # the estimate converged to the composite (robot + payload)


def test_reset_options_robot():
    env = FreeFlyerExcitationEnv()
    _, info = env.reset(seed=0, options={"robot": "astrobee"})
    np.testing.assert_array_equal(info["params"], ASTROBEE.pi)
    assert info["nominal"] == "astrobee" and info["error"] == 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"robots": []},
        {"robots": "nope"},
        {"duration": 0},
        {"mass_scale": (1.2, 0.9)},
        {"solve_every": 0},
        {"estimator_method": "fd"},
        {"workspace_half_width": -1},
        {"robot": "paper"},
    ],
)
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        FreeFlyerExcitationEnv(**kwargs)
