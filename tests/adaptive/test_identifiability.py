"""Identifiability from the data (docs/estimation.md#identifiability-from-the-data): a fit whose
least-squares mass is not above the margin by more than its standard error, or a log whose command
never changes, is insufficient_excitation, never a NaN or a crash."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from adaptive.cli import main
from adaptive.consistent_solve import mass_standard_error, mass_undetermined, wrench_unexcited
from adaptive.estimator import estimate_from_log
from adaptive.inertia import InertialParameters
from adaptive.logs import write_log_csv
from adaptive.results import Status
from adaptive.robots import PAPER_MAIN
from adaptive.signals import paper_excitation, paper_noise
from freeflyer_env.dynamics import initial_state, simulate
from freeflyer_env.state import log_from_states

H = 0.05


def _moving_log(
    wrench_override=None, params: InertialParameters = PAPER_MAIN, n: int = 300, seed=None, scale=1.0
):
    """The paper's excitation on ``params`` (robot and wrenches scaled by ``scale``), with the
    logged wrench replaced by ``wrench_override(W)`` (a logger that did not record the commands)."""
    truth = InertialParameters.from_pi(params.pi * scale)
    W = paper_excitation(n, H, params) * scale
    rng = None if seed is None else np.random.default_rng(seed)
    D = None if rng is None else rng.normal(0.0, paper_noise(H).acceleration, (n, 6))
    X = simulate(initial_state(), truth, W, H, D)
    logged = W if wrench_override is None else wrench_override(W)
    if rng is not None:
        logged = logged + scale * rng.normal(0.0, paper_noise(H).wrench, W.shape)
    return log_from_states(X, logged, H)


def _zero(W):
    return np.zeros_like(W)


def _constant(W):
    """One command of the log held throughout (a logger repeating a held value)."""
    return np.tile(W[W.shape[0] // 3], (W.shape[0], 1))


@pytest.mark.parametrize("consistency", [True, "lazy", False])
def test_all_zero_wrench_is_insufficient_excitation_in_every_mode(consistency):
    log = _moving_log(_zero)
    run = estimate_from_log(log, "dqvi4", consistency=consistency, smooth="none")
    assert np.abs(log.poses[-1, :3] - log.poses[0, :3]).max() > 0.01  # the robot moves
    assert run.final.status is Status.INSUFFICIENT_EXCITATION
    assert all(r.status is not Status.CONVERGED for r in run.trace)
    assert all(r.pi is None and r.params is None for r in run.trace)
    assert any("do not determine the mass" in w for r in run.trace for w in r.warnings)


@pytest.mark.parametrize("seed", range(6))
def test_wrench_noise_alone_never_converges(seed):
    """A zero command logged with the paper's wrench noise on a moving robot: no sample of the
    stream is converged (a one-sigma rule let 5 of these 6 seeds through at some samples)."""
    run = estimate_from_log(_moving_log(_zero, seed=seed, n=600), "dqvi4", smooth="none", consistency=False)
    assert all(r.status is not Status.CONVERGED for r in run.trace)
    assert run.final.params is None


def test_mass_standard_error_is_the_result_standard_error():
    run = estimate_from_log(_moving_log(seed=3), "dqvi4", smooth="none")
    r = run.final
    assert r.status is Status.CONVERGED
    se = mass_standard_error(r.rss, r.n_rows, float(r.R[9, 9]), r.noise_inflation)
    assert se == pytest.approx(r.standard_errors[9], rel=1e-12)
    assert not mass_undetermined(float(r.pi[9]), se, 1e-6)


def test_mass_undetermined_rule():
    assert mass_undetermined(0.0, 0.0, 1e-6)  # zero data
    assert mass_undetermined(-1.0, 0.1, 1e-6)  # a negative LS mass
    assert mass_undetermined(0.5, 0.6, 1e-6)  # within one standard error of the margin
    assert not mass_undetermined(5.0, 1e-3, 1e-6)
    assert mass_undetermined(math.nan, 0.1, 1e-6)  # never "determined" on NaN


@pytest.mark.parametrize("override", [None, _zero, _constant], ids=["excited", "zero", "constant"])
def test_the_rule_is_scale_free(override):
    """A 1.25 kg and a 1280 kg robot (the main set scaled by 2⁻² and 2⁸, wrenches and wrench noise
    in proportion: exact in floating point) get the same status at every sample and estimates in
    proportion.  Without consistency and with ε = 0, so that only the rule decides: the SDP
    solver's tolerances and the default margin ε = 1e-6 kg are absolute (by design far below any
    robot's mass, but they tip a fit that sits exactly at the rule's boundary)."""
    scales = (0.25, 256.0)
    runs = {
        s: estimate_from_log(
            _moving_log(override, seed=1, scale=s), "dqvi4", smooth="none", consistency=False, eps=0.0
        )
        for s in scales
    }
    small, large = runs[scales[0]], runs[scales[1]]
    assert [r.status for r in small.trace] == [r.status for r in large.trace]
    for a, b in zip(small.trace, large.trace, strict=True):
        assert (a.pi is None) == (b.pi is None)
        if a.pi is not None:
            np.testing.assert_allclose(b.pi / scales[1], a.pi / scales[0], rtol=1e-9, atol=0.0)
    if override is not _constant:  # (a constant command is refused on the whole log, by the CLI)
        expected = Status.CONVERGED if override is None else Status.INSUFFICIENT_EXCITATION
        assert small.final.status is expected


def test_wrench_unexcited_flags_zero_and_constant_commands():
    W = paper_excitation(50, H, PAPER_MAIN)
    assert wrench_unexcited(W) is None
    assert wrench_unexcited(np.zeros((50, 6))) == "all zero"
    assert wrench_unexcited(np.tile(W[3], (50, 1))) == "constant"
    nan_first = np.vstack([np.full((2, 6), np.nan), np.tile(W[3], (5, 1))])
    assert wrench_unexcited(nan_first) == "constant"  # NaN rows: no command yet
    assert wrench_unexcited(np.full((3, 6), np.nan)) == "all zero"
    one_change = np.tile(W[3], (50, 1))
    one_change[-1, 0] += 1e-9
    assert wrench_unexcited(one_change) is None


def test_excited_fits_still_converge():
    for seed in (None, 0):
        run = estimate_from_log(_moving_log(seed=seed, n=600), "dqvi4", smooth="none")
        assert run.final.status is Status.CONVERGED
        assert run.final.relative_std["mass"] < 1e-2


def _write(path: Path, log) -> Path:
    write_log_csv(path, log.t, log.poses, log.wrenches)
    return path


@pytest.mark.parametrize("override", [_zero, _constant], ids=["zero", "constant"])
@pytest.mark.parametrize("consistency", [[], ["--no-consistency"]], ids=["consistent", "unconstrained"])
def test_cli_unexcited_logs_have_no_estimate_and_no_nan(capsys, tmp_path, override, consistency):
    path = _write(tmp_path / "log.csv", _moving_log(override))
    trace = tmp_path / "trace.csv"
    assert main([str(path), "--json", "--trace", str(trace), *consistency]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "insufficient_excitation"
    assert out["estimate"] is None and out["physically_consistent"] is False
    assert any("commanded wrench columns are" in w for w in out["warnings"])
    with open(trace, newline="") as fh:
        rows = list(csv.reader(fh))[1:]
    assert rows and all(row[-1] != "converged" for row in rows)
    for row in rows:
        assert all(cell == "" for cell in row[1:-1])  # empty cells, never NaN
    # the table: no estimate, one explanation
    assert main([str(path), *consistency]) == 0
    text = capsys.readouterr().out
    assert "estimate: none" in text and "nan" not in text.lower()


def test_the_hot_path_form_of_the_rule_equals_the_reference():
    """ConsistentSolve tests the rule without a square root or a division; the decisions equal
    mass_undetermined's on random, boundary and non-finite values."""
    from adaptive.consistent_solve import MASS_SIGNIFICANCE, _mass_determined

    rng = np.random.default_rng(0)
    eps, c = 1e-6, 1.3
    cases = [(0.0, 0.0, 1.0, 40), (5.0, 0.0, 1.0, 40), (5.0, 1e-3, 0.0, 40), (-1.0, 1.0, 2.0, 40)]
    cases += [
        (math.nan, 1.0, 1.0, 40),
        (5.0, math.inf, 1.0, 40),
        (5.0, 1.0, math.nan, 40),
        (1.0, 1.0, 1.0, 5),
    ]
    for _ in range(2000):
        cases.append(
            (rng.normal(0, 2), abs(rng.normal(0, 1)) ** 3, rng.normal(0, 10), int(rng.integers(11, 500)))
        )
    for m, rss, r99, n_rows in cases:
        se = mass_standard_error(rss, n_rows, r99, c)
        fast = _mass_determined(m - eps, r99, n_rows, rss, (MASS_SIGNIFICANCE * c) ** 2)
        ref = not mass_undetermined(m, se, eps)
        if abs((m - eps) - MASS_SIGNIFICANCE * se) > 1e-9 * max(abs(m), 1e-300):  # (off the boundary)
            assert fast == ref, (m, rss, r99, n_rows)
