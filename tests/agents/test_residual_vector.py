"""The residual excitation on the native vector env (agents/residual_vector.py,
docs/sweeps.md#residual-training-on-the-native-vector-env): the same episodes as the residual
wrapper on single envs in SB3's DummyVecEnv, batched maps equal to the single ones, PPO on it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from adaptive.accelerate import numba_available
from adaptive.information import Multisine
from agents.residual import hold_wrench, make_residual_vec_env, residual_action
from agents.residual_vector import (
    ResidualExcitationVectorWrapper,
    batch_design_actions,
    batch_hold_wrench,
    batch_residual_action,
    make_residual_native_venv,
    make_residual_venv,
)
from freeflyer_env import EXCITATION_ID
from freeflyer_env.envs.excitation_vector import FreeFlyerExcitationVectorEnv

BACKENDS = [
    pytest.param("numba", marks=pytest.mark.skipif(not numba_available(), reason="numba not installed")),
    "numpy",
]


def residual_actions(n_steps: int, n_envs: int, seed: int = 5) -> np.ndarray:
    """Residual actions (T, B, 6) as PPO gives them (float32), partly beyond [−1, 1] (the clips)."""
    rng = np.random.default_rng(seed)
    return (1.3 * rng.standard_normal((n_steps, n_envs, 6))).astype(np.float32)


def compare_native_with_dummy(
    n_envs: int,
    n_steps: int,
    seed: int,
    hold: float,
    backend: str,
    barrier: bool = False,
    cost: float = 0.0,
    info: float = 0.0,
    **env_kwargs,
) -> dict[str, float]:
    """Step both SB3 vector envs with the same residual actions; the largest relative differences
    of observations (terminal ones included), rewards and final errors, and the episode ends."""
    dummy = make_residual_vec_env(n_envs, seed, env_kwargs, 0.25, "dummy", hold, barrier, cost, info)
    native = make_residual_native_venv(
        n_envs, seed, 0.25, hold, env_kwargs=env_kwargs, backend=backend,
        box_barrier=barrier, residual_cost=cost, information_weight=info,
    )  # fmt: skip
    obs_d, obs_n = dummy.reset(), native.reset()
    assert obs_n.shape == obs_d.shape == (n_envs, 43)

    def rel(a, b):
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))

    stats = dict(obs=rel(obs_n, obs_d), reward=0.0, error=0.0, episode_r=0.0, terminated=0)
    ends = np.zeros(n_envs, dtype=int)
    for r in residual_actions(n_steps, n_envs):
        obs_d, rew_d, done_d, infos_d = dummy.step(r)
        obs_n, rew_n, done_n, infos_n = native.step(r)
        assert np.array_equal(done_n, done_d)
        stats["obs"] = max(stats["obs"], rel(obs_n, obs_d))
        stats["reward"] = max(stats["reward"], rel(rew_n, rew_d))
        for i in np.flatnonzero(done_d).tolist():
            d, n = infos_d[i], infos_n[i]
            ends[i] += 1
            assert n["TimeLimit.truncated"] == d["TimeLimit.truncated"]
            stats["terminated"] += not d["TimeLimit.truncated"]
            assert n["episode"]["l"] == d["episode"]["l"]
            stats["episode_r"] = max(stats["episode_r"], abs(n["episode"]["r"] - d["episode"]["r"]))
            stats["error"] = max(stats["error"], abs(n["error"] - d["error"]) / d["error"])
            stats["obs"] = max(stats["obs"], rel(n["terminal_observation"], d["terminal_observation"]))
    dummy.close()
    native.close()
    stats["min_ends"] = int(ends.min())
    return stats


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("hold", [0.0, 0.3])
def test_same_episodes_as_the_dummy_residual_venv(backend, hold):
    """3 robots, 2 s episodes, 130 steps (≥ 3 episode ends each, terminations at 1 rad/s among
    them): observations (the design's phase and
    the nominal features included), rewards and the episodes' final errors agree to the vector
    env's rounding (docs/vector_env.md#equivalence), terminal observations too; dones exactly."""
    stats = compare_native_with_dummy(
        3, 130, seed=11, hold=hold, backend=backend, duration=2.0, max_angular_velocity=1.0
    )
    assert stats["min_ends"] >= 2 and 1 <= stats["terminated"] < 3 * stats["min_ends"]
    assert stats["obs"] <= 1e-9
    assert stats["reward"] <= 1e-6  # both venvs hand SB3 float32 rewards: one float32 rounding
    assert stats["error"] <= 1e-9
    assert stats["episode_r"] <= 2e-6  # Monitor rounds the return to 6 decimals


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_episodes_with_the_box_barrier_and_the_residual_cost(backend):
    """As above with the box barrier on, the L2 residual cost and the dense information reward in
    the reward: the same episodes on both vector envs."""
    stats = compare_native_with_dummy(
        3, 130, seed=11, hold=0.0, backend=backend, barrier=True, cost=0.05, info=0.1, duration=2.0,
        max_angular_velocity=1.0,
    )  # fmt: skip
    assert stats["min_ends"] >= 2
    assert stats["obs"] <= 1e-9
    assert stats["reward"] <= 1e-6
    assert stats["error"] <= 1e-9
    # no episode_r check: SB3's Monitor sits inside the single wrapper and sums the env's own
    # reward, the native adapter sums the shaped reward PPO learns from (checked above)


