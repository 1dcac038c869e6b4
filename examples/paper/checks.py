"""The reproduced numbers beside the reference numbers (``reference.json``), one line per disagreement
or finding."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .experiment import GROUPS, METHODS
from .numbers import fmt_g, fmt_median_iqr, fmt_spans, fmt_triple, median_iqr, rel_diff
from .reference import (
    AGREEMENT_RTOL,
    DESIGN_ABS_ERRORS,
    DESIGN_DQVI4_NOISY,
    DESIGN_MIDPOINT_SPANS,
    DESIGN_NOISE_X10_SET_II,
    DESIGN_RATIOS,
    DESIGN_RATIOS_NOISE_FREE,
    DESIGN_SWEEP_SPANS,
    PAPER_RATIOS,
)
from .runs import SetResult, SweepPoint

FloatArray = NDArray[np.float64]

__all__ = ["finding_checks", "reference_checks", "span_ratios"]


def _rounding_allowance(ref: float) -> float:
    """The reference values print two digits: their rounding, relative to ``ref``."""
    return 0.05 / (ref / 10 ** math.floor(math.log10(ref)))


def reference_checks(results: dict[str, SetResult]) -> list[str]:
    """Every reproduced Table I number beside the design reference value, flagged when it differs
    by more than :data:`~paper.reference.AGREEMENT_RTOL`; noisy medians also say whether the
    reference median lies inside the reproduced IQR (seed-to-seed spread)."""
    out: list[str] = []
    for name, res in results.items():
        nf = res.noise_free_ratio()
        for i, g in enumerate(GROUPS):
            ref = DESIGN_RATIOS_NOISE_FREE[name][i]
            d = rel_diff(nf[i], ref)
            if d > AGREEMENT_RTOL:
                out.append(
                    f"{name} {g}: noise-free ratio {fmt_g(nf[i])} vs reference {fmt_g(ref)} ({d:.0%} apart)"
                )
        med, lo, hi = median_iqr(res.ratios())
        for i, g in enumerate(GROUPS):
            ref = DESIGN_RATIOS[name][i][0]
            d = rel_diff(med[i], ref)
            if d > AGREEMENT_RTOL:
                inside = "inside" if lo[i] <= ref <= hi[i] else "OUTSIDE"
                out.append(
                    f"{name} {g}: noisy median ratio {fmt_g(med[i])} vs reference {fmt_g(ref)} "
                    f"({d:.0%} apart; the reference median is {inside} our IQR "
                    f"[{fmt_g(lo[i])}, {fmt_g(hi[i])}])"
                )
        for m in ("dqvi", "fd_forward"):
            med, lo, hi = median_iqr(res.noisy[m])
            for i, g in enumerate(GROUPS):
                ref = DESIGN_ABS_ERRORS[name][m][i]
                d = rel_diff(med[i], ref)
                if d > AGREEMENT_RTOL + _rounding_allowance(ref):
                    inside = "inside" if lo[i] <= ref <= hi[i] else "OUTSIDE"
                    out.append(
                        f"{name} {METHODS[m]} {g}: median error {fmt_g(med[i])} vs reference {fmt_g(ref)} "
                        f"({d:.0%} apart; reference {inside} our IQR)"
                    )
    return out


def span_ratios(sweep: dict[tuple[float, float], SweepPoint]) -> FloatArray:
    """Noise-free FD forward / DQVI ratios (points, 3) over the excitation sweep."""
    return np.array([p.errors["fd_forward"] / p.errors["dqvi"] for p in sweep.values()])


def _spans_agree(lo: FloatArray, hi: FloatArray, ref: dict[str, tuple[float, float]]) -> bool:
    return all(
        rel_diff(lo[i], ref[g][0]) <= AGREEMENT_RTOL and rel_diff(hi[i], ref[g][1]) <= AGREEMENT_RTOL
        for i, g in enumerate(GROUPS)
    )


def finding_checks(
    results: dict[str, SetResult],
    sweep: dict[tuple[float, float], SweepPoint] | None,
    noise_x10: FloatArray | None = None,
) -> list[str]:
    """The reproduced findings beside the design reference values, one line each: the excitation
    sweep, set (ii) with the noise × 10, FD midpoint / DQVI over the four sets, DQVI4 with noise."""
    out = []
    if sweep:
        r = span_ratios(sweep)
        lo, hi = r.min(axis=0), r.max(axis=0)
        verdict = "agrees" if _spans_agree(lo, hi, DESIGN_SWEEP_SPANS) else "DIFFERS"
        out.append(
            f"excitation sweep (FD forward / DQVI noise-free): {fmt_spans(lo, hi)} vs reference "
            f"{fmt_spans(*np.array(list(DESIGN_SWEEP_SPANS.values())).T)}: {verdict}"
        )
    if noise_x10 is not None:
        med, lo, hi = median_iqr(noise_x10)
        cells = [
            f"{fmt_median_iqr(med[i], lo[i], hi[i])} vs {fmt_g(ref)} ({rel_diff(med[i], ref):.0%} apart)"
            for i, ref in enumerate(DESIGN_NOISE_X10_SET_II)
        ]
        out.append(
            f"set (ii) with the noise × 10 (FD forward / DQVI, median [IQR] of {len(noise_x10)} seeds vs "
            f"reference): {'; '.join(cells)}; paper {fmt_triple(PAPER_RATIOS['(ii)'])}"
        )
    ref = np.array(list(DESIGN_MIDPOINT_SPANS.values())).T
    nf = np.array([r.noise_free_ratio("fd_midpoint", "dqvi") for r in results.values()])
    noisy = np.array([np.median(r.ratios("fd_midpoint", "dqvi"), axis=0) for r in results.values()])

    def worst(lo: FloatArray, hi: FloatArray) -> str:
        d = max(max(rel_diff(lo[i], ref[0, i]), rel_diff(hi[i], ref[1, i])) for i in range(3))
        return f"largest bound difference {d:.0%}"

    nf_lo, nf_hi, noisy_lo, noisy_hi = nf.min(0), nf.max(0), noisy.min(0), noisy.max(0)
    out.append(
        "FD midpoint / DQVI over the sets (called noise-free in the reference): reference "
        f"{fmt_spans(*ref)}; ours noise-free {fmt_spans(nf_lo, nf_hi)} ({worst(nf_lo, nf_hi)}); ours with "
        f"the paper's noise (medians) {fmt_spans(noisy_lo, noisy_hi)} ({worst(noisy_lo, noisy_hi)})"
    )
    for name, ref3 in DESIGN_DQVI4_NOISY.items():
        if name not in results:
            continue
        e = results[name].noisy["dqvi4"]
        out.append(
            f"DQVI4 with the paper's noise, set {name}: reference (median of 3 seeds, rows at even nodes "
            f"only) {fmt_triple(ref3)}; ours (online, rows at every node) median of seeds 0–2 "
            f"{fmt_triple(np.median(e[:3], axis=0))}, of all {len(e)} seeds "
            f"{fmt_triple(np.median(e, axis=0))}"
        )
    return out
