"""examples/excitation_headroom.py: its single-gain variant is the evaluation's loud baseline, its
relay is the feedback law it names, and the script runs end to end on a small configuration
(docs/sweeps.md#headroom-above-the-loud-designs)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.barrier import saturation_bound
from agents.evaluate import held_out_episodes, info_optimal_barrier_strategy, run_episode
from agents.residual import SATURATION_MARGIN_SIGMAS
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "excitation_headroom.py"


def _script():
    spec = importlib.util.spec_from_file_location("excitation_headroom", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["excitation_headroom"] = module  # the worker processes pickle by module name
    spec.loader.exec_module(module)
    return module


def test_single_gain_variant_is_the_loud_baseline_episode_for_episode() -> None:
    """``x g`` of the study and ``information-optimal multisine x g + saturation margin + box
    barrier`` of freeflyer-evaluate-excitation give the same episode, bit for bit."""
    h = _script()
    env = FreeFlyerExcitationEnv(robots="paper_i")
    (_, seed), *_ = held_out_episodes(robots_per_preset=1, seed_base=3_000_000, presets=["paper_i"])
    for g in (3.0, 100.0):
        ours = run_episode(env, seed, h.split_gain_design(g, g))
        theirs = run_episode(env, seed, info_optimal_barrier_strategy(SATURATION_MARGIN_SIGMAS, gain=g))
        assert ours == theirs


def test_force_relay_is_minus_the_bound_times_the_sign_of_the_body_velocity_held_for_n_steps() -> None:
    h = _script()
    env = FreeFlyerExcitationEnv(robots="paper")
    obs, _ = env.reset(seed=5)
    act = h.split_gain_design(3.0, 3.0, relay_hold=4)(env, 5)
    u = saturation_bound(env.actuators.limits, env.actuators.noise_std, SATURATION_MARGIN_SIGMAS)
    obs = np.asarray(obs, dtype=np.float64).copy()
    obs[:3] = env.reference[:3]  # at the box centre and at rest: the barrier does not act
    obs[7:13] = [0.0, 0.0, 0.0, 0.1, -0.2, 0.0]
    first = act(obs, 0.0)
    np.testing.assert_array_equal(first[3:], -u[3:] * np.array([1.0, -1.0, 1.0]))
    flipped = obs.copy()
    flipped[10:13] = -obs[10:13]
    for k in range(1, 4):  # held: the velocity's sign change is not seen until step 4
        np.testing.assert_array_equal(act(flipped, 0.05 * k)[3:], first[3:])
    np.testing.assert_array_equal(act(flipped, 0.2)[3:], -u[3:] * np.array([-1.0, 1.0, 1.0]))
    assert np.all(np.abs(first[:3]) <= u[:3])


def test_the_script_runs_and_reports_every_variant() -> None:
    h = _script()
    res = h.headroom(["paper_iii"], 2, 3_000_000, gains=[1.0, 3.0], noise_free_gains=[3.0], workers=1)
    names = list(res["paper_iii"])
    assert names[:2] == ["x1", "x3"] and names[-1] == "x3, noise-free"
    assert any("relay" in n for n in names) and any(n.startswith("torque x") for n in names)
    assert all(len(recs) == 2 for recs in res["paper_iii"].values())
    text = h.table(res, [1.0, 3.0])
    assert "### paper_iii" in text and "### Summary" in text
    # the noise-free episodes are the same robots without noise: a smaller error than with it
    e = {n: np.median([r["error"] for r in recs]) for n, recs in res["paper_iii"].items()}
    assert e["x3, noise-free"] < e["x3"]
    assert (
        h.main(
            ["--presets", "paper_iii", "--robots-per-preset", "1", "--gains", "3", "--noise-free-gains", ""]
        )
        == 0
    )


def test_a_noise_draw_keeps_the_robot_and_changes_only_the_noise() -> None:
    """``run_episode(..., noise_draw=k)``: draw 0 is the evaluation's episode; a draw k > 0 has the
    same robot (truth and nominal) and start, another error; the draws are reproducible; without
    noise every draw is the same episode."""
    h = _script()
    strategy = h.split_gain_design(3.0, 3.0)
    env = FreeFlyerExcitationEnv(robots="paper")
    own = run_episode(env, 11, strategy)
    truth = env.robot.pi.copy()
    assert run_episode(env, 11, strategy, noise_draw=0) == own
    first = run_episode(env, 11, strategy, noise_draw=1)
    np.testing.assert_array_equal(env.robot.pi, truth)
    assert first["nominal"] == own["nominal"] and first["error"] != own["error"]
    assert run_episode(env, 11, strategy, noise_draw=1) == first
    assert run_episode(env, 11, strategy, noise_draw=2)["error"] != first["error"]
    quiet = FreeFlyerExcitationEnv(robots="paper", **h.NOISE_FREE)
    assert run_episode(quiet, 11, strategy, noise_draw=3) == run_episode(quiet, 11, strategy)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="noise_draw"):
            run_episode(env, 11, strategy, noise_draw=bad)


def test_robot_or_noise_separates_a_robot_effect_from_noise_luck() -> None:
    """Synthetic e[robot, gain, draw]: with pure noise the cross-validated per-robot choice is worth
    nothing (about 1) while the best of the draws is lucky (< 1); when each robot has its own best
    gain and the noise is small, the choice is worth its real gain and the robot's share is ~1."""
    h = _script()
    rng = np.random.default_rng(0)
    n, gains, draws = 4000, 3, 4
    noise = np.exp(0.5 * rng.standard_normal((n, gains, draws)))
    r = h.robot_or_noise(1e-4 * noise)
    assert abs(r["robot_oracle"] - 1.0) < 0.05 and r["robot_share"] < 0.05
    assert r["noise_oracle"] < 0.7 and r["gain_oracle"] < 0.8
    # the log-median of m lognormal(σ = 0.5) robots: sd ≈ 1.2533 σ / √m; of a ratio of two: √2 times
    m, k = 400, 40
    spread = h.robot_or_noise(np.exp(0.5 * rng.standard_normal((m, 1, k))))["median_spread"]
    assert spread == pytest.approx(math.sqrt(2) * 1.2533 * 0.5 / math.sqrt(m), rel=0.3)
    # each robot: one gain at half the error of the others
    own = rng.integers(0, gains, n)
    effect = np.ones((n, gains))
    effect[np.arange(n), own] = 0.5
    r = h.robot_or_noise(1e-4 * effect[:, :, None] * np.exp(0.01 * rng.standard_normal((n, gains, draws))))
    assert abs(r["robot_oracle"] - 0.5) < 0.02 and r["robot_share"] > 0.9
    with pytest.raises(ValueError, match="errors"):
        h.robot_or_noise(np.ones((3, 2, 1)))
    with pytest.raises(ValueError, match="errors"):
        h.robot_or_noise(np.full((3, 2, 2), np.nan))


def test_the_noise_draw_study_runs_end_to_end() -> None:
    h = _script()
    e = h.noise_draws(["paper"], 2, 3_000_000, gains=[1.0, 3.0], draws=2, workers=1)
    assert e["paper"].shape == (2, 2, 2) and np.all(np.isfinite(e["paper"]))
    (_, seed), *_ = held_out_episodes(robots_per_preset=2, seed_base=3_000_000, presets=["paper"])
    own = run_episode(FreeFlyerExcitationEnv(robots="paper"), seed, h.split_gain_design(3.0, 3.0))
    assert e["paper"][0, 1, 0] == own["error"]  # draw 0 is the evaluation's episode
    assert "### The robot or the noise" in h.noise_table(e, [1.0, 3.0])
    with pytest.raises(ValueError, match="draws"):
        h.noise_draws(["paper"], 2, 3_000_000, gains=[1.0], draws=1)
    argv = ["--presets", "paper", "--robots-per-preset", "1", "--gains", "3", "--no-variants"]
    argv += ["--noise-draws", "2"]
    assert h.main(argv) == 0
