"""The reading of the reproduced numbers: paragraph templates, and the numbers that fill them.

The prose lives in :data:`TEMPLATES` (``str.format`` fields); :func:`reading` computes the fields
from the results and joins the paragraphs.  Only the choice between alternative phrasings (which
sets pass, whether there are exceptions) is code.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .checks import span_ratios
from .experiment import GROUPS, METHODS
from .numbers import fmt_g, fmt_spans, fmt_triple
from .reference import DESIGN_SWEEP_SPANS, PAPER_RATIOS
from .runs import SWEEP_AMPLITUDES, SWEEP_FREQUENCIES, SetResult, SweepPoint

FloatArray = NDArray[np.float64]

__all__ = ["BIAS_LIMITED_FACTOR", "TEMPLATES", "reading"]

#: A noisy error within this factor of the noise-free one counts as bias-limited.
BIAS_LIMITED_FACTOR = 1.5

TEMPLATES: dict[str, str] = {
    "order_of_magnitude": (
        "**Where “at least one order of magnitude” holds.** Against the first-order FD (forward) baseline, "
        "DQVI's median final error is ≥ 10× smaller {clauses}. {verdict}"
    ),
    "claim_fails": (
        "The paper's claim of “at least one order of magnitude” for each parameter therefore fails for "
        "{failing}."
    ),
    "claim_holds": "The paper's claim holds for every group and set.",
    "bias_limited": (
        "**Bias-limited, so the ratios are properties of the excitation.** At the paper's noise level, "
        "{n_limited} of the {n_total} median errors of DQVI and FD forward (sets × groups) are within "
        "×{factor} of the noise-free error{exceptions}: both are limited by their truncation errors "
        "(DQVI O(h²), FD forward O(h)), not by the noise, so the ratio compares two truncation errors and "
        "depends strongly on how the body is excited.{sweep}"
    ),
    "bias_exceptions": " (the exceptions, where the noise shows: {exceptions})",
    "bias_sweep": (
        " Over amplitude × {{{amplitudes}}} and frequency × {{{frequencies}}} of the main-set excitation "
        "the noise-free ratio spans {spans} (design reference: {reference_spans})."
    ),
    "set_iii": (
        "**Set (iii): {gain}.** The median inertia ratio is {inertia}× (paper {paper_inertia}×): the small "
        "body translates fast, and DQVI's truncation error contains a rotation–translation coupling term "
        "that exists only in the discretization (docs/dqvi.md#regressor-rows) and dominates its torque "
        "rows. It is a truncation error: noise-free, DQVI's inertia error is {dqvi_noise_free} and DQVI4's "
        "{dqvi4_noise_free}. Its CoM and mass still gain {com}× and {mass}×."
    ),
    "beside_paper": (
        "**Beside the paper's Table I** (inertia / CoM / mass, ours vs paper): {comparison}. {pattern}"
        "The paper's excitation for these sets and its noise model are not fully stated, and the "
        "ratios are excitation-dependent, so the individual values are not reproducible.{noise_x10}"
    ),
    "pattern": "Qualitatively the pattern agrees ({same}). ",
    "noise_x10": (
        " With the noise × 10, set (ii) gives {ratios} (paper {paper}): more noise moves every ratio "
        "toward 1, so the paper's small CoM ratios suggest a higher effective noise than this reading of "
        "its densities (docs/experiments.md#noise-model)."
    ),
    "second_order": (
        "**The gain is against a first-order baseline.** A second-order FD with the same measured twists "
        "is a much stronger baseline{inertia_note}. Error ratio FD/DQVI (inertia / CoM / mass, range over "
        "the four sets; below 1 the FD is better): noise-free FD central {central}, FD midpoint "
        "{midpoint}; with the paper's noise (medians) FD central {central_noisy}, FD midpoint "
        "{midpoint_noisy}. DQVI's practical advantage is that it needs **only poses** (no twist "
        "measurement, no differentiation of velocities)."
    ),
    "second_order_inertia": (
        ": it beats DQVI on the inertia in every set, with or without noise, and is comparable on CoM "
        "and mass"
    ),
    "dqvi4": (
        "**DQVI4 removes the bias.** The Richardson-extrapolated DQVI (docs/richardson.md, still poses "
        "only) is fourth-order: noise-free final errors ≤ {noise_free_max} over all sets and groups (main "
        "{noise_free_main}). With the paper's noise it becomes noise-limited: its median error is up to "
        "{gain_max}× below DQVI's (main {dqvi4_main} vs {dqvi_main}){no_gain} That floor is the data's: "
        "the Cramér–Rao bound of the paper's wrench noise on these motions "
        "(docs/information.md#cramer-rao-bound) predicts median errors of {bound_main} on the main set, "
        "and DQVI4's medians are {bound_lo}–{bound_hi}× the bound over all sets and groups (a median of "
        "{n_seeds} seeds scatters around its prediction: by ≈ ±40 % for one parameter like the mass, a "
        "half-normal error)."
    ),
    "dqvi4_no_gain": ", and no better where DQVI was already at the noise floor ({where}).",
}


def _label(group: str) -> str:
    return "CoM" if group == "com" else group


def _order_of_magnitude(med_ratio: dict[str, FloatArray]) -> str:
    def listing(names: list[str], i: int) -> str:
        return ", ".join(f"{n} {fmt_g(med_ratio[n][i])}×" for n in names) or "none"

    clauses, failing = [], []
    for i, g in enumerate(GROUPS):
        label = _label(g)
        holds = [n for n in med_ratio if med_ratio[n][i] >= 10.0]
        fails = [n for n in med_ratio if med_ratio[n][i] < 10.0]
        if not holds:
            clauses.append(f"for the {label} in no set ({listing(fails, i)})")
        elif not fails:
            clauses.append(f"for the {label} in every set ({listing(holds, i)})")
        else:
            clauses.append(f"for the {label} in {listing(holds, i)} but not in {listing(fails, i)}")
        if fails:
            where = "any set" if not holds else ", ".join(fails)
            failing.append(f"the {label} (reached in {'no set' if not holds else 'all but ' + where})")
    verdict = (
        TEMPLATES["claim_fails"].format(failing=" and for ".join(failing))
        if failing
        else TEMPLATES["claim_holds"]
    )
    return TEMPLATES["order_of_magnitude"].format(clauses="; ".join(clauses), verdict=verdict)


def _bias_limited(results: dict[str, SetResult], sweep: dict | None) -> str:
    limited, exceptions = [], []
    for n, r in results.items():
        for m in ("dqvi", "fd_forward"):
            f = np.median(r.noisy[m], axis=0) / r.noise_free[m]
            for i, g in enumerate(GROUPS):
                (limited if f[i] <= BIAS_LIMITED_FACTOR else exceptions).append((n, METHODS[m], g, f[i]))
    exc = "; ".join(f"{n} {m} {g} ×{fmt_g(f)}" for n, m, g, f in exceptions)
    sweep_txt = ""
    if sweep:
        ratios = span_ratios(sweep)
        sweep_txt = TEMPLATES["bias_sweep"].format(
            amplitudes=", ".join(fmt_g(a) for a in SWEEP_AMPLITUDES),
            frequencies=", ".join(fmt_g(f) for f in SWEEP_FREQUENCIES),
            spans=", ".join(
                f"{g} {fmt_g(ratios[:, i].min())}–{fmt_g(ratios[:, i].max())}" for i, g in enumerate(GROUPS)
            ),
            reference_spans=", ".join(
                f"{g} {fmt_g(a)}–{fmt_g(b)}" for g, (a, b) in DESIGN_SWEEP_SPANS.items()
            ),
        )
    return TEMPLATES["bias_limited"].format(
        n_limited=len(limited),
        n_total=len(limited) + len(exceptions),
        factor=fmt_g(BIAS_LIMITED_FACTOR),
        exceptions=TEMPLATES["bias_exceptions"].format(exceptions=exc) if exceptions else "",
        sweep=sweep_txt,
    )


def _set_iii(result: SetResult, ratio: FloatArray) -> str:
    gain = "no inertia gain" if ratio[0] < 1.5 else f"an inertia gain of only {fmt_g(ratio[0])}×"
    return TEMPLATES["set_iii"].format(
        gain=gain,
        inertia=fmt_g(ratio[0]),
        paper_inertia=fmt_g(PAPER_RATIOS["(iii)"][0]),
        dqvi_noise_free=fmt_g(result.noise_free["dqvi"][0]),
        dqvi4_noise_free=fmt_g(result.noise_free["dqvi4"][0]),
        com=fmt_g(ratio[1]),
        mass=fmt_g(ratio[2]),
    )


def _beside_paper(
    med_ratio: dict[str, FloatArray], paper_rows: list[str], noise_x10: FloatArray | None
) -> str:
    same = []
    mass_best = max(paper_rows, key=lambda n: med_ratio[n][2])
    if mass_best == max(paper_rows, key=lambda n: PAPER_RATIOS[n][2]):
        same.append(f"the mass gains most in {mass_best}")
    if "(iii)" in paper_rows and med_ratio["(iii)"][0] < 1.5 and PAPER_RATIOS["(iii)"][0] < 1.5:
        same.append("no inertia gain in (iii)")
    return TEMPLATES["beside_paper"].format(
        comparison="; ".join(
            f"{n} {fmt_triple(med_ratio[n])} vs {fmt_triple(PAPER_RATIOS[n])}" for n in paper_rows
        ),
        pattern=TEMPLATES["pattern"].format(same=", ".join(same)) if same else "",
        noise_x10=""
        if noise_x10 is None
        else TEMPLATES["noise_x10"].format(
            ratios=fmt_triple(np.median(noise_x10, axis=0)), paper=fmt_triple(PAPER_RATIOS["(ii)"])
        ),
    )


def _second_order(results: dict[str, SetResult]) -> str:
    cen = np.array([r.noise_free_ratio("fd_central", "dqvi") for r in results.values()])
    mid = np.array([r.noise_free_ratio("fd_midpoint", "dqvi") for r in results.values()])
    cen_noisy = np.array([np.median(r.ratios("fd_central", "dqvi"), axis=0) for r in results.values()])
    mid_noisy = np.array([np.median(r.ratios("fd_midpoint", "dqvi"), axis=0) for r in results.values()])
    second_order = np.concatenate([cen, mid, cen_noisy, mid_noisy])

    def spans(x: FloatArray) -> str:
        return fmt_spans(x.min(axis=0), x.max(axis=0))

    return TEMPLATES["second_order"].format(
        inertia_note=TEMPLATES["second_order_inertia"] if second_order[:, 0].max() < 1.0 else "",
        central=spans(cen),
        midpoint=spans(mid),
        central_noisy=spans(cen_noisy),
        midpoint_noisy=spans(mid_noisy),
    )


def _dqvi4(results: dict[str, SetResult]) -> str:
    names = list(results)
    d4 = np.array([np.median(results[n].noisy["dqvi4"], axis=0) for n in names])
    d2 = np.array([np.median(results[n].noisy["dqvi"], axis=0) for n in names])
    nf4 = np.array([results[n].noise_free["dqvi4"] for n in names])
    bound = np.array([results[n].bound for n in names])
    gain = d2 / d4
    no_gain = [f"{names[s]} {GROUPS[i]}" for s in range(len(names)) for i in range(3) if gain[s, i] < 1.5]
    return TEMPLATES["dqvi4"].format(
        noise_free_max=fmt_g(nf4.max()),
        noise_free_main=fmt_triple(nf4[0]),
        gain_max=fmt_g(gain.max()),
        dqvi4_main=fmt_triple(d4[0]),
        dqvi_main=fmt_triple(d2[0]),
        no_gain=TEMPLATES["dqvi4_no_gain"].format(where=", ".join(no_gain)) if no_gain else ".",
        bound_main=fmt_triple(bound[0]),
        bound_lo=fmt_g((d4 / bound).min()),
        bound_hi=fmt_g((d4 / bound).max()),
        n_seeds=len(results[names[0]].noisy["dqvi4"]),
    )


def reading(
    results: dict[str, SetResult],
    sweep: dict[tuple[float, float], SweepPoint] | None,
    noise_x10: FloatArray | None = None,
) -> str:
    """The reading of the reproduced numbers: the paragraphs of :data:`TEMPLATES`, filled in."""
    med_ratio = {n: np.median(r.ratios(), axis=0) for n, r in results.items()}
    parts = [_order_of_magnitude(med_ratio), _bias_limited(results, sweep)]
    if "(iii)" in results:
        parts.append(_set_iii(results["(iii)"], med_ratio["(iii)"]))
    paper_rows = [n for n in results if PAPER_RATIOS[n] is not None]
    if paper_rows:
        parts.append(_beside_paper(med_ratio, paper_rows, noise_x10))
    parts += [_second_order(results), _dqvi4(results)]
    return "\n\n".join(parts)
