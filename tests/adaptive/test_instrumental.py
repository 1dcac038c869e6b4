"""Instrumental variables (adaptive.instrumental, OnlineEstimator(instruments=L)) for actuation noise.

With the paper wrench noise on the *applied* wrench (the estimator gets the commanded one), the noise
moves the body and least squares underestimates the inertia of the light set (iii) robot (20 % at
h = 0.01 s); lagged regressor blocks as instruments remove that bias.  On measurement noise (no
bias) IV and LS agree within their errors.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from adaptive.estimator import OnlineEstimator, Status, estimate_from_log
from adaptive.inertia import InertialParameters, group_errors
from adaptive.instrumental import LaggedInstruments
from adaptive.logs import RobotLog
from freeflyer_env.experiments import run_paper_experiment
from freeflyer_env.payload import Payload, grasp, release


def _log(run, h: float) -> RobotLog:
    return RobotLog(
        t=run.t, poses=run.poses, wrenches=np.vstack([run.wrenches, np.zeros((1, 6))]), twists=None, h=h
    )


def test_iv_factors_give_the_instrumental_variable_estimate():
    """Against the batch formulas: π = (ZᵀH)⁻¹ ZᵀT and RᵀR = (ZᵀH)ᵀ (ZᵀZ)⁻¹ (ZᵀH), with Z the
    blocks ``lag`` before (forgetting: weights λ^age on every product)."""
    rng = np.random.default_rng(0)
    lag, lam, n_blocks = 3, 0.99, 40
    Hs = rng.normal(size=(n_blocks, 6, 10))
    Ts = rng.normal(size=(n_blocks, 6))
    iv = LaggedInstruments(10, lam, max_lag=5)
    assert iv.factors() is None
    for H, T in zip(Hs, Ts, strict=True):
        iv.add(H, T, lag)
    w = lam ** np.arange(n_blocks - lag - 1, -1, -1)  # age weights of the blocks with an instrument
    Z, Hh, Th = Hs[:-lag], Hs[lag:], Ts[lag:]
    S_zz = np.einsum("k,kij,kil->jl", w, Z, Z)
    S_zh = np.einsum("k,kij,kil->jl", w, Z, Hh)
    S_zt = np.einsum("k,kij,ki->j", w, Z, Th)
    R, z = iv.factors()
    assert np.allclose(np.tril(R, -1), 0.0)
    np.testing.assert_allclose(np.linalg.solve(R, z), np.linalg.solve(S_zh, S_zt), rtol=1e-9)
    np.testing.assert_allclose(R.T @ R, S_zh.T @ np.linalg.solve(S_zz, S_zh), rtol=1e-9, atol=1e-9)
    assert iv.n_rows == 6 * (n_blocks - lag)
    with pytest.raises(ValueError, match="lag: expected 1 … 5 blocks"):
        iv.add(Hs[0], Ts[0], 6)


@pytest.mark.parametrize("wrench_noise", ["actuation", "measurement"])
def test_instruments_remove_the_actuation_noise_bias_of_a_light_robot(wrench_noise):
    """Set (iii) (6 kg, J ≈ 0.05 kg m²), h = 0.01 s, 30 s, 3 fixed seeds: with actuation noise LS
    underestimates the inertia by ≈ 20 % (measured 20.5 %) and IV is within 1.5 % (measured 0.7 %);
    with measurement noise both are within 1.5 % (measured 1.2 % / 1.1 %).  Every IV estimate
    is consistent and its inertia error is within 4 of its own standard errors."""
    h = 0.01
    ls_err, iv_err = [], []
    for seed in range(3):
        run = run_paper_experiment(seed, 30.0, h=h, robot="paper_iii", wrench_noise=wrench_noise)
        truth = InertialParameters.from_pi(run.params[0])
        log = _log(run, h)
        ls = estimate_from_log(log, "dqvi4").final
        iv = estimate_from_log(log, "dqvi4", instruments=6)
        final = iv.final
        assert final.status is Status.CONVERGED and final.from_data
        assert all(r.pi is None or r.physically_consistent for r in iv.trace)
        ls_err.append(group_errors(ls.params, truth)["inertia"])
        iv_err.append(group_errors(final.params, truth)["inertia"])
        z = np.abs(final.pi[:6] - truth.pi[:6]) / final.standard_errors[:6]
        assert z.max() < 4.0, z
    if wrench_noise == "actuation":
        assert np.median(ls_err) > 0.1, ls_err
    else:
        assert np.median(ls_err) < 0.015, ls_err
    assert np.median(iv_err) < 0.015, iv_err


def test_instruments_with_change_detection_follow_grasp_and_release():
    """Set (iii) with actuation noise, h = 0.02 s, a 40 %-mass grasp at 15 s and its release at
    28 s (recalled fit): the detector (testing the LS fit) finds both as without instruments, and
    the IV fit stays unbiased through the restart and the recall.  Inertia errors at the end of
    each phase, seeds 0 and 1, measured: LS 6–10 %, IV 0.5–2.8 %.  A pickled copy taken after
    the grasp continues bit-identically."""
    h = 0.02
    payload = Payload.box(mass=0.4 * 6.047, size=[0.05, 0.05, 0.05], com_B=[0.06, -0.04, 0.03])
    ends = [round(15.0 / h) - 1, round(28.0 / h) - 1, round(40.0 / h) - 1]
    for seed in (0, 1):
        run = run_paper_experiment(
            seed,
            40.0,
            h=h,
            robot="paper_iii",
            wrench_noise="actuation",
            events=(grasp(15.0, payload), release(28.0)),
        )
        fits = {}
        for inst in (None, 6):
            est = OnlineEstimator("dqvi4", h, detect_changes=True, instruments=inst)
            res = []
            for k in range(len(run.wrenches)):
                res.append(est.update(run.t[k], run.poses[k], run.wrenches[k]))
                if inst is not None and k == ends[0] + 100:
                    copy = pickle.loads(pickle.dumps(est))
            errs = [
                group_errors(
                    InertialParameters.from_pi(res[k].pi), InertialParameters.from_pi(run.params[k])
                )["inertia"]
                for k in ends
            ]
            fits[inst] = (est, res, errs)
        (ls, _, ls_err), (iv, iv_res, iv_err) = fits[None], fits[6]
        assert [c.t_detected for c in iv.changes] == [c.t_detected for c in ls.changes]
        assert len(iv.changes) == 2 and len(iv.recalls) == 1
        assert min(ls_err) > 0.05, ls_err
        assert max(iv_err) < 0.04, iv_err
        assert all(r.pi is None or r.physically_consistent for r in iv_res)
        for k in range(ends[0] + 101, len(run.wrenches)):
            np.testing.assert_array_equal(
                copy.update(run.t[k], run.poses[k], run.wrenches[k]).pi, iv_res[k].pi
            )


def test_instruments_validation_and_pickling():
    for bad in (3, 0, True, 2.5):
        with pytest.raises(ValueError, match="instruments: expected None or a lag"):
            OnlineEstimator("dqvi4", 0.05, instruments=bad)
    h = 0.05
    run = run_paper_experiment(1, 12.0, h=h, robot="paper_iii", wrench_noise="actuation")
    a = OnlineEstimator("dqvi4", h, instruments=6, smooth="none")
    for k in range(120):
        a.update(run.t[k], run.poses[k], run.wrenches[k])
    b = pickle.loads(pickle.dumps(a))
    for k in range(120, 240):
        ra = a.update(run.t[k], run.poses[k], run.wrenches[k])
        rb = b.update(run.t[k], run.poses[k], run.wrenches[k])
        np.testing.assert_array_equal(ra.pi, rb.pi)
    assert ra.status is Status.CONVERGED
    a.reset()
    assert a.n_rows == 0
    # the reset also forgot the IV sums: the same samples again give a fresh estimator's results
    # (to rounding: the SDP's warm start survives a reset)
    fresh = OnlineEstimator("dqvi4", h, instruments=6, smooth="none")
    for k in range(240):
        ra, rf = (e.update(run.t[k], run.poses[k], run.wrenches[k]) for e in (a, fresh))
        assert ra.status is rf.status and ra.from_data == rf.from_data
        if rf.from_data:
            np.testing.assert_allclose(ra.pi, rf.pi, rtol=1e-9, atol=0.0)
    assert ra.status is Status.CONVERGED
