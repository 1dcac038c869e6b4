"""agents.baselines keeps the D-optimal multisine design that moved to adaptive.information (the
adaptive layer may not import agents): the same objects, and the same numbers on the env's
simulator (docs/information.md#designing-an-excitation)."""

from __future__ import annotations

import numpy as np

from adaptive import information
from adaptive.robots import PAPER_MAIN
from agents import baselines


def test_baselines_reexports_the_moved_design():
    assert baselines.Multisine is information.Multisine
    assert baselines.FREQ_BOUNDS_HZ == information.FREQ_BOUNDS_HZ
    x = np.concatenate([np.full(6, 0.3), np.linspace(0.2, 0.9, 6), np.linspace(0.0, 3.0, 6)])
    a = baselines.information_objective(x, PAPER_MAIN, n_steps=120)
    b = information.information_objective(x, PAPER_MAIN, baselines.env_rollout, n_steps=120)
    assert a == b and np.isfinite(a)
    lost = np.concatenate([np.full(6, 1.0), np.full(6, 0.05), np.zeros(6)])
    assert baselines.information_objective(lost, PAPER_MAIN) > 1e4  # the env would end it: penalised
