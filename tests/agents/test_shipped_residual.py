"""The shipped excitation policy (agents/policies/paired_tempo_excitation.*,
docs/sweeps.md#common-noise-groups): it loads, is run as the tempo policy it was trained as (one
decision per episode, gains and tempos on the design with the saturation margin, trained in
common-noise groups), stays in the box on a robot of every preset, and the other policies (the
tempo policy trained without the groups, the previous shipped residual, the gain policy with
action repeat, the information-reward residual, the barrier residual without it, the hold
residual, the full-authority policy) stay loadable."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

from agents import evaluate, residual
from agents.baselines import Multisine, zero_wrench
from freeflyer_env.envs.excitation import DEFAULT_PRESETS, FreeFlyerExcitationEnv

POLICIES = evaluate.SHIPPED_POLICY.parent
#: A seed base used by no evaluation or selection (training 0 … 7, selection 3,000,000 and
#: 4,000,000, claims 1,000,000 and 2,000,000).
TEST_SEED_BASE = 5_000_000


def test_shipped_policy_files_and_config():
    stem = evaluate.SHIPPED_POLICY.stem
    for suffix in (".zip", ".config.json", ".progress.csv", "_learning_curve.png"):
        assert (POLICIES / f"{stem}{suffix}").is_file(), f"agents/policies/{stem}{suffix} is missing"
    for base in (1_000_000, 2_000_000):
        summary = json.loads((POLICIES / f"{stem}.per_preset_{base}.json").read_text())
        assert list(summary) == list(DEFAULT_PRESETS) and all(v["robots"] == 30 for v in summary.values())
        summary = json.loads((POLICIES / f"{stem}.per_preset_100robots_{base}.json").read_text())
        assert list(summary) == list(DEFAULT_PRESETS) and all(v["robots"] == 100 for v in summary.values())
    cfg = evaluate.policy_config(evaluate.SHIPPED_POLICY)
    assert evaluate.is_residual_policy(evaluate.SHIPPED_POLICY)
    labels = list(residual.RESIDUAL_EXTRA_LABELS) + list(residual.CLOCK_LABELS)
    r = cfg["residual"]
    assert r["extra_observation"] == labels and r["observe_clock"] is True
    assert r["saturation_margin_sigmas"] == residual.SATURATION_MARGIN_SIGMAS and r["box_barrier"] is True
    assert r["design_gain"] == [1.0, 2.0] and r["gain_range"] == [1.0, 30.0]
    assert r["tempo_range"] == pytest.approx([1 / 3, 3.0], rel=1e-5)
    episode_steps = FreeFlyerExcitationEnv().episode_steps
    assert r["action_repeat"] == episode_steps  # one decision per episode
    assert r["common_noise_groups"] == 4 and cfg["n_envs"] % 4 == 0
    assert cfg["wall_time_s"] <= 30 * 60, "the shipped training run must fit in 30 min"
    assert cfg["timesteps"] > 0 and cfg["steps_per_s"] > 0
    names = list(evaluate.learned_strategies(evaluate.SHIPPED_POLICY))
    assert names == ["learned residual policy (PPO, sampled)", "learned residual policy (PPO, mean action)"]
    assert json.loads((POLICIES / f"{stem}.config.json").read_text()) == cfg


def test_the_shipped_policy_plays_one_design_per_episode():
    """Its mean action, decided at the start, holds: every step's applied design is the design at
    the chosen gains and tempos (the tempo policy's phase time at constant rates)."""
    from stable_baselines3 import PPO

    r = evaluate.policy_config(evaluate.SHIPPED_POLICY)["residual"]
    kw = dict(
        box_barrier=True, observe_clock=True, saturation_margin_sigmas=3.0,
        design_gain=tuple(r["design_gain"]), gain_range=tuple(r["gain_range"]),
        tempo_range=tuple(r["tempo_range"]),
    )  # fmt: skip
    model = PPO.load(str(evaluate.SHIPPED_POLICY), device="cpu")
    wrapped = residual.ResidualExcitationWrapper(FreeFlyerExcitationEnv(robots="paper_i"), **kw)
    obs, _ = wrapped.reset(seed=TEST_SEED_BASE + 1)
    a = model.predict(obs, deterministic=True)[0]
    rates = residual.tempo_rates(a[6:], kw["tempo_range"])
    d = wrapped.design
    played = Multisine(d.amplitudes, rates * d.frequencies_hz, d.phases_rad)
    dt = wrapped.unwrapped.control_dt
    for n in range(40):
        _, _, term, trunc, info = wrapped.step(a)
        assert abs(info["design_action"] - played.action(n * dt)).max() < 1e-6
    rec = evaluate.run_episode(
        FreeFlyerExcitationEnv(robots="paper_i"), TEST_SEED_BASE + 1,
        evaluate.learned_strategy(evaluate.SHIPPED_POLICY, deterministic=True),
    )  # fmt: skip
    wrapped.reset(seed=TEST_SEED_BASE + 1)
    done = False
    while not done:
        _, _, term, trunc, info = wrapped.step(a)
        done = term or trunc
    assert rec["error"] == info["error"]


def test_the_tempo_policy_trained_without_groups_stays_loadable_and_in_the_box():
    """agents/policies/tempo_excitation.* (the tempo policy trained on independent episodes, the
    shipped policy before) still runs as it was trained, in the box."""
    path = evaluate.TEMPO_POLICY
    assert path.is_file() and path != evaluate.SHIPPED_POLICY and evaluate.is_residual_policy(path)
    cfg = evaluate.policy_config(path)["residual"]
    assert cfg["tempo_range"] is not None and cfg.get("common_noise_groups", 1) == 1
    episodes = evaluate.held_out_episodes(robots_per_preset=1, seed_base=TEST_SEED_BASE)[3:4]
    (row,) = evaluate.run_episodes({"learned": evaluate.learned_strategy(path)}, episodes)["learned"]
    assert row["steps_outside"] == 0 and not row["terminated"] and row["error"] < 0.01


def test_the_previous_shipped_residual_policy_stays_loadable_and_in_the_box():
    """agents/policies/residual_margin_excitation.* (the residual on the design x2 with the margin
    and the information reward) still runs as it was trained, in the box."""
    path = evaluate.MARGIN_POLICY
    assert path.is_file() and path != evaluate.SHIPPED_POLICY and evaluate.is_residual_policy(path)
    cfg = evaluate.policy_config(path)["residual"]
    assert cfg["design_gain"] == 2.0 and cfg["gain_range"] is None and cfg["information_weight"] > 0.0
    episodes = evaluate.held_out_episodes(robots_per_preset=1, seed_base=TEST_SEED_BASE)[4:5]
    (row,) = evaluate.run_episodes({"learned": evaluate.learned_strategy(path)}, episodes)["learned"]
    assert row["steps_outside"] == 0 and not row["terminated"] and row["error"] < 0.01


def test_the_gain_policy_with_action_repeat_stays_loadable_and_in_the_box():
    """agents/policies/gain_excitation.* (per-axis gains on the design, each decision held 20
    steps) runs as it was trained, in the box."""
    path = evaluate.GAIN_POLICY
    assert path.is_file() and path != evaluate.SHIPPED_POLICY and evaluate.is_residual_policy(path)
    cfg = evaluate.policy_config(path)["residual"]
    assert cfg["gain_range"] == [1.0, 30.0] and cfg["action_repeat"] == 20
    assert cfg["saturation_margin_sigmas"] == 3.0
    episodes = evaluate.held_out_episodes(robots_per_preset=1, seed_base=TEST_SEED_BASE)[3:4]
    (row,) = evaluate.run_episodes({"learned": evaluate.learned_strategy(path)}, episodes)["learned"]
    assert row["steps_outside"] == 0 and not row["terminated"] and row["error"] < 0.01


def test_the_information_reward_policy_stays_loadable_and_in_the_box():
    """agents/policies/residual_info_excitation.* (the shipped policy before the margin) still runs
    as it was trained (no margin, no clock, the design at its own amplitudes), in the box."""
    path = evaluate.INFO_POLICY
    assert path.is_file() and path != evaluate.SHIPPED_POLICY and evaluate.is_residual_policy(path)
    cfg = evaluate.policy_config(path)["residual"]
    assert cfg["information_weight"] == 0.03 and "saturation_margin_sigmas" not in cfg
    episodes = evaluate.held_out_episodes(robots_per_preset=1, seed_base=TEST_SEED_BASE)[2:3]
    (row,) = evaluate.run_episodes({"learned": evaluate.learned_strategy(path)}, episodes)["learned"]
    assert row["steps_outside"] == 0 and not row["terminated"] and row["error"] < 0.01


def test_the_previous_barrier_residual_policy_stays_loadable_and_in_the_box():
    """agents/policies/residual_barrier_excitation.* (barrier, no information reward) still runs as
    it was trained, in the box."""
    path = evaluate.BARRIER_POLICY
    assert path.is_file() and path != evaluate.SHIPPED_POLICY and evaluate.is_residual_policy(path)
    cfg = evaluate.policy_config(path)["residual"]
    assert cfg["box_barrier"] is True and cfg["information_weight"] == 0.0
    episodes = evaluate.held_out_episodes(robots_per_preset=1, seed_base=TEST_SEED_BASE)[1:2]
    (row,) = evaluate.run_episodes({"learned": evaluate.learned_strategy(path)}, episodes)["learned"]
    assert row["steps_outside"] == 0 and not row["terminated"] and row["error"] < 0.01


def test_the_earlier_residual_policy_with_the_hold_stays_loadable():
    """agents/policies/residual_excitation.* (the hold, no barrier) still runs as it was trained."""
    path = evaluate.RESIDUAL_HOLD_POLICY
    assert path.is_file() and evaluate.is_residual_policy(path)
    cfg = evaluate.policy_config(path)["residual"]
    assert cfg["hold_natural_frequency"] == 0.3 and not cfg.get("box_barrier", False)
    episodes = evaluate.held_out_episodes(robots_per_preset=1, seed_base=TEST_SEED_BASE)[:1]
    (row,) = evaluate.run_episodes({"learned": evaluate.learned_strategy(path)}, episodes)["learned"]
    assert row["error"] < 0.01 and not row["terminated"]


@pytest.mark.parametrize("deterministic", [False, True])
def test_shipped_policy_stays_in_the_box_on_every_preset(deterministic):
    """One robot of each preset (seeds no evaluation uses): never outside the box, never lost,
    and a far better estimate than with no motion."""
    strategies = {
        "learned": evaluate.learned_strategy(evaluate.SHIPPED_POLICY, deterministic=deterministic),
        "zero wrench": evaluate.open_loop(lambda env, s: zero_wrench()),
    }
    episodes = evaluate.held_out_episodes(robots_per_preset=1, seed_base=TEST_SEED_BASE)
    assert [p for p, _ in episodes] == list(DEFAULT_PRESETS)
    results = evaluate.run_episodes(strategies, episodes)
    for learned, zero in zip(results["learned"], results["zero wrench"], strict=True):
        assert learned["nominal"] == zero["nominal"]
        assert learned["steps_outside"] == 0, learned
        assert not learned["terminated"], learned
        assert learned["error"] < 0.1 * zero["error"], (learned, zero)


def test_the_earlier_full_authority_policy_stays_loadable():
    assert evaluate.PPO_POLICY.is_file()
    assert not evaluate.is_residual_policy(evaluate.PPO_POLICY)
    names = list(evaluate.learned_strategies(evaluate.PPO_POLICY))
    assert names == ["learned policy (PPO, sampled)", "learned policy (PPO, mean action)"]
    env = FreeFlyerExcitationEnv(duration=2.0)
    row = evaluate.run_episode(env, TEST_SEED_BASE, evaluate.learned_strategy(evaluate.PPO_POLICY))
    assert row["steps"] == 40 and row["error"] < 10.0
