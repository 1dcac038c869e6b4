"""agents/: PPO training smoke test, the shipped policy, baselines and the evaluation table."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from adaptive.robots import PAPER_MAIN
from adaptive.signals import PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD
from agents import baselines, evaluate, train
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

SMOKE_PPO = '{"n_steps": 512, "batch_size": 256, "n_epochs": 1}'


def test_training_smoke_via_cli(tmp_path):
    out = tmp_path / "run"
    argv = [
        "--out",
        str(out),
        "--timesteps",
        "2048",
        "--n-envs",
        "2",
        "--seed",
        "3",
        "--ppo-kwargs",
        SMOKE_PPO,
        "--env-kwargs",
        '{"duration": 5.0}',
        "--progress-every",
        "1024",
    ]
    assert train.main(argv) == 0
    assert (out / "policy.zip").exists() and (out / "progress.csv").exists()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["seed"] == 3 and cfg["timesteps"] == 2048 and cfg["n_envs"] == 2
    assert cfg["env_kwargs"] == {"duration": 5.0}
    assert cfg["ppo"]["n_steps"] == 512 and cfg["ppo"]["gamma"] == train.DEFAULT_PPO["gamma"]
    assert "stable_baselines3" in cfg["versions"] and cfg["wall_time_s"] > 0
    from stable_baselines3 import PPO

    model = PPO.load(str(out / "policy.zip"), device="cpu")
    env = FreeFlyerExcitationEnv(duration=5.0)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (6,) and env.action_space.contains(np.clip(action, -1, 1).astype(np.float32))


@pytest.mark.parametrize(
    "argv",
    [
        ["--out", "x", "--env-kwargs", "[1]"],
        ["--out", "x", "--timesteps", "0"],
        ["--out", "x", "--net-arch", "a,b"],
    ],
)
def test_train_bad_arguments_exit_2(argv, tmp_path, capsys):
    argv = [a if a != "x" else str(tmp_path / "x") for a in argv]
    assert train.main(argv) == 2
    assert "freeflyer-train-excitation" in capsys.readouterr().err


def test_shipped_policy_loads_and_beats_zero_wrench():
    assert evaluate.SHIPPED_POLICY.exists(), f"the shipped policy {evaluate.SHIPPED_POLICY} is missing"
    env = FreeFlyerExcitationEnv()
    seed = evaluate.HELD_OUT_SEED_BASE + 100  # a held-out robot (training uses seeds 0 … n_envs − 1)
    learned = evaluate.run_episode(env, seed, evaluate.learned_strategy(evaluate.SHIPPED_POLICY))
    zero = evaluate.run_episode(env, seed, evaluate.open_loop(lambda e, s: baselines.zero_wrench()))
    assert learned["nominal"] == zero["nominal"]
    assert learned["error"] < 0.1 * zero["error"]


def test_paper_sinusoids_scalings():
    ms = baselines.paper_sinusoids(2.0, 3.0)
    assert ms.amplitudes[:3].max() == 1.0 and ms.amplitudes[3:].max() == 1.0
    np.testing.assert_allclose(ms.amplitudes[:3] * 1.2, PAPER_AMPLITUDES[:3])  # ratios kept
    # body-scaled for the main robot (tr J_B = 6.5, m = 5) is the paper's wrench itself
    body = baselines.paper_sinusoids(2.0, 3.0, body_scaled=True, nominal=PAPER_MAIN)
    t = 3.7
    expected = PAPER_AMPLITUDES * np.sin(2 * np.pi * PAPER_FREQUENCIES_HZ * t + PAPER_PHASES_RAD)
    np.testing.assert_allclose(body.action(t) * np.array([2, 2, 2, 3, 3, 3.0]), expected, rtol=1e-6)
    with pytest.raises(ValueError, match="nominal"):
        baselines.paper_sinusoids(body_scaled=True)


def test_multisine_clips_and_random_is_seeded():
    ms = baselines.Multisine(np.full(6, 2.0), np.full(6, 0.25), np.zeros(6))
    assert np.all(ms.action(1.0) == 1.0)  # sin(π/2) = 1, amplitude 2 → clipped
    np.testing.assert_allclose(ms.actions(5, 0.05)[2], ms.action(0.1), rtol=1e-6)  # action() is float32
    a, b = baselines.random_multisine(4), baselines.random_multisine(4)
    np.testing.assert_array_equal(a.phases_rad, b.phases_rad)


def test_information_objective_prefers_excitation_inside_the_box():
    zero = np.concatenate([np.zeros(6), np.full(6, 0.3), np.zeros(6)])
    assert baselines.information_objective(zero, PAPER_MAIN) == 1e6  # no information: singular
    small = np.concatenate([np.full(6, 0.1), np.linspace(0.4, 0.9, 6), np.zeros(6)])
    large = small.copy()
    large[:6] = 0.3
    # inside the box both: more amplitude, more information (log det grows)
    assert baselines.information_objective(large, PAPER_MAIN) < baselines.information_objective(
        small, PAPER_MAIN
    )


def test_cached_information_optimal_covers_presets():
    cache = baselines.load_information_optimal()
    from adaptive.robots import PRESETS

    assert set(cache) == set(PRESETS)
    for ms in cache.values():
        assert np.all((ms.amplitudes >= 0) & (ms.amplitudes <= 1))


def test_markdown_table():
    rows = [
        {
            "inertia": 0.1 * i,
            "com": 0.2,
            "mass": 0.3,
            "error": 0.2,
            "steps_outside": i,
            "steps_over_speed": 0,
            "terminated": False,
        }
        for i in range(1, 5)
    ]
    table = evaluate.markdown_table({"x": rows})
    line = table.splitlines()[2]
    assert line.startswith("| x | 2.50e-01 [1.75e-01, 3.25e-01]") and "| 4/4 |" in line


def test_ppo_learns_on_the_native_vector_env_adapter():
    """SB3 PPO runs a few hundred steps on the SB3 adapter of the native vector env: the episodes
    arrive as Monitor-style records (return, length, final error), terminal observations are the
    episodes' last ones, and the policy's parameters move."""
    import torch
    from stable_baselines3 import PPO

    from agents.vec_adapter import SB3VecEnvAdapter
    from freeflyer_env.envs.excitation_vector import FreeFlyerExcitationVectorEnv

    venv = SB3VecEnvAdapter(FreeFlyerExcitationVectorEnv(4, duration=2.0))
    venv.seed(5)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=128, n_epochs=2, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))
    episodes = list(model.ep_info_buffer)
    assert len(episodes) >= 4 and all(1 <= ep["l"] <= 40 for ep in episodes)
    assert all(np.isfinite(ep["r"]) for ep in episodes)
    obs = venv.reset()
    for _ in range(39):
        obs, _, dones, infos = venv.step(np.zeros((4, 6), dtype=np.float32))
    assert not dones.any()
    obs, _, dones, infos = venv.step(np.zeros((4, 6), dtype=np.float32))
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    assert all(info["terminal_observation"][13] == 0.0 for info in infos)  # no time left
    assert np.all(obs[:, 13] == 1.0) and all(np.isfinite(info["error"]) for info in infos)
    venv.close()


def test_train_rejects_unknown_vec():
    with pytest.raises(ValueError, match="vec"):
        train.make_vec_env(2, 0, {}, vec="ray")
