"""The tempo policy (agents/residual.py, agents/residual_vector.py, agents/evaluate.py;
docs/sweeps.md#the-tempo-policy): a gain policy with two more actions, the rates at which the
design's phase time runs on the torques and on the forces.  The map, the design it plays, the
native vector env agreeing with the single wrapper, and a policy evaluated as it was trained."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from adaptive.information import Multisine
from agents import evaluate, residual
from agents.residual import ResidualExcitationWrapper, tempo_rates
from agents.residual_vector import batch_tempo_rates, make_residual_native_venv
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

KW = dict(box_barrier=True, observe_clock=True, saturation_margin_sigmas=3.0, gain_range=(1.0, 10.0))


def test_tempo_rates_are_log_uniform_per_block_single_and_batched():
    lo, hi = 0.5, 2.0
    assert np.allclose(tempo_rates([-1.0, 1.0], (lo, hi)), [0.5] * 3 + [2.0] * 3)
    assert np.allclose(tempo_rates([0.0, 7.0], (lo, hi)), [1.0] * 3 + [2.0] * 3)  # geometric mean, clip
    rng = np.random.default_rng(2)
    a = 1.5 * rng.standard_normal((30, 2))
    single = np.array([tempo_rates(r, (0.3, 3.0)) for r in a])
    assert np.allclose(batch_tempo_rates(a, (0.3, 3.0)), single, rtol=0, atol=1e-15)
    for bad in [(1.0, 1.0), (0.0, 2.0), (2.0, 1.0), (1.0, math.nan), "x"]:
        with pytest.raises(ValueError, match="tempo_range"):
            residual.check_tempo_range(bad)
    for bad in ([0.0], [0.0, math.nan]):
        with pytest.raises(ValueError, match="action"):
            tempo_rates(bad, (lo, hi))
    with pytest.raises(ValueError, match="actions"):
        batch_tempo_rates(np.zeros((3, 6)), (lo, hi))


def test_a_constant_tempo_plays_the_design_at_that_multiple_of_its_frequencies():
    """Rates k_τ, k_F held: the design's action at step n is the multisine with the torques'
    frequencies times k_τ and the forces' times k_F at t = n dt (phase-continuous, the phases kept);
    a tempo policy needs a gain range, and its actions have 8 entries."""
    env = FreeFlyerExcitationEnv(robots="astrobee")
    wrapped = ResidualExcitationWrapper(env, tempo_range=(0.5, 3.0), **KW)
    assert wrapped.action_space.shape == (8,)
    wrapped.reset(seed=4)
    d = wrapped.design
    a = np.array([-1.0] * 6 + [1.0, -1.0], dtype=np.float32)  # gain 1; torques at 3 x, forces at 0.5 x
    played = Multisine(d.amplitudes, np.repeat([3.0, 0.5], 3) * d.frequencies_hz, d.phases_rad)
    dt = env.control_dt
    for n in range(60):
        _, _, term, trunc, info = wrapped.step(a)
        assert np.allclose(info["design_action"], played.action(n * dt), rtol=0, atol=1e-6)
        assert not (term or trunc)
    with pytest.raises(ValueError, match="action"):
        wrapped.step(np.zeros(6, dtype=np.float32))
    with pytest.raises(ValueError, match="tempo_range"):
        ResidualExcitationWrapper(FreeFlyerExcitationEnv(), tempo_range=(0.5, 3.0))


def test_the_native_tempo_policy_equals_the_single_wrappers_across_autoresets():
    """3 robots, 2 s episodes, 100 steps of random 8-entry actions (the tempo changing at every
    step): the observations, the clock entries on the phase time included, and the final errors
    are the single wrappers'."""
    kw = dict(duration=2.0)
    native = make_residual_native_venv(3, 5, env_kwargs=kw, tempo_range=(0.5, 3.0), **KW)
    singles = [
        ResidualExcitationWrapper(FreeFlyerExcitationEnv(**kw), tempo_range=(0.5, 3.0), **KW)
        for _ in range(3)
    ]
    obs = native.reset()
    single_obs = np.array([s.reset(seed=5 + i)[0] for i, s in enumerate(singles)])
    diff = float(np.max(np.abs(obs - single_obs)))
    rng = np.random.default_rng(8)
    ends = 0
    for _ in range(100):
        a = rng.uniform(-1.2, 1.2, (3, 8)).astype(np.float32)
        obs, _, done, infos = native.step(a)
        for i, s in enumerate(singles):
            o, _, term, trunc, info = s.step(a[i])
            if term or trunc:
                ends += 1
                assert done[i] and abs(infos[i]["error"] - info["error"]) <= 1e-9 * info["error"]
                np.testing.assert_allclose(infos[i]["terminal_observation"], o, rtol=1e-9, atol=1e-12)
                o, _ = s.reset()
            diff = max(diff, float(np.max(np.abs(obs[i] - o) / np.maximum(1.0, np.abs(o)))))
    assert ends >= 3 and diff <= 1e-9
    with pytest.raises(ValueError, match="6 gains, 2 tempos"):
        native.step(np.zeros((3, 6), dtype=np.float32))


def test_a_tempo_policy_is_evaluated_as_it_was_trained(tmp_path):
    """A tiny tempo policy with action repeat 5: the single-env evaluation gives the native vector
    env's episode, the same final error; the config records the tempo range."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "tempo"
    model = residual.train_residual(
        out, timesteps=64, n_envs=2, env_kwargs={"duration": 2.0}, action_repeat=5, tempo_range=(0.5, 3.0),
        ppo_kwargs={"n_steps": 32, "batch_size": 32, "n_epochs": 1}, **KW,
    )  # fmt: skip
    cfg = json.loads((out / "config.json").read_text())["residual"]
    assert cfg["tempo_range"] == [0.5, 3.0] and cfg["gain_range"] == [1.0, 10.0]
    venv = make_residual_native_venv(
        1, 321, env_kwargs={"duration": 2.0}, action_repeat=5, tempo_range=(0.5, 3.0), **KW
    )
    obs = venv.reset()
    while True:
        obs, _, done, infos = venv.step(model.predict(obs, deterministic=True)[0])
        if done[0]:
            break
    rec = evaluate.run_episode(
        FreeFlyerExcitationEnv(duration=2.0), 321, evaluate.learned_strategy(out / "policy.zip", True)
    )
    assert rec["steps"] == 40 and rec["error"] == infos[0]["error"]
    with pytest.raises(ValueError, match="tempo_range"):
        residual.train_residual(tmp_path / "bad", timesteps=8, tempo_range=(0.5, 3.0))
