"""The residual policy's saturation margin and clock observation (agents/residual.py,
agents/residual_vector.py; docs/sweeps.md#the-saturation-margin-and-the-louder-designs and
#the-clock-observation-and-the-gain-policy):
why a saturated command biases the estimate's data, the bound's arithmetic and errors, the single
and batched maps agreeing, and a policy evaluated as it was trained."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agents import evaluate, residual
from agents.residual import (
    CLOCK_FREQUENCIES_HZ,
    CLOCK_LABELS,
    ResidualExcitationWrapper,
    clock_features,
    residual_action,
    saturation_bound,
)
from agents.residual_vector import (
    batch_clock_features,
    batch_residual_action,
    make_residual_native_venv,
    make_residual_venv,
)
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv
from freeflyer_env.sensors import ActuatorModel, actuate


def test_a_command_at_the_limit_is_biased_and_one_below_the_margin_is_not():
    """The env applies clip(command + noise, ±limit): at the limit the mean applied wrench falls
    short of the command by σ/√(2π) (the half-normal mean), 3 σ below it the bias is nil; the
    estimator regresses on the command, so only the second is unbiased data."""
    sigma, limit = 0.05, 2.0
    act = ActuatorModel(limit, limit, sigma, sigma)
    rng = np.random.default_rng(0)
    n = 40_000
    u = saturation_bound(act.limits, act.noise_std, 3.0)
    at_limit = np.array([actuate(act.limits, act, rng) for _ in range(n)]) - act.limits
    at_bound = np.array([actuate(u * act.limits, act, rng) for _ in range(n)]) - u * act.limits
    se = sigma / math.sqrt(n)
    assert np.all(np.abs(at_limit.mean(0) + sigma / math.sqrt(2 * math.pi)) < 5 * se)
    assert np.all(np.abs(at_bound.mean(0)) < 5 * se)


def test_saturation_bound_arithmetic_and_bad_input():
    u = saturation_bound([2, 2, 2, 3, 3, 3], [0.01] * 6, 3.0)
    assert np.allclose(u, [1 - 0.015] * 3 + [1 - 0.01] * 3)
    assert np.array_equal(saturation_bound(np.ones(6), np.zeros(6), 3.0), np.ones(6))
    with pytest.raises(ValueError, match="saturation_margin_sigmas"):
        saturation_bound(np.ones(6), np.zeros(6), -1.0)
    with pytest.raises(ValueError, match="saturation_margin_sigmas"):
        saturation_bound(np.ones(6), np.full(6, 0.5), 3.0)  # 3 σ beyond the limit
    with pytest.raises(ValueError, match="limits, noise_std"):
        saturation_bound(np.ones(5), np.zeros(5), 3.0)
    with pytest.raises(ValueError, match="saturation_margin_sigmas"):
        ResidualExcitationWrapper(FreeFlyerExcitationEnv(), saturation_margin_sigmas=math.nan)


def test_bounded_residual_action_single_and_batched():
    rng = np.random.default_rng(1)
    base = np.clip(rng.uniform(-1.2, 1.2, (50, 6)), -1, 1)
    r = 2.0 * rng.standard_normal((50, 6))
    u = np.tile(saturation_bound([2, 2, 2, 3, 3, 3], [0.02] * 6, 3.0), (50, 1))
    out = batch_residual_action(base, r, 0.5, u)
    single = [residual_action(b, ri, 0.5, ui) for b, ri, ui in zip(base, r, u, strict=True)]
    assert np.array_equal(out, np.array(single))
    assert np.all(np.abs(out) <= u) and np.any(np.isclose(np.abs(out), u))
    # a zero residual is the design clipped to the bound
    assert np.array_equal(batch_residual_action(base, np.zeros_like(r), 0.5, u), np.clip(base, -u, u))


def test_clock_features_single_and_batched():
    omega, phase = np.linspace(0.3, 6.0, 6), np.linspace(0.0, 2.0, 6)
    f = clock_features(omega, phase, 1.7)
    assert f.shape == (len(CLOCK_LABELS),) == (12 + 2 * len(CLOCK_FREQUENCIES_HZ),)
    assert np.allclose(f[:6], np.sin(omega * 1.7 + phase)) and np.allclose(
        f[6:12], np.cos(omega * 1.7 + phase)
    )
    assert np.isclose(f[12], np.sin(2 * np.pi * CLOCK_FREQUENCIES_HZ[0] * 1.7))
    t = np.array([0.0, 1.7, 19.95])
    batch = batch_clock_features(np.tile(omega, (3, 1)), np.tile(phase, (3, 1)), t)
    assert np.allclose(batch, np.array([clock_features(omega, phase, ti) for ti in t]), rtol=0, atol=1e-15)


def test_native_residual_with_clock_and_margin_equals_the_single_wrappers():
    """3 robots, 2 s episodes, 130 steps with autoresets: the vector wrapper's observations (the
    clock entries included) and errors are the single wrappers', and every applied action
    inside the box stays within the bound."""
    kw = dict(duration=2.0)
    native = make_residual_native_venv(
        3, 7, 0.5, env_kwargs=kw, box_barrier=True, observe_clock=True, saturation_margin_sigmas=3.0
    )
    singles = [
        ResidualExcitationWrapper(
            FreeFlyerExcitationEnv(**kw), residual_scale=0.5, box_barrier=True, observe_clock=True,
            saturation_margin_sigmas=3.0,
        )
        for _ in range(3)
    ]  # fmt: skip
    obs = native.reset()
    single_obs = np.array([s.reset(seed=7 + i)[0] for i, s in enumerate(singles)])
    assert obs.shape == (3, 35 + len(residual.RESIDUAL_EXTRA_LABELS) + len(CLOCK_LABELS))
    diff = float(np.max(np.abs(obs - single_obs)))
    rng = np.random.default_rng(3)
    u = saturation_bound(singles[0].unwrapped.actuators.limits, singles[0].unwrapped.actuators.noise_std, 3.0)
    ends = 0
    bounded = 0
    for _ in range(130):
        r = (2.0 * rng.standard_normal((3, 6))).astype(np.float32)
        spin = np.linalg.norm(obs[:, 7:10], axis=1)
        obs, _, done, infos = native.step(r)
        for i, s in enumerate(singles):
            o, _, term, trunc, info = s.step(r[i])
            applied = info["design_action"] + info["residual_action"]
            if spin[i] <= singles[i].unwrapped.max_angular_speed:  # the barrier's spin damper is off
                assert np.all(np.abs(applied[:3]) <= u[:3] + 1e-12)
                bounded += 1
            if term or trunc:
                ends += 1
                assert done[i] and abs(infos[i]["error"] - info["error"]) <= 1e-9 * info["error"]
                o, _ = s.reset()
            diff = max(diff, float(np.max(np.abs(obs[i] - o) / np.maximum(1.0, np.abs(o)))))
    assert ends >= 6 and diff <= 1e-9 and bounded > 300


def test_policy_with_clock_and_margin_is_evaluated_as_it_was_trained(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "res"
    model = residual.train_residual(
        out, timesteps=128, n_envs=2, env_kwargs={"duration": 2.0},
        ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, residual_scale=0.5, box_barrier=True,
        observe_clock=True, saturation_margin_sigmas=3.0, design_gain=2.0,
    )  # fmt: skip
    cfg = json.loads((out / "config.json").read_text())["residual"]
    assert cfg["observe_clock"] is True and cfg["saturation_margin_sigmas"] == 3.0
    assert cfg["design_gain"] == 2.0
    assert cfg["extra_observation"][-len(CLOCK_LABELS) :] == list(CLOCK_LABELS)
    seed = evaluate.HELD_OUT_SEED_BASE + 4
    rec = evaluate.run_episode(
        FreeFlyerExcitationEnv(duration=2.0), seed, evaluate.learned_strategy(out / "policy.zip", True)
    )
    wrapped = ResidualExcitationWrapper(
        FreeFlyerExcitationEnv(duration=2.0), residual_scale=0.5, box_barrier=True, observe_clock=True,
        saturation_margin_sigmas=3.0, design_gain=2.0,
    )  # fmt: skip
    info = _wrapped_episode(wrapped, seed, lambda o: model.predict(o, deterministic=True)[0])
    assert rec["error"] == info["error"]


def _wrapped_episode(wrapped: ResidualExcitationWrapper, seed: int, act) -> dict:
    """The last info of an episode of ``wrapped`` with the action ``act(obs)`` at every step."""
    obs, _ = wrapped.reset(seed=seed)
    done = False
    while not done:
        obs, _, term, trunc, info = wrapped.step(act(obs))
        done = term or trunc
    return info


def _zero_residual_episode(wrapped: ResidualExcitationWrapper, seed: int) -> dict:
    """The last info of an episode of ``wrapped`` with a zero action at every step."""
    return _wrapped_episode(wrapped, seed, lambda obs: np.zeros(6, dtype=np.float32))


def test_margin_baseline_is_the_zero_residual_of_a_margin_policy():
    """The non-learned ``+ saturation margin + box barrier`` baseline is what a margin policy with
    a zero residual does (the comparison includes the policy's own starting point)."""
    seed = evaluate.HELD_OUT_SEED_BASE + 2
    name = "information-optimal multisine + saturation margin + box barrier"
    rec = evaluate.run_episode(FreeFlyerExcitationEnv(), seed, evaluate.baseline_strategies()[name])
    wrapped = ResidualExcitationWrapper(
        FreeFlyerExcitationEnv(), residual_scale=0.5, box_barrier=True,
        saturation_margin_sigmas=residual.SATURATION_MARGIN_SIGMAS,
    )  # fmt: skip
    assert rec["error"] == _zero_residual_episode(wrapped, seed)["error"]


def test_design_gain_scales_the_amplitudes_and_its_baseline_is_the_zero_residual():
    plain, loud = residual.InformationOptimalDesigns(), residual.InformationOptimalDesigns(gain=2.0)
    env = FreeFlyerExcitationEnv(robots="paper_i")
    env.reset(seed=3)
    d1, d2 = plain.for_env(env), loud.for_env(env)
    assert np.array_equal(d2.amplitudes, 2.0 * d1.amplitudes) and np.array_equal(d2.phases_rad, d1.phases_rad)
    t = np.linspace(0.0, 20.0, 401)
    a1, a2 = np.array([d1.action(x) for x in t]), np.array([d2.action(x) for x in t])
    assert np.all(np.abs(a2) >= np.abs(a1)) and np.mean(np.abs(a2) == 1.0) > np.mean(np.abs(a1) == 1.0)
    assert plain.gain == 1.0 and plain.for_env(env) is plain._cache[env.nominal_name]  # the design itself
    with pytest.raises(ValueError, match="design_gain"):
        residual.InformationOptimalDesigns(gain=0.5)
    with pytest.raises(ValueError, match="design_gain"):
        ResidualExcitationWrapper(FreeFlyerExcitationEnv(), designs=plain, design_gain=2.0)
    seed = evaluate.HELD_OUT_SEED_BASE + 5
    name = "information-optimal multisine x2 + saturation margin + box barrier"
    rec = evaluate.run_episode(FreeFlyerExcitationEnv(), seed, evaluate.baseline_strategies()[name])
    wrapped = ResidualExcitationWrapper(
        FreeFlyerExcitationEnv(), residual_scale=0.5, box_barrier=True, design_gain=2.0,
        saturation_margin_sigmas=residual.SATURATION_MARGIN_SIGMAS,
    )  # fmt: skip
    assert rec["error"] == _zero_residual_episode(wrapped, seed)["error"]


def test_the_barrier_respects_the_margin_when_it_acts():
    """With a margin, the barrier's spin damper and brake stay within the bound (their clips at the
    limits would be saturated, biased commands again); without one it is the filter as before."""
    env = FreeFlyerExcitationEnv(robots="paper_iii", workspace_half_width=0.3)
    env.reset(seed=1)
    plain = residual.BarrierConstants.from_env(env)
    bounded = residual.BarrierConstants.from_env(env, 3.0)
    u = bounded.bound
    assert np.array_equal(plain.bound, np.ones(6)) and np.all(u < 1.0)
    rng = np.random.default_rng(2)
    acted = 0
    for _ in range(400):
        obs = np.zeros(13)
        obs[0:3] = rng.uniform(-0.4, 0.4, 3)
        q = rng.standard_normal(4)
        obs[3:7] = q / np.linalg.norm(q)
        obs[7:10] = rng.uniform(-6.0, 6.0, 3)
        obs[10:13] = rng.uniform(-0.3, 0.3, 3)
        a = np.clip(rng.uniform(-1.5, 1.5, 6), -u, u)
        out = residual.box_barrier_action(a, obs, bounded)
        assert np.all(np.abs(out) <= u)
        ref = residual.box_barrier_action(a, obs, plain)
        acted += not np.array_equal(out, ref)
        assert np.array_equal(np.clip(ref, -u, u), out)  # the same filter, bounded
    assert acted > 50


def test_gain_action_is_a_log_uniform_per_axis_gain_single_and_batched():
    from agents.residual_vector import batch_gain_action

    base = np.array([0.5, -0.2, 0.05, 0.0, 0.9, -0.01])
    lo, hi = 1.0, 10.0
    assert np.allclose(residual.gain_action(base, -np.ones(6), (lo, hi)), base)  # g_lo = 1
    mid = residual.gain_action(base, np.zeros(6), (lo, hi))
    assert np.allclose(mid, np.clip(math.sqrt(10) * base, -1, 1))
    assert np.allclose(residual.gain_action(base, 5 * np.ones(6), (lo, hi)), np.clip(10 * base, -1, 1))
    u = saturation_bound([2, 2, 2, 3, 3, 3], [0.02] * 6, 3.0)
    out = residual.gain_action(base, np.ones(6), (lo, hi), u)
    assert np.all(np.abs(out) <= u) and out[3] == 0.0  # an unexcited axis stays unexcited
    rng = np.random.default_rng(4)
    b, r = np.clip(rng.uniform(-1.1, 1.1, (40, 6)), -1, 1), 1.5 * rng.standard_normal((40, 6))
    uu = np.tile(u, (40, 1))
    rows = zip(b, r, uu, strict=True)
    single = np.array([residual.gain_action(bi, ri, (0.5, 8.0), ui) for bi, ri, ui in rows])
    assert np.allclose(batch_gain_action(b, r, (0.5, 8.0), uu), single, rtol=0, atol=1e-15)
    for bad in [(1.0, 1.0), (0.0, 2.0), (2.0, 1.0), (1.0, math.inf), "x"]:
        with pytest.raises(ValueError, match="gain_range"):
            residual.check_gain_range(bad)
    with pytest.raises(ValueError, match="action"):
        residual.gain_action(base, [math.nan] * 6, (lo, hi))
    with pytest.raises(ValueError, match="hold"):
        ResidualExcitationWrapper(FreeFlyerExcitationEnv(), gain_range=(1, 10), hold_natural_frequency=0.3)


def test_gain_policy_is_evaluated_as_it_was_trained(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "gain"
    model = residual.train_residual(
        out, timesteps=128, n_envs=2, env_kwargs={"duration": 2.0},
        ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, box_barrier=True,
        observe_clock=True, saturation_margin_sigmas=3.0, gain_range=(1.0, 10.0),
    )  # fmt: skip
    assert json.loads((out / "config.json").read_text())["residual"]["gain_range"] == [1.0, 10.0]
    seed = evaluate.HELD_OUT_SEED_BASE + 6
    rec = evaluate.run_episode(
        FreeFlyerExcitationEnv(duration=2.0), seed, evaluate.learned_strategy(out / "policy.zip", True)
    )
    wrapped = ResidualExcitationWrapper(
        FreeFlyerExcitationEnv(duration=2.0), box_barrier=True, observe_clock=True,
        saturation_margin_sigmas=3.0, gain_range=(1.0, 10.0),
    )  # fmt: skip
    info = _wrapped_episode(wrapped, seed, lambda o: model.predict(o, deterministic=True)[0])
    assert rec["error"] == info["error"]


def test_action_repeat_sums_the_rewards_and_keeps_the_ended_episode():
    """K = 7 on 40-step episodes (the end falls inside a decision): the repeated env's rewards are
    the plain env's summed over each decision up to the episode's end, its final error is the
    plain env's, and the bad repeat values are refused."""
    from agents.residual_vector import ActionRepeatVectorWrapper

    kw = dict(
        env_kwargs={"duration": 2.0}, box_barrier=True, saturation_margin_sigmas=3.0, gain_range=(1.0, 10.0)
    )
    plain = make_residual_native_venv(2, 21, **kw)
    repeated = make_residual_native_venv(2, 21, action_repeat=7, **kw)
    plain.reset(), repeated.reset()
    rng = np.random.default_rng(5)
    for decision in range(6):
        a = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
        want = np.zeros(2)
        ended = np.zeros(2, dtype=bool)
        for _ in range(7):
            _, r, d, infos_p = plain.step(a)
            want[~ended] += r[~ended]
            for i in np.flatnonzero(d & ~ended):
                err = infos_p[i]["error"]
            ended |= d
        _, got, done, infos_r = repeated.step(a)
        assert np.allclose(got, want, rtol=1e-6, atol=1e-6)
        assert np.array_equal(done, ended) and done.all() == (decision == 5)
    assert abs(infos_r[1]["error"] - err) <= 1e-12 * err and infos_r[1]["episode"]["l"] == 6
    base = repeated.venv.env
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="action_repeat"):
            ActionRepeatVectorWrapper(base, bad)
    with pytest.raises(ValueError, match="action_repeat"):
        make_residual_venv(1, 0, {}, vec="dummy", action_repeat=2)


def test_repeated_gain_policy_is_evaluated_as_it_was_trained(tmp_path):
    """A tiny gain policy trained with action_repeat 5: the single-env evaluation (holding each
    action 5 steps) gives the native vector env's episode, the same final error."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "rep"
    kw = dict(box_barrier=True, observe_clock=True, saturation_margin_sigmas=3.0, gain_range=(1.0, 10.0))
    model = residual.train_residual(
        out, timesteps=64, n_envs=2, env_kwargs={"duration": 2.0},
        ppo_kwargs={"n_steps": 32, "batch_size": 32, "n_epochs": 1}, action_repeat=5, **kw,
    )  # fmt: skip
    assert json.loads((out / "config.json").read_text())["residual"]["action_repeat"] == 5
    venv = make_residual_native_venv(1, 123, env_kwargs={"duration": 2.0}, action_repeat=5, **kw)
    obs, decisions = venv.reset(), 0
    while True:
        obs, _, done, infos = venv.step(model.predict(obs, deterministic=True)[0])
        decisions += 1
        if done[0]:
            break
    rec = evaluate.run_episode(
        FreeFlyerExcitationEnv(duration=2.0), 123, evaluate.learned_strategy(out / "policy.zip", True)
    )
    assert decisions == 8 and rec["steps"] == 40 and rec["error"] == infos[0]["error"]


def test_a_design_gain_pair_scales_the_torques_and_the_forces_separately():
    """``design_gain=(g_τ, g_F)``: the torques' amplitudes times g_τ and the forces' times g_F; an
    equal pair is the one gain; bad pairs are refused with the field named."""
    env = FreeFlyerExcitationEnv(robots="paper_i")
    env.reset(seed=3)
    d1 = residual.InformationOptimalDesigns().for_env(env)
    d = residual.InformationOptimalDesigns(gain=(1.0, 10.0)).for_env(env)
    assert np.array_equal(d.amplitudes[:3], d1.amplitudes[:3])
    assert np.array_equal(d.amplitudes[3:], 10.0 * d1.amplitudes[3:])
    assert d.name.endswith("torque x1, force x10")
    assert residual.check_design_gain([2, 2]) == 2.0 and residual.parse_design_gain("2") == 2.0
    assert residual.parse_design_gain("1,30") == (1.0, 30.0)
    assert np.array_equal(residual.design_gain_vector((2.0, 5.0)), [2, 2, 2, 5, 5, 5])
    for bad in ((0.5, 2.0), (1.0, 2.0, 3.0), (1.0, math.nan)):
        with pytest.raises(ValueError, match="design_gain"):
            residual.check_design_gain(bad)
    with pytest.raises(ValueError, match="design_gain"):
        residual.parse_design_gain("1;2")


def test_a_gain_policy_on_a_design_gain_pair_is_the_same_on_the_native_env_and_evaluated_as_trained(tmp_path):
    pytest.importorskip("stable_baselines3")
    kw = dict(box_barrier=True, observe_clock=True, saturation_margin_sigmas=3.0, gain_range=(1.0, 10.0))
    pair = (1.0, 10.0)
    native = make_residual_native_venv(2, 11, env_kwargs={"duration": 2.0}, design_gain=pair, **kw)
    singles = [
        ResidualExcitationWrapper(FreeFlyerExcitationEnv(duration=2.0), design_gain=pair, **kw)
        for _ in range(2)
    ]
    obs = native.reset()  # sub-env i is seeded 11 + i
    plain = make_residual_native_venv(2, 11, env_kwargs={"duration": 2.0}, **kw).reset()
    assert not np.allclose(obs, plain)  # the design's forces (observed) are ten times louder
    single_obs = [s.reset(seed=11 + i)[0] for i, s in enumerate(singles)]
    assert np.allclose(obs, np.array(single_obs), rtol=1e-9, atol=1e-12)
    rng = np.random.default_rng(4)
    for _ in range(30):  # inside the first 40-step episodes
        a = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
        obs, *_ = native.step(a)
        single_obs = [s.step(a[i])[0] for i, s in enumerate(singles)]
        assert np.allclose(obs, np.array(single_obs), rtol=1e-9, atol=1e-12)
    out = tmp_path / "pair"
    model = residual.train_residual(
        out, timesteps=128, n_envs=2, env_kwargs={"duration": 2.0}, design_gain=pair,
        ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, **kw,
    )  # fmt: skip
    assert json.loads((out / "config.json").read_text())["residual"]["design_gain"] == [1.0, 10.0]
    seed = evaluate.HELD_OUT_SEED_BASE + 8
    rec = evaluate.run_episode(
        FreeFlyerExcitationEnv(duration=2.0), seed, evaluate.learned_strategy(out / "policy.zip", True)
    )
    wrapped = ResidualExcitationWrapper(FreeFlyerExcitationEnv(duration=2.0), design_gain=pair, **kw)
    info = _wrapped_episode(wrapped, seed, lambda o: model.predict(o, deterministic=True)[0])
    assert rec["error"] == info["error"]
