"""The native vector env of FreeFlyerExcitation-v0 (docs/vector_env.md): the same episodes as the
single env, its stacked integrator, the batched estimator, Gymnasium's vector API.  The
equivalence tests run on both backends (docs/vector_env.md#the-numba-accelerator): the numba
kernels (skipped without numba) and the numpy path."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from adaptive.accelerate import numba_available
from adaptive.batch import STATUS_CODES, BatchEstimator, batch_is_pd_pseudo_inertia
from adaptive.estimator import OnlineEstimator, RejectedStepWarning
from adaptive.inertia import is_pd_pseudo_inertia
from adaptive.robots import PRESETS
from adaptive.signals import paper_excitation
from freeflyer_env import EXCITATION_ID
from freeflyer_env.dynamics import RigidBodyModel, initial_state, integrate_interval, simulate
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv, normalised_errors, random_robot
from freeflyer_env.envs.excitation_vector import (
    FreeFlyerExcitationVectorEnv,
    batch_normalised_errors,
    batch_truth_terms,
)
from freeflyer_env.envs.vector_physics import StackedModels, integrate_intervals

#: Both paths of the vector env's kernels (the numba one needs the ``fast`` extra).
BACKENDS = [
    pytest.param("numba", marks=pytest.mark.skipif(not numba_available(), reason="numba not installed")),
    "numpy",
]


def mixed_actions(n_steps: int, n_envs: int, seed: int = 1) -> np.ndarray:
    """Actions (T, B, 6): env 0 torques only (the mass stays undetermined: the insufficient-excitation
    path), env 1 a fast spin (several substeps, rejected steps, terminations), the others noisy
    multisines."""
    rng = np.random.default_rng(seed)
    k = np.arange(n_steps)[:, None, None]
    f = np.arange(1, 7)[None, None, :] * (1.0 + 0.1 * np.arange(n_envs)[None, :, None])
    a = 0.3 * np.sin(0.05 * k * f) + 0.2 * rng.standard_normal((n_steps, n_envs, 6))
    a[:, 0, 3:] = 0.0
    a[:, 1, :3] = 1.0
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def compare_with_single_envs(
    n_envs: int, n_steps: int, seed: int, backend: str = "auto", **kwargs
) -> dict[str, float]:
    """Step the vector env and n single envs (seeds seed + i) with the same actions; the largest
    differences, and the counts of ended episodes and SDP reads."""
    venv = FreeFlyerExcitationVectorEnv(n_envs, backend=backend, **kwargs)
    assert venv.backend == backend or backend == "auto"
    singles = [FreeFlyerExcitationEnv(backend="numpy", **kwargs) for _ in range(n_envs)]
    obs_v, _ = venv.reset(seed=seed)
    obs_s = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    assert np.array_equal(obs_v, np.array(obs_s))
    stats = dict(state=0.0, estimate=0.0, obs=0.0, reward=0.0, ended=0, terminated=0)
    for a in mixed_actions(n_steps, n_envs):
        obs_v, rew_v, term_v, trunc_v, info_v = venv.step(a)
        for i, env in enumerate(singles):
            obs, rew, term, trunc, info = env.step(a[i])
            assert (term, trunc) == (bool(term_v[i]), bool(trunc_v[i]))
            vec_obs, vec_pi = obs_v[i], info_v["estimate_pi"][i]
            if term or trunc:
                assert info_v["_final_obs"][i] and info_v["_final_info"][i]
                vec_obs, vec_pi = info_v["final_obs"][i], info_v["final_info"]["estimate_pi"][i]
                stats["ended"] += 1
                stats["terminated"] += term
            else:
                stats["state"] = max(stats["state"], np.abs(venv._states[i] - env.state).max())
            stats["estimate"] = max(
                stats["estimate"],
                np.linalg.norm(vec_pi - info["estimate_pi"]) / np.linalg.norm(info["estimate_pi"]),
            )
            stats["obs"] = max(stats["obs"], np.abs(vec_obs - obs).max())
            stats["reward"] = max(stats["reward"], abs(rew_v[i] - rew))
            if term or trunc:
                obs, _ = env.reset()
                assert np.abs(obs - obs_v[i]).max() <= 1e-12  # the same-step autoreset's first obs
    return stats


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_episodes_as_the_single_env(backend):
    """5 robots, 3 s episodes, 260 steps: every sub-env's states within 1e-12 of the single env's,
    estimates within 1e-9 relative, observations and rewards to rounding, through terminations,
    truncations and autoresets."""
    stats = compare_with_single_envs(5, 260, seed=7, backend=backend, duration=3.0)
    assert stats["ended"] >= 15 and stats["terminated"] >= 1
    assert stats["state"] <= 1e-12
    assert stats["estimate"] <= 1e-9
    assert stats["obs"] <= 1e-8 and stats["reward"] <= 1e-8


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_episodes_at_the_default_duration(backend):
    stats = compare_with_single_envs(3, 420, seed=100, backend=backend)
    assert stats["ended"] >= 3
    assert stats["state"] <= 1e-12 and stats["estimate"] <= 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
def test_sdp_path_is_exercised_and_matches(backend):
    """Forces only (env 0): the mass is determined while the inertia is barely excited, so the LS
    fits are often inconsistent and the consistent estimate is the SDP's, the same in both envs.
    (Torques only would leave the mass undetermined: insufficient_excitation, no SDP at all;
    docs/estimation.md#identifiability-from-the-data.)"""
    venv = FreeFlyerExcitationVectorEnv(2, backend=backend, duration=5.0)
    single = FreeFlyerExcitationEnv(backend="numpy", duration=5.0)
    venv.reset(seed=0)
    single.reset(seed=0)
    actions = mixed_actions(99, 2)
    k = np.arange(99)[:, None]
    actions[:, 0, :3] = 0.0
    actions[:, 0, 3:] = 0.3 * np.sin(0.05 * k * np.arange(1, 4)[None, :])
    solves = 0
    for a in actions:
        _, _, _, _, info_v = venv.step(a)
        _, _, _, _, info = single.step(a[0])
        est = venv._estimator
        solves += int(est.from_data[0] and not est.ls_consistent[0] and venv._steps[0] % 5 == 0)
        pi_v = info_v["estimate_pi"][0]
        assert np.linalg.norm(pi_v - info["estimate_pi"]) <= 1e-9 * np.linalg.norm(info["estimate_pi"])
        assert is_pd_pseudo_inertia(pi_v.tolist(), 0.0)
    assert solves >= 3 and single.estimator.solver_stats.n_solves >= 3


@pytest.mark.parametrize("i", [0, 2])
def test_each_sub_env_passes_check_env(i):
    venv = FreeFlyerExcitationVectorEnv(3, duration=2.0)
    with pytest.warns(UserWarning, match="infinity"):  # unbounded state entries are documented
        check_env(venv.envs[i], skip_render_check=True)


def test_make_vec_gives_the_native_env_and_gymnasium_conventions():
    venv = gym.make_vec(EXCITATION_ID, num_envs=4, duration=1.0)
    native = venv.unwrapped
    assert isinstance(native, FreeFlyerExcitationVectorEnv)
    assert native.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    obs, info = venv.reset(seed=0)
    assert obs.shape == (4, 35) and venv.observation_space.contains(obs)
    assert venv.single_action_space.shape == (6,)
    for _ in range(20):
        obs, _, term, trunc, info = venv.step(venv.action_space.sample() * 0.1)
    assert trunc.all() and not term.any()  # 1 s = 20 steps
    assert info["_final_obs"].all() and info["final_info"]["_error"].all()
    assert np.all(info["time"] == 0.0) and np.all(info["elapsed_steps"] == 0)
    venv.close()
    sync = gym.make_vec(EXCITATION_ID, num_envs=2, vectorization_mode="sync", duration=1.0)
    assert not isinstance(sync.unwrapped, FreeFlyerExcitationVectorEnv)
    sync.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"position_noise_std": 1e-3}, "position_noise_std"),
        ({"attitude_noise_std": 1e-3}, "attitude_noise_std"),
        ({"payloads": "random"}, "payloads"),
        ({"estimator_method": "dqvi"}, "estimator_method"),
        ({"render_mode": "rgb_array"}, "render_mode"),
        ({"num_envs": 0}, "num_envs"),
        ({"duration": -1.0}, "duration"),
    ],
)
def test_unsupported_configurations(kwargs, match):
    kwargs = {"num_envs": 2, **kwargs}
    with pytest.raises(ValueError, match=match):
        FreeFlyerExcitationVectorEnv(**kwargs)


