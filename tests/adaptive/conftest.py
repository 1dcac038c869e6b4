"""Shared simulated trajectories for the estimator tests (built once per session).

The paper's experiment (docs/experiments.md#excitation): start at rest at the origin with q = 1, the
multisine excitation sampled at
``t_k = k h`` and held, ground truth from :func:`freeflyer_env.dynamics.simulate` (its own
integrator of the continuous Newton–Euler equations, never the DQVI).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pytest

from adaptive.inertia import InertialParameters
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state, simulate

#: Sample periods of the convergence studies (docs/dqvi.md#checks, docs/richardson.md#checks).
STEP_SIZES = (0.1, 0.05, 0.025, 0.0125)


@dataclass(frozen=True)
class Run:
    """One noise-free simulated run: ``states`` (N+1, 13) at ``t_k = k h``, ``wrenches`` (N, 6)
    with ``wrenches[k]`` held over ``[t_k, t_{k+1})``."""

    params: InertialParameters
    h: float
    states: np.ndarray
    wrenches: np.ndarray

    @cached_property
    def poses(self) -> np.ndarray:
        """(N+1, 7) ``[p_I, q_IB]`` (robot-log order)."""
        return np.concatenate([self.states[:, 4:7], self.states[:, 0:4]], axis=1)

    @cached_property
    def twists(self) -> np.ndarray:
        """(N+1, 6) body twists ``[ω_B; v_B]``."""
        return self.states[:, 7:13].copy()

    def first(self, duration: float) -> Run:
        """The first ``duration`` seconds (identical to a shorter run: same start, same samples)."""
        n = round(duration / self.h)
        return Run(self.params, self.h, self.states[: n + 1], self.wrenches[:n])


def make_run(params: InertialParameters, h: float, duration: float, body_scaled: bool = True) -> Run:
    n = round(duration / h)
    wrenches = paper_excitation(n, h, params, body_scaled=body_scaled)
    states = simulate(initial_state(), params, wrenches, h)
    return Run(params, h, states, wrenches)


@pytest.fixture(scope="session")
def main_runs() -> dict[float, Run]:
    """Main parameter set, the paper's excitation, 30 s, for every h in :data:`STEP_SIZES`."""
    return {h: make_run(PAPER_MAIN, h, 30.0) for h in STEP_SIZES}


@pytest.fixture(scope="session")
def run_factory() -> Callable[..., Run]:
    """``run_factory(params, h, duration, body_scaled=True)``, memoised for the session."""
    cache: dict[tuple, Run] = {}

    def factory(params: InertialParameters, h: float, duration: float, body_scaled: bool = True) -> Run:
        key = (params.pi.tobytes(), h, duration, body_scaled)
        if key not in cache:
            cache[key] = make_run(params, h, duration, body_scaled)
        return cache[key]

    return factory
