"""The best fixed design a tempo policy could play on one preset, found by a search.

See docs/sweeps.md#the-frontier-on-paper_iii.

The tempo policy decides once an episode: six per-axis gains and two tempos
(:mod:`agents.residual`, ``--gain-range``, ``--tempo-range``), from the robot's nominal features.
On robots of one preset, the best it can do is close to the best *fixed* point of that 8-d box.
This script looks for that point with the cross-entropy method (CEM; a Gaussian over the log gains
and log tempos, refitted to the best quarter of each population) on validation robots, scoring a
point by the median final error e over the robots. The search's own robots flatter the point it
finds (it was chosen on their noise), so the point is then scored on fresh validation bases, next
to the evaluation's single-gain loud designs ``x g`` there. The held-out bases (1,000,000 and
2,000,000) are never used.

    python examples/design_search.py --preset paper_iii                        # ~6 min + ~1 min a check base
    python examples/design_search.py --preset paper --robots 30 --iterations 3 --check-bases 6000000
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from excitation_headroom import axis_gain_design, split_gain_design

from agents.evaluate import DEFAULT_PRESETS, DESIGN_GAINS, held_out_episodes, run_episode
from agents.residual import check_design_gain, check_gain_range, check_tempo_range, design_gain_vector
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

#: The search's robots (a validation base) and the fresh bases its point is checked on.
SEARCH_SEED_BASE = 3_000_000
CHECK_SEED_BASES: tuple[int, ...] = (6_000_000, 7_000_000, 8_000_000)
#: The shipped tempo policy's box: design gain (1, 2), gains 1–30, tempos 1/3–3.
DEFAULT_DESIGN_GAIN = (1.0, 2.0)
DEFAULT_GAIN_RANGE = (1.0, 30.0)
DEFAULT_TEMPO_RANGE = (1.0 / 3.0, 3.0)

_ENVS: dict[str, FreeFlyerExcitationEnv] = {}


def search_box(
    design_gain: Any = DEFAULT_DESIGN_GAIN,
    gain_range: Any = DEFAULT_GAIN_RANGE,
    tempo_range: Any = DEFAULT_TEMPO_RANGE,
) -> tuple[np.ndarray, np.ndarray]:
    """The tempo policy's box in the search's coordinates ``[log g_i (6), log k_τ, log k_F]``:
    per-axis total gains ``design_gain × [g_lo, g_hi]`` and tempos ``[k_lo, k_hi]`` (lower, upper)."""
    base = design_gain_vector(check_design_gain(design_gain))
    g_lo, g_hi = check_gain_range(gain_range)
    k_lo, k_hi = check_tempo_range(tempo_range)
    lo = np.r_[np.log(base * g_lo), np.log(k_lo), np.log(k_lo)]
    hi = np.r_[np.log(base * g_hi), np.log(k_hi), np.log(k_hi)]
    return lo, hi


def point_design(x: Sequence[float]):
    """The strategy of a point ``[log g (6), log k_τ, log k_F]`` (:func:`axis_gain_design`)."""
    v = np.asarray(x, dtype=np.float64)
    if v.shape != (8,) or not np.all(np.isfinite(v)):
        raise ValueError(f"x: expected 8 finite numbers [log gains (6), log tempos (2)], got {x!r}")
    return axis_gain_design(
        np.exp(v[:6]), torque_frequency_scale=float(np.exp(v[6])), force_frequency_scale=float(np.exp(v[7]))
    )


def describe(x: Sequence[float]) -> str:
    """A point as ``torque x(a, b, c) at k, force x(d, e, f) at k``."""
    g = np.exp(np.asarray(x, dtype=np.float64))
    return (
        f"torque x({g[0]:.2f}, {g[1]:.2f}, {g[2]:.2f}) at {g[6]:.2f}, "
        f"force x({g[3]:.2f}, {g[4]:.2f}, {g[5]:.2f}) at {g[7]:.2f}"
    )


def preset_seeds(preset: str, robots: int, seed_base: int) -> list[int]:
    """The reset seeds ``freeflyer-evaluate-excitation --robots-per-preset robots --seed-base
    seed_base`` gives ``preset``."""
    if preset not in DEFAULT_PRESETS:
        raise ValueError(f"preset: expected one of {list(DEFAULT_PRESETS)}, got {preset!r}")
    episodes = held_out_episodes(robots_per_preset=robots, seed_base=seed_base)
    return [s for p, s in episodes if p == preset]


def _score(job: tuple[str, str, tuple[float, ...], list[int]]) -> tuple[float, int, int]:
    """(median e, episodes outside the box, episodes ended early) of a point or a gain."""
    preset, kind, value, seeds = job
    env = _ENVS.setdefault(preset, FreeFlyerExcitationEnv(robots=preset))
    strategy = point_design(value) if kind == "point" else split_gain_design(value[0], value[0])
    records = [run_episode(env, s, strategy) for s in seeds]
    return (
        float(np.median([r["error"] for r in records])),
        sum(r["steps_outside"] > 0 for r in records),
        sum(bool(r["terminated"]) for r in records),
    )


def best_single_gain(preset: str, seeds: list[int], pool: Executor | None = None) -> tuple[float, float]:
    """(g, median e) of the best of the evaluation's loud designs ``x g`` (g in
    ``agents.evaluate.DESIGN_GAINS``) on these robots."""
    jobs = [(preset, "gain", (g,), seeds) for g in DESIGN_GAINS]
    scores = list(pool.map(_score, jobs)) if pool is not None else [_score(j) for j in jobs]
    i = int(np.argmin([s[0] for s in scores]))
    return DESIGN_GAINS[i], scores[i][0]


def cem_search(
    preset: str,
    seeds: list[int],
    x0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    iterations: int = 6,
    population: int = 16,
    seed: int = 0,
    pool: Executor | None = None,
    log: Any = print,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The cross-entropy method from ``x0`` (initial std 0.5 in log units, at least 0.05) in the box
    ``[lo, hi]``: returns (the final mean, the best point seen, its median e)."""
    if iterations < 1 or population < 2:
        raise ValueError(f"iterations, population: expected >= 1 and >= 2, got {iterations}, {population}")
    rng = np.random.default_rng(seed)
    mu, sd = np.clip(np.asarray(x0, dtype=np.float64), lo, hi), np.full(8, 0.5)
    best_x, best_e = mu.copy(), np.inf
    n_elite = max(2, population // 4)
    for it in range(iterations):
        X = np.clip(mu + sd * rng.standard_normal((population, 8)), lo, hi)
        jobs = [(preset, "point", tuple(x.tolist()), seeds) for x in X]
        f = np.array([s[0] for s in (pool.map(_score, jobs) if pool is not None else map(_score, jobs))])
        elite = np.argsort(f)[:n_elite]
        mu, sd = X[elite].mean(axis=0), np.maximum(X[elite].std(axis=0), 0.05)
        if f[elite[0]] < best_e:
            best_x, best_e = X[elite[0]].copy(), float(f[elite[0]])
        log(
            f"iteration {it}: best median e {f[elite[0]]:.3g}, elite mean {f[elite].mean():.3g}; "
            f"mean {describe(mu)}"
        )
    return mu, best_x, best_e


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", required=True, choices=list(DEFAULT_PRESETS))
    p.add_argument("--robots", type=int, default=90, help="search robots (default 90)")
    p.add_argument("--seed-base", type=int, default=SEARCH_SEED_BASE)
    p.add_argument("--iterations", type=int, default=6)
    p.add_argument("--population", type=int, default=16)
    p.add_argument("--check-bases", default=",".join(map(str, CHECK_SEED_BASES)))
    p.add_argument("--check-robots", type=int, default=30)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    lo, hi = search_box()
    checks = [int(b) for b in args.check_bases.split(",") if b.strip()]
    if {1_000_000, 2_000_000} & {*checks, args.seed_base}:
        raise SystemExit("design_search: the held-out bases 1000000 and 2000000 are not for searching")
    pool = ProcessPoolExecutor(args.workers) if args.workers > 1 else None
    try:
        seeds = preset_seeds(args.preset, args.robots, args.seed_base)
        g0, e0 = best_single_gain(args.preset, seeds, pool)
        print(
            f"{args.preset}: {len(seeds)} search robots (base {args.seed_base}); "
            f"best x g: x{g0:g}, median e {e0:.3g}"
        )
        x0 = np.clip(np.r_[np.full(6, np.log(g0)), 0.0, 0.0], lo, hi)
        mu, best_x, best_e = cem_search(
            args.preset, seeds, x0, lo, hi, args.iterations, args.population, pool=pool
        )
        print(f"\nsearch robots: mean {best_e / e0:.3f} of x{g0:g} at best; the final mean is {describe(mu)}")
        print("\n| base | best x g (median e) | final mean ÷ best x g | best point ÷ best x g |")
        print("|---|---|---|---|")
        for base in checks:
            s = preset_seeds(args.preset, args.check_robots, base)
            g, e = best_single_gain(args.preset, s, pool)
            jobs = [(args.preset, "point", tuple(x.tolist()), s) for x in (mu, best_x)]
            (em, om, tm), (eb, ob, tb) = pool.map(_score, jobs) if pool is not None else map(_score, jobs)
            print(
                f"| {base} | x{g:g} ({e:.3g}) | {em / e:.3f} (outside {om}, ended {tm}) "
                f"| {eb / e:.3f} (outside {ob}, ended {tb}) |"
            )
    finally:
        if pool is not None:
            pool.shutdown()
    print(f"\n{args.check_robots} robots per check base, {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
