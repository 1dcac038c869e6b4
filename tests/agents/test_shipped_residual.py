"""The shipped residual excitation policy (agents/policies/residual_margin_excitation.*,
docs/sweeps.md): it loads, is run as a residual on the louder design with the saturation margin,
stays in the box on a robot of every preset, and the other policies (the gain policy with action
repeat, the information-reward residual, the barrier residual without it, the hold residual, the
full-authority policy) stay loadable."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

from agents import evaluate, residual
from agents.baselines import zero_wrench
from freeflyer_env.envs.excitation import DEFAULT_PRESETS, FreeFlyerExcitationEnv

POLICIES = evaluate.SHIPPED_POLICY.parent
#: A seed base used by no evaluation or selection (training 0 … 7, selection 3,000,000, claims
#: 1,000,000 and 2,000,000).
TEST_SEED_BASE = 4_000_000


def test_shipped_residual_policy_files_and_config():
    stem = evaluate.SHIPPED_POLICY.stem
    for suffix in (".zip", ".config.json", ".progress.csv", "_learning_curve.png"):
        assert (POLICIES / f"{stem}{suffix}").is_file(), f"agents/policies/{stem}{suffix} is missing"
    cfg = evaluate.policy_config(evaluate.SHIPPED_POLICY)
    assert evaluate.is_residual_policy(evaluate.SHIPPED_POLICY)
    labels = list(residual.RESIDUAL_EXTRA_LABELS) + list(residual.CLOCK_LABELS)
    assert cfg["residual"]["extra_observation"] == labels and cfg["residual"]["observe_clock"] is True
    assert cfg["residual"]["saturation_margin_sigmas"] == residual.SATURATION_MARGIN_SIGMAS
    assert cfg["residual"]["design_gain"] == 2.0 and cfg["residual"]["gain_range"] is None
    assert 0.0 < cfg["residual"]["residual_scale"] <= 1.0
    assert cfg["wall_time_s"] <= 30 * 60, "the shipped training run must fit in 30 min"
    assert cfg["timesteps"] > 0 and cfg["steps_per_s"] > 0
    names = list(evaluate.learned_strategies(evaluate.SHIPPED_POLICY))
    assert names == ["learned residual policy (PPO, sampled)", "learned residual policy (PPO, mean action)"]
    assert json.loads((POLICIES / f"{stem}.config.json").read_text()) == cfg
    assert cfg["residual"]["box_barrier"] is True
    assert cfg["residual"]["information_weight"] > 0.0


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
def test_shipped_residual_policy_stays_in_the_box_on_every_preset(deterministic):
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
