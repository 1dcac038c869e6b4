"""The single FreeFlyerExcitation-v0 on the compiled kernels
(docs/vector_env.md#the-single-env-on-the-compiled-kernels): the numpy step's episodes, the backend
choice, bad input, the estimator's read API, pickling."""

from __future__ import annotations

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

from adaptive.accelerate import numba_available
from adaptive.estimator import OnlineEstimator
from freeflyer_env import EXCITATION_ID
from freeflyer_env.envs.excitation import EXCITATION_REWARD_TERMS, BatchRobotEstimator, FreeFlyerExcitationEnv
from freeflyer_env.payload import Payload, grasp

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba not installed (the fast extra)")

@pytest.fixture(autouse=True)
def _auto_backend(monkeypatch):
    """``backend="auto"`` means the compiled step here, whatever FREEFLYER_BACKEND says outside."""
    monkeypatch.delenv("FREEFLYER_BACKEND", raising=False)


INF = {"max_position_error": float("inf"), "max_angular_velocity": float("inf")}


def actions(n: int, seed: int = 0, scale: float = 0.5) -> np.ndarray:
    """Noisy multisines past the box [-1, 1] (clipped by the env), float32 as a policy's."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)[:, None]
    a = 0.3 * np.sin(0.2 * k * np.arange(1, 7)[None, :]) + scale * rng.standard_normal((n, 6))
    return np.clip(a, -1.5, 1.5).astype(np.float32)


def compare(kwargs: dict, seed: int, acts: np.ndarray) -> dict[str, float]:
    """Run the compiled and the numpy step with the same seed and actions (resetting after each
    episode end); the largest differences and counts."""
    fast = FreeFlyerExcitationEnv(backend="numba", **kwargs)
    ref = FreeFlyerExcitationEnv(backend="numpy", **kwargs)
    assert fast.backend == "numba" and ref.backend == "numpy"
    of, inf = fast.reset(seed=seed)
    orf, inr = ref.reset(seed=seed)
    assert np.array_equal(of, orf)
    w = dict(state=0.0, estimate=0.0, obs=0.0, reward=0.0, ended=0, terminated=0, statuses=set())
    for a in acts:
        of, rf, tf, uf, inf = fast.step(a)
        orf, rr, tr, ur, inr = ref.step(a)
        assert (tf, uf) == (tr, ur)
        assert type(rf) is type(rr) and rf == sum(inf[t] for t in EXCITATION_REWARD_TERMS)
        assert inf.keys() == inr.keys()
        for key in inr:
            assert type(inf[key]) is type(inr[key]), key
        for key in ("estimate_status", "nominal", "event", "outside_workspace", "over_speed", "time"):
            assert inf[key] == inr[key], key
        for key in ("pose_I", "twist_B", "wrench_B", "params", "wrench_commanded_B"):
            w["state"] = max(w["state"], float(np.abs(inf[key] - inr[key]).max()))
        w["state"] = max(w["state"], float(np.abs(fast.state - ref.state).max()))
        pi = inr["estimate_pi"]
        rel = float(np.linalg.norm(inf["estimate_pi"] - pi) / np.linalg.norm(pi))
        w["estimate"] = max(w["estimate"], rel)
        w["obs"] = max(w["obs"], float(np.abs(of - orf).max()))
        w["reward"] = max(w["reward"], abs(rf - rr))
        w["statuses"].add(inr["estimate_status"])
        if tf or uf:
            w["ended"] += 1
            w["terminated"] += tf
            of, _ = fast.reset()
            orf, _ = ref.reset()
            assert np.array_equal(of, orf)
            assert fast.np_random.bit_generator.state == ref.np_random.bit_generator.state
    w["sdp"] = (fast.estimator.solver_stats.n_solves, ref.estimator.solver_stats.n_solves)
    return w


def test_same_episodes_as_the_numpy_step_at_the_defaults():
    """Default settings (five presets, actuation noise and disturbance), 2 s episodes with
    terminations: states within 1e-12, estimates within 1e-9 relative, observations and rewards to
    1e-9, the same ends, statuses, info keys and types, and generators."""
    w = compare({"duration": 2.0}, 3, actions(300, 1, scale=0.8))
    assert w["ended"] >= 5 and w["terminated"] >= 1
    assert {"warming_up", "converged"} <= w["statuses"]
    assert w["state"] <= 1e-12 and w["estimate"] <= 1e-9
    assert w["obs"] <= 1e-9 and w["reward"] <= 1e-9


def test_same_episodes_through_sdp_reads():
    """Forces only: the LS fit is often inconsistent, so the estimate is the SDP's (read every
    step with solve_every=1), through the same warm-started solves in both."""
    a = actions(120, 2, scale=0.1)
    a[:, :3] = 0.0
    w = compare({"robots": "paper", "solve_every": 1, **INF}, 0, a)
    assert w["sdp"][0] >= 5 and w["sdp"][0] == w["sdp"][1]
    assert w["state"] <= 1e-12 and w["estimate"] <= 1e-9 and w["reward"] <= 1e-9


def test_same_episodes_with_twist_noise_and_no_actuation_noise():
    kwargs = {
        "angular_velocity_noise_std": 1e-3,
        "linear_velocity_noise_std": 1e-3,
        "torque_noise_std": 0.0,
        "force_noise_std": 0.0,
        **INF,
    }
    w = compare(kwargs, 5, actions(150, 3))
    assert w["state"] <= 1e-12 and w["estimate"] <= 1e-9 and w["obs"] <= 1e-9


def test_backend_choice(monkeypatch):
    assert FreeFlyerExcitationEnv().backend == "numba"
    env = FreeFlyerExcitationEnv(backend="numpy")
    assert env.backend == "numpy" and isinstance(env.estimator, OnlineEstimator)
    monkeypatch.setenv("FREEFLYER_BACKEND", "numpy")
    assert FreeFlyerExcitationEnv().backend == "numpy"
    monkeypatch.delenv("FREEFLYER_BACKEND")
    # configurations the batched estimator does not support: the numpy step under "auto"
    for kwargs in (
        {"position_noise_std": 1e-3},
        {"payloads": [grasp(1.0, Payload.box(1.0, [0.2] * 3, [0.3, 0.0, 0.0]))]},
        {"estimator_method": "dqvi"},
        {"render_mode": "rgb_array"},
    ):
        assert FreeFlyerExcitationEnv(**kwargs).backend == "numpy"
        with pytest.raises(ValueError, match="backend"):
            FreeFlyerExcitationEnv(backend="numba", **kwargs)
    with pytest.raises(ValueError, match="backend"):
        FreeFlyerExcitationEnv(backend="fortran")
    # numba missing: the Python step under "auto", an ImportError for an explicit "numba"
    with monkeypatch.context() as m:
        m.setattr("adaptive.accelerate.numba_available", lambda: False)
        assert FreeFlyerExcitationEnv().backend == "numpy"
        with pytest.raises(ImportError, match="numba"):
            FreeFlyerExcitationEnv(backend="numba")
    env = FreeFlyerExcitationEnv()
    assert env.backend == "numba"
    with pytest.raises(ValueError, match="payloads"):
        env.reset(seed=0, options={"payloads": [grasp(1.0, Payload.box(1.0, [0.2] * 3, [0.3, 0.0, 0.0]))]})


def test_gym_make_and_check_env():
    env = gym.make(EXCITATION_ID)
    assert env.unwrapped.backend == "numba"
    with pytest.warns(UserWarning, match="infinity"):  # unbounded state entries are documented
        check_env(env.unwrapped, skip_render_check=True)


def test_bad_actions_leave_the_env_unchanged():
    env = FreeFlyerExcitationEnv()
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(6))
    env.reset(seed=0)
    env.step(np.full(6, 0.2))
    state, rng_state = env.state, env.np_random.bit_generator.state
    for bad, match in (
        (np.array([0.0, math.nan, 0, 0, 0, 0]), "non-finite"),
        (np.array([0.0, 0, math.inf, 0, 0, 0]), "non-finite"),
        (np.zeros(5), "shape"),
        ("abcdef", "6 numbers"),
    ):
        with pytest.raises(ValueError, match=match):
            env.step(bad)
        assert np.array_equal(env.state, state) and env.elapsed_steps == 1
        assert env.np_random.bit_generator.state == rng_state


def test_estimator_read_api():
    """The view of the one-robot batched estimator answers as an OnlineEstimator on the same data."""
    fast, ref = FreeFlyerExcitationEnv(backend="numba", robots="paper"), FreeFlyerExcitationEnv(
        backend="numpy", robots="paper"
    )
    fast.reset(seed=4)
    ref.reset(seed=4)
    assert isinstance(fast.estimator, BatchRobotEstimator)
    assert fast.estimate.status == ref.estimate.status and fast.estimate.n_rows == 0
    for a in actions(60, 4):
        fast.step(a)
        ref.step(a)
    a, b = fast.estimator, ref.estimator
    assert (a.n_rows, a.n_samples) == (b.n_rows, b.n_samples)
    ea, eb = a.estimate, b.estimate
    assert ea.status == eb.status and ea.from_data == eb.from_data and ea.ls_consistent == eb.ls_consistent
    assert ea.t == pytest.approx(eb.t) and ea.rss == pytest.approx(eb.rss, rel=1e-9)
    np.testing.assert_allclose(ea.pi, eb.pi, rtol=1e-9)
    scale = np.arange(1.0, 11.0)
    np.testing.assert_allclose(a.information_matrix(scale), b.information_matrix(scale), rtol=1e-10)
    sv_a, sv_b = a.information_singular_values(scale), b.information_singular_values(scale)
    np.testing.assert_allclose(sv_a, sv_b, rtol=1e-10)
    Ra, za = a.fit_factors()
    Rb, zb = b.fit_factors()
    np.testing.assert_allclose(Ra.T @ Ra, Rb.T @ Rb, rtol=1e-10)
    np.testing.assert_allclose(Ra.T @ za, Rb.T @ zb, rtol=1e-9)
    ca, cb = a.consistent_estimate(), b.consistent_estimate()
    np.testing.assert_allclose(ca.pi, cb.pi, rtol=1e-9)
    assert ca.from_data == cb.from_data


@pytest.mark.parametrize("clone_of", [lambda env: pickle.loads(pickle.dumps(env)), copy.deepcopy])
def test_pickled_compiled_env_continues_identically(clone_of):
    env = FreeFlyerExcitationEnv(robots="paper", solve_every=1)
    env.reset(seed=3)
    acts = actions(80, 5)
    for a in acts[:25]:
        env.step(a)
    clone = clone_of(env)
    assert clone.backend == "numba" and clone._fast.F is not env._fast.F
    for a in acts[25:]:
        oa, ra, ta, ua, ia = env.step(a)
        ob, rb, tb, ub, ib = clone.step(a)
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb and (ta, ua) == (tb, ub)
        np.testing.assert_array_equal(ia["estimate_pi"], ib["estimate_pi"])
        np.testing.assert_array_equal(env.state, clone.state)
    assert env.estimator.solver_stats.n_solves == clone.estimator.solver_stats.n_solves
