"""Reproduce the seed paper's Fig. 4 / Fig. 5 and Table I (Ekal & Ventura, ICRA 2020) with the
library's streaming estimator, beside the paper's and ESTIMATOR_SPEC §9's numbers.

Experiments of ESTIMATOR_SPEC §7: the four parameter sets (main, (i), (ii), (iii)), the body-scaled
multisine excitation held over h = 0.05 s for 30 s from rest, and the §7 noise — white wrench noise
of std 1e-3/√h on every measured ``W_k`` and a held disturbance acceleration of std 1e-5/√h
(velocity process noise).  DQVI / DQVI4 get the exact poses and FD the exact twists of the disturbed
trajectory; all get the same noisy wrench.  Every estimate is the *online* one, after every sample:
:func:`adaptive.estimator.estimate_from_log` (recursive QR + SDP) for ``dqvi``, ``dqvi4`` and
``fd_forward``; for the second-order FD baselines (``fd_central``, and ``fd_midpoint`` of §9 finding
4), which :class:`~adaptive.estimator.OnlineEstimator` does not offer, the
rows of :func:`adaptive.regressors.fd_regressor` stream through
:class:`~adaptive.recursive.RecursiveQR` and :class:`~adaptive.sdp.ConsistentLeastSquares`.

Outputs (in ``--out``, default ``out/paper``; ``out/paper_quick`` with ``--quick``):
``fig4_main_noise_free.png``, ``fig5_main_noisy.png`` (relative error of each parameter over time),
``table1.png`` (ratios and absolute errors), ``table1.md`` (the tables, checks against the spec and
a reading), ``results.json``; with ``--docs DIR`` also ``DIR/table1.md`` and a small
``DIR/figures/fig5_main_noisy.png`` (the copies the README shows).

    python examples/reproduce_paper.py [--out DIR] [--seeds N] [--quick] [--docs DIR]

Runtime: ≈ 20 s of CPU for the full run (10 seeds), ≈ 7 s with ``--quick``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from adaptive.estimator import estimate_from_log
from adaptive.excitation import (
    PAPER_AMPLITUDES,
    PAPER_FREQUENCIES_HZ,
    PAPER_PHASES_RAD,
    paper_excitation,
    sinusoid_wrenches,
)
from adaptive.inertia import InertialParameters, group_errors
from adaptive.recursive import RecursiveQR
from adaptive.regressors import fd_regressor
from adaptive.robots import PAPER_MAIN, PAPER_SET_I, PAPER_SET_II, PAPER_SET_III
from adaptive.sdp import ConsistentLeastSquares
from freeflyer_env.dynamics import initial_state, simulate

FloatArray = NDArray[np.float64]

# ----------------------------------------------------------------------------- experiment (§7)
H_S = 0.05
DURATION_S = 30.0
#: Wrench measurement noise density [N, Nm per √Hz] → per-sample std density/√h.
WRENCH_NOISE_DENSITY = 1e-3
#: Velocity process noise density [rad/s, m/s per √Hz] → held disturbance acceleration std density/√h.
PROCESS_NOISE_DENSITY = 1e-5
#: Rows before the first estimate of the composed FD-central/midpoint estimator (as OnlineEstimator).
MIN_ROWS = 30

SETS: dict[str, InertialParameters] = {
    "main": PAPER_MAIN,
    "(i)": PAPER_SET_I,
    "(ii)": PAPER_SET_II,
    "(iii)": PAPER_SET_III,
}
GROUPS = ("inertia", "com", "mass")
#: Methods of Table I: name → label.
METHODS: dict[str, str] = {
    "dqvi": "DQVI",
    "dqvi4": "DQVI4",
    "fd_forward": "FD forward",
    "fd_central": "FD central",
}
#: Methods of the figures and the Table I comparison: name → label.
#: (``METHODS`` above, plus the second-order FD of ESTIMATOR_SPEC §9 finding 4 in the tables.)
ALL_METHODS: dict[str, str] = {**METHODS, "fd_midpoint": "FD midpoint"}
PARAMETER_NAMES = ("Jxx", "Jyy", "Jzz", "Jxy", "Jxz", "Jyz", "rx", "ry", "rz", "m")

# ----------------------------------------------------------------------------- reference numbers
#: The paper's Table I (accuracy FD/DQVI: inertia, CoM, mass); main: Fig. 5 text "≥ 10×".
PAPER_RATIOS: dict[str, tuple[float, float, float] | None] = {
    "main": None,
    "(i)": (20.9, 12.0, 218.0),
    "(ii)": (1.92, 3.05, 20.1),
    "(iii)": (1.06, 2.42, 9.12),
}
#: ESTIMATOR_SPEC §9: ratio FD forward / DQVI, 10 seeds, median (q25, q75) per group.
SPEC_RATIOS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "main": ((1.89, 1.72, 1.97), (23.9, 19.6, 26.8), (6.68, 5.67, 8.37)),
    "(i)": ((9.80, 9.52, 10.0), (49.6, 48.9, 50.4), (212.0, 205.0, 220.0)),
    "(ii)": ((2.79, 2.73, 2.91), (27.8, 22.6, 43.8), (43.9, 33.7, 68.9)),
    "(iii)": ((0.79, 0.68, 0.90), (74.0, 50.0, 93.0), (21.5, 16.7, 32.2)),
}
#: ESTIMATOR_SPEC §9: noise-free ratios.
SPEC_RATIOS_NOISE_FREE: dict[str, tuple[float, float, float]] = {
    "main": (1.92, 22.7, 6.39),
    "(i)": (9.75, 50.5, 211.0),
    "(ii)": (2.86, 52.4, 41.7),
    "(iii)": (0.74, 195.0, 20.0),
}
#: ESTIMATOR_SPEC §9: median absolute errors with noise (CoM of (iii) in metres).
SPEC_ABS_ERRORS: dict[str, dict[str, tuple[float, float, float]]] = {
    "main": {"dqvi": (9.8e-4, 1.3e-3, 3.6e-4), "fd_forward": (1.8e-3, 3.2e-2, 2.4e-3)},
    "(i)": {"dqvi": (3.7e-3, 7.1e-4, 1.3e-3), "fd_forward": (3.6e-2, 3.5e-2, 2.7e-1)},
    "(ii)": {"dqvi": (5.8e-4, 3.3e-4, 2.4e-4), "fd_forward": (1.6e-3, 9.1e-3, 1.0e-2)},
    "(iii)": {"dqvi": (2.5e-2, 5.0e-5, 2.0e-4), "fd_forward": (2.0e-2, 3.7e-3, 4.2e-3)},
}
#: ESTIMATOR_SPEC §9 finding 1: noise-free ratio spans over the excitation sweep.
SPEC_SWEEP_SPANS = {"inertia": (0.4, 15.0), "com": (3.7, 129.0), "mass": (1.6, 207.0)}
#: ESTIMATOR_SPEC §9 finding 4: FD-midpoint / DQVI error ratio spans over the four sets ("noise-free").
SPEC_MIDPOINT_SPANS = {"inertia": (0.1, 0.4), "com": (0.46, 1.0), "mass": (0.14, 1.3)}
#: ESTIMATOR_SPEC §11: DQVI4 final errors with the §7 noise (median of 3 seeds, even nodes only).
SPEC_DQVI4_NOISY = {"main": (1.8e-4, 2.7e-4, 9.2e-5), "(i)": (1.4e-4, 4.9e-5, 3.5e-5)}
#: ESTIMATOR_SPEC §9 finding 2: set (ii) with the §7 noise × 10, FD forward / DQVI ratios.
SPEC_NOISE_X10_SET_II = (1.71, 3.15, 7.07)
#: Amplitude × frequency scalings of the sweep (main set, noise-free).
SWEEP_AMPLITUDES = (0.5, 1.0, 2.0, 4.0)
SWEEP_FREQUENCIES = (0.5, 1.0, 2.0)
#: A reproduced number "agrees" with the spec within this relative difference.
AGREEMENT_RTOL = 0.10


# ============================================================================= data
@dataclass(frozen=True)
class Config:
    """One run of the reproduction: seeds, duration [s], sample period [s], excitation sweep."""

    seeds: int = 10
    duration_s: float = DURATION_S
    h: float = H_S
    #: also run the excitation sweep and the noise × 10 runs (§9 findings 1, 2)
    sweep: bool = True


@dataclass(frozen=True, eq=False)
class SimulatedLog:
    """What the estimators see (the duck type of :func:`adaptive.estimator.estimate_from_log`):
    times ``t`` (N+1,), poses ``[p_I, q_IB]`` (N+1, 7), measured wrenches (N+1, 6; row k held
    over ``[t_k, t_{k+1})``, the last row is never used), exact twists ``[ω_B; v_B]`` (N+1, 6),
    ``h``; plus the commanded wrenches (N, 6) for checks."""

    t: FloatArray
    poses: FloatArray
    wrenches: FloatArray
    twists: FloatArray
    h: float
    commanded: FloatArray


@dataclass(frozen=True, eq=False)
class OnlineTrace:
    """Per-sample online estimates: ``t`` (n,), ``pi`` (n, 10) (rows without an estimate are 0),
    ``has_estimate`` (n,) bool, and the number of steps the estimator rejected."""

    t: FloatArray
    pi: FloatArray
    has_estimate: NDArray[np.bool_]
    rejected_steps: int = 0

    @property
    def final_pi(self) -> FloatArray:
        if not self.has_estimate[-1]:
            raise ValueError("trace: no estimate at the final sample")
        return self.pi[-1]


@dataclass(eq=False)
class SetResult:
    """Final group errors of one parameter set: ``noisy[method]`` (seeds, 3) and
    ``noise_free[method]`` (3,), groups in :data:`GROUPS` order."""

    name: str
    noisy: dict[str, FloatArray] = field(default_factory=dict)
    noise_free: dict[str, FloatArray] = field(default_factory=dict)
    rejected_steps: int = 0
    #: per-sample traces of :data:`METHODS`, noise-free and seed 0 (only with ``keep_traces``)
    traces_noise_free: dict[str, OnlineTrace] = field(default_factory=dict)
    traces_seed0: dict[str, OnlineTrace] = field(default_factory=dict)

    def ratios(self, num: str = "fd_forward", den: str = "dqvi") -> FloatArray:
        """Per-seed accuracy ratios ``num error / den error`` (seeds, 3)."""
        return self.noisy[num] / self.noisy[den]

    def noise_free_ratio(self, num: str = "fd_forward", den: str = "dqvi") -> FloatArray:
        return self.noise_free[num] / self.noise_free[den]


def simulate_log(
    params: InertialParameters,
    seed: int | None,
    duration_s: float = DURATION_S,
    h: float = H_S,
    wrenches_B: FloatArray | None = None,
    noise_scale: float = 1.0,
) -> SimulatedLog:
    """Simulate the §7 experiment for ``params``: body-scaled excitation (or ``wrenches_B`` (N, 6)),
    from rest at the origin; ``seed`` None → noise-free, else ``numpy.random.default_rng(seed)``
    draws the disturbance accelerations (N, 6) first, then the wrench noise (N, 6), both with
    ``noise_scale`` × the §7 densities."""
    n = round(duration_s / h)
    if n < 5 or not math.isclose(n * h, duration_s, rel_tol=1e-9):
        raise ValueError(
            f"duration_s: expected a multiple of h = {h} s with at least 5 steps, got {duration_s}"
        )
    W = paper_excitation(n, h, params, body_scaled=True) if wrenches_B is None else np.asarray(wrenches_B)
    if W.shape != (n, 6):
        raise ValueError(f"wrenches_B: expected shape ({n}, 6), got {W.shape}")
    if seed is None:
        disturbance, measured = None, W.copy()
    else:
        rng = np.random.default_rng(seed)
        disturbance = rng.normal(0.0, noise_scale * PROCESS_NOISE_DENSITY / math.sqrt(h), (n, 6))
        measured = W + rng.normal(0.0, noise_scale * WRENCH_NOISE_DENSITY / math.sqrt(h), (n, 6))
    X = simulate(initial_state(), params, W, h, disturbance)
    poses = np.concatenate([X[:, 4:7], X[:, 0:4]], axis=1)  # state [q, p, ω, v] → pose [p, q]
    return SimulatedLog(
        t=np.arange(n + 1) * h,
        poses=poses,
        wrenches=np.vstack([measured, np.zeros((1, 6))]),
        twists=X[:, 7:13].copy(),
        h=h,
        commanded=W,
    )


def online_trace(log: SimulatedLog, method: str, **estimator_kwargs) -> OnlineTrace:
    """The online estimate after every sample of ``log`` for ``method`` (see the module doc);
    ``estimator_kwargs`` go to :class:`~adaptive.estimator.OnlineEstimator` (dqvi, dqvi4, fd_forward;
    the composed FD-central/midpoint estimator forms every row)."""
    n = len(log.t)
    pi = np.zeros((n, 10))
    has = np.zeros(n, dtype=bool)
    if method in ("dqvi", "dqvi4", "fd_forward"):
        # the experiment feeds the exact poses as given: no pose smoothing, whatever the default
        kwargs = {"smooth": "none", **estimator_kwargs}
        run = estimate_from_log(log, "fd" if method == "fd_forward" else method, **kwargs)
        for k, res in enumerate(run.trace):
            if res.pi is not None:
                pi[k], has[k] = res.pi, True
        return OnlineTrace(log.t, pi, has, len(run.rejected_steps))
    if method not in ("fd_central", "fd_midpoint"):
        raise ValueError(f"method: expected one of {list(ALL_METHODS)}, got {method!r}")
    scheme = method.removeprefix("fd_")
    rows = fd_regressor(log.twists, log.wrenches[:-1], log.h, scheme)
    qr = RecursiveQR(10)
    solver = ConsistentLeastSquares()
    for node, H, T in zip(rows.nodes, rows.H, rows.T, strict=True):
        qr.update(H, T)
        if qr.n_rows < MIN_ROWS:
            continue
        res = solver.solve_recursive(qr)
        if res.ok and not res.rank_deficient:
            k = node + 1  # central row k needs V_{k+1}; midpoint row k needs V_{k+1}: known at t_{k+1}
            pi[k], has[k] = res.pi, True
    # a sample completing no row keeps the previous estimate (as the online estimator does)
    for k in range(1, n):
        if not has[k] and has[k - 1]:
            pi[k], has[k] = pi[k - 1], True
    return OnlineTrace(log.t, pi, has, 0)


def parameter_errors(pi: FloatArray, truth: InertialParameters) -> FloatArray:
    """Per-parameter errors (…, 10) of estimates ``pi`` (…, 10) in :data:`PARAMETER_NAMES` order:
    ``|θ̂ − θ|/|θ|`` for θ = (J entries, r, m) with ``r̂ = (m r)^/m̂`` (§7); absolute where θ = 0."""
    pi = np.asarray(pi, dtype=float)
    theta_hat = np.concatenate([pi[..., :6], pi[..., 6:9] / pi[..., 9:10], pi[..., 9:10]], axis=-1)
    theta = np.concatenate([truth.pi[:6], truth.com_B, [truth.mass]])
    scale = np.where(theta != 0.0, np.abs(theta), 1.0)
    return np.abs(theta_hat - theta) / scale


def final_group_errors(trace: OnlineTrace, truth: InertialParameters) -> FloatArray:
    """Group errors (inertia, CoM, mass) of the estimate at the last sample (§7 metrics)."""
    e = group_errors(InertialParameters.from_pi(trace.final_pi), truth)
    return np.array([e[g] for g in GROUPS])


def run_set(name: str, config: Config, keep_traces: bool = False) -> SetResult:
    """All Table I runs of one parameter set: noise-free and ``config.seeds`` noisy seeds (with
    ``keep_traces``, the per-sample traces of the noise-free run and of seed 0 are kept)."""
    params = SETS[name]
    out = SetResult(name)
    log = simulate_log(params, None, config.duration_s, config.h)
    for method in ALL_METHODS:
        trace = online_trace(log, method)
        out.noise_free[method] = final_group_errors(trace, params)
        out.rejected_steps += trace.rejected_steps
        if keep_traces and method in METHODS:
            out.traces_noise_free[method] = trace
    noisy: dict[str, list[FloatArray]] = {m: [] for m in ALL_METHODS}
    for seed in range(config.seeds):
        log = simulate_log(params, seed, config.duration_s, config.h)
        for method in ALL_METHODS:
            trace = online_trace(log, method)
            noisy[method].append(final_group_errors(trace, params))
            out.rejected_steps += trace.rejected_steps
            if keep_traces and seed == 0 and method in METHODS:
                out.traces_seed0[method] = trace
    out.noisy = {m: np.array(v) for m, v in noisy.items()}
    return out


@dataclass(frozen=True, eq=False)
class SweepPoint:
    """One excitation of the sweep: final noise-free group errors per method and the largest
    rotation per sample ``max |ω| h`` [rad] of the trajectory."""

    errors: dict[str, FloatArray]
    max_omega_h: float


#: The sweep's fast excitations rotate up to ~0.8 rad per sample; the estimator's default step
#: rejection (0.35 rad) would drop a third of DQVI's and FD forward's rows there but none of the
#: composed FD-midpoint rows, so the sweep forms every row (largest allowed limit, π/2).
SWEEP_MAX_STEP_ROTATION = math.pi / 2


def excitation_sweep(config: Config) -> dict[tuple[float, float], SweepPoint]:
    """Main set, noise-free: final group errors of DQVI, FD forward and FD midpoint for the
    multisine with amplitudes × a and frequencies × f (§9 finding 1)."""
    out: dict[tuple[float, float], SweepPoint] = {}
    n = round(config.duration_s / config.h)
    t = np.arange(n) * config.h
    for a in SWEEP_AMPLITUDES:
        for f in SWEEP_FREQUENCIES:
            W = sinusoid_wrenches(t, a * PAPER_AMPLITUDES, f * PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD)
            log = simulate_log(PAPER_MAIN, None, config.duration_s, config.h, wrenches_B=W)
            errors = {}
            for m in ("dqvi", "fd_forward", "fd_midpoint"):
                trace = online_trace(log, m, max_step_rotation_rad=SWEEP_MAX_STEP_ROTATION)
                if trace.rejected_steps:
                    raise RuntimeError(f"sweep a={a}, f={f}, {m}: {trace.rejected_steps} steps rejected")
                errors[m] = final_group_errors(trace, PAPER_MAIN)
            max_wh = float(np.max(np.linalg.norm(log.twists[:, :3], axis=1)) * config.h)
            out[(a, f)] = SweepPoint(errors, max_wh)
    return out


def noise_x10_ratios(config: Config, name: str = "(ii)", scale: float = 10.0) -> FloatArray:
    """Per-seed FD forward / DQVI ratios (seeds, 3) of set ``name`` with the noise × ``scale``
    (§9 finding 2: more noise moves every ratio toward 1)."""
    params = SETS[name]
    out = []
    for seed in range(config.seeds):
        log = simulate_log(params, seed, config.duration_s, config.h, noise_scale=scale)
        fd = final_group_errors(online_trace(log, "fd_forward"), params)
        dq = final_group_errors(online_trace(log, "dqvi"), params)
        out.append(fd / dq)
    return np.array(out)


# ============================================================================= reporting
def _median_iqr(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    return np.median(x, axis=0), np.percentile(x, 25, axis=0), np.percentile(x, 75, axis=0)


def _g(x: float) -> str:
    """Three significant digits, plain for 0.01 … 1000, else scientific."""
    if x == 0.0 or not math.isfinite(x):
        return f"{x:g}"
    return f"{x:.3g}" if 1e-2 <= abs(x) < 1e3 else f"{x:.2e}"


def _mi(med: float, lo: float, hi: float) -> str:
    return f"{_g(med)} [{_g(lo)}, {_g(hi)}]"


def _rel_diff(ours: float, ref: float) -> float:
    return abs(ours - ref) / abs(ref)


def table_markdown(results: dict[str, SetResult], config: Config) -> str:
    """Table I (ratios) and the absolute errors as Markdown."""
    n = config.seeds
    lines = [
        f"**Table I — accuracy ratio FD forward / DQVI** (final online estimate at {config.duration_s:g} s, "
        f"recursive QR + SDP; median [IQR] over {n} noise seeds; body-scaled excitation, h = {config.h:g} s, "
        "§7 noise). Groups: inertia / CoM / mass.",
        "",
        "| set | paper (Table I) | ESTIMATOR_SPEC §9 | reproduced: inertia | CoM | mass "
        "| reproduced noise-free | spec noise-free |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, res in results.items():
        med, lo, hi = _median_iqr(res.ratios())
        paper = PAPER_RATIOS[name]
        paper_txt = "Fig. 5: “≥ 10×”" if paper is None else " / ".join(_g(v) for v in paper)
        spec_txt = " / ".join(_g(v[0]) for v in SPEC_RATIOS[name])
        nf = res.noise_free_ratio()
        cells = [_mi(med[i], lo[i], hi[i]) for i in range(3)]
        if name == "(iii)":
            cells[1] += " (abs., r = 0)"
        lines.append(
            f"| {name} | {paper_txt} | {spec_txt} | {' | '.join(cells)} | "
            f"{' / '.join(_g(v) for v in nf)} | {' / '.join(_g(v) for v in SPEC_RATIOS_NOISE_FREE[name])} |"
        )
    lines += [
        "",
        f"**Absolute final errors** (median [IQR] over {n} seeds, same runs; relative errors, CoM of (iii) "
        "in metres because r = 0). ESTIMATOR_SPEC §9 medians in the last column (DQVI ; FD forward).",
        "",
        "| set | group | " + " | ".join(ALL_METHODS.values()) + " | spec §9 DQVI ; FD forward |",
        "|---|---|" + "---|" * len(ALL_METHODS) + "---|",
    ]
    for name, res in results.items():
        for i, g in enumerate(GROUPS):
            cells = []
            for m in ALL_METHODS:
                med, lo, hi = _median_iqr(res.noisy[m])
                cells.append(_mi(med[i], lo[i], hi[i]))
            spec = SPEC_ABS_ERRORS[name]
            lines.append(
                f"| {name} | {g} | {' | '.join(cells)} | "
                f"{_g(spec['dqvi'][i])} ; {_g(spec['fd_forward'][i])} |"
            )
    lines += [
        "",
        "**Noise-free final errors** (inertia / CoM / mass; one run per set).",
        "",
        "| set | " + " | ".join(ALL_METHODS.values()) + " |",
        "|---|" + "---|" * len(ALL_METHODS),
    ]
    for name, res in results.items():
        cells = [" / ".join(_g(v) for v in res.noise_free[m]) for m in ALL_METHODS]
        lines.append(f"| {name} | {' | '.join(cells)} |")
    return "\n".join(lines)


def spec_checks(results: dict[str, SetResult]) -> list[str]:
    """Comparison with ESTIMATOR_SPEC §9: every reproduced number beside the spec's, flagged when it
    differs by more than :data:`AGREEMENT_RTOL`; noisy medians also say whether the spec's median
    lies inside the reproduced IQR (seed-to-seed spread)."""
    out: list[str] = []
    for name, res in results.items():
        nf = res.noise_free_ratio()
        for i, g in enumerate(GROUPS):
            ref = SPEC_RATIOS_NOISE_FREE[name][i]
            d = _rel_diff(nf[i], ref)
            if d > AGREEMENT_RTOL:
                out.append(f"{name} {g}: noise-free ratio {_g(nf[i])} vs spec {_g(ref)} ({d:.0%} apart)")
        med, lo, hi = _median_iqr(res.ratios())
        for i, g in enumerate(GROUPS):
            ref = SPEC_RATIOS[name][i][0]
            d = _rel_diff(med[i], ref)
            if d > AGREEMENT_RTOL:
                inside = "inside" if lo[i] <= ref <= hi[i] else "OUTSIDE"
                out.append(
                    f"{name} {g}: noisy median ratio {_g(med[i])} vs spec {_g(ref)} ({d:.0%} apart; "
                    f"the spec's median is {inside} our IQR [{_g(lo[i])}, {_g(hi[i])}])"
                )
        for m in ("dqvi", "fd_forward"):
            med, lo, hi = _median_iqr(res.noisy[m])
            for i, g in enumerate(GROUPS):
                ref = SPEC_ABS_ERRORS[name][m][i]
                # the spec prints two digits: allow its rounding on top of the tolerance
                d = _rel_diff(med[i], ref)
                if d > AGREEMENT_RTOL + 0.05 / (ref / 10 ** math.floor(math.log10(ref))):
                    inside = "inside" if lo[i] <= ref <= hi[i] else "OUTSIDE"
                    out.append(
                        f"{name} {METHODS[m]} {g}: median error {_g(med[i])} vs spec {_g(ref)} "
                        f"({d:.0%} apart; spec {inside} our IQR)"
                    )
    return out


def finding_checks(
    results: dict[str, SetResult],
    sweep: dict[tuple[float, float], SweepPoint] | None,
    noise_x10: FloatArray | None = None,
) -> list[str]:
    """Comparison with ESTIMATOR_SPEC §9 findings 1 (excitation sweep), 2 (set (ii) with the noise
    × 10), 4 (FD midpoint / DQVI over the four sets) and with §11 (DQVI4 with noise), one line each."""
    out = []

    def fmt(lo: FloatArray, hi: FloatArray) -> str:
        return " / ".join(f"{_g(a)}–{_g(b)}" for a, b in zip(lo, hi, strict=True))

    def agree(lo: FloatArray, hi: FloatArray, ref: dict[str, tuple[float, float]]) -> bool:
        return all(
            _rel_diff(lo[i], ref[g][0]) <= AGREEMENT_RTOL and _rel_diff(hi[i], ref[g][1]) <= AGREEMENT_RTOL
            for i, g in enumerate(GROUPS)
        )

    if sweep:
        r = np.array([p.errors["fd_forward"] / p.errors["dqvi"] for p in sweep.values()])
        lo, hi = r.min(axis=0), r.max(axis=0)
        verdict = "agrees" if agree(lo, hi, SPEC_SWEEP_SPANS) else "DIFFERS"
        out.append(
            f"finding 1 (sweep, FD forward / DQVI noise-free): {fmt(lo, hi)} vs spec "
            f"{fmt(*np.array(list(SPEC_SWEEP_SPANS.values())).T)}: {verdict}"
        )
    if noise_x10 is not None:
        med, lo, hi = _median_iqr(noise_x10)
        cells = [
            f"{_mi(med[i], lo[i], hi[i])} vs {_g(ref)} ({_rel_diff(med[i], ref):.0%} apart)"
            for i, ref in enumerate(SPEC_NOISE_X10_SET_II)
        ]
        out.append(
            f"finding 2 (set (ii), noise × 10, FD forward / DQVI, median [IQR] of {len(noise_x10)} seeds vs "
            f"spec): {'; '.join(cells)}; paper 1.92 / 3.05 / 20.1"
        )
    ref = np.array(list(SPEC_MIDPOINT_SPANS.values())).T
    nf = np.array([r.noise_free_ratio("fd_midpoint", "dqvi") for r in results.values()])
    noisy = np.array([np.median(r.ratios("fd_midpoint", "dqvi"), axis=0) for r in results.values()])

    def worst(lo: FloatArray, hi: FloatArray) -> str:
        d = max(max(_rel_diff(lo[i], ref[0, i]), _rel_diff(hi[i], ref[1, i])) for i in range(3))
        return f"largest bound difference {d:.0%}"

    line = (
        f"finding 4 (FD midpoint / DQVI over the sets, called noise-free in the spec): spec {fmt(*ref)}; "
        f"ours noise-free {fmt(nf.min(0), nf.max(0))} ({worst(nf.min(0), nf.max(0))}); ours with the §7 "
        f"noise (medians) {fmt(noisy.min(0), noisy.max(0))} ({worst(noisy.min(0), noisy.max(0))})"
    )
    out.append(line)
    for name, ref in SPEC_DQVI4_NOISY.items():
        if name not in results:
            continue
        e = results[name].noisy["dqvi4"]
        first3 = " / ".join(_g(v) for v in np.median(e[:3], axis=0))
        out.append(
            f"§11 DQVI4 with the §7 noise, set {name}: spec (median of 3 seeds, rows at even nodes only) "
            f"{' / '.join(_g(v) for v in ref)}; ours (online, rows at every node) median of seeds 0–2 "
            f"{first3}, of all {len(e)} seeds {' / '.join(_g(v) for v in np.median(e, axis=0))}"
        )
    return out


#: A noisy error within this factor of the noise-free one counts as bias-limited.
BIAS_LIMITED_FACTOR = 1.5


def reading(
    results: dict[str, SetResult],
    sweep: dict[tuple[float, float], SweepPoint] | None,
    noise_x10: FloatArray | None = None,
) -> str:
    """The honest reading of the reproduced numbers (generated from them)."""
    med_ratio = {n: np.median(r.ratios(), axis=0) for n, r in results.items()}

    def listing(names: list[str], i: int) -> str:
        return ", ".join(f"{n} {_g(med_ratio[n][i])}×" for n in names) or "none"

    clauses, failing = [], []
    for i, g in enumerate(GROUPS):
        label = "CoM" if g == "com" else g
        holds = [n for n in results if med_ratio[n][i] >= 10.0]
        fails = [n for n in results if med_ratio[n][i] < 10.0]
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
        "The paper's claim of “at least one order of magnitude” for each parameter therefore fails for "
        + " and for ".join(failing)
        + "."
        if failing
        else "The paper's claim holds for every group and set."
    )
    parts = [
        "**Where “at least one order of magnitude” holds.** Against the first-order FD (forward) baseline, "
        f"DQVI's median final error is ≥ 10× smaller {'; '.join(clauses)}. {verdict}"
    ]
    # bias-limited: noisy vs noise-free errors of DQVI and FD forward
    limited, exceptions = [], []
    for n, r in results.items():
        for m in ("dqvi", "fd_forward"):
            f = np.median(r.noisy[m], axis=0) / r.noise_free[m]
            for i, g in enumerate(GROUPS):
                (limited if f[i] <= BIAS_LIMITED_FACTOR else exceptions).append((n, METHODS[m], g, f[i]))
    total = len(limited) + len(exceptions)
    exc = "; ".join(f"{n} {m} {g} ×{_g(f)}" for n, m, g, f in exceptions)
    spread = ""
    if sweep:
        ratios = np.array([p.errors["fd_forward"] / p.errors["dqvi"] for p in sweep.values()])
        spans = ", ".join(
            f"{g} {_g(ratios[:, i].min())}–{_g(ratios[:, i].max())}" for i, g in enumerate(GROUPS)
        )
        spread = (
            f" Over amplitude × {{{', '.join(_g(a) for a in SWEEP_AMPLITUDES)}}} and frequency × "
            f"{{{', '.join(_g(f) for f in SWEEP_FREQUENCIES)}}} of the main-set excitation the noise-free "
            f"ratio spans {spans} (spec §9: "
            + ", ".join(f"{g} {_g(a)}–{_g(b)}" for g, (a, b) in SPEC_SWEEP_SPANS.items())
            + ")."
        )
    parts.append(
        "**Bias-limited, so the ratios are properties of the excitation.** At the paper's noise level, "
        f"{len(limited)} of the {total} median errors of DQVI and FD forward (sets × groups) are within "
        f"×{_g(BIAS_LIMITED_FACTOR)} of the noise-free error"
        + (f" (the exceptions, where the noise shows: {exc})" if exceptions else "")
        + ": both are limited by their truncation errors (DQVI O(h²), FD forward O(h)), not by the noise, "
        "so the ratio compares two truncation errors and depends strongly on how the body is excited."
        + spread
    )
    if "(iii)" in results:
        r3 = med_ratio["(iii)"]
        nf3 = results["(iii)"].noise_free
        gain = "no inertia gain" if r3[0] < 1.5 else f"an inertia gain of only {_g(r3[0])}×"
        parts.append(
            f"**Set (iii): {gain}.** The median inertia ratio is {_g(r3[0])}× (paper 1.06×): the small body "
            "translates fast, and DQVI's truncation error contains a rotation–translation coupling term that "
            "exists only in the discretization (spec §3.5) and dominates its torque rows. It is a "
            f"truncation error: noise-free, DQVI's inertia error is {_g(nf3['dqvi'][0])} and DQVI4's "
            f"{_g(nf3['dqvi4'][0])}. Its CoM and mass still gain {_g(r3[1])}× and {_g(r3[2])}×."
        )
    paper_rows = [n for n in results if PAPER_RATIOS[n] is not None]
    if paper_rows:
        same = []
        mass_best = max(paper_rows, key=lambda n: med_ratio[n][2])
        if mass_best == max(paper_rows, key=lambda n: PAPER_RATIOS[n][2]):
            same.append(f"the mass gains most in {mass_best}")
        if "(iii)" in paper_rows and med_ratio["(iii)"][0] < 1.5 and PAPER_RATIOS["(iii)"][0] < 1.5:
            same.append("no inertia gain in (iii)")
        pattern = f"Qualitatively the pattern agrees ({', '.join(same)}). " if same else ""
        cmp = "; ".join(
            f"{n} {' / '.join(_g(v) for v in med_ratio[n])} vs {' / '.join(_g(v) for v in PAPER_RATIOS[n])}"
            for n in paper_rows
        )
        parts.append(
            "**Beside the paper's Table I** (inertia / CoM / mass, ours vs paper): "
            f"{cmp}. {pattern}"
            "The paper's excitation for these sets and its noise model are not fully stated, and the "
            "ratios are excitation-dependent, so the individual values are not reproducible."
            + (
                " With the noise × 10, set (ii) gives "
                f"{' / '.join(_g(v) for v in np.median(noise_x10, axis=0))} (paper 1.92 / 3.05 / 20.1): more "
                "noise moves every ratio toward 1, so the paper's small CoM ratios suggest a higher "
                "effective noise than §7's reading of its densities."
                if noise_x10 is not None
                else ""
            )
        )
    cen = np.array([r.noise_free_ratio("fd_central", "dqvi") for r in results.values()])
    mid = np.array([r.noise_free_ratio("fd_midpoint", "dqvi") for r in results.values()])
    cen_noisy = np.array([np.median(r.ratios("fd_central", "dqvi"), axis=0) for r in results.values()])
    mid_noisy = np.array([np.median(r.ratios("fd_midpoint", "dqvi"), axis=0) for r in results.values()])

    second_order = np.concatenate([cen, mid, cen_noisy, mid_noisy])
    inertia_note = (
        ": it beats DQVI on the inertia in every set, with or without noise, and is comparable on CoM "
        "and mass"
        if second_order[:, 0].max() < 1.0
        else ""
    )

    def spans(x: FloatArray) -> str:
        return " / ".join(f"{_g(x[:, i].min())}–{_g(x[:, i].max())}" for i in range(3))

    parts.append(
        "**The gain is against a first-order baseline.** A second-order FD with the same measured twists "
        f"is a much stronger baseline{inertia_note}. Error ratio FD/DQVI (inertia / CoM / mass, range over "
        f"the four sets; below 1 the FD is better): noise-free FD central {spans(cen)}, FD midpoint "
        f"{spans(mid)}; with the §7 noise (medians) FD central {spans(cen_noisy)}, FD midpoint "
        f"{spans(mid_noisy)}. DQVI's practical advantage is that it needs **only poses** (no twist "
        "measurement, no differentiation of velocities)."
    )
    names = list(results)
    d4 = np.array([np.median(results[n].noisy["dqvi4"], axis=0) for n in names])
    d2 = np.array([np.median(results[n].noisy["dqvi"], axis=0) for n in names])
    nf4 = np.array([results[n].noise_free["dqvi4"] for n in names])
    gain = d2 / d4
    flat = [(names[s], GROUPS[i], gain[s, i]) for s in range(len(names)) for i in range(3)]
    no_gain = [f"{n} {g}" for n, g, x in flat if x < 1.5]
    parts.append(
        "**DQVI4 removes the bias.** The Richardson-extrapolated DQVI (spec §11, still poses only) is "
        f"fourth-order: noise-free final errors ≤ {_g(nf4.max())} over all sets and groups (main "
        f"{' / '.join(_g(v) for v in nf4[0])}). With the §7 noise it becomes noise-limited: its median "
        f"error is up to {_g(gain.max())}× below DQVI's (main {' / '.join(_g(v) for v in d4[0])} vs "
        f"{' / '.join(_g(v) for v in d2[0])})"
        + (
            f", and no better where DQVI was already at the noise floor ({', '.join(no_gain)})."
            if no_gain
            else "."
        )
    )
    return "\n\n".join(parts)


def sweep_markdown(sweep: dict[tuple[float, float], SweepPoint]) -> str:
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
            f"| {_g(a)} | {_g(f)} | {p.max_omega_h:.2f} | {' / '.join(_g(x) for x in fw)} | "
            f"{' / '.join(_g(x) for x in mp)} |"
        )
    return "\n".join(lines)


# ============================================================================= figures
METHOD_COLORS = {
    "dqvi": "tab:blue",
    "dqvi4": "tab:green",
    "fd_forward": "tab:red",
    "fd_central": "tab:orange",
}


def _plot_parameter_errors(traces: dict[str, OnlineTrace], truth: InertialParameters, title: str, path: Path):
    import matplotlib.pyplot as plt

    styles = {m: (METHOD_COLORS[m], "-" if m in ("dqvi", "fd_forward") else "--") for m in METHODS}
    fig, axes = plt.subplots(2, 5, figsize=(13, 5.2), sharex=True)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.1, top=0.88, wspace=0.28, hspace=0.25)
    for method, trace in traces.items():
        err = parameter_errors(trace.pi[trace.has_estimate], truth)
        t = trace.t[trace.has_estimate]
        color, ls = styles[method]
        for j, ax in enumerate(axes.flat):
            ax.semilogy(t, np.maximum(err[:, j], 1e-9), ls, color=color, lw=1.0, label=METHODS[method])
    for j, ax in enumerate(axes.flat):
        ax.set_title(PARAMETER_NAMES[j], fontsize=10)
        ax.set_ylim(1e-7, 10.0)
        ax.grid(True, which="major", alpha=0.3)
        if j >= 5:
            ax.set_xlabel("t [s]")
        if j % 5 == 0:
            ax.set_ylabel("relative error")
    axes.flat[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _plot_table(results: dict[str, SetResult], config: Config, path: Path) -> None:
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(2, len(names), figsize=(3.2 * len(names), 6.4))
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.05, top=0.95, wspace=0.3, hspace=0.25)
    x = np.arange(3)
    for c, name in enumerate(names):
        res = results[name]
        ax = axes[0, c]
        med, lo, hi = _median_iqr(res.ratios())
        ax.bar(x, med, color="tab:gray", alpha=0.6, label=f"reproduced (median, IQR, {config.seeds} seeds)")
        ax.errorbar(x, med, yerr=[med - lo, hi - med], fmt="none", color="k", capsize=3)
        ax.plot(x, [s[0] for s in SPEC_RATIOS[name]], "o", color="tab:green", label="ESTIMATOR_SPEC §9")
        if PAPER_RATIOS[name] is not None:
            ax.plot(x, PAPER_RATIOS[name], "x", color="tab:red", ms=9, mew=2, label="paper Table I")
        ax.axhline(10.0, color="gray", ls=":", lw=1)
        ax.axhline(1.0, color="gray", ls="-", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylim(0.3, 500)
        ax.set_xticks(x, GROUPS)
        ax.set_title(f"set {name}: FD forward / DQVI", fontsize=10)
        if c == 1:
            ax.legend(fontsize=7, loc="upper left")
        ax = axes[1, c]
        width = 0.2
        for k, (m, label) in enumerate(METHODS.items()):
            med, lo, hi = _median_iqr(res.noisy[m])
            ax.bar(x + (k - 1.5) * width, med, width, label=label, color=METHOD_COLORS[m])
            ax.errorbar(x + (k - 1.5) * width, med, yerr=[med - lo, hi - med], fmt="none", color="k", lw=0.8)
        ax.set_yscale("log")
        ax.set_xticks(x, GROUPS)
        ax.set_title(f"set {name}: final error (noisy)", fontsize=10)
        if c == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.savefig(path, dpi=80)
    plt.close(fig)


# ============================================================================= main
def _results_json(results, sweep, noise_x10, checks, findings, config, runtime_s) -> dict:
    def per_set(r: SetResult) -> dict:
        return {
            "noisy_errors": {m: v.tolist() for m, v in r.noisy.items()},
            "noise_free_errors": {m: v.tolist() for m, v in r.noise_free.items()},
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
    }


def report_markdown(
    results: dict[str, SetResult],
    config: Config,
    sweep: dict[tuple[float, float], SweepPoint] | None,
    noise_x10: FloatArray | None,
    checks: list[str],
    findings: list[str],
    quick: bool,
    figure: str,
) -> str:
    """The whole Markdown report; ``figure`` is the path of the Fig. 5-style PNG relative to it."""
    md = [
        "# Table I of Ekal & Ventura (ICRA 2020), reproduced",
        "",
        f"Generated by `python examples/reproduce_paper.py --seeds {config.seeds}"
        + (" --quick" if quick else "")
        + "` (ESTIMATOR_SPEC §7 experiments; every estimate is the online one of the streaming "
        "estimator, recursive QR + SDP, after every sample).",
        "",
        f"![Fig. 5 style: main set with the §7 noise, relative error of each parameter over time]({figure})",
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
    md += ["## Checks against ESTIMATOR_SPEC §9 and §11", ""]
    md += [f"- {c}" for c in findings]
    md += [f"- {c}" for c in checks] or [
        f"- every Table I number is within {AGREEMENT_RTOL:.0%} of the spec's"
    ]
    if checks:
        md += [
            "",
            f"(Noise-free numbers are deterministic; noisy medians over {config.seeds} seeds depend on the "
            "seed set, see the IQRs.)",
        ]
    return "\n".join(md) + "\n"


def _write_small_png(src: Path, dst: Path) -> None:
    """Copy a PNG, palette-quantised to 64 colours when Pillow is available (≈ 3× smaller)."""
    try:
        from PIL import Image
    except ImportError:
        dst.write_bytes(src.read_bytes())
        return
    with Image.open(src) as im:
        im.convert("RGB").quantize(colors=64).save(dst, optimize=True)


def main(argv: Sequence[str] | None = None) -> int:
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
        help="smoke-test configuration: 2 seeds, no excitation sweep, no noise × 10 runs",
    )
    parser.add_argument(
        "--docs",
        type=Path,
        default=None,
        help="also write table1.md and a small figures/fig5_main_noisy.png into this directory (e.g. docs)",
    )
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
    out_dir: Path = (
        args.out if args.out is not None else Path("out/paper_quick" if args.quick else "out/paper")
    )
    out_dir.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    results = {name: run_set(name, config, keep_traces=name == "main") for name in SETS}
    sweep = excitation_sweep(config) if config.sweep else None
    noise_x10 = noise_x10_ratios(config) if config.sweep else None
    t_compute = time.perf_counter() - t0

    _plot_parameter_errors(
        results["main"].traces_noise_free,
        PAPER_MAIN,
        "Fig. 4 style — main set, noise-free: relative error of each parameter (online, recursive QR + SDP)",
        out_dir / "fig4_main_noise_free.png",
    )
    _plot_parameter_errors(
        results["main"].traces_seed0,
        PAPER_MAIN,
        "Fig. 5 style — main set, §7 noise (seed 0): relative error of each parameter "
        "(online, recursive QR + SDP)",
        out_dir / "fig5_main_noisy.png",
    )
    _plot_table(results, config, out_dir / "table1.png")
    checks = spec_checks(results)
    findings = finding_checks(results, sweep, noise_x10)
    runtime = time.perf_counter() - t0

    def report(figure: str) -> str:
        return report_markdown(results, config, sweep, noise_x10, checks, findings, args.quick, figure)

    text = report("fig5_main_noisy.png")
    (out_dir / "table1.md").write_text(text)
    (out_dir / "results.json").write_text(
        json.dumps(_results_json(results, sweep, noise_x10, checks, findings, config, runtime), indent=1)
    )
    print(text)
    written = "fig4_main_noise_free.png, fig5_main_noisy.png, table1.png, table1.md, results.json"
    if args.docs is not None:
        (args.docs / "figures").mkdir(parents=True, exist_ok=True)
        _write_small_png(out_dir / "fig5_main_noisy.png", args.docs / "figures" / "fig5_main_noisy.png")
        (args.docs / "table1.md").write_text(report("figures/fig5_main_noisy.png"))
        written += f"; {args.docs}/: table1.md, figures/fig5_main_noisy.png"
    print(f"\nwrote {out_dir}/: {written} (runtime {runtime:.1f} s, of which computing {t_compute:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
