"""Smoke and correctness tests of examples/reproduce_paper.py and its package examples/paper
(quick configuration).

The expected numbers are the design reference values and the issue 4 targets of
examples/paper/reference.json (read here with ``json``, independently of the package's loader,
which is checked against it) and independent computations.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from adaptive.inertia import InertialParameters
from adaptive.regressors import fd_regressor
from adaptive.robots import PAPER_MAIN, PAPER_SET_III
from adaptive.signals import paper_noise

pytest.importorskip("matplotlib")

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SCRIPT = EXAMPLES / "reproduce_paper.py"
REFERENCE = json.loads((EXAMPLES / "paper" / "reference.json").read_text(encoding="utf-8"))

#: Design reference values: noise-free FD forward / DQVI (inertia, CoM, mass).
NOISE_FREE_RATIOS = REFERENCE["design"]["ratios_noise_free"]
#: Design reference values: noise-free DQVI4 final errors, main set.
DQVI4_NOISE_FREE_MAIN = REFERENCE["design"]["dqvi4_noise_free_main"]
#: Issue 4 targets: smoothed pose-only estimate, all groups, at 30 s.
POSE_NOISE_TARGETS = REFERENCE["targets"]["pose_noise_max_group_error"]


def _package_module(name: str):
    """``examples/paper/<name>.py`` (the package the script puts on its path)."""
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    return importlib.import_module(f"paper.{name}")


@pytest.fixture(scope="module")
def rp():
    spec = importlib.util.spec_from_file_location("reproduce_paper", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["reproduce_paper"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def quick_run(rp, tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    status = rp.main(["--quick", "--out", str(out)])
    return status, out


def test_quick_run_writes_every_output(quick_run):
    status, out = quick_run
    assert status == 0
    for name in ("fig4_main_noise_free.png", "fig5_main_noisy.png", "table1.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    md = (out / "table1.md").read_text()
    for row in ("| main |", "| (i) |", "| (ii) |", "| (iii) |"):
        assert row in md
    headings = ("Table I", "Absolute final errors", "## Checks against the design reference", "## Reading")
    for heading in headings:
        assert heading in md
    results = json.loads((out / "results.json").read_text())
    assert results["config"] == {"seeds": 2, "duration_s": 30.0, "h": 0.05}
    for s in results["sets"].values():
        for method in ("dqvi", "dqvi4", "fd_forward", "fd_central"):
            errors = np.array(s["noisy_errors"][method])
            assert errors.shape == (2, 3) and np.all(np.isfinite(errors)) and np.all(errors > 0)
        assert s["rejected_steps"] == 0  # body-scaled excitation: |ω| h ≤ 0.1 rad


def test_report_cites_only_the_repository(quick_run):
    """The generated report points at docs/ pages, never at design notes outside the repository."""
    _, out = quick_run
    md = (out / "table1.md").read_text()
    outside = ("ESTIMATOR" + "_SPEC", "ARCHITECTURE", "\u00a7")  # in pieces: this file cites neither
    assert [s for s in outside if s in md] == []
    assert "docs/experiments.md" in md


def test_noise_free_ratios_match_spec(quick_run):
    """Deterministic part of Table I: the noise-free FD-forward/DQVI ratios within 10 %."""
    _, out = quick_run
    results = json.loads((out / "results.json").read_text())
    for name, expected in NOISE_FREE_RATIOS.items():
        got = results["sets"][name]["ratio_fd_forward_over_dqvi"]["noise_free"]
        np.testing.assert_allclose(got, expected, rtol=0.10, err_msg=name)


def test_dqvi4_noise_free_errors_are_fourth_order_small(quick_run):
    """Noise-free DQVI4 on the main set: the design reference errors within 10 %."""
    _, out = quick_run
    results = json.loads((out / "results.json").read_text())
    got = results["sets"]["main"]["noise_free_errors"]["dqvi4"]
    np.testing.assert_allclose(got, DQVI4_NOISE_FREE_MAIN, rtol=0.10)


def test_reference_loader_matches_the_json():
    """The package's typed constants are the JSON's numbers (the script and this test share them)."""
    reference = _package_module("reference")
    design = REFERENCE["design"]
    for name, v in REFERENCE["paper"]["ratios"].items():
        assert reference.PAPER_RATIOS[name] == (None if v is None else tuple(v))
    for name, v in design["ratios_median_q25_q75"].items():
        assert reference.DESIGN_RATIOS[name] == tuple(tuple(x) for x in v)
    for name, v in design["ratios_noise_free"].items():
        assert reference.DESIGN_RATIOS_NOISE_FREE[name] == tuple(v)
    for name, per in design["abs_errors_median"].items():
        assert reference.DESIGN_ABS_ERRORS[name] == {m: tuple(v) for m, v in per.items()}
    for name, key in (
        ("DESIGN_SWEEP_SPANS", "sweep_ratio_spans_noise_free"),
        ("DESIGN_MIDPOINT_SPANS", "midpoint_ratio_spans"),
    ):
        assert getattr(reference, name) == {g: tuple(v) for g, v in design[key].items()}
    assert reference.DESIGN_NOISE_X10_SET_II == tuple(design["noise_x10_set_ii_ratios"])
    assert reference.AGREEMENT_RTOL == design["agreement_rtol"] == 0.10
    assert set(REFERENCE["provenance"]) == {"paper", "design", "targets"}


def test_simulated_noise_has_the_section7_statistics(rp):
    """Wrench noise std 1e-3/√h on every measured W_k (docs/experiments.md#noise-model);
    noise-free logs carry the commanded wrench."""
    h = 0.05
    std = paper_noise(h).wrench
    clean = rp.simulate_log(PAPER_MAIN, None)
    noisy = rp.simulate_log(PAPER_MAIN, 3)
    assert clean.poses.shape == (601, 7) and clean.twists.shape == (601, 6)
    np.testing.assert_array_equal(clean.wrenches[:-1], clean.commanded)
    noise = noisy.wrenches[:-1] - noisy.commanded
    assert abs(noise.std() / std - 1.0) < 0.05  # 3600 samples: SE ≈ 1.2 %
    assert abs(noise.mean()) < 4 * std / math.sqrt(noise.size)
    # process noise: same commanded wrench, slightly different trajectory (not the same one)
    np.testing.assert_array_equal(noisy.commanded, clean.commanded)
    drift = np.abs(noisy.poses[:, :3] - clean.poses[:, :3]).max()
    assert 1e-7 < drift < 1e-2
    # poses are [p_I, q_IB] with unit quaternions
    np.testing.assert_allclose(np.linalg.norm(noisy.poses[:, 3:], axis=1), 1.0, atol=1e-12)


def test_parameter_errors_against_known_perturbation(rp):
    truth = PAPER_MAIN
    delta = np.array([0.01, -0.02, 0.03, 0.1, -0.2, 0.05])
    j6 = truth.pi[:6] * (1.0 + delta)
    m_hat = truth.mass * 1.04
    com_hat = truth.com_B + np.array([0.005, 0.0, -0.01])  # r = (0.05, 0.1, 0.05)
    pi_hat = np.concatenate([j6, m_hat * com_hat, [m_hat]])
    err = rp.parameter_errors(pi_hat, truth)
    np.testing.assert_allclose(err[:6], np.abs(delta), rtol=1e-12)
    np.testing.assert_allclose(err[6:9], [0.1, 0.0, 0.2], atol=1e-12)
    assert err[9] == pytest.approx(0.04, rel=1e-12)
    # r = 0 (set iii): absolute CoM error in metres
    pi3 = PAPER_SET_III.pi.copy()
    pi3[6:9] = PAPER_SET_III.mass * np.array([0.0, 0.003, -0.004])
    np.testing.assert_allclose(rp.parameter_errors(pi3, PAPER_SET_III)[6:9], [0.0, 0.003, 0.004], atol=1e-15)


def test_fd_central_online_estimate_ends_at_the_batch_least_squares(rp):
    """The composed recursive QR + SDP for FD central ends at the LS fit of every central row
    (numpy lstsq), the fit being physically consistent here; earlier samples hold estimates once
    the 30-row minimum is reached."""
    log = rp.simulate_log(PAPER_MAIN, 0, duration_s=10.0)
    trace = rp.online_trace(log, "fd_central")
    rows = fd_regressor(log.twists, log.wrenches[:-1], log.h, "central")
    pi_ls = np.linalg.lstsq(rows.H.reshape(-1, 10), rows.T.reshape(-1), rcond=None)[0]
    assert InertialParameters.from_pi(pi_ls).is_physically_consistent()
    np.testing.assert_allclose(trace.final_pi, pi_ls, rtol=1e-9, atol=1e-12)
    first = int(np.argmax(trace.has_estimate))
    assert first == 6  # rows at nodes 1…5 (30 rows) complete at sample 6
    assert trace.has_estimate[first:].all()


def test_composed_fd_forward_is_the_online_estimator(rp):
    """The composed FD estimator (fd_regressor rows, recursive QR + SDP) with the forward scheme
    gives OnlineEstimator("fd")'s estimate at every sample: the second-order baselines differ from
    the library's FD estimator only in their rows."""
    fd_scheme_trace = _package_module("estimators").fd_scheme_trace
    log = rp.simulate_log(PAPER_MAIN, 0, duration_s=10.0)
    composed = fd_scheme_trace(log, "forward")
    online = rp.online_trace(log, "fd_forward")
    np.testing.assert_array_equal(composed.has_estimate, online.has_estimate)
    scale = np.abs(online.final_pi).max()
    np.testing.assert_allclose(composed.pi, online.pi, rtol=0, atol=1e-10 * scale)
    with pytest.raises(ValueError, match="scheme"):
        fd_scheme_trace(log, "backward")
    with pytest.raises(ValueError, match="method"):
        rp.online_trace(log, "fd_backward")


def test_bad_seed_count_is_a_usage_error(rp):
    with pytest.raises(SystemExit) as exc:
        rp.main(["--seeds", "0", "--out", "/nonexistent/never-written"])
    assert exc.value.code == 2


def test_bad_experiment_input_names_the_argument(rp):
    runs = _package_module("runs")
    with pytest.raises(ValueError, match="seeds"):
        rp.Config(seeds=0)
    with pytest.raises(ValueError, match="h: expected a positive"):
        rp.Config(h=-0.05)
    with pytest.raises(ValueError, match="name: expected one of the parameter sets"):
        runs.run_set("(iv)", rp.Config(seeds=1))
    with pytest.raises(ValueError, match="duration_s"):
        rp.simulate_log(PAPER_MAIN, None, duration_s=0.12)


# ----------------------------------------------------------------------------- beyond the paper

def test_quick_run_has_the_beyond_the_paper_tables(quick_run):
    _, out = quick_run
    md = (out / "table1.md").read_text()
    assert "## Beyond the paper" in md
    for row in (
        '| 1 mm / 0.1° | DQVI4, smooth="auto" |',
        "| 0.1 mm / 0.01° | FD forward, twists from the poses |",
    ):
        assert row in md
    assert "| grasp |" in md and "| release |" in md and "False detections" in md
    beyond = json.loads((out / "results.json").read_text())["beyond_the_paper"]
    pose = beyond["pose_noise"]
    assert set(pose) == set(POSE_NOISE_TARGETS)
    for level, target in POSE_NOISE_TARGETS.items():
        auto = np.array(pose[level]["dqvi4_auto"])
        raw = np.array(pose[level]["dqvi4_none"])
        assert auto.shape == (1, 3) and np.all(np.isfinite(auto))
        assert np.all(auto <= target), (level, auto)
        # raw noisy poses: errors-in-variables shrink the estimate, ≥ 10× worse
        # (docs/smoothing.md#error-model)
        assert np.all(raw >= 10.0 * auto), (level, raw, auto)
        window = pose[level]["window"][0]
        assert window == int(window) and window % 2 == 1 and window > 3
    # the FD baseline fed from the same poses reaches the 1 mm target too
    assert np.all(np.array(pose["1 mm / 0.1°"]["fd_from_poses"]) <= 0.03)
    cd = beyond["change_detection"]
    for kind in ("grasp", "release"):
        (score,) = cd["events"][kind]
        assert score["delay_s"] is not None and 0.0 <= score["delay_s"] <= 0.2
        assert score["time_to_tol_s"] is not None and score["time_to_tol_s"] <= 2.5
        assert score["extra_detections"] == 0
    assert cd["detections_before_first_event"] == 0
    assert cd["false_detections"] == {"1": [0]}
