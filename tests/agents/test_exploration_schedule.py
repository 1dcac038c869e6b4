"""The exploration schedule of ``agents.train`` (``log_std_final``): the Gaussian policy's log std is
set, not learned, linearly from ``log_std_init`` to ``log_std_final`` over the run
(docs/sweeps.md#the-exploration-schedule)."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from agents import residual, train


def test_log_std_at_is_linear_in_the_progress_and_clipped():
    assert train.log_std_at(0.0, -1.0, -3.0) == -1.0
    assert train.log_std_at(1.0, -1.0, -3.0) == -3.0
    assert train.log_std_at(0.25, -1.0, -3.0) == pytest.approx(-1.5)
    assert train.log_std_at(1.7, -1.0, -3.0) == -3.0 and train.log_std_at(-0.2, -1.0, -3.0) == -1.0
    assert train.log_std_at(0.6, -1.0, None) == -1.0  # no schedule: the initial value (PPO learns it)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 3.0, -11.0, True, "x", None])
def test_a_bad_log_std_is_a_value_error_naming_the_field(bad):
    with pytest.raises(ValueError, match="log_std_final"):
        train.check_log_std(bad, "log_std_final")


def test_the_schedule_callback_sets_the_log_std_at_each_rollout_and_freezes_it():
    torch = pytest.importorskip("torch")
    log_std = torch.nn.Parameter(torch.full((8,), -1.0))
    model = SimpleNamespace(policy=SimpleNamespace(log_std=log_std), num_timesteps=0)
    cb = train._log_std_schedule_callback(1000, -1.0, -3.0)
    cb.model = model
    cb._on_training_start()
    assert not log_std.requires_grad
    seen = []
    for n in (0, 250, 500, 1000):
        model.num_timesteps = n
        cb._on_rollout_start()
        seen.append(float(log_std[0]))
    np.testing.assert_allclose(seen, [-1.0, -1.5, -2.0, -3.0], atol=1e-6)
    model.num_timesteps = 900
    cb._on_rollout_start()
    cb._on_training_end()
    np.testing.assert_allclose(log_std.detach().numpy(), -3.0)


def test_a_scheduled_run_saves_the_final_log_std_and_records_the_schedule(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    out = tmp_path / "sched"
    argv = ["--out", str(out), "--timesteps", "48", "--n-envs", "2", "--gain-range", "1,30"]
    argv += ["--tempo-range", "0.5,2", "--action-repeat", "10", "--log-std-init", "-1"]
    argv += ["--log-std-final", "-2.5", "--env-kwargs", '{"duration": 1.0}']
    argv += ["--ppo-kwargs", '{"n_steps": 8, "batch_size": 16, "n_epochs": 2}']
    assert residual.main(argv) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["log_std_init"] == -1.0 and cfg["log_std_final"] == -2.5
    model = PPO.load(out / "policy.zip", device="cpu")
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), -2.5)
    assert residual.main([*argv[:-4], "--log-std-final", "nan", *argv[-4:]]) == 2
