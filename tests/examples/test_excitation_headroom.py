"""examples/excitation_headroom.py: its single-gain variant is the evaluation's loud baseline, its
relay is the feedback law it names, and the script runs end to end on a small configuration
(docs/sweeps.md#headroom-above-the-loud-designs)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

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
