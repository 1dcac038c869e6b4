"""The Table I runs: every method on every parameter set, the excitation sweep and the noise × 10 runs."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from adaptive.inertia import InertialParameters
from adaptive.information import cramer_rao_bound, predicted_group_errors
from adaptive.robots import PAPER_MAIN
from adaptive.signals import (
    PAPER_AMPLITUDES,
    PAPER_FREQUENCIES_HZ,
    PAPER_PHASES_RAD,
    paper_noise,
    sinusoid_wrenches,
)

from .estimators import OnlineTrace, final_group_errors, online_trace
from .experiment import ALL_METHODS, GROUPS, METHODS, SETS, Config, simulate_log

FloatArray = NDArray[np.float64]

__all__ = [
    "SWEEP_AMPLITUDES",
    "SWEEP_FREQUENCIES",
    "SWEEP_MAX_STEP_ROTATION",
    "SetResult",
    "SweepPoint",
    "excitation_sweep",
    "noise_x10_ratios",
    "run_set",
]

#: Amplitude × frequency scalings of the sweep (main set, noise-free).
SWEEP_AMPLITUDES = (0.5, 1.0, 2.0, 4.0)
SWEEP_FREQUENCIES = (0.5, 1.0, 2.0)
#: The sweep's fast excitations rotate up to ~0.8 rad per sample; the estimator's default step
#: rejection (0.35 rad, docs/dqvi.md#step-rejection) would drop a third of DQVI's and FD forward's
#: rows there but none of the composed FD-midpoint rows, so the sweep forms every row (largest
#: allowed limit, π/2).
SWEEP_MAX_STEP_ROTATION = math.pi / 2


def _set_params(name: str) -> InertialParameters:
    if name not in SETS:
        raise ValueError(f"name: expected one of the parameter sets {list(SETS)}, got {name!r}")
    return SETS[name]


@dataclass(eq=False)
class SetResult:
    """Final group errors of one parameter set: ``noisy[method]`` (seeds, 3) and
    ``noise_free[method]`` (3,), groups in :data:`~paper.experiment.GROUPS` order."""

    name: str
    noisy: dict[str, FloatArray] = field(default_factory=dict)
    noise_free: dict[str, FloatArray] = field(default_factory=dict)
    #: median group errors (3,) predicted by the Cramér–Rao bound of the wrench noise on the
    #: noise-free motion (docs/information.md#cramer-rao-bound): what no estimator can beat on these data
    bound: FloatArray = field(default_factory=lambda: np.full(3, np.nan))
    rejected_steps: int = 0
    #: per-sample traces of :data:`~paper.experiment.METHODS`, noise-free and seed 0 (only with
    #: ``keep_traces``)
    traces_noise_free: dict[str, OnlineTrace] = field(default_factory=dict)
    traces_seed0: dict[str, OnlineTrace] = field(default_factory=dict)

    def ratios(self, num: str = "fd_forward", den: str = "dqvi") -> FloatArray:
        """Per-seed accuracy ratios ``num error / den error`` (seeds, 3)."""
        return self.noisy[num] / self.noisy[den]

    def noise_free_ratio(self, num: str = "fd_forward", den: str = "dqvi") -> FloatArray:
        """Noise-free accuracy ratios ``num error / den error`` (3,)."""
        return self.noise_free[num] / self.noise_free[den]


def run_set(name: str, config: Config, keep_traces: bool = False) -> SetResult:
    """All Table I runs of one parameter set: noise-free and ``config.seeds`` noisy seeds (with
    ``keep_traces``, the per-sample traces of the noise-free run and of seed 0 are kept)."""
    params = _set_params(name)
    out = SetResult(name)
    log = simulate_log(params, None, config.duration_s, config.h)
    cov = cramer_rao_bound(params, log.twists, log.commanded, paper_noise(config.h).wrench)
    predicted = predicted_group_errors(params, cov)
    out.bound = np.array([predicted[g] for g in GROUPS])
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


def excitation_sweep(config: Config) -> dict[tuple[float, float], SweepPoint]:
    """Main set, noise-free: final group errors of DQVI, FD forward and FD midpoint for the
    multisine with amplitudes × a and frequencies × f."""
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
    (more noise moves every ratio toward 1)."""
    params = _set_params(name)
    out = []
    for seed in range(config.seeds):
        log = simulate_log(params, seed, config.duration_s, config.h, noise_scale=scale)
        fd = final_group_errors(online_trace(log, "fd_forward"), params)
        dq = final_group_errors(online_trace(log, "dqvi"), params)
        out.append(fd / dq)
    return np.array(out)
