"""The instrumented fit as a test of the least-squares mass and CoM and of the model in force
(docs/docking.md#reference-instruments)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from adaptive.adaptive_control import AdaptiveTrackingAgent, iv_replacement, iv_wald_statistic
from adaptive.control import SE3TrackingController
from adaptive.estimator import OnlineEstimator
from adaptive.inertia import InertialParameters, attach_payload
from adaptive.instrumental import IVFit
from adaptive.results import BETTER_MODEL_LEVEL, EstimateResult, Status
from adaptive.robots import PAPER_MAIN
from adaptive.trajectory import ExcitationManoeuvre

CENTER = np.array([0.1, -0.2, 0.3, 1.0, 0.0, 0.0, 0.0])
TRUTH = attach_payload(
    PAPER_MAIN, InertialParameters.from_com_inertia(4.0, [0.3, 0.1, 0.0], np.eye(3) * 0.02)
)


def test_iv_wald_statistic_is_chi2_4_when_the_hypothesis_is_true():
    rng = np.random.default_rng(7)
    A = rng.standard_normal((4, 4))
    cov = A @ A.T + 0.5 * np.eye(4)
    theta0 = np.array([0.3, -0.1, 0.2, 9.0])
    draws = rng.multivariate_normal(theta0, cov, size=20000)
    w = np.array([iv_wald_statistic(IVFit(d, cov, 50.0, 100), theta0) for d in draws])
    assert w.mean() == pytest.approx(4.0, abs=0.1)  # E χ²₄ = 4, Var = 8
    assert w.var() == pytest.approx(8.0, rel=0.08)
    assert np.mean(w > chi2.ppf(0.99, 4)) == pytest.approx(0.01, abs=0.003)
    d = rng.standard_normal(4)
    assert iv_wald_statistic(IVFit(theta0 + d, cov, 50.0, 100), theta0) == pytest.approx(
        float(d @ np.linalg.solve(cov, d)), rel=1e-10
    )
    assert math.isnan(iv_wald_statistic(IVFit(theta0, -np.eye(4), 50.0, 100), theta0))


class _StubInstruments:
    """Stands in for the agent's ReferenceInstruments: no fit usable by its own precision test,
    ``last_fit`` the given one."""

    mass_se = 0.0

    def __init__(self, fit: IVFit | None) -> None:
        self.last_fit = fit

    def usable_mass_com(self, estimator, inertia6, tol):
        return None


def _agent_after_a_grasp(fit: IVFit | None) -> AdaptiveTrackingAgent:
    est = OnlineEstimator("dqvi4", 0.05, prior=PAPER_MAIN, smooth="none", keep_rows=True)
    agent = AdaptiveTrackingAgent(
        SE3TrackingController(PAPER_MAIN),
        ExcitationManoeuvre(CENTER, 0.0, 8.0, 0.07, 0.03),
        est,
        partial_adoption=True,
        reference_instruments=True,
        better_than_model=BETTER_MODEL_LEVEL,
    )
    agent.act(0.0, CENTER, np.zeros(6))
    agent.notify_change(None, "grasp")
    agent._base_pi = PAPER_MAIN.pi.copy()  # the body before the change, as after a new fit
    agent._iv = _StubInstruments(fit)
    return agent


def _ls_mass_com_precise(mass_scale: float) -> EstimateResult:
    """A least-squares result with the truth's inertia and first moment / mass scaled by
    ``mass_scale`` (a biased fit), mass and first moment precise (se 1e-6), inertia not (se 1e3)."""
    pi = TRUTH.pi.copy()
    pi[6:10] *= mass_scale
    R = np.diag([1e-3] * 6 + [1e6] * 4)
    return EstimateResult(1.0, pi, Status.CONVERGED, 100, 600, 590.0, 0.5, False, True, (), R)


def _iv_at_truth(first_stage_f: float = 50.0, rel_se: float = 0.1) -> IVFit:
    theta = TRUTH.pi[6:10]
    se = np.array([0.02, 0.02, 0.02, rel_se * theta[3]])  # [kg m] ×3, [kg]
    return IVFit(theta.copy(), np.diag(se**2), first_stage_f, 300)


def test_a_strong_instrument_vetoes_a_biased_least_squares_mass_and_replaces_a_rejected_model():
    """With a strong instrument whose fit is not precise enough for adoption on its own: a
    least-squares mass and CoM that it rejects are not adopted; the model in force, which it also
    rejects, is replaced by the instrumented mass and CoM; a consistent least-squares one is
    adopted as before; a weak instrument tests nothing."""
    m_truth = TRUTH.mass
    # biased far below the grasp bound (lighter than the body before the grasp): the instrument is
    # asked all the same, and it rejects the model in force
    agent = _agent_after_a_grasp(_iv_at_truth())
    agent._maybe_swap(_ls_mass_com_precise(0.5))
    assert agent.n_iv_updates == 1 and agent.controller.model_mass_com()[0] == pytest.approx(m_truth)
    # biased heavy, precise, inside the bound: vetoed, the instrumented fit adopted instead
    agent = _agent_after_a_grasp(_iv_at_truth())
    agent._maybe_swap(_ls_mass_com_precise(1.6))
    assert agent.n_iv_updates == 1 and agent.controller.model_mass_com()[0] == pytest.approx(m_truth)
    # consistent with the instrumented fit (2 % off, its se 10 %): the precise LS one is adopted
    agent = _agent_after_a_grasp(_iv_at_truth())
    agent._maybe_swap(_ls_mass_com_precise(1.02))
    assert agent.n_iv_updates == 0 and agent.n_partial_updates == 1
    assert agent.controller.model_mass_com()[0] == pytest.approx(1.02 * m_truth)
    # a weak instrument: neither veto nor adoption, the least-squares path as without instruments
    agent = _agent_after_a_grasp(_iv_at_truth(first_stage_f=5.0))
    agent._maybe_swap(_ls_mass_com_precise(1.6))
    assert agent.n_iv_updates == 0 and agent.controller.model_mass_com()[0] == pytest.approx(1.6 * m_truth)
    # the instrumented fit agrees with the model in force: nothing to adopt from it
    agent = _agent_after_a_grasp(IVFit(PAPER_MAIN.pi[6:10].copy(), np.diag([4e-4] * 3 + [1.0]), 50.0, 300))
    agent._maybe_swap(_ls_mass_com_precise(0.5))
    assert agent.n_model_updates == 0


def test_an_instrumented_model_gives_way_to_least_squares_only_where_an_instrument_can_check():
    """After an instrumented adoption, a precise least-squares mass and CoM are adopted only while a
    strong instrumented fit exists that does not reject them (a fit restarted by a detected change
    has none for its first seconds); a notified change ends this."""
    agent = _agent_after_a_grasp(_iv_at_truth())
    agent._maybe_swap(_ls_mass_com_precise(1.6))  # vetoed; the instrumented fit adopted
    assert agent.n_iv_updates == 1
    agent._iv = _StubInstruments(None)  # e.g. a new fit after a detected change: no fit yet
    agent._maybe_swap(_ls_mass_com_precise(0.7))
    agent._iv = _StubInstruments(_iv_at_truth(first_stage_f=5.0))  # weak
    agent._maybe_swap(_ls_mass_com_precise(0.7))
    assert agent.n_model_updates == 1 and agent.controller.model_mass_com()[0] == pytest.approx(TRUTH.mass)
    agent._iv = _StubInstruments(_iv_at_truth())  # strong, and consistent with this one
    agent._maybe_swap(_ls_mass_com_precise(1.03))
    assert agent.n_model_updates == 2 and agent.controller.model_mass_com()[0] == pytest.approx(
        1.03 * TRUTH.mass
    )
    # a notified change: the least-squares path is open again (here: no instrumented fit yet)
    agent = _agent_after_a_grasp(_iv_at_truth())
    agent._maybe_swap(_ls_mass_com_precise(1.6))
    agent.notify_change(None, "grasp")
    agent._iv = _StubInstruments(None)
    agent._maybe_swap(_ls_mass_com_precise(1.3))
    assert agent.n_model_updates == 2 and agent.controller.model_mass_com()[0] == pytest.approx(
        1.3 * TRUTH.mass
    )


def test_iv_replacement_takes_the_mass_and_the_com_where_each_is_expected_to_improve():
    """The instrumented better-than-the-model test takes the fit's mass, and its CoM ``r = c/m``,
    each only where ``‖θ₀ − θ̂‖² > 2 tr Σ`` (an unbiased comparison of squared errors; the CoM's
    covariance by the delta method): a mass that is clearly wrong does not bring in a CoM known
    only to a metre, and a mass taken alone keeps the model's CoM (not its first moment)."""
    model = np.array([0.5, 0.0, 0.2, 8.0])  # r = (0.0625, 0, 0.025) m
    chi2_4 = chi2.ppf(1.0 - BETTER_MODEL_LEVEL, 4)
    both = IVFit(np.array([0.9, 0.3, 0.2, 10.0]), np.diag([1e-4, 1e-4, 1e-4, 0.04]), 50.0, 300)
    assert iv_replacement(both, model, chi2_4) == pytest.approx(both.pi.tolist())
    vague_com = IVFit(np.array([3.0, -2.0, 1.0, 10.0]), np.diag([9.0, 9.0, 9.0, 0.04]), 50.0, 300)
    assert iv_wald_statistic(vague_com, model) > chi2_4
    np.testing.assert_allclose(iv_replacement(vague_com, model, chi2_4), [*(10.0 * model[:3] / 8.0), 10.0])
    vague_mass = IVFit(np.array([1.8, 0.6, 0.4, 12.0]), np.diag([1e-4, 1e-4, 1e-4, 25.0]), 50.0, 300)
    np.testing.assert_allclose(
        iv_replacement(vague_mass, model, chi2_4), [*(8.0 * vague_mass.pi[:3] / 12.0), 8.0]
    )
    consistent = IVFit(model + np.array([0.01, 0.0, 0.0, 0.1]), np.diag([1e-3, 1e-3, 1e-3, 0.04]), 50.0, 300)
    assert iv_replacement(consistent, model, chi2_4) is None  # not rejected
    # rejected along a correlated direction, yet neither the mass nor the CoM is expected to improve
    cov = np.diag([1.0, 1.0, 1.0, 1.0])
    cov[0, 3] = cov[3, 0] = 0.999
    along = IVFit(model + np.array([1.0, 0.0, 0.0, -1.0]), cov, 50.0, 300)
    assert iv_wald_statistic(along, model) > chi2_4
    assert iv_replacement(along, model, chi2_4) is None
