"""examples/tuned_tempo_design.py: the designed rival of the tempo policy runs the headroom study's
variant it names, on the evaluation's robots, and divides by the summary's best non-learned median
(docs/sweeps.md#the-tempo-policy)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.evaluate import held_out_episodes, run_episode
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_the_tuned_design_is_the_named_variant_on_the_evaluations_robots(tmp_path, capsys) -> None:
    t = _load("tuned_tempo_design")
    h = _load("excitation_headroom")
    recs = t.tuned_design_records(1, 3_000_000, ["paper_iii"])["paper_iii"]
    episodes = held_out_episodes(robots_per_preset=1, seed_base=3_000_000)
    ((_, seed),) = [e for e in episodes if e[0] == "paper_iii"]
    gt, gf, kt, kf = t.TUNED["paper_iii"]
    strategy = h.split_gain_design(gt, gf, torque_frequency_scale=kt, force_frequency_scale=kf)
    assert recs == [run_episode(FreeFlyerExcitationEnv(robots="paper_iii"), seed, strategy)]
    best = 2.0 * recs[0]["error"]
    summary = {
        "paper_iii": {
            "robots": 1,
            "median": {"x": best},
            "best_non_learned": "x",
            "ratio": {"learned a": 0.5},
        }
    }
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(summary))
    argv = ["--seed-base", "3000000", "--robots-per-preset", "1", "--presets", "paper_iii", "--workers", "1"]
    assert t.main([*argv, "--summary-json", str(path)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| paper_iii"))
    assert "| 0.50 | learned a: 0.50 |" in row and np.isfinite(recs[0]["error"])
    with pytest.raises(ValueError, match="presets"):
        t.tuned_design_records(1, 3_000_000, ["nope"])
