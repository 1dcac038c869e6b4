"""Per-step cost of FreeFlyerExcitation-v0 against FreeFlyer-v0 (median of repeated episodes).

    .venv/bin/python benchmarks/bench_excitation.py [--episodes 5]

Prints the median wall time per env step [µs] for the base env, the excitation env with the SDP
solved whenever the LS estimate is inconsistent (``solve_every=1``) and with the default
``solve_every=5``, under the seed paper's excitation of the main robot (randomised around the
``"paper"`` preset; no termination).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from adaptive.signals import paper_excitation
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv
from freeflyer_env.envs.freeflyer import FreeFlyerEnv


def per_step_us(env, episodes: int, steps: int = 400) -> float:
    # the seed paper's multisine of the main robot (|ω| ≤ 1.8 rad/s, as in training episodes)
    actions = (paper_excitation(steps, 0.05) / np.array([2.0, 2, 2, 3, 3, 3])).astype(np.float32)
    times = []
    for ep in range(episodes):
        env.reset(seed=ep)
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        times.append((time.perf_counter() - t0) / steps)
    return 1e6 * float(np.median(times))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=5)
    args = p.parse_args()
    kw = {"max_position_error": float("inf"), "max_angular_velocity": float("inf")}
    base = per_step_us(FreeFlyerEnv(**kw), args.episodes)
    every1 = per_step_us(FreeFlyerExcitationEnv(robots="paper", solve_every=1, **kw), args.episodes)
    every5 = per_step_us(FreeFlyerExcitationEnv(robots="paper", **kw), args.episodes)
    print(f"FreeFlyer-v0                         {base:7.0f} us/step")
    print(f"FreeFlyerExcitation-v0 solve_every=1 {every1:7.0f} us/step  ({every1 / base:.1f}x base)")
    print(f"FreeFlyerExcitation-v0 solve_every=5 {every5:7.0f} us/step  ({every5 / base:.1f}x base)")


if __name__ == "__main__":
    main()