def test_bad_actions_and_step_before_reset():
    venv = FreeFlyerExcitationVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 6)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        venv.step(np.zeros((3, 6)))
    bad = np.zeros((2, 6))
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"actions: non-finite values in rows \[1\]"):
        venv.step(bad)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])


# ------------------------------------------------------------------ stacked integrator
@pytest.mark.parametrize("backend", BACKENDS)
def test_stacked_integrator_matches_the_scalar_path(backend):
    """Random robots and states, some spinning (several substeps): every row as integrate_interval."""
    rng = np.random.default_rng(3)
    names = list(PRESETS)
    models = [RigidBodyModel(random_robot(rng, PRESETS[names[i % 5]])) for i in range(24)]
    X = np.array(
        [
            initial_state(
                rng.standard_normal(4),
                rng.standard_normal(3),
                rng.standard_normal(3) * (4.0 if i % 4 == 0 else 0.5),
                rng.standard_normal(3) * 0.1,
            )
            for i in range(24)
        ]
    )
    W = rng.standard_normal((24, 6))
    D = 1e-3 * rng.standard_normal((24, 6))
    for dist in (None, D):
        got = integrate_intervals(X, StackedModels(models), W, 0.05, dist, backend)
        want = np.array(
            [
                integrate_interval(X[i], models[i], W[i], 0.05, None if dist is None else dist[i])
                for i in range(24)
            ]
        )
        assert np.abs(got - want).max() <= 1e-13


