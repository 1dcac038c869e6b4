"""Compare excitation strategies on held-out robots of ``FreeFlyerExcitation-v0``.

Every strategy runs on the same held-out episodes: ``env.reset(seed=s)`` with
``s = HELD_OUT_SEED_BASE + i`` (i < ``--robots``, default 24), far from the training seeds
(``seed … seed + n_envs − 1`` of :mod:`agents.train`, whose later episodes continue those
streams), so the robot, start state and all noise draws are identical across strategies; same
actuator limits, workspace, speed limits and duration (the env's defaults unless ``--env-kwargs``).

Strategies: the learned policy (``--policy``, default the shipped
``agents/policies/ppo_excitation.zip``; sampled actions as trained, seeded, and its mean action
alone), zero wrench, a random multisine (seeded per robot), the
seed paper's sinusoids scaled to the limits and body-scaled, and the information-optimal
multisine of the episode's nominal robot (:mod:`agents.baselines`).

Printed: a Markdown table of the median [IQR] over robots of the final group errors
(docs/experiments.md#error-metrics, ``adaptive.inertia.group_errors``: inertia, CoM relative to
|r|, mass), of the env's mean
normalised error ``e`` (CoM relative to max(|r|, 0.05 m), the quantity the reward uses), the
number of episodes with any workspace / speed violation, the median number of steps outside the
box, and terminations.

Usage (console script ``freeflyer-evaluate-excitation`` once registered)::

    python -m agents.evaluate [--policy agents/policies/ppo_excitation.zip] [--robots 24] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from adaptive.inertia import InertialParameters, group_errors
from agents.baselines import (
    Multisine,
    information_optimal_multisine,
    load_information_optimal,
    paper_sinusoids,
    random_multisine,
    zero_wrench,
)
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

#: Held-out reset seeds are HELD_OUT_SEED_BASE + i.
HELD_OUT_SEED_BASE = 1_000_000
SHIPPED_POLICY = Path(__file__).parent / "policies" / "ppo_excitation.zip"

#: A strategy: given the env (after reset) and the seed, returns ``act(obs, t) -> action``.
Strategy = Callable[[FreeFlyerExcitationEnv, int], Callable[[np.ndarray, float], np.ndarray]]


def run_episode(env: FreeFlyerExcitationEnv, seed: int, strategy: Strategy) -> dict[str, Any]:
    """One held-out episode; final errors (the group errors and the env's), violations, termination."""
    obs, info = env.reset(seed=seed)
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


def learned_strategy(policy_path: str | Path, deterministic: bool = False) -> Strategy:
    """The PPO policy.  By default its actions are *sampled* (the Gaussian policy as trained, with
    torch's generator seeded by the episode's seed, so evaluations are reproducible):
    the trained policy's mean action keeps the robot in the box and its learned noise (std ≈
    0.13–0.34 of the limits) is a large part of the excitation (see agents/README.md), so the
    mean action alone (``deterministic=True``) excites much less."""
    import torch
    from stable_baselines3 import PPO

    model = PPO.load(str(policy_path), device="cpu")

    def make(env: FreeFlyerExcitationEnv, seed: int):
        torch.manual_seed(seed)
        return lambda obs, t: model.predict(obs, deterministic=deterministic)[0]

    return make


def open_loop(make_signal: Callable[[FreeFlyerExcitationEnv, int], Multisine]) -> Strategy:
    def make(env: FreeFlyerExcitationEnv, seed: int):
        ms = make_signal(env, seed)
        return lambda obs, t: ms.action(t)

    return make


def info_optimal_strategy() -> Strategy:
    cache = load_information_optimal()

    def signal(env: FreeFlyerExcitationEnv, seed: int) -> Multisine:
        name = env.nominal_name
        if name not in cache:  # a custom nominal robot: optimise now (≈ 1 min)
            cache[name] = information_optimal_multisine(env.nominal, n_starts=2, maxiter=40)[0]
        return cache[name]

    return open_loop(signal)


def default_strategies(policy: str | Path | None) -> dict[str, Strategy]:
    strategies: dict[str, Strategy] = {}
    if policy is not None:
        strategies["learned policy (PPO, sampled)"] = learned_strategy(policy)
        strategies["learned policy (PPO, mean action)"] = learned_strategy(policy, deterministic=True)
    lim = lambda env: (float(env.actuators.limits[0]), float(env.actuators.limits[3]))  # noqa: E731
    strategies.update(
        {
            "zero wrench": open_loop(lambda env, s: zero_wrench()),
            "random multisine": open_loop(lambda env, s: random_multisine(s)),
            "paper sinusoids, scaled to limits": open_loop(lambda env, s: paper_sinusoids(*lim(env))),
            "paper sinusoids, body-scaled": open_loop(
                lambda env, s: paper_sinusoids(*lim(env), body_scaled=True, nominal=env.nominal)
            ),
            "information-optimal multisine": info_optimal_strategy(),
        }
    )
    return strategies


def evaluate(
    strategies: dict[str, Strategy],
    n_robots: int = 24,
    env_kwargs: dict[str, Any] | None = None,
    seed_base: int = HELD_OUT_SEED_BASE,
) -> dict[str, list[dict[str, Any]]]:
    env = FreeFlyerExcitationEnv(**(env_kwargs or {}))
    seeds = [seed_base + i for i in range(n_robots)]
    return {name: [run_episode(env, s, strat) for s in seeds] for name, strat in strategies.items()}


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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="freeflyer-evaluate-excitation",
        description="Compare the learned excitation policy with non-learned baselines on held-out robots.",
    )
    p.add_argument("--policy", default=str(SHIPPED_POLICY), help="SB3 PPO .zip (default: the shipped policy)")
    p.add_argument("--no-policy", action="store_true", help="evaluate the baselines only")
    p.add_argument(
        "--robots", type=int, default=24, help="held-out robots (default 24, at least 20 recommended)"
    )
    p.add_argument("--env-kwargs", default="{}", help="JSON object of env keyword arguments (default: none)")
    p.add_argument("--json", default=None, help="also write every episode's numbers to this JSON file")
    args = p.parse_args(argv)
    try:
        env_kwargs = json.loads(args.env_kwargs)
        if not isinstance(env_kwargs, dict):
            raise ValueError("--env-kwargs must be a JSON object")
        if args.robots < 1:
            raise ValueError("--robots must be >= 1")
    except (json.JSONDecodeError, ValueError) as exc:
        print(f"freeflyer-evaluate-excitation: {exc}", file=sys.stderr)
        return 2
    policy = None if args.no_policy else args.policy
    if policy is not None and not Path(policy).exists():
        print(f"freeflyer-evaluate-excitation: policy file not found: {policy}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    results = evaluate(default_strategies(policy), args.robots, env_kwargs)
    print(markdown_table(results))
    print(
        f"\n{args.robots} held-out robots (reset seeds {HELD_OUT_SEED_BASE} … "
        f"{HELD_OUT_SEED_BASE + args.robots - 1}),"
        f" {time.perf_counter() - t0:.0f} s"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
