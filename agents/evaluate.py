"""Compare excitation strategies on held-out robots of ``FreeFlyerExcitation-v0``.

Every strategy runs on the same held-out episodes, so the robot, start state and all noise draws
are identical across strategies; same actuator limits, workspace, speed limits and duration (the
env's defaults unless ``--env-kwargs``).  The episodes (docs/sweeps.md#held-out-robots):

* ``--robots N`` (default 24): ``env.reset(seed=s)``, ``s = seed_base + i`` (i < N), each robot
  drawn around a preset the env picks from its ``robots`` (all five by default);
* ``--robots-per-preset N``: N robots drawn around *each* preset, on an env restricted to that
  preset, with seeds ``seed_base + j · PRESET_SEED_STRIDE + i`` for the j-th preset.

``--seed-base`` (default :data:`HELD_OUT_SEED_BASE`) chooses the held-out seeds; it is far from the
training seeds (``seed … seed + n_envs − 1`` of :mod:`agents.train`, whose later episodes continue
those streams).

Strategies: the learned policy (``--policy``, default the shipped tempo policy trained in
common-noise groups ``agents/policies/paired_tempo_excitation.zip``, :data:`SHIPPED_POLICY`; the
tempo policy before it is :data:`TEMPO_POLICY`; the residual policies before that
are :data:`MARGIN_POLICY`, :data:`INFO_POLICY` and, trained without the information reward,
:data:`BARRIER_POLICY`; the earlier residual
policy with the fixed hold is :data:`RESIDUAL_HOLD_POLICY`; sampled actions as trained,
seeded, and its mean action alone; a residual policy of :mod:`agents.residual` is recognised from
its config and runs on the episode's design; the earlier full-authority policy is
:data:`PPO_POLICY`), zero
wrench, a random multisine (seeded per robot), the seed paper's sinusoids scaled to the limits and
body-scaled, the information-optimal multisine of the episode's nominal robot
(:mod:`agents.baselines`), and that multisine through the box barrier of :mod:`agents.barrier`
(the non-learned base of a barrier residual policy).  Learned strategies' names start with
``learned``.

Printed: a Markdown table of the median [IQR] over robots of the final group errors
(docs/experiments.md#error-metrics, ``adaptive.inertia.group_errors``: inertia, CoM relative to
|r|, mass), of the env's mean normalised error ``e`` (CoM relative to max(|r|, 0.05 m), the
quantity the reward uses), the number of episodes with any workspace / speed violation, the
median number of steps outside the box, and terminations; then the per-preset table
(docs/sweeps.md#the-per-preset-table): the median e of every strategy with a bootstrap
confidence interval, the best non-learned strategy and each learned strategy's ratio to it.

``--ray`` fans the episodes out over Ray (the ``sweep`` extra): locally by default, a cluster with
``--address`` or ``RAY_ADDRESS``.

Usage (console script ``freeflyer-evaluate-excitation``)::

    python -m agents.evaluate [--policy P.zip] [--robots 24 | --robots-per-preset 30]
        [--seed-base 1000000] [--json OUT] [--ray]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from adaptive.inertia import InertialParameters, group_errors
from agents.barrier import BarrierConstants, box_barrier_action
from agents.baselines import (
    Multisine,
    paper_sinusoids,
    random_multisine,
    zero_wrench,
)
from agents.residual import (
    SATURATION_MARGIN_SIGMAS,
    HoldTerm,
    InformationOptimalDesigns,
    check_design_gain,
    check_gain_range,
    check_hold_frequency,
    check_residual_scale,
    check_tempo_range,
    clock_features,
    gain_action,
    nominal_scale_features,
    residual_action,
    residual_observation,
    saturation_bound,
    tempo_rates,
)
from freeflyer_env.envs.excitation import DEFAULT_PRESETS, FreeFlyerExcitationEnv

#: Held-out reset seeds are HELD_OUT_SEED_BASE + i (``--seed-base`` changes the base).
HELD_OUT_SEED_BASE = 1_000_000
#: With ``--robots-per-preset``, the j-th preset's seeds start at ``seed_base + j · PRESET_SEED_STRIDE``.
PRESET_SEED_STRIDE = 100_000
#: The shipped policy: the tempo policy, one decision per episode: per-axis gains on the
#: information-optimal multisine and the rates of its phase time on the torques and the forces,
#: chosen from the robot's nominal features at the start, bounded by the saturation margin,
#: through the box barrier (:mod:`agents.residual`, docs/sweeps.md#the-tempo-policy), trained in
#: common-noise groups of 4 (docs/sweeps.md#common-noise-groups); what ``--policy`` defaults to.
SHIPPED_POLICY = Path(__file__).parent / "policies" / "paired_tempo_excitation.zip"
#: The previous shipped policy: the same tempo policy trained without the groups
#: (docs/sweeps.md#the-tempo-policy), kept loadable.
TEMPO_POLICY = Path(__file__).parent / "policies" / "tempo_excitation.zip"
#: The shipped policy before that: the residual PPO policy on the design at twice its amplitudes,
#: bounded by the saturation margin, through the box barrier, with the clock observation and the
#: dense information reward (docs/sweeps.md#the-shipped-residual-policy), kept loadable.
MARGIN_POLICY = Path(__file__).parent / "policies" / "residual_margin_excitation.zip"
#: A gain policy with action repeat (per-axis gains in [1, 30] on the design, each decision held
#: 1 s; docs/sweeps.md#the-gain-policy-with-action-repeat): as accurate as the shipped policy on
#: held-out robots but it loses light robots to spin, kept loadable.
GAIN_POLICY = Path(__file__).parent / "policies" / "gain_excitation.zip"
#: The previous shipped policy: the residual on the design (no margin, no gain) with the dense
#: information reward (docs/sweeps.md#the-information-reward-policy), kept loadable.
INFO_POLICY = Path(__file__).parent / "policies" / "residual_info_excitation.zip"
#: The shipped policy before the information reward: the residual through the barrier
#: (docs/sweeps.md#the-barrier-residual-policy), kept loadable.
BARRIER_POLICY = Path(__file__).parent / "policies" / "residual_barrier_excitation.zip"
#: The earlier residual policy (with the fixed 0.3 rad/s hold, no barrier), kept loadable.
RESIDUAL_HOLD_POLICY = Path(__file__).parent / "policies" / "residual_excitation.zip"
#: The earlier full-authority PPO policy (no design underneath), kept loadable for comparison.
PPO_POLICY = Path(__file__).parent / "policies" / "ppo_excitation.zip"
#: The amplitude scales of the louder designed baselines (``x g``): the design's amplitudes times g,
#: clipped at the saturation margin (docs/sweeps.md#the-saturation-margin-and-the-louder-designs).
DESIGN_GAINS: tuple[float, ...] = (1.5, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0)
#: Bootstrap resamples and confidence level of the per-preset table; the resampling is seeded.
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_CONFIDENCE = 0.95
BOOTSTRAP_SEED = 0
#: The last word of the generator seed of a fresh noise draw (:func:`run_episode`'s ``noise_draw``),
#: so the draws are not any episode's own stream.
NOISE_DRAW_KEY = 0x5EED_D4A3

#: A strategy: given the env (after reset) and the seed, returns ``act(obs, t) -> action``.
Strategy = Callable[[FreeFlyerExcitationEnv, int], Callable[[np.ndarray, float], np.ndarray]]
#: A held-out episode: the preset the env is restricted to (None: the env's own ``robots``) and the
#: reset seed.
Episode = tuple[str | None, int]


def run_episode(
    env: FreeFlyerExcitationEnv, seed: int, strategy: Strategy, noise_draw: int = 0
) -> dict[str, Any]:
    """One held-out episode; final errors (the group errors and the env's), violations, termination.

    ``noise_draw`` k > 0 keeps the seed's robot and start state but re-seeds the env's generator
    after the reset with ``(seed, k)``, so the actuation noise and the disturbances are a fresh draw
    (k = 0: the seed's own, as the evaluation runs it).  Used to tell the robot's share of the spread
    of e from the noise's (docs/sweeps.md#the-robot-or-the-noise)."""
    if isinstance(noise_draw, bool) or not isinstance(noise_draw, int | np.integer) or noise_draw < 0:
        raise ValueError(f"noise_draw: expected a non-negative integer, got {noise_draw!r}")
    obs, info = env.reset(seed=seed)
    if noise_draw:
        env.np_random = np.random.default_rng([seed, int(noise_draw), NOISE_DRAW_KEY])
    act = strategy(env, seed)
    outside = over = 0
    max_out = 0.0
    terminated = truncated = False
    t = 0.0
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(act(obs, t))
        t = info["time"]
        outside += info["outside_workspace"]
        over += info["over_speed"]
        if info["outside_workspace"]:
            p = np.abs(info["pose_I"][:3] - env.reference[:3]) - env.workspace_half_width
            max_out = max(max_out, float(np.linalg.norm(np.maximum(p, 0.0))))
    truth = InertialParameters.from_pi(info["params"])
    est = InertialParameters.from_pi(info["estimate_pi"])
    g = group_errors(est, truth)
    return {
        "seed": seed,
        "nominal": info["nominal"],
        "inertia": g["inertia"],
        "com": g["com"],
        "mass": g["mass"],
        "error": info["error"],
        "steps_outside": outside,
        "max_outside_m": max_out,
        "steps_over_speed": over,
        "terminated": bool(terminated),
        "steps": env.elapsed_steps,
    }


# ---------------------------------------------------------------------------- strategies
def policy_config(policy_path: str | Path) -> dict[str, Any]:
    """The training configuration saved beside a policy: ``DIR/config.json`` for ``DIR/policy.zip``
    (what :mod:`agents.train` and :mod:`agents.residual` write), else ``STEM.config.json`` (the
    shipped policy's); ``{}`` if there is none."""
    p = Path(policy_path)
    for candidate in (p.parent / f"{p.stem}.config.json", p.parent / "config.json"):
        if candidate.is_file() and (candidate.name != "config.json" or p.name == "policy.zip"):
            return json.loads(candidate.read_text())
    return {}


def is_residual_policy(policy_path: str | Path) -> bool:
    return "residual" in policy_config(policy_path)


def sde_predictor(model: Any, deterministic: bool) -> Callable[[np.ndarray], np.ndarray]:
    """``obs -> action`` of an SB3 model for one episode.  A policy trained with gSDE
    (``use_sde``) samples its noise as in training: a fresh exploration matrix at the start of the
    episode and every ``sde_sample_freq`` steps (if > 0), from torch's generator; any other
    policy is ``model.predict`` as it is."""
    if deterministic or not getattr(model, "use_sde", False):
        return lambda obs: model.predict(obs, deterministic=deterministic)[0]
    freq = int(getattr(model, "sde_sample_freq", -1))
    model.policy.reset_noise(1)
    steps = [0]

    def predict(obs: np.ndarray) -> np.ndarray:
        if freq > 0 and steps[0] > 0 and steps[0] % freq == 0:
            model.policy.reset_noise(1)
        steps[0] += 1
        return model.predict(obs, deterministic=False)[0]

    return predict


def learned_strategy(policy_path: str | Path, deterministic: bool = False) -> Strategy:
    """The PPO policy.  By default its actions are *sampled* (the Gaussian policy as trained, with
    torch's generator seeded by the episode's seed, so evaluations are reproducible):
    the trained policy's mean action keeps the robot in the box and its learned noise (std ≈
    0.13–0.34 of the limits) is a large part of the excitation (see agents/README.md), so the
    mean action alone (``deterministic=True``) excites much less.

    A residual policy (its config has a ``"residual"`` entry, :mod:`agents.residual`) acts as
    ``residual_action(design(t), policy(observation), residual_scale)`` on the episode's
    information-optimal design, exactly as :class:`agents.residual.ResidualExcitationWrapper`."""
    import torch
    from stable_baselines3 import PPO

    model = PPO.load(str(policy_path), device="cpu")
    residual = policy_config(policy_path).get("residual")
    if residual is None:

        def make(env: FreeFlyerExcitationEnv, seed: int):
            torch.manual_seed(seed)
            predict = sde_predictor(model, deterministic)
            return lambda obs, t: predict(obs)

        return make

    scale = check_residual_scale(residual["residual_scale"])
    hold_wn = check_hold_frequency(residual.get("hold_natural_frequency", 0.0))
    observe = bool(residual.get("observe_design", True))
    observe_clock = bool(residual.get("observe_clock", False))
    margin = float(residual.get("saturation_margin_sigmas", 0.0))
    gain = check_design_gain(residual.get("design_gain", 1.0))
    gains = residual.get("gain_range")
    gains = None if gains is None else check_gain_range(gains)
    tempos = residual.get("tempo_range")
    tempos = None if tempos is None else check_tempo_range(tempos)
    repeat = int(residual.get("action_repeat", 1))
    barrier_on = bool(residual.get("box_barrier", False))
    designs = InformationOptimalDesigns(gain=gain)

    def make_residual(env: FreeFlyerExcitationEnv, seed: int):
        torch.manual_seed(seed)
        predict = sde_predictor(model, deterministic)
        design, features = designs.for_env(env), nominal_scale_features(env.nominal)
        omega = 2.0 * np.pi * design.frequencies_hz
        held: list[Any] = [None, 0]  # the held action and the steps taken (action_repeat)
        act_model = env.actuators
        bound = saturation_bound(act_model.limits, act_model.noise_std, margin) if margin > 0.0 else None
        hold = HoldTerm(env, hold_wn, scale) if hold_wn > 0.0 else None
        barrier = BarrierConstants.from_env(env, margin) if barrier_on else None
        tau = [np.zeros(6)]  # the design's phase time per axis (a tempo policy's)

        def act(obs: np.ndarray, t: float) -> np.ndarray:
            base = design.action(t if tempos is None else tau[0])
            o = residual_observation(obs, base, features) if observe else obs
            if observe_clock:
                clock = clock_features(omega, design.phases_rad, t, None if tempos is None else tau[0])
                o = np.concatenate([o, clock])
            if repeat == 1 or held[1] % repeat == 0:
                held[0] = predict(o)
            held[1] += 1
            r = held[0]
            if hold is not None:
                r = np.asarray(r, dtype=np.float64) + hold(obs)
            if tempos is not None:
                r = np.asarray(r, dtype=np.float64)
                tau[0] = tau[0] + tempo_rates(r[6:], tempos) * float(env.control_dt)
                r = r[:6]
            if gains is None:
                a = residual_action(base, r, scale, bound)
            else:
                a = gain_action(base, r, gains, bound)
            return a if barrier is None else box_barrier_action(a, obs, barrier)

        return act

    return make_residual


def open_loop(make_signal: Callable[[FreeFlyerExcitationEnv, int], Multisine]) -> Strategy:
    def make(env: FreeFlyerExcitationEnv, seed: int):
        ms = make_signal(env, seed)
        return lambda obs, t: ms.action(t)

    return make


def info_optimal_strategy() -> Strategy:
    """The information-optimal multisine of the episode's nominal robot (the shipped cache; a
    custom nominal robot is optimised on first use, ≈ 1 min)."""
    designs = InformationOptimalDesigns()
    return open_loop(lambda env, seed: designs.for_env(env))


def info_optimal_barrier_strategy(saturation_margin_sigmas: float = 0.0, gain: float = 1.0) -> Strategy:
    """The information-optimal multisine through the box barrier (:mod:`agents.barrier`): a
    residual policy's design with a zero residual, the non-learned base a barrier policy starts
    from.  ``saturation_margin_sigmas`` k > 0 first bounds the design by
    :func:`agents.residual.saturation_bound` (k actuation-noise stds inside the limits), as a
    residual policy trained with that margin does; ``gain`` g scales the design's amplitudes
    (:class:`agents.residual.InformationOptimalDesigns`)."""
    designs = InformationOptimalDesigns(gain=gain)

    def make(env: FreeFlyerExcitationEnv, seed: int):
        design, barrier = designs.for_env(env), BarrierConstants.from_env(env, saturation_margin_sigmas)
        if saturation_margin_sigmas <= 0.0:
            return lambda obs, t: box_barrier_action(design.action(t), obs, barrier)
        u = saturation_bound(env.actuators.limits, env.actuators.noise_std, saturation_margin_sigmas)
        return lambda obs, t: box_barrier_action(np.clip(design.action(t), -u, u), obs, barrier)

    return make


def baseline_strategies() -> dict[str, Strategy]:
    """The non-learned strategies, by name."""
    lim = lambda env: (float(env.actuators.limits[0]), float(env.actuators.limits[3]))  # noqa: E731
    return {
        "zero wrench": open_loop(lambda env, s: zero_wrench()),
        "random multisine": open_loop(lambda env, s: random_multisine(s)),
        "paper sinusoids, scaled to limits": open_loop(lambda env, s: paper_sinusoids(*lim(env))),
        "paper sinusoids, body-scaled": open_loop(
            lambda env, s: paper_sinusoids(*lim(env), body_scaled=True, nominal=env.nominal)
        ),
        "information-optimal multisine": info_optimal_strategy(),
        "information-optimal multisine + box barrier": info_optimal_barrier_strategy(),
        "information-optimal multisine + saturation margin + box barrier": info_optimal_barrier_strategy(
            SATURATION_MARGIN_SIGMAS
        ),
        **{
            f"information-optimal multisine x{g:g} + saturation margin + box barrier": (
                info_optimal_barrier_strategy(SATURATION_MARGIN_SIGMAS, g)
            )
            for g in DESIGN_GAINS
        },
    }


def learned_strategies(policy: str | Path) -> dict[str, Strategy]:
    """The policy as trained (sampled) and its mean action; names start with ``learned``."""
    kind = "learned residual policy" if is_residual_policy(policy) else "learned policy"
    return {
        f"{kind} (PPO, sampled)": learned_strategy(policy),
        f"{kind} (PPO, mean action)": learned_strategy(policy, deterministic=True),
    }


def default_strategies(policy: str | Path | None, baselines: bool = True) -> dict[str, Strategy]:
    """The learned strategies of ``policy`` (if any), then the baselines (if ``baselines``)."""
    strategies: dict[str, Strategy] = {}
    if policy is not None:
        strategies.update(learned_strategies(policy))
    if baselines:
        strategies.update(baseline_strategies())
    return strategies


def is_learned(name: str) -> bool:
    return name.startswith("learned")


# ---------------------------------------------------------------------------- episodes
def held_out_episodes(
    n_robots: int | None = 24,
    robots_per_preset: int | None = None,
    seed_base: int = HELD_OUT_SEED_BASE,
    presets: Sequence[str] = DEFAULT_PRESETS,
) -> list[Episode]:
    """The held-out episodes: ``n_robots`` seeds on the env's own presets, or ``robots_per_preset``
    seeds for each of ``presets`` (see the module docstring)."""
    if isinstance(seed_base, bool) or not isinstance(seed_base, int | np.integer) or seed_base < 0:
        raise ValueError(f"seed_base: expected a non-negative integer, got {seed_base!r}")
    if robots_per_preset is not None:
        if not 1 <= robots_per_preset <= PRESET_SEED_STRIDE:
            raise ValueError(
                f"robots_per_preset: expected an integer in [1, {PRESET_SEED_STRIDE}], "
                f"got {robots_per_preset!r}"
            )
        names = list(presets)
        if not names or not all(isinstance(n, str) for n in names):
            raise ValueError(f"robots: --robots-per-preset needs preset names, got {names!r}")
        return [
            (name, seed_base + j * PRESET_SEED_STRIDE + i)
            for j, name in enumerate(names)
            for i in range(robots_per_preset)
        ]
    if n_robots is None or n_robots < 1:
        raise ValueError(f"n_robots: expected a positive integer, got {n_robots!r}")
    return [(None, seed_base + i) for i in range(n_robots)]


def run_episodes(
    strategies: dict[str, Strategy], episodes: Sequence[Episode], env_kwargs: dict[str, Any] | None = None
) -> dict[str, list[dict[str, Any]]]:
    """Every strategy on every episode (one env per preset restriction, reused)."""
    kwargs = dict(env_kwargs or {})
    envs: dict[str | None, FreeFlyerExcitationEnv] = {}

    def env_for(preset: str | None) -> FreeFlyerExcitationEnv:
        if preset not in envs:
            own = kwargs if preset is None else {**kwargs, "robots": preset}
            envs[preset] = FreeFlyerExcitationEnv(**own)
        return envs[preset]

    return {
        name: [run_episode(env_for(p), s, strat) for p, s in episodes] for name, strat in strategies.items()
    }


def evaluate(
    strategies: dict[str, Strategy],
    n_robots: int = 24,
    env_kwargs: dict[str, Any] | None = None,
    seed_base: int = HELD_OUT_SEED_BASE,
    robots_per_preset: int | None = None,
) -> dict[str, list[dict[str, Any]]]:
    """Run ``strategies`` on the held-out episodes (:func:`held_out_episodes`) in this process."""
    presets = (env_kwargs or {}).get("robots", DEFAULT_PRESETS)
    presets = (presets,) if isinstance(presets, str) else presets
    episodes = held_out_episodes(n_robots, robots_per_preset, seed_base, presets)
    return run_episodes(strategies, episodes, env_kwargs)


# ---------------------------------------------------------------------------- over Ray
def policy_blob(policy: str | Path | None) -> tuple[bytes, dict[str, Any]] | None:
    """A policy's file and its config, to ship to workers that do not share this file system."""
    if policy is None:
        return None
    return Path(policy).read_bytes(), policy_config(policy)


def run_chunk(
    blob: tuple[bytes, dict[str, Any]] | None,
    baselines: bool,
    env_kwargs: dict[str, Any],
    episodes: Sequence[Episode],
) -> dict[str, list[dict[str, Any]]]:
    """One Ray task: build the strategies here (the policy from ``blob``) and run the episodes."""
    with tempfile.TemporaryDirectory() as tmp:
        policy = None
        if blob is not None:
            policy = Path(tmp) / "policy.zip"
            policy.write_bytes(blob[0])
            (Path(tmp) / "config.json").write_text(json.dumps(blob[1]))
        strategies = default_strategies(policy, baselines)
    return run_episodes(strategies, episodes, env_kwargs)


def merge_results(parts: Sequence[dict[str, list[dict[str, Any]]]]) -> dict[str, list[dict[str, Any]]]:
    """Concatenate per-chunk results strategy by strategy, in chunk order."""
    out: dict[str, list[dict[str, Any]]] = {}
    for part in parts:
        for name, rows in part.items():
            out.setdefault(name, []).extend(rows)
    return out


def evaluate_on_ray(
    policy: str | Path | None,
    episodes: Sequence[Episode],
    env_kwargs: dict[str, Any] | None = None,
    baselines: bool = True,
    n_chunks: int | None = None,
) -> dict[str, list[dict[str, Any]]]:
    """:func:`run_episodes` of :func:`default_strategies` fanned out over Ray tasks (one CPU each,
    ``n_chunks`` contiguous chunks of episodes, default twice the cluster's CPUs); ``ray.init`` must
    have been called.  The results are those of one process, in the same order."""
    import ray

    if n_chunks is None:
        n_chunks = 2 * max(1, int(ray.cluster_resources().get("CPU", 1)))
    n_chunks = max(1, min(int(n_chunks), len(episodes)))
    bounds = np.linspace(0, len(episodes), n_chunks + 1).round().astype(int)
    task = ray.remote(num_cpus=1)(run_chunk)
    blob = ray.put(policy_blob(policy))
    kwargs = dict(env_kwargs or {})
    futures = [
        task.remote(blob, baselines, kwargs, list(episodes[a:b])) for a, b in itertools.pairwise(bounds)
    ]
    return merge_results(ray.get(futures))


# ---------------------------------------------------------------------------- tables
def _med_iqr(x: list[float]) -> str:
    q1, med, q3 = np.percentile(np.asarray(x, dtype=float), [25, 50, 75])
    return f"{med:.2e} [{q1:.2e}, {q3:.2e}]"


def markdown_table(results: dict[str, list[dict[str, Any]]]) -> str:
    head = (
        "| strategy | inertia | CoM | mass | mean error e | episodes outside box | median steps outside "
        "| episodes over speed | terminated |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for name, rows in results.items():
        n = len(rows)
        lines.append(
            f"| {name} | {_med_iqr([r['inertia'] for r in rows])} | {_med_iqr([r['com'] for r in rows])} "
            f"| {_med_iqr([r['mass'] for r in rows])} | {_med_iqr([r['error'] for r in rows])} "
            f"| {sum(r['steps_outside'] > 0 for r in rows)}/{n} "
            f"| {np.median([r['steps_outside'] for r in rows]):.0f} "
            f"| {sum(r['steps_over_speed'] > 0 for r in rows)}/{n} "
            f"| {sum(r['terminated'] for r in rows)}/{n} |"
        )
    return "\n".join(lines)


def bootstrap_medians(errors: np.ndarray, n_boot: int, seed: int) -> np.ndarray:
    """Medians of ``n_boot`` paired resamples of the columns (robots) of ``errors`` (strategies ×
    robots) → (strategies, n_boot): every strategy is resampled on the same robots, as the
    episodes are paired."""
    n = errors.shape[1]
    idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    return np.median(errors[:, idx], axis=2)


def _ratio(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.asarray(b) > 0, np.asarray(a) / np.where(np.asarray(b) > 0, b, 1.0), np.inf)


def per_preset_summary(
    results: dict[str, list[dict[str, Any]]],
    n_boot: int = BOOTSTRAP_RESAMPLES,
    confidence: float = BOOTSTRAP_CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
) -> dict[str, dict[str, Any]]:
    """Per preset (the episodes' ``nominal``): the median e of every strategy with a percentile
    bootstrap interval, the best non-learned strategy (lowest median) and each learned strategy's
    ratio ``median_learned / min over non-learned medians`` with its interval (the minimum taken
    again in every resample, so the interval includes the choice of the best baseline).  See
    docs/sweeps.md#the-per-preset-table."""
    if not results:
        raise ValueError("results: expected at least one strategy")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")
    if n_boot < 1:
        raise ValueError(f"n_boot: expected a positive integer, got {n_boot!r}")
    names = list(results)
    first = results[names[0]]
    for name in names[1:]:
        if [r["seed"] for r in results[name]] != [r["seed"] for r in first]:
            raise ValueError(f"results: strategy {name!r} was not run on the same episodes as {names[0]!r}")
    q = [50.0 * (1.0 - confidence), 50.0 * (1.0 + confidence)]
    learned = [n for n in names if is_learned(n)]
    base = [n for n in names if not is_learned(n)]
    presets = list(dict.fromkeys(r["nominal"] for r in first))
    out: dict[str, dict[str, Any]] = {}
    for k, preset in enumerate(presets):
        cols = [i for i, r in enumerate(first) if r["nominal"] == preset]
        E = np.array([[results[n][i]["error"] for i in cols] for n in names], dtype=float)
        med = np.median(E, axis=1)
        boot = bootstrap_medians(E, n_boot, seed + k)
        ci = np.percentile(boot, q, axis=1).T
        entry: dict[str, Any] = {
            "robots": len(cols),
            "median": {n: float(med[i]) for i, n in enumerate(names)},
            "ci": {n: [float(ci[i, 0]), float(ci[i, 1])] for i, n in enumerate(names)},
            "best_non_learned": None,
            "ratio": {},
            "ratio_ci": {},
        }
        if base:
            ib = [names.index(n) for n in base]
            entry["best_non_learned"] = base[int(np.argmin(med[ib]))]
            best, best_boot = med[ib].min(), boot[ib].min(axis=0)
            for n in learned:
                i = names.index(n)
                lo, hi = np.percentile(_ratio(boot[i], best_boot), q)
                entry["ratio"][n] = float(_ratio(med[i], best))
                entry["ratio_ci"][n] = [float(lo), float(hi)]
        out[preset] = entry
    return out


def worst_ratio(summary: dict[str, dict[str, Any]], strategy: str) -> float:
    """The largest per-preset ratio of a learned strategy (≤ 1: at least as accurate as the best
    non-learned strategy on every preset)."""
    return max(entry["ratio"][strategy] for entry in summary.values())


def per_preset_table(summary: dict[str, dict[str, Any]], confidence: float = BOOTSTRAP_CONFIDENCE) -> str:
    """Markdown: one row per preset, median e [bootstrap CI] of every strategy, the best
    non-learned strategy and the learned ÷ best ratios [CI]; a last line per learned strategy
    with its worst ratio."""
    entries = list(summary.values())
    names = list(entries[0]["median"])
    learned = list(entries[0]["ratio"])
    cols = ["preset", "robots", *names, "best non-learned", *(f"{n} ÷ best" for n in learned)]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for preset, e in summary.items():
        cells = [preset, str(e["robots"])]
        cells += [f"{e['median'][n]:.2e} [{e['ci'][n][0]:.2e}, {e['ci'][n][1]:.2e}]" for n in names]
        cells.append(str(e["best_non_learned"]))
        for n in learned:
            lo, hi = e["ratio_ci"][n]
            cells.append(f"{e['ratio'][n]:.2f} [{lo:.2f}, {hi:.2f}]")
        lines.append("| " + " | ".join(cells) + " |")
    level = f"{100 * confidence:g} %"
    lines.append("")
    lines.append(f"median e per preset [{level} paired percentile bootstrap interval of the median]")
    for n in learned:
        w = worst_ratio(summary, n)
        verdict = "at least as accurate on every preset" if w <= 1.0 else "less accurate on some preset"
        lines.append(f"{n}: worst ratio to the best non-learned strategy {w:.2f} ({verdict})")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="freeflyer-evaluate-excitation",
        description="Compare the learned excitation policy with non-learned baselines on held-out robots.",
    )
    p.add_argument("--policy", default=str(SHIPPED_POLICY), help="SB3 PPO .zip (default: the shipped policy)")
    p.add_argument("--no-policy", action="store_true", help="evaluate the baselines only")
    p.add_argument(
        "--robots", type=int, default=None, help="held-out robots across presets (default 24, at least 20)"
    )
    p.add_argument(
        "--robots-per-preset",
        type=int,
        default=None,
        help="instead of --robots: N held-out robots drawn around each preset (30 for the per-preset claim)",
    )
    p.add_argument(
        "--seed-base",
        type=int,
        default=HELD_OUT_SEED_BASE,
        help=f"first held-out reset seed (default {HELD_OUT_SEED_BASE})",
    )
    p.add_argument("--env-kwargs", default="{}", help="JSON object of env keyword arguments (default: none)")
    p.add_argument("--json", default=None, help="also write every episode's numbers to this JSON file")
    p.add_argument("--summary-json", default=None, help="also write the per-preset summary to this JSON file")
    p.add_argument(
        "--bootstrap",
        type=int,
        default=BOOTSTRAP_RESAMPLES,
        help=f"bootstrap resamples of the per-preset intervals (default {BOOTSTRAP_RESAMPLES}, seeded)",
    )
    p.add_argument("--ray", action="store_true", help="fan the episodes out over Ray (the 'sweep' extra)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else local)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray instance (default: all)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = "freeflyer-evaluate-excitation"
    try:
        env_kwargs = json.loads(args.env_kwargs)
        if not isinstance(env_kwargs, dict):
            raise ValueError("--env-kwargs must be a JSON object")
        if args.robots is not None and args.robots_per_preset is not None:
            raise ValueError("--robots and --robots-per-preset: give one of them")
        if args.robots is not None and args.robots < 1:
            raise ValueError("--robots must be >= 1")
        if args.robots_per_preset is not None and args.robots_per_preset < 1:
            raise ValueError("--robots-per-preset must be >= 1")
        if args.seed_base < 0:
            raise ValueError("--seed-base must be >= 0")
        if args.bootstrap < 1:
            raise ValueError("--bootstrap must be >= 1")
        if args.num_cpus is not None and args.num_cpus < 1:
            raise ValueError("--num-cpus must be >= 1")
        presets = env_kwargs.get("robots", DEFAULT_PRESETS)
        presets = (presets,) if isinstance(presets, str) else presets
        n_robots = 24 if args.robots is None and args.robots_per_preset is None else args.robots
        episodes = held_out_episodes(n_robots, args.robots_per_preset, args.seed_base, presets)
    except (json.JSONDecodeError, ValueError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    policy = None if args.no_policy else args.policy
    if policy is not None and not Path(policy).exists():
        print(f"{prog}: policy file not found: {policy}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    if args.ray:
        from agents.sweep import RayMissing, connect_ray, import_ray

        try:
            ray, _ = import_ray()
        except RayMissing as exc:
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2
        started = not ray.is_initialized()
        connect_ray(args.address, args.num_cpus)
        try:
            results = evaluate_on_ray(policy, episodes, env_kwargs)
        finally:
            if started:
                ray.shutdown()
    else:
        results = run_episodes(default_strategies(policy), episodes, env_kwargs)
    summary = per_preset_summary(results, n_boot=args.bootstrap)
    print(markdown_table(results))
    print()
    print(per_preset_table(summary))
    seeds = [s for _, s in episodes]
    how = (
        f"{args.robots_per_preset} held-out robots per preset ({', '.join(map(str, presets))}; reset seeds "
        f"{args.seed_base} + j·{PRESET_SEED_STRIDE} + i)"
        if args.robots_per_preset is not None
        else f"{len(episodes)} held-out robots (reset seeds {seeds[0]} … {seeds[-1]})"
    )
    where = " on Ray" if args.ray else ""
    print(f"\n{how},{where} {time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