@pytest.mark.parametrize("backend", BACKENDS)
def test_barrier_actions_equal_the_single_wrappers_row_by_row(backend):
    """In a 0.3 m box, where the barrier acts on most steps: for the same last observation, the
    vector wrapper's applied actions are the single wrappers' (the barrier is a threshold, so a
    1e-12 difference of the states can flip a decision later and the episodes need not stay
    equal; the map itself must)."""
    kw = dict(duration=2.0, workspace_half_width=0.3)
    dummy = make_residual_vec_env(3, 11, kw, 0.25, "dummy", 0.0, True)
    native = make_residual_native_venv(3, 11, 0.25, 0.0, env_kwargs=kw, backend=backend, box_barrier=True)
    dummy.reset(), native.reset()
    wrapper = native.venv
    acted = 0
    for r in residual_actions(90, 3):
        got = wrapper.actions(r)
        for i, single in enumerate(dummy.envs):
            single._last_obs = wrapper._last_obs[i]
            want = single.action(r[i])
            assert np.allclose(got[i], want, rtol=0.0, atol=1e-12)
            plain = residual_action(single._base_action, r[i], 0.25)
            acted += not np.array_equal(want, plain)
        dummy.step(r), native.step(r)
    assert acted > 30


def test_batched_maps_equal_the_single_maps():
    rng = np.random.default_rng(0)
    base = rng.uniform(-1.0, 1.0, (20, 6)).astype(np.float32)
    r = 1.5 * rng.standard_normal((20, 6))
    out = batch_residual_action(base, r, 0.25)
    assert np.array_equal(
        out, np.array([residual_action(b, ri, 0.25) for b, ri in zip(base, r, strict=True)])
    )
    assert np.array_equal(batch_residual_action(base, np.zeros((20, 6)), 0.25), base.astype(np.float64))
    designs = [
        Multisine(rng.uniform(0, 1.2, 6), rng.uniform(0.05, 1, 6), rng.uniform(0, 6.3, 6)) for _ in range(20)
    ]
    t = 0.05 * rng.integers(0, 400, 20)
    got = batch_design_actions(
        np.array([d.amplitudes for d in designs]),
        np.array([2.0 * np.pi * d.frequencies_hz for d in designs]),
        np.array([d.phases_rad for d in designs]),
        t,
    )
    assert got.dtype == np.float32
    assert np.array_equal(got, np.array([d.action(ti) for d, ti in zip(designs, t, strict=True)]))
    obs = rng.standard_normal((20, 13))
    obs[:, 3:7] /= np.linalg.norm(obs[:, 3:7], axis=1, keepdims=True)
    obs[:10, 7:10] *= 0.1  # half below the spin threshold (no torque), half above
    ref, mass, inertia = rng.standard_normal((20, 3)), rng.uniform(1, 20, 20), rng.uniform(0.1, 3, 20)
    got = batch_hold_wrench(obs, ref, mass, inertia, 0.3, 0.5)
    want = np.array([hold_wrench(obs[i], ref[i], mass[i], inertia[i], 0.3, 0.5) for i in range(20)])
    assert np.all(got[:10, :3] == 0.0) and np.all(np.abs(got[10:, :3]) > 0.0)
    assert np.allclose(got, want, rtol=1e-13, atol=1e-13 * np.abs(want).max())


