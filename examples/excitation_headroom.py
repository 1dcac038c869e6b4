"""How much room is there above the loud designed excitations?

See docs/sweeps.md#headroom-above-the-loud-designs.

For each preset robot, on validation robots (never the held-out bases; the robots
``freeflyer-evaluate-excitation --robots-per-preset N --seed-base B`` draws), this runs variants of the
information-optimal multisine through the box barrier and the saturation margin, and reports the
median final error e of each and its ratio to the best single-gain loud design ``x g`` (the family
``freeflyer-evaluate-excitation`` compares a learned policy against):

* ``x g``: the design's amplitudes times g (g in ``--gains``), the baselines themselves;
* ``torque x gt, force x gf``: separate gains for the torques and the forces;
* ``torque x gt, force relay N``: the torques of ``x gt``, and the forces a relay on the body velocity,
  ``F = −u sign(v_B)`` held for N steps: a saturated force at a low speed (a feedback design);
* ``torque x gt at k x the frequencies, force x gf``: the torques' frequencies times k as well, so
  that a louder torque turns the robot no faster (the spin amplitude of a sinusoid is
  ``τ / (J 2π f)``);
* ``torque x gt at kt x, force x gf at kf x the frequencies``: slower torques or forces (k < 1), a
  smoother motion for the discrete model's truncation error;
* ``x g, noise-free``: the same design with the actuation noise and the process disturbance off,
  so what is left of e is the estimator's deterministic (truncation) error on that motion;
* ``per-robot oracle``: for each robot the smallest e of every noisy variant, then the median; an
  optimistic bound for a policy that picks one of these variants per robot, since the minimum of
  many noisy outcomes is biased low.

With ``--noise-draws K`` it also tells the robot's part of that spread from the noise's
(docs/sweeps.md#the-robot-or-the-noise): each robot runs every ``x g`` on K noise draws (the
same robot and start state, the noise re-seeded), and the table reports the luck of the best of K
draws, the robot's share of the variance of log e, and a cross-validated per-robot oracle: the gain
best for that robot on draws 1..K-1, scored on draw 0 (the evaluation's own noise).

    python examples/excitation_headroom.py                       # 20 robots per preset, ~3 min
    python examples/excitation_headroom.py --robots-per-preset 30 --workers 2
    python examples/excitation_headroom.py --robots-per-preset 30 --workers 2 --no-variants --noise-draws 6
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from adaptive.information import Multisine
from agents.barrier import BarrierConstants, box_barrier_action, saturation_bound
from agents.evaluate import DEFAULT_PRESETS, Strategy, held_out_episodes, run_episode
from agents.residual import SATURATION_MARGIN_SIGMAS, InformationOptimalDesigns, design_gain_vector
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

#: The validation seed base of docs/sweeps.md (the held-out bases are 1,000,000 and 2,000,000).
VALIDATION_SEED_BASE = 3_000_000
#: The env's noise switched off for the ``noise-free`` variants.
NOISE_FREE = {
    "torque_noise_std": 0.0,
    "force_noise_std": 0.0,
    "angular_accel_disturbance_std": 0.0,
    "linear_accel_disturbance_std": 0.0,
}


def axis_gain_design(
    gains: Sequence[float],
    *,
    torque_frequency_scale: float = 1.0,
    force_frequency_scale: float = 1.0,
    relay_hold: int = 0,
) -> Strategy:
    """The design with its amplitude on axis i times ``gains[i]`` (6 positive numbers, ``[τ; F]``
    order), its torques' and forces' frequencies times ``torque_frequency_scale`` and
    ``force_frequency_scale``, bounded by the saturation margin, through the box barrier: the
    design a tempo policy plays for a constant action.  With ``relay_hold`` N > 0 the forces are
    instead ``−u sign(v_B)`` per body axis, re-decided every N steps."""
    scale = np.asarray(gains, dtype=np.float64)
    if scale.shape != (6,) or not np.all(np.isfinite(scale)) or not np.all(scale > 0.0):
        raise ValueError(f"gains: expected 6 positive finite per-axis gains [tau; F], got {gains!r}")
    rates = np.array([torque_frequency_scale, force_frequency_scale], dtype=np.float64)
    if not np.all(np.isfinite(rates)) or not np.all(rates > 0.0):
        raise ValueError(f"frequency scales: expected positive finite numbers, got {rates.tolist()}")
    designs = InformationOptimalDesigns()
    k = np.repeat(rates, 3)

    def make(env: FreeFlyerExcitationEnv, seed: int) -> Callable[[np.ndarray, float], np.ndarray]:
        d = designs.for_env(env)
        design = Multisine(scale * d.amplitudes, k * d.frequencies_hz, d.phases_rad)
        barrier = BarrierConstants.from_env(env, SATURATION_MARGIN_SIGMAS)
        u = saturation_bound(env.actuators.limits, env.actuators.noise_std, SATURATION_MARGIN_SIGMAS)
        state: dict[str, Any] = {"step": 0, "force": np.zeros(3)}

        def act(obs: np.ndarray, t: float) -> np.ndarray:
            a = np.clip(design.action(t), -u, u)
            if relay_hold > 0:
                if state["step"] % relay_hold == 0:
                    state["force"] = -u[3:] * np.where(obs[10:13] >= 0.0, 1.0, -1.0)
                a[3:] = state["force"]
            state["step"] += 1
            return box_barrier_action(a, obs, barrier)

        return act

    return make


def split_gain_design(
    torque_gain: float,
    force_gain: float,
    *,
    relay_hold: int = 0,
    torque_frequency_scale: float = 1.0,
    force_frequency_scale: float = 1.0,
) -> Strategy:
    """:func:`axis_gain_design` with gain ``torque_gain`` on the three torques and ``force_gain`` on
    the three forces (the options keyword-only, as :func:`axis_gain_design`'s)."""
    gains = design_gain_vector((torque_gain, force_gain))
    return axis_gain_design(
        gains,
        torque_frequency_scale=torque_frequency_scale,
        force_frequency_scale=force_frequency_scale,
        relay_hold=relay_hold,
    )


def variants(gains: Sequence[float], noise_free_gains: Sequence[float]) -> dict[str, tuple[Strategy, bool]]:
    """name -> (strategy, noise-free env?)."""
    out: dict[str, tuple[Strategy, bool]] = {f"x{g:g}": (split_gain_design(g, g), False) for g in gains}
    for gt, gf in ((3.0, 100.0), (10.0, 100.0), (100.0, 10.0), (10.0, 3.0)):
        out[f"torque x{gt:g}, force x{gf:g}"] = (split_gain_design(gt, gf), False)
    for gt, hold in ((10.0, 8), (10.0, 16), (3.0, 16)):
        out[f"torque x{gt:g}, force relay {hold}"] = (split_gain_design(gt, gt, relay_hold=hold), False)
    for gt, gf, k in ((6.0, 3.0, 2.0), (20.0, 10.0, 2.0), (30.0, 10.0, 3.0)):
        out[f"torque x{gt:g} at {k:g} x the frequencies, force x{gf:g}"] = (
            split_gain_design(gt, gf, torque_frequency_scale=k),
            False,
        )
    for gt, kt, gf, kf in (
        (10.0, 0.5, 10.0, 1.0),
        (30.0, 0.7, 10.0, 0.7),
        (10.0, 0.7, 10.0, 1.0),
        (3.0, 1.0, 10.0, 0.7),
    ):
        out[f"torque x{gt:g} at {kt:g} x, force x{gf:g} at {kf:g} x the frequencies"] = (
            split_gain_design(gt, gf, torque_frequency_scale=kt, force_frequency_scale=kf),
            False,
        )
    for g in noise_free_gains:
        out[f"x{g:g}, noise-free"] = (split_gain_design(g, g), True)
    return out


def run_variant(
    args: tuple[str, str, bool, list[int], Sequence[float], Sequence[float]],
) -> tuple[str, str, list[dict]]:
    preset, name, noise_free, seeds, gains, nf_gains = args
    strategy = variants(gains, nf_gains)[name][0]
    env = FreeFlyerExcitationEnv(robots=preset, **(NOISE_FREE if noise_free else {}))
    return preset, name, [run_episode(env, s, strategy) for s in seeds]


def headroom(
    presets: Sequence[str],
    robots_per_preset: int,
    seed_base: int,
    gains: Sequence[float],
    noise_free_gains: Sequence[float],
    workers: int = 1,
) -> dict[str, dict[str, list[dict]]]:
    """preset -> variant -> per-episode records (:func:`agents.evaluate.run_episode`)."""
    # the seeds freeflyer-evaluate-excitation --robots-per-preset gives each preset (its stride)
    order = list(DEFAULT_PRESETS) + [p for p in presets if p not in DEFAULT_PRESETS]
    episodes = held_out_episodes(robots_per_preset=robots_per_preset, seed_base=seed_base, presets=order)
    jobs = []
    for preset in presets:
        seeds = [s for p, s in episodes if p == preset]
        for name, (_, noise_free) in variants(gains, noise_free_gains).items():
            jobs.append((preset, name, noise_free, seeds, tuple(gains), tuple(noise_free_gains)))
    results: dict[str, dict[str, list[dict]]] = {p: {} for p in presets}
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            done = list(pool.map(run_variant, jobs))
    else:
        done = [run_variant(j) for j in jobs]
    for preset, name, records in done:
        results[preset][name] = records
    return results


def table(results: dict[str, dict[str, list[dict]]], gains: Sequence[float]) -> str:
    """One markdown table per preset, then the summary."""
    lines: list[str] = []
    summary = [
        "| preset | best x g | best variant (÷ best x g) | per-robot oracle ÷ best x g "
        "| noise-free e of best x g ÷ its e |",
        "|---|---|---|---|---|",
    ]
    for preset, by_name in results.items():
        med = {n: float(np.median([r["error"] for r in recs])) for n, recs in by_name.items()}
        single = [f"x{g:g}" for g in gains]
        best_single = min(single, key=med.__getitem__)
        ref = med[best_single]
        lines += [
            f"### {preset}",
            "",
            "| variant | median e | ÷ best x g | inertia | CoM | mass | ended early |",
            "|---|---|---|---|---|---|---|",
        ]
        for n, recs in by_name.items():
            g = {k: float(np.median([r[k] for r in recs])) for k in ("inertia", "com", "mass")}
            ended = sum(r["terminated"] for r in recs)
            lines.append(
                f"| {n} | {med[n]:.3g} | {med[n] / ref:.2f} | {g['inertia']:.2g} | {g['com']:.2g} "
                f"| {g['mass']:.2g} | {ended}/{len(recs)} |"
            )
        noisy = [n for n in by_name if not n.endswith("noise-free")]
        best = min(noisy, key=med.__getitem__)
        per_robot = np.min([[r["error"] for r in by_name[n]] for n in noisy], axis=0)
        nf = f"{best_single}, noise-free"
        nf_share = f"{med[nf] / ref:.2f}" if nf in med else "–"
        summary.append(
            f"| {preset} | {best_single} ({ref:.3g}) | {best} ({med[best] / ref:.2f}) "
            f"| {np.median(per_robot) / ref:.2f} | {nf_share} |"
        )
        lines.append("")
    return "\n".join([*lines, "### Summary", "", *summary])


def run_noise_draw(args: tuple[str, int, float, int]) -> tuple[str, int, float, int, float]:
    preset, seed, gain, draw = args
    env = FreeFlyerExcitationEnv(robots=preset)
    return preset, seed, gain, draw, run_episode(env, seed, split_gain_design(gain, gain), draw)["error"]


def noise_draws(
    presets: Sequence[str],
    robots_per_preset: int,
    seed_base: int,
    gains: Sequence[float],
    draws: int,
    workers: int = 1,
) -> dict[str, np.ndarray]:
    """preset -> final errors ``e[robot, gain, draw]`` of the single-gain designs ``x g``; draw 0 is
    the seed's own noise (the evaluation's episode), draws k > 0 re-seed it
    (:func:`agents.evaluate.run_episode`'s ``noise_draw``)."""
    if draws < 2:
        raise ValueError(
            f"draws: expected an integer >= 2 (one to score on, one to choose on), got {draws!r}"
        )
    order = list(DEFAULT_PRESETS) + [p for p in presets if p not in DEFAULT_PRESETS]
    episodes = held_out_episodes(robots_per_preset=robots_per_preset, seed_base=seed_base, presets=order)
    seeds = {p: [s for q, s in episodes if q == p] for p in presets}
    jobs = [(p, s, float(g), k) for p in presets for s in seeds[p] for g in gains for k in range(draws)]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            done = list(pool.map(run_noise_draw, jobs, chunksize=8))
    else:
        done = [run_noise_draw(j) for j in jobs]
    out = {p: np.full((len(seeds[p]), len(gains), draws), np.nan) for p in presets}
    column = {float(g): j for j, g in enumerate(gains)}
    for p, s, g, k, e in done:
        out[p][seeds[p].index(s), column[g], k] = e
    return out


def robot_or_noise(errors: np.ndarray) -> dict[str, float]:
    """From ``e[robot, gain, draw]`` (draw 0 the evaluation's noise, at least 2 draws):

    * ``best``: the gain column with the smallest median e over the robots on draw 0, ``reference``
      that median;
    * ``gain_oracle``: per robot the smallest e over the gains on draw 0, median, ÷ reference (the
      headroom table's per-robot oracle, restricted to the single gains);
    * ``noise_oracle``: per robot the smallest e of the best gain over the draws, median, ÷ reference
      (what luck alone gives a minimum of that many outcomes);
    * ``robot_share``: the share of the variance of log e (best gain) between robots, the rest
      being between noise draws of the same robot;
    * ``robot_oracle``: per robot the gain with the smallest mean log e on draws 1.., its e on draw 0,
      median, ÷ reference: what choosing the gain per robot is worth, scored on a draw it was not
      chosen on;
    * ``median_spread``: the standard deviation of log(m_i / m_j) over pairs of draws i ≠ j, m_k the
      median over the robots of the best gain on draw k: how far the per-preset median of one
      strategy on the same robots moves with the noise draw alone."""
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 3 or e.shape[2] < 2 or not np.all(np.isfinite(e)) or np.any(e <= 0.0):
        raise ValueError(
            f"errors: expected finite positive e[robot, gain, draw] with >= 2 draws, got {e.shape}"
        )
    med = np.median(e[:, :, 0], axis=0)
    best = int(np.argmin(med))
    ref = float(med[best])
    log_best = np.log(e[:, best, :])
    within = float(log_best.var(axis=1, ddof=1).mean())  # unbiased: few draws per robot
    total = float(log_best.var(ddof=1))
    pick = np.log(e[:, :, 1:]).mean(axis=2).argmin(axis=1)
    log_med = np.log(np.median(e[:, best, :], axis=0))
    pairs = (log_med[:, None] - log_med[None, :])[~np.eye(e.shape[2], dtype=bool)]
    return {
        "best": best,
        "reference": ref,
        "gain_oracle": float(np.median(e[:, :, 0].min(axis=1))) / ref,
        "noise_oracle": float(np.median(e[:, best, :].min(axis=1))) / ref,
        "robot_share": max(0.0, 1.0 - within / total) if total > 0.0 else 0.0,
        "robot_oracle": float(np.median(e[np.arange(e.shape[0]), pick, 0])) / ref,
        "median_spread": float(np.std(pairs)),
    }


def noise_table(errors: dict[str, np.ndarray], gains: Sequence[float]) -> str:
    draws = next(iter(errors.values())).shape[2]
    lines = [
        f"| preset | best x g (e) | median e of x g over all {draws} draws | per-robot oracle over the gains "
        f"| best of {draws} noise draws | robot's share of var(log e) | per-robot gain, cross-validated "
        "| sd of log(median ratio) between draws |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for preset, e in errors.items():
        r = robot_or_noise(e)
        all_draws = " / ".join(f"{float(np.median(e[:, j, :])):.3g}" for j in range(len(gains)))
        lines.append(
            f"| {preset} | x{gains[r['best']]:g} ({r['reference']:.3g}) | {all_draws} "
            f"| {r['gain_oracle']:.2f} "
            f"| {r['noise_oracle']:.2f} | {r['robot_share']:.2f} | {r['robot_oracle']:.2f} "
            f"| {r['median_spread']:.3f} |"
        )
    return "\n".join(
        ["### The robot or the noise", "", f"gains {', '.join(f'x{g:g}' for g in gains)}", "", *lines]
    )


def run_footer(robots_per_preset: int, seed_base: int, t0: float) -> str:
    """The line that ends a study's output: its robots, its seed base and the wall time since the
    ``time.perf_counter()`` reading ``t0``."""
    return f"\n{robots_per_preset} robots per preset, seed base {seed_base}, {time.perf_counter() - t0:.0f} s"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", default=",".join(DEFAULT_PRESETS))
    p.add_argument("--robots-per-preset", type=int, default=20)
    p.add_argument("--seed-base", type=int, default=VALIDATION_SEED_BASE)
    p.add_argument("--gains", default="1,3,10,30,100", help="the single-gain designs x g (comma-separated)")
    p.add_argument("--noise-free-gains", default="1,3,10,100")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument(
        "--noise-draws", type=int, default=0, help="K >= 2: also the robot-or-noise study on K noise draws"
    )
    p.add_argument("--no-variants", action="store_true", help="skip the variants' table")
    args = p.parse_args(argv)
    gains = [float(g) for g in args.gains.split(",")]
    nf_gains = [float(g) for g in args.noise_free_gains.split(",")] if args.noise_free_gains else []
    presets = args.presets.split(",")
    t0 = time.perf_counter()
    if not args.no_variants:
        res = headroom(presets, args.robots_per_preset, args.seed_base, gains, nf_gains, args.workers)
        print(table(res, gains))
    if args.noise_draws:
        draws = noise_draws(
            presets, args.robots_per_preset, args.seed_base, gains, args.noise_draws, args.workers
        )
        print(noise_table(draws, gains))
    print(run_footer(args.robots_per_preset, args.seed_base, t0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