def test_stacked_models_validate():
    with pytest.raises(ValueError, match="models"):
        StackedModels([])
    with pytest.raises(ValueError, match="RigidBodyModel"):
        StackedModels([PRESETS["paper"]])


# ------------------------------------------------------------------ batched estimator
def _streams(names, n, h=0.05):
    out = []
    for i, name in enumerate(names):
        W = paper_excitation(n, h) * (1.0 + 0.3 * i) + 0.01 * np.random.default_rng(i).standard_normal((n, 6))
        if i == 2:
            W[100:140] *= 6.0  # a fast spin: rejected steps
        X = simulate(initial_state(), PRESETS[name], W, h)
        out.append((np.concatenate([X[:, 4:7], X[:, 0:4]], axis=1), W))
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_batch_estimator_matches_online_estimators(backend):
    """Three robots (one with rejected steps): the same estimate, status and Cholesky test as three
    OnlineEstimator(dqvi4, consistency="lazy", smooth="none") at every sample."""
    names = ["paper", "astrobee", "paper_iii"]
    streams = _streams(names, 300)
    batch = BatchEstimator(3, 0.05, backend=backend)
    batch.reset(np.arange(3), np.array([PRESETS[n].pi for n in names]))
    single = [
        OnlineEstimator("dqvi4", 0.05, prior=PRESETS[n], consistency="lazy", smooth="none") for n in names
    ]
    worst = 0.0
    for k in range(300):
        batch.update(np.array([s[0][k] for s in streams]), np.array([s[1][k] for s in streams]))
        for i, est in enumerate(single):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RejectedStepWarning)
                r = est.update(k * 0.05, streams[i][0][k], streams[i][1][k])
            assert STATUS_CODES[batch.status[i]] is r.status and batch.from_data[i] == r.from_data
            assert batch.n_rows[i] == r.n_rows
            if r.ls_consistent is not None:
                assert batch.ls_consistent[i] == r.ls_consistent
            worst = max(worst, np.linalg.norm(batch.pi[i] - r.pi) / np.linalg.norm(r.pi))
    assert worst <= 1e-12
    assert single[2]._stencil.n_rejected_steps > 0 and batch.n_rows[0] > 1000
    sv = batch.information_singular_values(np.ones(10))
    assert np.allclose(sv[0], single[0].information_singular_values(), rtol=1e-10)