def test_bad_input():
    venv = FreeFlyerExcitationVectorEnv(2, duration=1.0)
    with pytest.raises(ValueError, match="residual_scale"):
        ResidualExcitationVectorWrapper(venv, residual_scale=1.5)
    with pytest.raises(ValueError, match="hold_natural_frequency"):
        ResidualExcitationVectorWrapper(venv, residual_scale=0.0, hold_natural_frequency=0.3)
    wrapped = ResidualExcitationVectorWrapper(venv)
    with pytest.raises(RuntimeError, match="reset"):
        wrapped.step(np.zeros((2, 6)))
    wrapped.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        wrapped.step(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="residual"):
        wrapped.step(np.full((2, 6), np.nan))
    with pytest.raises(ValueError, match="vec"):
        make_residual_venv(2, 0, {}, vec="async")
    with pytest.raises(ValueError, match="env"):
        ResidualExcitationVectorWrapper(_NotExcitation())


class _NotExcitation(FreeFlyerExcitationVectorEnv):
    """A vector env whose sub-envs lack the excitation env's public properties."""

    def __init__(self) -> None:
        super().__init__(1, duration=1.0)
        self.envs = [object()]


def test_zero_residual_is_the_design_and_restarts_after_autoreset():
    """Zero residual: the applied action is the design, bit for bit.  At a same-step autoreset the
    final observation carries the ended episode's design at its last time, and the new episode's
    design starts at t = 0 (its design entries are the new robot's design at 0)."""
    venv = ResidualExcitationVectorWrapper(gym.make_vec(EXCITATION_ID, num_envs=2, duration=1.0))
    assert isinstance(venv.unwrapped, FreeFlyerExcitationVectorEnv)
    obs, _ = venv.reset(seed=3)
    designs = [venv.designs(name, venv.envs[i].nominal) for i, name in enumerate(venv.design_names)]
    for k in range(20):
        base = obs[:, 35:41].astype(np.float32)
        assert all(np.array_equal(base[i], designs[i].action(0.05 * k)) for i in range(2))
        obs, _, term, trunc, infos = venv.step(np.zeros((2, 6), dtype=np.float32))
        assert np.array_equal(infos["design_action"], base)
        assert np.array_equal(infos["residual_action"], np.zeros((2, 6)))
    assert trunc.all() and not term.any()  # 1 s = 20 steps
    assert infos["final_info"]["_design_action"].all()
    for i in range(2):
        assert np.array_equal(infos["final_obs"][i][35:41], designs[i].action(1.0))
        new = venv.designs(venv.design_names[i], venv.envs[i].nominal)
        assert np.array_equal(obs[i, 35:41], new.action(0.0))
    assert venv.observation_space.contains(obs) and venv.single_observation_space.shape == (43,)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_ppo_trains_the_same_policy_on_the_native_residual_venv(tmp_path):
    """PPO through agents.train.train, 2048 steps on 8 robots with the hold: the native residual
    venv gives the training of the DummyVecEnv one (the policy sees float32 observations, equal
    once the vector env's rounding is cast away): the same episode returns and final errors in
    progress.csv and the same weights, to float32 rounding."""
    import torch

    from agents import train as base

    runs = {}
    for vec in ("dummy", "native"):
        model = base.train(
            tmp_path / vec,
            timesteps=2048,
            seed=0,
            n_envs=8,
            vec=vec,
            env_kwargs={"duration": 2.0},
            ppo_kwargs={"n_steps": 128, "batch_size": 256, "n_epochs": 2},
            progress_every=1024,
            make_venv=lambda n, s, kwargs, v: make_residual_venv(n, s, kwargs, 0.25, v, 0.3),
        )
        assert model.num_timesteps >= 2048 and model.observation_space.shape == (43,)
        weights = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach().numpy()
        rows = (tmp_path / vec / "progress.csv").read_text().splitlines()[1:]
        runs[vec] = weights, np.array([[float(x) for x in row.split(",")] for row in rows])
    (w_d, p_d), (w_n, p_n) = runs["dummy"], runs["native"]
    assert np.allclose(w_n, w_d, rtol=1e-5, atol=1e-6)
    assert np.array_equal(p_n[:, [0, 2]], p_d[:, [0, 2]]) and p_d[-1, 2] >= 40  # steps, episodes
    assert np.allclose(p_n[:, 3:], p_d[:, 3:], rtol=1e-6)  # mean return, median final error
