"""examples/design_search.py: its box is the tempo policy's, a point plays the per-axis design a
constant tempo-policy action plays, and the search stays in the box and refuses the held-out bases
(docs/sweeps.md#the-frontier-on-paper_iii)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.evaluate import run_episode
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # the worker processes pickle by module name
    spec.loader.exec_module(module)
    return module


def test_the_box_is_the_tempo_policys_and_a_point_is_its_per_axis_design():
    d = _load("design_search")
    h = _load("excitation_headroom")
    lo, hi = d.search_box((1.0, 2.0), (1.0, 30.0), (0.5, 2.0))
    np.testing.assert_allclose(np.exp(lo), [1, 1, 1, 2, 2, 2, 0.5, 0.5])
    np.testing.assert_allclose(np.exp(hi), [30, 30, 30, 60, 60, 60, 2, 2])
    env = FreeFlyerExcitationEnv(robots="paper_iii", duration=2.0)
    x = np.r_[np.log([3.0, 3.0, 3.0, 10.0, 10.0, 10.0]), 0.0, np.log(0.7)]
    split = h.split_gain_design(3.0, 10.0, force_frequency_scale=0.7)
    assert run_episode(env, 7, d.point_design(x)) == run_episode(env, 7, split)
    assert d.describe(x).startswith("torque x(3.00, 3.00, 3.00) at 1.00, force x(10.00")
    with pytest.raises(ValueError, match="x: expected 8"):
        d.point_design(np.zeros(7))
    with pytest.raises(ValueError, match="gains"):
        h.axis_gain_design([1.0, 1.0, 1.0, 1.0, 1.0, -1.0])
    with pytest.raises(ValueError, match="preset"):
        d.preset_seeds("nope", 1, 3_000_000)


def test_the_search_stays_in_the_box_and_never_uses_the_held_out_bases(capsys):
    d = _load("design_search")
    lo, hi = d.search_box()
    seeds = d.preset_seeds("paper_iii", 1, 3_000_000)
    mu, best, e = d.cem_search("paper_iii", seeds, np.zeros(8) - 5.0, lo, hi, 1, 2, log=lambda s: None)
    assert np.all(mu >= lo) and np.all(mu <= hi) and np.all(best >= lo) and np.all(best <= hi)
    assert np.isfinite(e) and e > 0.0
    with pytest.raises(SystemExit, match="held-out"):
        d.main(["--preset", "paper_iii", "--check-bases", "1000000", "--workers", "1"])
    with pytest.raises(ValueError, match="iterations"):
        d.cem_search("paper_iii", seeds, np.zeros(8), lo, hi, 0, 2)