@pytest.mark.parametrize("backend", BACKENDS)
def test_batch_estimator_validates(backend):
    with pytest.raises(ValueError, match="n:"):
        BatchEstimator(0, 0.05, backend=backend)
    with pytest.raises(ValueError, match="h:"):
        BatchEstimator(2, -1.0, backend=backend)
    est = BatchEstimator(2, 0.05, backend=backend)
    with pytest.raises(ValueError, match="prior_pi"):
        est.reset([0], -PRESETS["paper"].pi)
    est.reset([0, 1], PRESETS["paper"].pi)
    pose = np.array([[0.0, 0, 0, 1, 0, 0, 0]] * 2)
    with pytest.raises(ValueError, match="shapes"):
        est.update(pose[:1], np.zeros((1, 6)))
    with pytest.raises(ValueError, match="finite"):
        est.update(pose, np.full((2, 6), np.inf))
    with pytest.raises(ValueError, match="quaternion"):
        est.update(pose * 2.0, np.zeros((2, 6)))
    assert np.all(est.n_samples == 0)  # state unchanged by the rejected calls


def test_batched_pure_functions_match_the_scalar_ones():
    rng = np.random.default_rng(0)
    pis = np.array([random_robot(rng, PRESETS[n]).pi for n in PRESETS for _ in range(4)])
    assert np.all(batch_is_pd_pseudo_inertia(pis, 1e-6))
    bad = pis.copy()
    bad[::3, 9] *= -1.0
    want = np.array([is_pd_pseudo_inertia(p.tolist(), 1e-6) for p in bad])
    assert np.array_equal(batch_is_pd_pseudo_inertia(bad, 1e-6), want)
    est = pis * (1.0 + 0.05 * rng.standard_normal(pis.shape))
    got = batch_normalised_errors(est, pis)
    want = np.array([normalised_errors(e, t) for e, t in zip(est, pis, strict=True)])
    assert np.allclose(got, want, rtol=1e-12, atol=0.0)
    # with the episode's truth terms kept by the caller: the same values; m_est <= 0 gives inf
    est[::4, 9] = -est[::4, 9]
    terms = batch_truth_terms(pis, 0.05)
    assert np.array_equal(batch_normalised_errors(est, pis, 0.05, terms), batch_normalised_errors(est, pis))
    assert np.all(np.isinf(batch_normalised_errors(est, pis, 0.05, terms)[::4, 1]))


def test_dynamics_public_names_for_the_stacked_integrator():
    """The stacked integrator reads the simulator's tableau and model constants through public
    names, which are the private ones the scalar kernel uses (kept working)."""
    from freeflyer_env import dynamics
    from freeflyer_env.dynamics import DOP853_TABLEAU

    assert DOP853_TABLEAU.c is dynamics._DOP853_C
    assert DOP853_TABLEAU.a is dynamics._DOP853_A
    assert DOP853_TABLEAU.b is dynamics._DOP853_B
    assert len(DOP853_TABLEAU.a) == len(DOP853_TABLEAU.c) == 12
    model = RigidBodyModel(PRESETS["paper"])
    assert model.constants is model._consts and len(model.constants) == 30
    assert model.constants[0] == model.params.mass


def test_batched_relative_pose_z_matches_the_stencil():
    """The tensor form of the relative-pose polynomials = the stencil's scalar formulas (including
    the sign flip to c >= 0), on random poses."""
    from adaptive.batch import batch_relative_pose_z
    from adaptive.stencil_tables import _relative_pose_z

    rng = np.random.default_rng(3)
    P, Q = rng.standard_normal((2, 300, 7))
    P[:, 3:] /= np.linalg.norm(P[:, 3:], axis=1)[:, None]
    Q[:, 3:] /= np.linalg.norm(Q[:, 3:], axis=1)[:, None]
    z = batch_relative_pose_z(P, Q)
    ref = np.array([_relative_pose_z(list(a), list(b)) for a, b in zip(P, Q, strict=True)])
    assert np.all(z[:, 0] >= 0.0)
    np.testing.assert_allclose(z, ref, rtol=0, atol=1e-14)
