"""agents.evaluate.sde_predictor: a gSDE policy is sampled as in training
(docs/sweeps.md#the-information-reward-policy)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents import evaluate
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv


def _model(use_sde: bool, freq: int = -1):
    import torch
    from stable_baselines3 import PPO

    torch.manual_seed(0)
    kwargs = {"use_sde": True, "sde_sample_freq": freq} if use_sde else {}
    return PPO("MlpPolicy", FreeFlyerExcitationEnv(duration=1.0), n_steps=64, batch_size=64, seed=0, **kwargs)


def _actions(model, deterministic: bool, seed: int, obs: np.ndarray, n: int = 4) -> np.ndarray:
    import torch

    torch.manual_seed(seed)
    predict = evaluate.sde_predictor(model, deterministic)
    return np.array([predict(obs) for _ in range(n)])


def test_sde_policy_resamples_its_noise_every_sde_sample_freq_steps_from_the_seed():
    model = _model(True, freq=2)
    obs = FreeFlyerExcitationEnv(duration=1.0).reset(seed=1)[0]
    a = _actions(model, False, 7, obs)
    np.testing.assert_array_equal(a, _actions(model, False, 7, obs))  # seeded: reproducible
    assert not np.array_equal(a, _actions(model, False, 8, obs))
    # the same observation: equal actions while the exploration matrix is kept, new after 2 steps
    np.testing.assert_array_equal(a[0], a[1])
    np.testing.assert_array_equal(a[2], a[3])
    assert not np.array_equal(a[1], a[2])
    mean = _actions(model, True, 7, obs)
    assert np.all(mean == mean[0]) and not np.array_equal(mean[0], a[0])


def test_a_policy_without_sde_is_model_predict():
    import torch

    model = _model(False)
    obs = FreeFlyerExcitationEnv(duration=1.0).reset(seed=1)[0]
    torch.manual_seed(3)
    expected = [model.predict(obs, deterministic=False)[0] for _ in range(3)]
    np.testing.assert_array_equal(_actions(model, False, 3, obs, 3), np.array(expected))
