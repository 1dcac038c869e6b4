"""The paper's experiment: parameter sets, methods, sample period, noise, and the simulated log.

The experiment (docs/experiments.md#parameter-sets, #excitation, #noise-model): each parameter set
driven from rest at the origin by the body-scaled multisine, held over h = 0.05 s for 30 s, with
white wrench noise on every measured ``W_k`` and a held disturbance acceleration (velocity
process noise).  DQVI / DQVI4 get the exact poses and FD the exact twists of the disturbed
trajectory; all get the same noisy wrench.

:func:`simulate_log` integrates :func:`freeflyer_env.dynamics.simulate` directly rather than
flying ``FreeFlyer-v0`` (:func:`freeflyer_env.experiments.run_paper_experiment`) because the
Table I runs need what the env does not give: the exact twists (the FD baselines' input), an
arbitrary wrench sequence (the excitation sweep) and the noise drawn from one
``numpy.random.default_rng(seed)`` stream, disturbance first, on which the reported numbers rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from adaptive.inertia import InertialParameters
from adaptive.robots import PAPER_MAIN, PAPER_SET_I, PAPER_SET_II, PAPER_SET_III
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.dynamics import IDX_OMEGA, IDX_P, IDX_Q, IDX_V, initial_state, simulate

FloatArray = NDArray[np.float64]

__all__ = [
    "ALL_METHODS",
    "DURATION_S",
    "GROUPS",
    "H_S",
    "METHODS",
    "MIN_ROWS",
    "PARAMETER_NAMES",
    "SETS",
    "Config",
    "SimulatedLog",
    "simulate_log",
]

H_S = 0.05
DURATION_S = 30.0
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
#: Methods of the figures and the Table I comparison: :data:`METHODS` plus the second-order FD
#: midpoint baseline (docs/fd.md#fd-schemes) in the tables.
ALL_METHODS: dict[str, str] = {**METHODS, "fd_midpoint": "FD midpoint"}
PARAMETER_NAMES = ("Jxx", "Jyy", "Jzz", "Jxy", "Jxz", "Jyz", "rx", "ry", "rz", "m")


@dataclass(frozen=True)
class Config:
    """One run of the reproduction: seeds, duration [s], sample period [s], excitation sweep."""

    seeds: int = 10
    duration_s: float = DURATION_S
    h: float = H_S
    #: also run the excitation sweep and the noise × 10 runs
    sweep: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise ValueError(f"seeds: expected a positive number of noise seeds, got {self.seeds!r}")
        if not (math.isfinite(self.h) and self.h > 0.0):
            raise ValueError(f"h: expected a positive sample period in seconds, got {self.h!r}")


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


def simulate_log(
    params: InertialParameters,
    seed: int | None,
    duration_s: float = DURATION_S,
    h: float = H_S,
    wrenches_B: FloatArray | None = None,
    noise_scale: float = 1.0,
) -> SimulatedLog:
    """Simulate the experiment for ``params``: body-scaled excitation (or ``wrenches_B`` (N, 6)),
    from rest at the origin; ``seed`` None → noise-free, else ``numpy.random.default_rng(seed)``
    draws the disturbance accelerations (N, 6) first, then the wrench noise (N, 6), both with
    ``noise_scale`` × the paper's densities."""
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
        noise = paper_noise(h)  # docs/experiments.md#noise-model
        rng = np.random.default_rng(seed)
        disturbance = rng.normal(0.0, noise_scale * noise.acceleration, (n, 6))
        measured = W + rng.normal(0.0, noise_scale * noise.wrench, (n, 6))
    X = simulate(initial_state(), params, W, h, disturbance)
    return SimulatedLog(
        t=np.arange(n + 1) * h,
        poses=np.concatenate([X[:, IDX_P], X[:, IDX_Q]], axis=1),  # the simulator's state → [p, q]
        wrenches=np.vstack([measured, np.zeros((1, 6))]),
        twists=np.concatenate([X[:, IDX_OMEGA], X[:, IDX_V]], axis=1),
        h=h,
        commanded=W,
    )
