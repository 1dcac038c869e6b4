"""OnlineEstimator.declare_change: a known change (a gripper's contact switch) restarts the fit at
the right block, with or without change detection, through pose smoothing and its auto decision."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from adaptive.estimator import OnlineEstimator, Status
from adaptive.inertia import InertialParameters, group_errors
from freeflyer_env.experiments import run_paper_experiment
from freeflyer_env.payload import Payload, grasp, release

H = 0.05
PAYLOAD = Payload.box(mass=2.0, size=[0.1, 0.1, 0.1], com_B=[0.3, -0.2, 0.15])


def _max_error(result, pi_true) -> float:
    e = group_errors(InertialParameters.from_pi(result.pi), InertialParameters.from_pi(pi_true))
    return max(e.values())


def _stream(run, declare_at=(), **kwargs):
    """Feed the run; declare each change right after the sample at its time (as a contact switch
    read with that sample would)."""
    est = OnlineEstimator("dqvi4", H, **kwargs)
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(len(run.wrenches)):
            out.append(est.update(run.t[k], run.poses[k], run.wrenches[k]))
            for t_c in declare_at:
                if abs(run.t[k] - t_c) < 1e-9:
                    est.declare_change(t_c)
    return est, out


@pytest.fixture(scope="module")
def grasp_release():
    return run_paper_experiment(0, 30.0, events=(grasp(15.0, PAYLOAD), release(22.0)), h=H)


def test_declared_changes_restart_the_fit_at_the_event(grasp_release):
    """Exact poses, §7 noise, 2 kg grasp at 15 s, release at 22 s, no detector: each declaration
    restarts the fit with the first block whose stencil lies after the event; the 3 DQVI4 blocks
    whose stencils straddle it are not fitted; 1 s after each event the error is below 5 %
    (measured 1.9 % / 0.2 %), at the end 0.3 % (measured 0.08 %)."""
    run = grasp_release
    est, res = _stream(run, declare_at=(15.0, 22.0))
    assert [(c.test, c.t_change) for c in est.changes] == [("declared", 15.0), ("declared", 22.0)]
    assert est.n_dropped == 6
    for t_event in (15.0, 22.0):
        k_change = round(t_event / H)
        # the block of node k − 1 is the first to see the change (poses up to k + 1): the fallback
        assert res[k_change + 1].change is not None and res[k_change + 1].status is Status.WARMING_UP
        k = k_change + round(1.0 / H)
        assert _max_error(res[k], run.params[k]) < 0.05
    assert _max_error(res[-1], run.params[-1]) < 0.003
    assert all(r.pi is None or r.physically_consistent for r in res)


def test_declared_and_detected_changes_agree_and_declaring_keeps_recall(grasp_release):
    run = grasp_release
    _, res_d = _stream(run, detect_changes=True)
    both, res_b = _stream(run, declare_at=(15.0, 22.0), detect_changes=True)
    assert [c.test for c in both.changes] == ["declared", "declared"]  # the detector adds none
    assert len(both.recalls) == 1  # the release returns to the stored pre-grasp fit
    assert _max_error(res_b[-1], run.params[-1]) < 2 * _max_error(res_d[-1], run.params[-1]) + 1e-3


def test_declared_changes_through_noisy_poses_and_the_auto_decision():
    """1 mm / 0.1° pose noise (smooth="auto"), detector on: declared at the events, the fit ends
    within 3 % (measured 1.3 %).  A grasp at 5 s is declared before smooth="auto" decides (10 s):
    the declaration survives the decision's replay."""
    att = math.radians(0.1)
    run = run_paper_experiment(
        0, 30.0, events=(grasp(15.0, PAYLOAD), release(22.0)), position_noise_std=1e-3, attitude_noise_std=att
    )
    est, res = _stream(run, declare_at=(15.0, 22.0), detect_changes=True)
    assert [c.test for c in est.changes][:2] == ["declared", "declared"]
    assert _max_error(res[-1], run.params[-1]) < 0.03
    early = run_paper_experiment(
        1, 30.0, events=(grasp(5.0, PAYLOAD),), position_noise_std=1e-3, attitude_noise_std=att
    )
    est, res = _stream(early, declare_at=(5.0,))
    assert est.smoothing_window is not None  # decided after the declaration, with a replay
    assert [(c.test, c.t_change) for c in est.changes] == [("declared", 5.0)]
    assert _max_error(res[-1], early.params[-1]) < 0.03


def test_declare_change_validation():
    est = OnlineEstimator("dqvi4", H)
    with pytest.raises(ValueError, match="declare_change: no sample yet"):
        est.declare_change()
    est.update(0.0, np.array([0, 0, 0, 1.0, 0, 0, 0]), np.zeros(6))
    with pytest.raises(ValueError, match="t_change: expected a finite time"):
        est.declare_change(float("nan"))
    est.declare_change()
    est.reset()
    assert est.n_pending_declared == 0
