"""The report: Markdown tables, the "beyond the paper" section, the whole ``table1.md`` and
``results.json``."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .beyond import (
    DETECTION_TARGET_S,
    FALSE_ALARM_DURATION_S,
    PAYLOAD_COM_B,
    PAYLOAD_MASS_KG,
    POSE_NOISE_ROWS,
    POSE_NOISE_TARGETS,
    RECOVERY_TARGET_S,
    RECOVERY_TOL,
    T_GRASP_S,
    T_RELEASE_S,
    BeyondConfig,
)
from .experiment import ALL_METHODS, GROUPS, Config
from .numbers import fmt_g, fmt_median_iqr, fmt_triple, median_iqr
from .reading import reading
from .reference import (
    AGREEMENT_RTOL,
    DESIGN_ABS_ERRORS,
    DESIGN_RATIOS,
    DESIGN_RATIOS_NOISE_FREE,
    PAPER_RATIOS,
)
from .runs import SetResult, SweepPoint

FloatArray = NDArray[np.float64]

__all__ = ["beyond_markdown", "report_markdown", "results_json", "sweep_markdown", "table_markdown"]


def table_markdown(results: dict[str, SetResult], config: Config) -> str:
    """Table I (ratios) and the absolute errors as Markdown."""
    n = config.seeds
    lines = [
        f"**Table I — accuracy ratio FD forward / DQVI** (final online estimate at {config.duration_s:g} s, "
        f"recursive QR + SDP; median [IQR] over {n} noise seeds; body-scaled excitation, h = {config.h:g} s, "
        "the paper's noise). Groups: inertia / CoM / mass.",
        "",
        "| set | paper (Table I) | design reference | reproduced: inertia | CoM | mass "
        "| reproduced noise-free | reference noise-free |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, res in results.items():
        med, lo, hi = median_iqr(res.ratios())
        paper = PAPER_RATIOS[name]
        paper_txt = "Fig. 5: “≥ 10×”" if paper is None else fmt_triple(paper)
        design_txt = " / ".join(fmt_g(v[0]) for v in DESIGN_RATIOS[name])
        cells = [fmt_median_iqr(med[i], lo[i], hi[i]) for i in range(3)]
        if name == "(iii)":
            cells[1] += " (abs., r = 0)"
        lines.append(
            f"| {name} | {paper_txt} | {design_txt} | {' | '.join(cells)} | "
            f"{fmt_triple(res.noise_free_ratio())} | {fmt_triple(DESIGN_RATIOS_NOISE_FREE[name])} |"
        )
    lines += [
        "",
        f"**Absolute final errors** (median [IQR] over {n} seeds, same runs; relative errors, CoM of (iii) "
        "in metres because r = 0). The design reference medians in the last column (DQVI ; FD forward).",
        "",
        "| set | group | " + " | ".join(ALL_METHODS.values()) + " | reference DQVI ; FD forward |",
        "|---|---|" + "---|" * len(ALL_METHODS) + "---|",
    ]
    for name, res in results.items():
        ref = DESIGN_ABS_ERRORS[name]
        for i, g in enumerate(GROUPS):
            cells = []
            for m in ALL_METHODS:
                med, lo, hi = median_iqr(res.noisy[m])
                cells.append(fmt_median_iqr(med[i], lo[i], hi[i]))
            lines.append(
                f"| {name} | {g} | {' | '.join(cells)} | "
                f"{fmt_g(ref['dqvi'][i])} ; {fmt_g(ref['fd_forward'][i])} |"
            )
    lines += [
        "",
        "**Noise-free final errors** (inertia / CoM / mass; one run per set).",
        "",
        "| set | " + " | ".join(ALL_METHODS.values()) + " |",
        "|---|" + "---|" * len(ALL_METHODS),
    ]
    for name, res in results.items():
        cells = [fmt_triple(res.noise_free[m]) for m in ALL_METHODS]
        lines.append(f"| {name} | {' | '.join(cells)} |")
    return "\n".join(lines)


def sweep_markdown(sweep: dict[tuple[float, float], SweepPoint]) -> str:
    """The excitation sweep as a Markdown table."""
    lines = [
        "**Excitation sweep** (main set, noise-free, final online estimate, every row formed): ratio "
        "FD forward / DQVI and FD midpoint / DQVI, inertia / CoM / mass.",
        "",
        "| amplitude × | frequency × | max abs(ω) h [rad] | FD forward / DQVI | FD midpoint / DQVI |",
        "|---|---|---|---|---|",
    ]
    for (a, f), p in sweep.items():
        fw = p.errors["fd_forward"] / p.errors["dqvi"]
        mp = p.errors["fd_midpoint"] / p.errors["dqvi"]
        lines.append(
            f"| {fmt_g(a)} | {fmt_g(f)} | {p.max_omega_h:.2f} | {fmt_triple(fw)} | {fmt_triple(mp)} |"
        )
    return "\n".join(lines)


def _stat(values: list[float | None], scale: float = 1.0) -> str:
    """``median (max)`` of the values that exist, and how many are missing."""
    got = [v * scale for v in values if v is not None]
    missing = len(values) - len(got)
    if not got:
        return f"none ({missing} missing)"
    txt = f"{fmt_g(float(np.median(got)))} ({fmt_g(max(got))})"
    return txt + (f", {missing} missing" if missing else "")


def _percent(fraction: float) -> str:
    return f"{100.0 * fraction:g} %"


def _pose_noise_section(pose: dict[str, dict[str, FloatArray]], config: BeyondConfig) -> list[str]:
    targets = ", ".join(f"≤ {_percent(t)} at {label}" for label, t in POSE_NOISE_TARGETS.items())
    lines = [
        f"**Pose noise** (30 s; white pose noise from the env's sensor model, `position_noise_std` per axis "
        "and `attitude_noise_std` per body axis; final online estimate; group errors in %, median (max) "
        "over "
        f'{config.pose_seeds} seeds). `smooth="auto"` decides on a Savitzky–Golay window on the manifold '
        "from the first 10 s; FD forward gets body twists differentiated from the same noisy poses "
        "(`adaptive.smoothing.twists_from_poses`, the window DQVI4 chose) so the comparison stays fair. "
        f"Issue 4 targets for the smoothed estimator: {targets}.",
        "",
        "| pose noise | estimator | window [samples] | inertia [%] | CoM [%] | mass [%] | target met |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, rows in pose.items():
        w = rows["window"]
        wtxt = f"{int(w.min())}" if w.min() == w.max() else f"{int(w.min())}–{int(w.max())}"
        for key, name in POSE_NOISE_ROWS.items():
            a = rows[key] * 100.0
            med, mx = np.median(a, axis=0), a.max(axis=0)
            cells = " | ".join(f"{fmt_g(m)} ({fmt_g(x)})" for m, x in zip(med, mx, strict=True))
            ok = "yes" if np.all(med <= 100.0 * POSE_NOISE_TARGETS[label]) else "no"
            lines.append(f"| {label} | {name} | {'none' if key == 'dqvi4_none' else wtxt} | {cells} | {ok} |")
    return lines


def _payload_section(changes: dict, config: BeyondConfig) -> list[str]:
    n_ev = config.event_seeds
    lines = [
        f"**Payload grasp and release** (DQVI4, `detect_changes=True`, exact poses, the paper's noise; a "
        f"{PAYLOAD_MASS_KG:g} kg 0.1 m cube with its CoM at "
        f"({', '.join(f'{c:g}' for c in PAYLOAD_COM_B)}) m in "
        f"B grasped at {T_GRASP_S:g} s and released at {T_RELEASE_S:g} s; median (max) over {n_ev} seeds). "
        f"Detection delay: first confirmed change after the event; time to {_percent(RECOVERY_TOL)}: from "
        f"the event until all three group errors stay below {_percent(RECOVERY_TOL)}. Issue 4 targets: "
        f"≤ {DETECTION_TARGET_S:g} s and ≤ {RECOVERY_TARGET_S:g} s.",
        "",
        f"| event | detection delay [s] | time to {_percent(RECOVERY_TOL)} [s] | extra detections "
        "| targets met |",
        "|---|---|---|---|---|",
    ]
    for kind, rows in changes["events"].items():
        delays = [r["delay_s"] for r in rows]
        recov = [r["time_to_tol_s"] for r in rows]
        ok = all(d is not None and d <= DETECTION_TARGET_S + 1e-9 for d in delays) and all(
            r is not None and r <= RECOVERY_TARGET_S + 1e-9 for r in recov
        )
        extra = sum(r["extra_detections"] for r in rows)
        lines.append(
            f"| {kind} | {_stat(delays)} | {_stat(recov)} | {extra} "
            f"| {'yes' if ok else 'no'} ({len(rows)} runs) |"
        )
    lines += [
        "",
        f"Detections before the grasp: {changes['detections_before_first_event']} in {n_ev} runs. "
        f"**False detections** in event-free {FALSE_ALARM_DURATION_S:g} s runs (exact poses): "
        + "; ".join(
            f"the paper's noise × {s}: {sum(c)} in {len(c)} runs"
            for s, c in changes["false_detections"].items()
        )
        + ". (benchmarks/bench_changes.py and bench_pose_noise.py run the same cases over more seeds.)",
    ]
    return lines


def beyond_markdown(pose: dict[str, dict[str, FloatArray]], changes: dict, config: BeyondConfig) -> str:
    """The "beyond the paper" section: pose-noise table and change-detection table."""
    lines = [
        "## Beyond the paper",
        "",
        "Conditions the paper does not treat (issue 4), on data from `FreeFlyer-v0` itself (its integrator, "
        "its momentum-conserving grasp/release, its pose sensor and disturbance models): main set, the "
        "paper's excitation from rest, h = 0.05 s, the paper's noise as wrench measurement noise on the "
        "commanded wrench the estimators get and as the env's acceleration disturbance. The estimators "
        "get only `(t, measured pose, commanded wrench)` (FD also the twists below), never the env's events.",
        "",
        *_pose_noise_section(pose, config),
        "",
        *_payload_section(changes, config),
    ]
    return "\n".join(lines)


def report_markdown(
    results: dict[str, SetResult],
    config: Config,
    sweep: dict[tuple[float, float], SweepPoint] | None,
    noise_x10: FloatArray | None,
    checks: list[str],
    findings: list[str],
    quick: bool,
    figure: str,
    beyond: str | None = None,
) -> str:
    """The whole Markdown report; ``figure`` is the path of the Fig. 5-style PNG relative to it."""
    md = [
        "# Table I of Ekal & Ventura (ICRA 2020), reproduced",
        "",
        f"Generated by `python examples/reproduce_paper.py --seeds {config.seeds}"
        + (" --quick" if quick else "")
        + "` (the experiments of docs/experiments.md; every estimate is the online one of the streaming "
        "estimator, recursive QR + SDP, after every sample).",
        "",
        "![Fig. 5 style: main set with the paper's noise, relative error of each parameter over time]"
        f"({figure})",
        "",
        "## Reading",
        "",
        reading(results, sweep, noise_x10),
        "",
        "## Tables",
        "",
        table_markdown(results, config),
        "",
    ]
    if sweep is not None:
        md += [sweep_markdown(sweep), ""]
    md += ["## Checks against the design reference values", ""]
    md += [f"- {c}" for c in findings]
    md += [f"- {c}" for c in checks] or [
        f"- every Table I number is within {AGREEMENT_RTOL:.0%} of the design reference value"
    ]
    if checks:
        md += [
            "",
            f"(Noise-free numbers are deterministic; noisy medians over {config.seeds} seeds depend on the "
            "seed set, see the IQRs.)",
        ]
    if beyond is not None:
        md += ["", beyond]
    return "\n".join(md) + "\n"


def results_json(
    results: dict[str, SetResult],
    sweep: dict[tuple[float, float], SweepPoint] | None,
    noise_x10: FloatArray | None,
    checks: list[str],
    findings: list[str],
    config: Config,
    runtime_s: float,
    beyond: tuple[dict, dict] | None = None,
) -> dict[str, Any]:
    """The content of ``results.json``; ``beyond`` is (pose-noise errors, change-detection runs)."""

    def per_set(r: SetResult) -> dict:
        return {
            "noisy_errors": {m: v.tolist() for m, v in r.noisy.items()},
            "noise_free_errors": {m: v.tolist() for m, v in r.noise_free.items()},
            "cramer_rao_median_errors": r.bound.tolist(),
            "ratio_fd_forward_over_dqvi": {
                "median": np.median(r.ratios(), 0).tolist(),
                "q25": np.percentile(r.ratios(), 25, 0).tolist(),
                "q75": np.percentile(r.ratios(), 75, 0).tolist(),
                "noise_free": r.noise_free_ratio().tolist(),
            },
            "rejected_steps": r.rejected_steps,
        }

    return {
        "config": {"seeds": config.seeds, "duration_s": config.duration_s, "h": config.h},
        "groups": list(GROUPS),
        "sets": {n: per_set(r) for n, r in results.items()},
        "sweep": None
        if sweep is None
        else [
            {"amplitude": a, "frequency": f, "max_omega_h": p.max_omega_h}
            | {m: v.tolist() for m, v in p.errors.items()}
            for (a, f), p in sweep.items()
        ],
        "noise_x10_set_ii_ratios": None if noise_x10 is None else noise_x10.tolist(),
        "disagreements_with_spec": checks,
        "finding_checks": findings,
        "runtime_s": runtime_s,
        "beyond_the_paper": None
        if beyond is None
        else {
            "pose_noise": {
                level: {k: v.tolist() for k, v in rows.items()} for level, rows in beyond[0].items()
            },
            "change_detection": beyond[1],
        },
    }
