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
* ``x g, noise-free``: the same design with the actuation noise and the process disturbance off,
  so what is left of e is the estimator's deterministic (truncation) error on that motion;
* ``per-robot oracle``: for each robot the smallest e of every noisy variant, then the median; an
  optimistic bound for a policy that picks one of these variants per robot, since the minimum of
  many noisy outcomes is biased low.

    python examples/excitation_headroom.py                       # 20 robots per preset, ~3 min
    python examples/excitation_headroom.py --robots-per-preset 30 --workers 2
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


def split_gain_design(
    torque_gain: float, force_gain: float, relay_hold: int = 0, torque_frequency_scale: float = 1.0
) -> Strategy:
    """The design with gain ``torque_gain`` on the torques and ``force_gain`` on the forces (and its
    torques' frequencies times ``torque_frequency_scale``), bounded by the saturation margin, through
    the box barrier.  With ``relay_hold`` N > 0 the forces are instead ``−u sign(v_B)`` per body
    axis, re-decided every N steps."""
    designs = InformationOptimalDesigns()
    scale = design_gain_vector((torque_gain, force_gain))
    k = np.repeat([torque_frequency_scale, 1.0], 3)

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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", default=",".join(DEFAULT_PRESETS))
    p.add_argument("--robots-per-preset", type=int, default=20)
    p.add_argument("--seed-base", type=int, default=VALIDATION_SEED_BASE)
    p.add_argument("--gains", default="1,3,10,30,100", help="the single-gain designs x g (comma-separated)")
    p.add_argument("--noise-free-gains", default="1,3,10,100")
    p.add_argument("--workers", type=int, default=1)
    args = p.parse_args(argv)
    gains = [float(g) for g in args.gains.split(",")]
    nf_gains = [float(g) for g in args.noise_free_gains.split(",")] if args.noise_free_gains else []
    t0 = time.perf_counter()
    res = headroom(
        args.presets.split(","), args.robots_per_preset, args.seed_base, gains, nf_gains, args.workers
    )
    print(table(res, gains))
    print(
        f"\n{args.robots_per_preset} robots per preset, seed base {args.seed_base}, "
        f"{time.perf_counter() - t0:.0f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
