"""The designed rival of the tempo policy: the information-optimal multisine with its gains and its
tempos chosen per preset on the validation bases (docs/sweeps.md#the-tempo-policy).

For each preset, the variant of ``examples/excitation_headroom.py`` with the smallest geometric mean
of its ratios to the best single gain on the two validation bases (3,000,000 and 4,000,000; the
study's ``hr4`` runs): ``torque x gt at kt x, force x gf at kf x the frequencies`` through the
saturation margin and the box barrier. It is chosen once and then run, as a non-learned strategy, on
any seed base (the held-out ones included), on the robots ``freeflyer-evaluate-excitation
--robots-per-preset N`` draws there. With ``--summary-json`` (the evaluation's per-preset summary on
the same base and robots) it prints its ratio to the best non-learned strategy there and the
learned policies' ratios beside it.

    python examples/tuned_tempo_design.py --seed-base 1000000 --summary-json summary_1000000.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from excitation_headroom import run_footer, split_gain_design

from agents.evaluate import DEFAULT_PRESETS, held_out_episodes, run_episode
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

#: preset -> (torque gain, force gain, torque tempo, force tempo), chosen on the validation bases
#: (docs/sweeps.md#the-tempo-policy: the ratios on 3M / 4M in brackets).
TUNED: dict[str, tuple[float, float, float, float]] = {
    "paper": (30.0, 10.0, 0.7, 0.7),  # 0.86 / 0.85
    "paper_i": (3.0, 10.0, 1.0, 0.7),  # 0.93 / 0.89
    "paper_ii": (10.0, 10.0, 0.7, 1.0),  # 1.04 / 0.82
    "paper_iii": (3.0, 10.0, 1.0, 0.7),  # 0.87 / 0.92
    "astrobee": (30.0, 10.0, 3.0, 1.0),  # 0.63 / 0.58
}


def run_preset(args: tuple[str, list[int]]) -> tuple[str, list[dict]]:
    preset, seeds = args
    gt, gf, kt, kf = TUNED[preset]
    strategy = split_gain_design(gt, gf, torque_frequency_scale=kt, force_frequency_scale=kf)
    env = FreeFlyerExcitationEnv(robots=preset)
    return preset, [run_episode(env, s, strategy) for s in seeds]


def tuned_design_records(
    robots_per_preset: int, seed_base: int, presets: list[str], workers: int = 1
) -> dict[str, list[dict]]:
    """preset -> the episode records (:func:`agents.evaluate.run_episode`) of its tuned design."""
    unknown = [p for p in presets if p not in TUNED]
    if unknown:
        raise ValueError(f"presets: no tuned design for {unknown}; expected some of {list(TUNED)}")
    episodes = held_out_episodes(robots_per_preset=robots_per_preset, seed_base=seed_base)
    jobs = [(p, [s for q, s in episodes if q == p]) for p in presets]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            return dict(pool.map(run_preset, jobs))
    return dict(run_preset(j) for j in jobs)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed-base", type=int, required=True)
    p.add_argument("--robots-per-preset", type=int, default=30)
    p.add_argument("--presets", default=",".join(DEFAULT_PRESETS))
    p.add_argument(
        "--summary-json", default=None, help="freeflyer-evaluate-excitation --summary-json, same base"
    )
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    records = tuned_design_records(
        args.robots_per_preset, args.seed_base, args.presets.split(","), args.workers
    )
    summary = json.loads(Path(args.summary_json).read_text()) if args.summary_json else None
    print("| preset | design | median e | outside | ended early | ÷ best non-learned | learned ÷ best |")
    print("|---|---|---|---|---|---|---|")
    for preset, recs in records.items():
        med = float(np.median([r["error"] for r in recs]))
        gt, gf, kt, kf = TUNED[preset]
        ratio = learned = "–"
        if summary is not None and preset in summary:
            s = summary[preset]
            if s["robots"] != len(recs):
                raise ValueError(f"summary_json: {s['robots']} robots for {preset}, expected {len(recs)}")
            best = s["median"][s["best_non_learned"]]
            ratio = f"{med / best:.2f}"
            learned = ", ".join(f"{k}: {v:.2f}" for k, v in s["ratio"].items() if k.startswith("learned"))
        print(
            f"| {preset} | torque x{gt:g} at {kt:g} x, force x{gf:g} at {kf:g} x | {med:.3g} "
            f"| {sum(r['steps_outside'] > 0 for r in recs)}/{len(recs)} "
            f"| {sum(r['terminated'] for r in recs)}/{len(recs)} | {ratio} | {learned} |"
        )
    print(run_footer(args.robots_per_preset, args.seed_base, t0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
