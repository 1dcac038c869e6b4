"""Reproduce the seed paper's Fig. 4 / Fig. 5 and Table I with the library's streaming estimator.

Outputs (in ``--out``, default ``out/paper``; ``out/paper_quick`` with ``--quick``):
``fig4_main_noise_free.png``, ``fig5_main_noisy.png`` (relative error of each parameter over time),
``table1.png`` (ratios and absolute errors), ``table1.md`` (the tables, the checks against the
reference numbers and a reading), ``results.json``; with ``--docs DIR`` also ``DIR/table1.md`` and a
small ``DIR/figures/fig5_main_noisy.png`` (the copies the README shows).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .beyond import BeyondConfig, change_detection_runs, pose_noise_errors
from .checks import finding_checks, reference_checks
from .experiment import SETS, Config
from .figures import write_figures, write_small_png
from .report import beyond_markdown, report_markdown, results_json
from .runs import excitation_sweep, noise_x10_ratios, run_set

__all__ = ["main"]

QUICK_BEYOND = BeyondConfig(pose_seeds=1, event_seeds=1, false_alarm_seeds=1, false_alarm_scales=(1.0,))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (created; default out/paper, out/paper_quick)",
    )
    parser.add_argument(
        "--seeds", type=int, default=None, help="noise seeds per set (default 10; 2 with --quick)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="smoke-test configuration: 2 seeds, no excitation sweep, no noise × 10 runs, one seed of "
        "each beyond-the-paper case",
    )
    parser.add_argument(
        "--docs",
        type=Path,
        default=None,
        help="also write table1.md and a small figures/fig5_main_noisy.png into this directory (e.g. docs)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    seeds = args.seeds if args.seeds is not None else (2 if args.quick else 10)
    if seeds < 1:
        parser.error(f"--seeds: expected a positive number of noise seeds, got {seeds}")
    try:
        import matplotlib

        matplotlib.use("Agg")
    except ImportError:
        print("error: matplotlib is needed for the figures (pip install 'freeflyer[plot]')", file=sys.stderr)
        return 2
    config = Config(seeds=seeds, sweep=not args.quick)
    beyond_config = QUICK_BEYOND if args.quick else BeyondConfig()
    out_dir: Path = (
        args.out if args.out is not None else Path("out/paper_quick" if args.quick else "out/paper")
    )
    out_dir.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    results = {name: run_set(name, config, keep_traces=name == "main") for name in SETS}
    sweep = excitation_sweep(config) if config.sweep else None
    noise_x10 = noise_x10_ratios(config) if config.sweep else None
    t_beyond = time.perf_counter()
    pose = pose_noise_errors(beyond_config, config.h)
    change_runs = change_detection_runs(beyond_config, config.h)
    beyond_md = beyond_markdown(pose, change_runs, beyond_config)
    t_beyond = time.perf_counter() - t_beyond
    t_compute = time.perf_counter() - t0

    write_figures(results, config, out_dir)
    checks = reference_checks(results)
    findings = finding_checks(results, sweep, noise_x10)
    runtime = time.perf_counter() - t0

    def report(figure: str) -> str:
        return report_markdown(
            results, config, sweep, noise_x10, checks, findings, args.quick, figure, beyond_md
        )

    text = report("fig5_main_noisy.png")
    (out_dir / "table1.md").write_text(text)
    data = results_json(results, sweep, noise_x10, checks, findings, config, runtime, (pose, change_runs))
    (out_dir / "results.json").write_text(json.dumps(data, indent=1))
    print(text)
    written = "fig4_main_noise_free.png, fig5_main_noisy.png, table1.png, table1.md, results.json"
    if args.docs is not None:
        (args.docs / "figures").mkdir(parents=True, exist_ok=True)
        write_small_png(out_dir / "fig5_main_noisy.png", args.docs / "figures" / "fig5_main_noisy.png")
        (args.docs / "table1.md").write_text(report("figures/fig5_main_noisy.png"))
        written += f"; {args.docs}/: table1.md, figures/fig5_main_noisy.png"
    print(
        f"\nwrote {out_dir}/: {written} (runtime {runtime:.1f} s, of which computing {t_compute:.1f} s, "
        f"beyond the paper {t_beyond:.1f} s)"
    )
    return 0
