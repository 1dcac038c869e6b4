"""Common-noise groups (agents/residual_vector.py ``CommonNoiseGroupsWrapper``,
docs/sweeps.md#common-noise-groups): groups of training envs share each episode's robot, start and
noise, so that only their actions differ, and each reward becomes its leave-one-out difference."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents import residual
from agents.residual import ResidualExcitationWrapper
from agents.residual_vector import leave_one_out_rewards, make_residual_native_venv
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

KW = dict(
    box_barrier=True,
    observe_clock=True,
    saturation_margin_sigmas=3.0,
    design_gain=(1.0, 2.0),
    gain_range=(1.0, 30.0),
    tempo_range=(0.5, 2.0),
)
ENV = dict(duration=1.0)  # 20 steps: one decision of action_repeat 20


def test_leave_one_out_rewards_subtract_the_others_mean_and_sum_to_zero_per_group():
    r = np.array([1.0, 3.0, 2.0, 2.0, 0.0, 6.0])
    np.testing.assert_allclose(leave_one_out_rewards(r, 2), [-2, 2, 0, 0, -6, 6])
    loo3 = leave_one_out_rewards(r, 3)
    np.testing.assert_allclose(loo3, [1 - 2.5, 3 - 1.5, 2 - 2, 2 - 3, 0 - 4, 6 - 1])
    np.testing.assert_allclose(loo3.reshape(2, 3).sum(axis=1), 0.0, atol=1e-12)
    for bad in ((r, 1), (r, 4), (r.reshape(2, 3), 3)):
        with pytest.raises(ValueError, match="group_size"):
            leave_one_out_rewards(*bad)


def test_a_group_plays_one_episode_per_decision_and_its_members_differ_only_by_their_actions():
    venv = make_residual_native_venv(4, 11, env_kwargs=ENV, action_repeat=20, common_noise_groups=2, **KW)
    groups = venv.venv
    obs = venv.reset()
    rng = np.random.default_rng(3)
    for _ in range(3):
        seeds = list(groups.episode_seeds)
        assert seeds[0] == seeds[1] and seeds[2] == seeds[3] and seeds[0] != seeds[2]
        np.testing.assert_array_equal(obs[0], obs[1])
        np.testing.assert_array_equal(obs[2], obs[3])
        a = rng.uniform(-1, 1, (4, 8)).astype(np.float32)
        a[3] = a[2]  # group 1: the same action, so the same episode
        obs, rewards, dones, infos = venv.step(a)
        assert dones.all()
        raw = np.array([info["episode"]["r"] for info in infos])
        assert raw[2] == raw[3] and rewards[2] == rewards[3] == 0.0
        np.testing.assert_allclose(rewards, leave_one_out_rewards(raw, 2), rtol=1e-6, atol=1e-6)
        for i in (0, 1):  # each member's episode is the single wrapper's for its seed and action
            single = ResidualExcitationWrapper(FreeFlyerExcitationEnv(**ENV), **KW)
            single.reset(seed=seeds[i])
            total, done = 0.0, False
            while not done:
                _, r, term, trunc, info = single.step(a[i])
                total, done = total + r, term or trunc
            assert abs(total - raw[i]) <= 1e-9 * max(1.0, abs(total))
            assert abs(info["error"] - infos[i]["error"]) <= 1e-9 * info["error"]


def test_common_noise_groups_refuse_what_they_cannot_pair(tmp_path):
    with pytest.raises(ValueError, match="does not divide"):
        make_residual_native_venv(3, 0, env_kwargs=ENV, action_repeat=20, common_noise_groups=2, **KW)
    with pytest.raises(ValueError, match="one decision per episode"):
        make_residual_native_venv(4, 0, env_kwargs=ENV, action_repeat=10, common_noise_groups=2, **KW)
    with pytest.raises(ValueError, match="integer >= 2"):
        make_residual_native_venv(4, 0, env_kwargs=ENV, action_repeat=20, common_noise_groups=0, **KW)
    with pytest.raises(ValueError, match="native"):
        from agents.residual_vector import make_residual_venv

        make_residual_venv(4, 0, ENV, vec="dummy", common_noise_groups=2)
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "groups"
    argv = ["--out", str(out), "--timesteps", "32", "--n-envs", "4", "--gain-range", "1,30"]
    argv += ["--tempo-range", "0.5,2", "--action-repeat", "20", "--common-noise-groups", "2"]
    argv += ["--env-kwargs", json.dumps(ENV)]
    argv += ["--ppo-kwargs", '{"n_steps": 4, "batch_size": 16, "n_epochs": 1}']
    assert residual.main(argv) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["residual"]["common_noise_groups"] == 2 and cfg["residual"]["action_repeat"] == 20
