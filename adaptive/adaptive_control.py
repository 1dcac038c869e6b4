"""Closing the loop: online estimator → model-based tracking controller.

:class:`AdaptiveTrackingAgent` runs, once per control step, the reference trajectory, the
:class:`~adaptive.control.SE3TrackingController` and (optionally) an
:class:`~adaptive.estimator.OnlineEstimator`:

1. ``ref = trajectory(t)``; ``W = controller.compute(pose, twist, ref)`` with the current model;
2. the estimator gets the sample ``(t, pose, W)`` (plus the measured twist for the FD method): the
   **commanded** wrench, held over ``[t, t + h)``, and the **measured** pose, exactly what a robot
   knows (never the simulator's true wrench, parameters or events);
3. if the new estimate is *good* (status ``converged``, fitted to this step's data, physically
   consistent, the equilibrated information matrix at least ``min_excitation_rcond`` away from
   singular, relative standard errors ≤ 5 % and, optionally, a small fit residual), it becomes
   the controller's model from the next step on (certainty equivalence); if only its mass and CoM
   are that precise (noisy poses: the inertia is the hard part), the controller takes those
   (``partial_adoption``: after a change, a heavier estimate is the body before the change plus
   the payload as a point mass, :func:`added_body_pi`; otherwise the inertia about the CoM it had,
   :func:`shifted_inertia_pi`); otherwise it keeps the model it has.

With ``consistency="lazy"`` (the docking agents' choice) the estimator's updates are the
least-squares fits and the agent reads the consistent estimate (the SDP) only for a full adoption
(docs/docking.md#adoption).

Without an estimator the agent is a fixed-model controller (the *nominal* or, with the true
parameters swapped in by the caller, the *oracle* of the docking benchmark).

Parameter changes (a grasp) are the estimator's business (unless the caller knows them, e.g. from a
gripper's contact switch: :meth:`AdaptiveTrackingAgent.notify_change`):
:func:`make_estimator` builds the estimator with its change detection (``detect_changes=True``);
``detect_changes=False`` is the explicit alternative of forgetting (λ = 0.8) plus the agent's
fit-residual gate, which keeps fits spanning the change out of the controller (see
:class:`AdaptiveTrackingAgent`); it says which it built.

With noisy poses the estimator's default ``smooth="auto"`` returns the prior (status
``warming_up``, ``from_data`` false) for its first 10 s while it decides on a smoothing window:
the agent adopts no estimate then, i.e. it flies on its initial (nominal) model.

The docking task's reference (``plan_docking_trajectory``) lives with the task, in
:mod:`freeflyer_env.docking_plan`; the trajectory pieces it uses are in :mod:`adaptive.trajectory`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from adaptive.control import SE3TrackingController
from adaptive.estimator import EstimateResult, OnlineEstimator, Status
from adaptive.inertia import InertialParameters, is_pd_pseudo_inertia
from adaptive.instrumental import WEAK_INSTRUMENT_F, IVFit, ReferenceInstruments
from adaptive.results import better_model_threshold, residual_reduction
from adaptive.trajectory import ExcitationManoeuvre, ReferenceState, SequencedTrajectory, Trajectory

FloatArray = NDArray[np.float64]

# ExcitationManoeuvre, SequencedTrajectory: re-exported from adaptive.trajectory (their home).
__all__ = [
    "INERTIA_TEST_CHI2",
    "REEVALUATE_EVERY",
    "AdaptiveTrackingAgent",
    "EstimatorChoice",
    "ExcitationManoeuvre",
    "SequencedTrajectory",
    "added_body_pi",
    "inertia_mahalanobis2",
    "make_estimator",
    "point_mass_inertia6",
    "shifted_inertia_pi",
]


# ============================================================================ partial adoption
def point_mass_inertia6(first_moment: Sequence[float], mass: float) -> tuple[float, ...]:
    """``[Jxx, Jyy, Jzz, Jxy, Jxz, Jyz]`` about B of a point mass ``mass`` [kg] with first moment
    ``c = m r`` [kg m]: ``m (|r|² I − r rᵀ) = (|c|² I − c cᵀ)/m`` (the parallel-axis term)."""
    cx, cy, cz = first_moment
    k = 1.0 / mass
    return (
        k * (cy * cy + cz * cz),
        k * (cx * cx + cz * cz),
        k * (cx * cx + cy * cy),
        -k * cx * cy,
        -k * cx * cz,
        -k * cy * cz,
    )


def shifted_inertia_pi(model_pi: ArrayLike, mass: float, first_moment: Sequence[float]) -> FloatArray:
    """π with the given mass and first moment and the inertia about the CoM of ``model_pi``:
    ``J_B = J_C + m̂ (|r̂|² I − r̂ r̂ᵀ)``, ``J_C = J_B,model − m (|r|² I − r rᵀ)`` (parallel axes).
    Physically consistent whenever ``model_pi`` is and ``mass > 0``."""
    model = np.asarray(model_pi, dtype=float).tolist()
    old = point_mass_inertia6(model[6:9], model[9])
    new = point_mass_inertia6(first_moment, mass)
    J = [j - a + b for j, a, b in zip(model[:6], old, new, strict=True)]
    return np.array([*J, *first_moment, mass])


def added_body_pi(base_pi: ArrayLike, mass: float, first_moment: Sequence[float]) -> FloatArray:
    """π of ``base_pi`` with a rigidly attached point mass that brings the total to ``mass`` and
    ``first_moment``: the added body's mass ``Δm = m̂ − m`` (> 0) at ``r_p = Δc/Δm``, whose
    inertia about B is ``Δm (|r_p|² I − r_p r_pᵀ)``.  The smallest inertia any added body with
    that mass and CoM can have (its own inertia about its CoM is ⪰ 0 and unknown); physically
    consistent whenever ``base_pi`` is (a sum of two consistent bodies)."""
    base = np.asarray(base_pi, dtype=float).tolist()
    dm = mass - base[9]
    if not dm > 0.0:
        raise ValueError(f"mass: expected more than the base body's {base[9]!r} kg, got {mass!r}")
    dc = [c - b for c, b in zip(first_moment, base[6:9], strict=True)]
    added = point_mass_inertia6(dc, dm)
    return np.array([*(j + a for j, a in zip(base[:6], added, strict=True)), *first_moment, mass])


#: With ``min_change_std``, the gate is evaluated again after at most this many skipped samples (as
#: the estimator re-tests its excitation: ``adaptive.consistent_solve.RCOND_REPORT_EVERY``), so that
#: a precision that improves without the estimate moving is still seen within a second at 20 Hz.
REEVALUATE_EVERY = 20
#: One-sided normal quantile of 1 − 1e-3: the added mass of partial adoption must exceed this many
#: of its standard errors (the level of the agent's other tests).
ADDED_MASS_Z = 3.0902
#: χ²₆ quantile of 1 − 1e-3: the inertia test's level (a false rejection once in 1000 tests).
INERTIA_TEST_CHI2 = 22.4577


def inertia_mahalanobis2(result: EstimateResult, inertia6: Sequence[float]) -> float:
    """``δᵀ C⁻¹ δ`` with ``δ = Ĵ₆ − inertia6``: how far (in its own standard errors) the fit's
    inertia about B ``Ĵ₆ = π̂[:6]`` is from a model's ``[Jxx, Jyy, Jzz, Jxy, Jxz, Jyz]``.  ``C`` is
    the 6×6 inertia block of the fit's covariance ``(c σ̂)² R⁻¹R⁻ᵀ`` (as
    :attr:`~adaptive.results.EstimateResult.standard_errors`).  Under the model and Gaussian
    errors it is χ²₆-distributed; NaN without a fit from data."""
    R, pi = result.R, result.pi
    if R is None or pi is None or result.n_rows <= 10:
        return math.nan
    R_inv, info = lapack.dtrtri(R, lower=0)
    if info != 0:
        return math.nan
    scale = result.noise_inflation**2 * result.rss / (result.n_rows - 10)
    C = scale * (R_inv[:6] @ R_inv[:6].T)
    delta = pi[:6] - np.asarray(inertia6, dtype=float)
    try:
        L = np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        return math.nan
    y = np.linalg.solve(L, delta)
    return float(y @ y)


def iv_wald_statistic(fit: IVFit, theta4: Sequence[float]) -> float:
    """Wald statistic ``(θ̂ − θ₀)ᵀ Σ̂⁻¹ (θ̂ − θ₀)`` of an IV fit of ``θ = [m c, m]`` (``fit.pi`` (4,),
    sandwich covariance ``fit.cov``) against ``theta4`` = θ₀ (e.g. the model in force's first
    moment [kg m] and mass [kg]): χ²₄ when θ₀ is the truth.  NaN if Σ̂ is not positive definite."""
    d = np.asarray(fit.pi, dtype=float) - np.asarray(theta4, dtype=float)
    try:
        L = np.linalg.cholesky(np.asarray(fit.cov, dtype=float))
    except np.linalg.LinAlgError:
        return math.nan
    z = np.linalg.solve(L, d)
    return float(z @ z)


def iv_replacement(fit: IVFit, theta4: Sequence[float], chi2_level: float) -> list[float] | None:
    """The instrumented better-than-the-model test: None unless the IV fit rejects the model's
    ``theta4 = [m c, m]`` (:func:`iv_wald_statistic` above ``chi2_level``); then ``[m c, m]`` (4
    floats) with the mass and the CoM ``r = c/m`` each taken from the fit where it is expected to
    be the better guess, and the model's otherwise (None when neither is).  For an unbiased ``θ̂``
    with covariance ``Σ``, ``‖θ₀ − θ̂‖² − tr Σ`` estimates ``‖θ₀ − θ‖²`` without bias, so ``θ̂`` is
    the better guess where ``‖θ₀ − θ̂‖² > 2 tr Σ``; for ``r̂ = ĉ/m̂``, ``Σ_r = J Σ Jᵀ`` with
    ``J = [I/m̂, −r̂/m̂]``.  Mass and CoM, not mass and first moment: a first moment taken with the
    other mass would move the CoM."""
    if not iv_wald_statistic(fit, theta4) > chi2_level:
        return None
    est, model = np.asarray(fit.pi, dtype=float), np.asarray(theta4, dtype=float)
    cov = np.asarray(fit.cov, dtype=float)
    m_fit, m_model = float(est[3]), float(model[3])
    r_fit, r_model = est[:3] / m_fit, model[:3] / m_model
    J = np.hstack([np.eye(3) / m_fit, -r_fit[:, None] / m_fit])
    use_r = float((r_model - r_fit) @ (r_model - r_fit)) > 2.0 * float(np.trace(J @ cov @ J.T))
    use_m = (m_model - m_fit) ** 2 > 2.0 * cov[3, 3]
    if not (use_r or use_m):
        return None
    m = m_fit if use_m else m_model
    return [*(m * (r_fit if use_r else r_model)).tolist(), m]


def strong_iv_fit(fit: IVFit | None) -> IVFit | None:
    """``fit`` when its instrument is strong (first-stage F ≥ :data:`WEAK_INSTRUMENT_F`) and its
    mass positive, else None: a weak instrument tests nothing."""
    if fit is None or not (fit.first_stage_f >= WEAK_INSTRUMENT_F and fit.pi[3] > 0.0):
        return None
    return fit


def _mass_se(result: EstimateResult) -> float:
    """The standard error [kg] of the fit's mass (0 without standard errors)."""
    se = result.standard_errors
    return 0.0 if se is None else float(se[9])


def _number_or_none(value: object, name: str, *, positive: bool, allow_none: bool = True) -> float | None:
    """``value`` as a finite float (> 0 if ``positive``, else >= 0), or None when allowed."""
    if value is None and allow_none:
        return None
    x = float(value)  # type: ignore[arg-type]
    if not ((x > 0.0 if positive else x >= 0.0) and math.isfinite(x)):
        form = "a positive number" if positive else "a finite value >= 0"
        raise ValueError(f"{name}: expected {form}{' or None' if allow_none else ''}, got {value!r}")
    return x


def _flag(value: object, name: str, *, allow_none: bool = False) -> bool | None:
    """``value`` if it is a bool (or None when allowed); ValueError naming ``name`` otherwise."""
    if (value is None and allow_none) or isinstance(value, (bool, np.bool_)):
        return None if value is None else bool(value)
    raise ValueError(f"{name}: expected True, False{' or None' if allow_none else ''}, got {value!r}")


# ============================================================================ the agent
class AdaptiveTrackingAgent:
    """Estimator → controller, once per control step (see the module docstring).

    Arguments:
        controller: the tracking controller; its model is the agent's current belief (the initial
            model is the prior, e.g. the robot without payload).
        trajectory: ``t -> ReferenceState`` (e.g. a
            :class:`~adaptive.trajectory.MinimumJerkTrajectory` or a
            :class:`~adaptive.trajectory.SequencedTrajectory`).
        estimator: an :class:`OnlineEstimator` (``None``: fixed model, no adaptation).
        min_excitation_rcond: extra acceptance test of an estimate, on the estimator's
            ``excitation_rcond`` (0 … 1, default 1e-4): estimates from nearly rank-deficient data
            are not swapped into the controller.
        min_relative_change: the model is replaced only if π changed by more than this (relative,
            2-norm; default 1e-4: far below what matters for tracking, and it saves rebuilding the
            model at every step once the estimate is steady).
        max_residual_rms: optional fit-quality test: accept only fits whose RMS regressor residual
            ``sqrt(rss / n_eff)`` (wrench units; ``n_eff`` = rows in the fit, or ``6/(1 − λ)``
            with forgetting λ) is at most this.  A fit across a parameter change (rows of the old
            and the new body, or rows straddling the grasp's momentum jump) has a large residual
            while exact data fit to ~1e-9: the test keeps such fits out of the controller while
            forgetting flushes the old rows.  ``None`` (default) disables it; it must sit above
            the residual level of the data (noise), so it suits the noise-free simulator.  It
            never resets or alters the estimator (it is not change detection).
        max_relative_std: precision test (default 0.05): accept only fits whose relative standard
            errors (:attr:`~adaptive.estimator.EstimateResult.relative_std`) of the inertia and of
            the mass are at most this, and of the first moment ``‖se(m r)‖/m`` at most this many
            metres.  Exact data pass it trivially; with noisy poses and no smoothing the raw DQVI
            fits are far off (docs/smoothing.md#error-model) and, without this test, the
            controller would adopt them; with it the agent stays on its prior, i.e. flies as the
            nominal controller.  Evaluated only for a would-be swap.  ``None`` disables it.
        partial_adoption: when the whole estimate fails the precision test but its mass and first
            moment pass it (``mass`` and ``com_m`` of ``relative_std`` at most ``max_relative_std``),
            adopt the estimate's mass ``m̂`` and CoM ``r̂ = (m r)^/m̂``: after a change (detected or
            declared) with ``m̂`` above the mass of the model in force at the change, that body
            plus the payload as a point mass (:func:`added_body_pi`); otherwise with the current
            model's inertia about its CoM ``J_C``: ``J_B = J_C + m̂ (|r̂|² I − r̂ r̂ᵀ)``
            (:func:`shifted_inertia_pi`).  Both are physically consistent whenever the current
            model is and ``m̂ > 0`` (checked before the swap).  Estimates that
            pass the test in full are adopted in full as before.  With noisy poses a docking
            motion determines mass and CoM well but the inertia poorly (its angular accelerations
            are small against the pose noise differentiated twice).  ``None`` (default): on for a
            DQVI4 estimator with change detection, off otherwise; ``True`` / ``False`` force it
            (no effect without ``max_relative_std``).  Why that narrow: FD fits on noisy measured
            twists are biased (errors in variables) with small standard errors, so adopting their
            mass and CoM misleads the controller; with forgetting instead of change detection a
            fit sliding from the old to the new body has small mass errors that hide its bias.
            Change detection holds suspect blocks out of the fit, so its fits do not span a grasp
            (``benchmarks/bench_docking.py --noise`` measures the effect).
        partial_max_relative_std: the precision test of partial adoption (default 0.05; the
            smaller of it and ``max_relative_std`` applies to ``mass`` and ``com_m``).  The
            standard errors do not show the bias of fits on noisy poses, so a smaller value trades
            later adoption for fewer biased adoptions.
        adopt_rejected_inertia: with partial adoption, adopt the fit's inertia (in full) when
            the composed one is rejected by the data (:func:`inertia_mahalanobis2` above
            :data:`INERTIA_TEST_CHI2`).  Default False: the fit's standard errors do not show the
            bias of fits on noisy poses (docs/docking.md#adoption).
        better_than_model: with partial adoption, also adopt the composed mass-and-CoM model when
            the precision test fails but the data prefer it to the model in force at this level α
            (:func:`~adaptive.results.residual_reduction` above ``χ²₁₀(1 − α)``: a false switch at
            most once in 1/α tests; docs/docking.md#better-than-the-model-in-force).  Default None:
            off (the precision test alone decides).
        reference_instruments: with partial adoption, after a change, fit the mass and first
            moment also by instrumental variables with the reference trajectory's rows as the
            instrument (:class:`~adaptive.instrumental.ReferenceInstruments`: free of the
            closed-loop errors-in-variables bias of least squares on noisy poses), and adopt
            them (composed as in partial adoption) when the instrument is strong (first-stage F ≥
            :data:`~adaptive.instrumental.WEAK_INSTRUMENT_F`) and their sandwich standard errors
            pass the partial precision test; re-fitted every :data:`REEVALUATE_EVERY` samples.
            A strong instrumented fit also vetoes a least-squares mass and CoM that it rejects and
            replaces a model in force that it rejects (:func:`iv_wald_statistic` above χ²₄(1 − α),
            α = ``better_than_model``; docs/docking.md#the-instrument-as-a-test).
            Needs ``OnlineEstimator(keep_rows=True)``.  Default False.
        min_change_std: skip the gate while the estimate is within this many standard errors
            (per entry of π) of the one last evaluated, for at most :data:`REEVALUATE_EVERY`
            samples (default 0.3: a swap smaller than a third of the estimate's own standard error
            cannot be told from its noise; None: evaluate every sample).
        adaptation: a label of how the agent handles parameter changes, for reports (default
            ``"none"`` without an estimator, else ``"estimator"``; e.g.
            :attr:`EstimatorChoice.description`).
    """

    def __init__(
        self,
        controller: SE3TrackingController,
        trajectory: Trajectory,
        estimator: OnlineEstimator | None = None,
        *,
        min_excitation_rcond: float = 1e-4,
        min_relative_change: float = 1e-4,
        max_residual_rms: float | None = None,
        max_relative_std: float | None = 0.05,
        partial_adoption: bool | None = None,
        partial_max_relative_std: float = 0.05,
        adopt_rejected_inertia: bool = False,
        min_change_std: float | None = 0.3,
        adaptation: str | None = None,
        better_than_model: float | None = None,
        reference_instruments: bool = False,
    ) -> None:
        if not isinstance(controller, SE3TrackingController):
            raise ValueError(
                f"controller: expected an SE3TrackingController, got {type(controller).__name__}"
            )
        if not callable(trajectory):
            raise ValueError("trajectory: expected a callable t -> ReferenceState")
        if estimator is not None and not isinstance(estimator, OnlineEstimator):
            raise ValueError(
                f"estimator: expected an OnlineEstimator or None, got {type(estimator).__name__}"
            )
        rc = float(min_excitation_rcond)
        if not (0.0 <= rc < 1.0):
            raise ValueError(
                f"min_excitation_rcond: expected a value in [0, 1), got {min_excitation_rcond!r}"
            )
        change: float = _number_or_none(  # type: ignore[assignment]
            min_relative_change, "min_relative_change", positive=False, allow_none=False
        )
        self.controller = controller
        self.trajectory = trajectory
        self.estimator = estimator
        if adaptation is not None and not isinstance(adaptation, str):
            raise ValueError(f"adaptation: expected a string or None, got {adaptation!r}")
        self.adaptation = adaptation or ("none" if estimator is None else "estimator")
        self.min_excitation_rcond = rc
        self.min_relative_change = change
        self.max_residual_rms = _number_or_none(max_residual_rms, "max_residual_rms", positive=True)
        self.max_relative_std = _number_or_none(max_relative_std, "max_relative_std", positive=True)
        if _flag(partial_adoption, "partial_adoption", allow_none=True) is None:
            partial_adoption = (
                estimator is not None and estimator.method == "dqvi4" and bool(estimator.detect_changes)
            )
        self.partial_adoption = bool(partial_adoption) and estimator is not None
        self._partial_ok = self.partial_adoption and self.max_relative_std is not None
        self.partial_max_relative_std: float = _number_or_none(  # type: ignore[assignment]
            partial_max_relative_std, "partial_max_relative_std", positive=True, allow_none=False
        )
        self.adopt_rejected_inertia = bool(_flag(adopt_rejected_inertia, "adopt_rejected_inertia"))
        if better_than_model is not None and not 0.0 < float(better_than_model) < 1.0:
            raise ValueError(
                f"better_than_model: expected a level in (0, 1) or None, got {better_than_model!r}"
            )
        self.better_than_model = None if better_than_model is None else float(better_than_model)
        self._better_chi2 = (
            math.inf if better_than_model is None else better_model_threshold(better_than_model)
        )
        self.n_better_updates = 0
        level = better_than_model
        self._iv_chi2 = math.inf if level is None else better_model_threshold(level, n_params=4)
        if reference_instruments and not (estimator is not None and estimator.keep_rows):
            raise ValueError("reference_instruments: needs an estimator with keep_rows=True")
        self._iv = ReferenceInstruments(estimator.h, REEVALUATE_EVERY) if reference_instruments else None
        self.n_iv_updates = 0
        self._model_from_iv = False  # the model in force came from an instrumented fit
        self.min_change_std = _number_or_none(min_change_std, "min_change_std", positive=False)
        self._evaluated: tuple[list[float], list[float]] | None = None
        self._n_skipped = 0
        # Without forgetting a fit's information only grows, so once it passes the precision test
        # in full it is treated as precise until the fit restarts (a change, a recall: its row
        # count falls), as the estimator treats its excitation test (docs/estimation.md).
        self._sticky = estimator is not None and estimator.forgetting == 1.0
        self._precise_fit = False
        self._n_rows = 0
        self._mass_bounds = (0.0, math.inf)  # (see notify_change)
        lam = 1.0 if estimator is None else estimator.forgetting
        self._rows_memory = math.inf if lam == 1.0 else 6.0 / (1.0 - lam)
        self._needs_twist = estimator is not None and estimator.method == "fd"
        self._set_model_pi(controller.model_pi)
        self._base_pi: FloatArray | None = None
        self.n_model_updates = 0
        self.n_partial_updates = 0
        self.last_reference: ReferenceState | None = None
        self.last_estimate: EstimateResult | None = None

    @property
    def adaptive(self) -> bool:
        return self.estimator is not None

    def act(self, t: float, pose_I: ArrayLike, twist_B: ArrayLike) -> FloatArray:
        """Body wrench ``[τ about B; F]`` (6,) [Nm, N] to hold over ``[t, t + h)`` for the measured
        pose ``[p_I, q_IB]`` (7,) and body twist ``[ω; v]`` (6,) at time ``t`` [s]."""
        ref = self.trajectory(t)
        wrench = self.controller.compute(pose_I, twist_B, ref)
        self.last_reference = ref
        if self.estimator is not None:
            result = self.estimator.update(t, pose_I, wrench, twist_B if self._needs_twist else None)
            self.last_estimate = result
            if result.change is not None or result.n_rows < self._n_rows:  # a new fit
                self._base_pi = self._model_pi  # the body before the change: partial adoption's base
                self._precise_fit = False
                if self._iv is not None:
                    self._iv.restart(t if result.change is None else result.change.t_change)
            if self._iv is not None:
                self._iv.record(t, ref.twist_B.tolist(), ref.twist_dot_B.tolist())
            self._n_rows = result.n_rows
            if self._acceptable(result) and not self._unchanged(result):
                self._maybe_swap(result)
        return wrench

    def _acceptable(self, result: EstimateResult) -> bool:
        """The cheap part of :meth:`is_good` (the consistency test is done before a swap only)."""
        if not (
            result.status is Status.CONVERGED
            and result.from_data
            and result.pi is not None
            and result.excitation_rcond >= self.min_excitation_rcond
        ):
            return False
        return self.max_residual_rms is None or self.residual_rms(result) <= self.max_residual_rms

    def residual_rms(self, result: EstimateResult) -> float:
        """RMS regressor residual of a fit, ``sqrt(rss / n_eff)`` (see ``max_residual_rms``)."""
        n_eff = min(float(result.n_rows), self._rows_memory)
        return math.sqrt(result.rss / n_eff) if n_eff > 0 else math.inf

    def is_good(self, result: EstimateResult) -> bool:
        """The acceptance test of an estimate (see the class docstring)."""
        return self._acceptable(result) and result.physically_consistent and self._precise(result)

    def identified(self) -> bool:
        """True when the latest estimate passes the acceptance tests in full (all ten parameters
        within ``max_relative_std``): the body is known well enough for tracking and an
        identification manoeuvre may stop.  False without an estimator or estimate."""
        r = self.last_estimate
        return r is not None and self._acceptable(r) and self._precise(r)

    def _precise(self, result: EstimateResult) -> bool:
        return self._precision(result)[0]

    def _precision(self, result: EstimateResult) -> tuple[bool, bool]:
        """(whole estimate precise under ``max_relative_std``, mass and first moment precise under
        ``min(max_relative_std, partial_max_relative_std)``)."""
        tol = self.max_relative_std
        if tol is None:
            return True, True
        rel = result.relative_std
        if rel is None:
            return False, False
        mass_com = max(rel["mass"], rel["com_m"])
        full = mass_com <= tol and rel["inertia"] <= tol
        return full, mass_com <= min(tol, self.partial_max_relative_std)

    def mass_com_model(self, pi: ArrayLike) -> InertialParameters:
        """The model partial adoption builds from an estimate's mass and first moment (see
        ``partial_adoption``), as :class:`InertialParameters`."""
        pi = np.asarray(pi, dtype=float)
        mass = float(pi[9])
        if not (mass > 0.0 and math.isfinite(mass)):
            raise ValueError(f"pi: expected a positive mass pi[9], got {mass!r}")
        return InertialParameters.from_pi(self._composed_pi(pi.tolist()))

    def _composed_pi(self, pi: list[float], mass_se: float = 0.0) -> FloatArray:
        """π of partial adoption from the estimate's mass ``m̂`` and first moment ``ĉ`` (``pi``, 10
        floats, ``m̂ > 0``; ``mass_se`` the standard error of ``m̂`` [kg]): :func:`added_body_pi`
        on the body before the last change when the added mass ``Δm = m̂ − m_base`` is
        significantly positive (``Δm > z · mass_se``, :data:`ADDED_MASS_Z`: then ``r_p = Δc/Δm``
        is known to about 1/z; a Δm within its noise would put the point mass metres away), else
        :func:`shifted_inertia_pi` of the current model (docs/docking.md#adoption)."""
        base = self._base_pi
        if base is not None and pi[9] - float(base[9]) > max(0.0, ADDED_MASS_Z * mass_se):
            return added_body_pi(base, pi[9], pi[6:9])
        return shifted_inertia_pi(self._model_pi, pi[9], pi[6:9])

    def _consistent_pi(self, result: EstimateResult) -> FloatArray | None:
        """The physically consistent π to adopt in full: the result's (``consistency`` "always",
        or an LS fit that passed the Cholesky test), else the estimator's lazy consistent estimate
        (the SDP, solved only now that the gate asks for it; None if it fails)."""
        pi = result.pi
        assert pi is not None and self.estimator is not None
        mode = self.estimator.consistency
        if mode == "always" or (mode == "lazy" and result.ls_consistent):
            return pi
        if mode != "lazy":
            return pi if is_pd_pseudo_inertia(pi.tolist()) else None
        out = self.estimator.consistent_estimate(self._model_pi)
        return out.pi if out.from_data and out.pi is not None else None

    def _close_to_model(self, pi: FloatArray) -> bool:
        d = pi - self._model_pi
        return float(d @ d) <= self._close_tol2

    def _unchanged(self, result: EstimateResult) -> bool:
        """True if the estimate is within ``min_change_std`` standard errors (per entry of π) of
        the one last evaluated for a swap, which was at most ``REEVALUATE_EVERY`` samples ago:
        then the gate's answer cannot have changed meaningfully and is not evaluated again."""
        ref = self._evaluated
        if ref is None or self._n_skipped >= REEVALUATE_EVERY:
            return False
        pi_ref, tol = ref
        assert result.pi is not None
        for x, x0, d in zip(result.pi.tolist(), pi_ref, tol, strict=True):
            if abs(x - x0) > d:
                return False
        self._n_skipped += 1
        return True

    def _remember_evaluated(self, result: EstimateResult) -> None:
        """The reference of :meth:`_unchanged`: this estimate and ``min_change_std`` times its
        standard errors (none without them or with ``min_change_std`` None)."""
        self._n_skipped = 0
        se = result.standard_errors if self.min_change_std is not None else None
        if se is None or result.pi is None:
            self._evaluated = None
        else:
            self._evaluated = (result.pi.tolist(), (self.min_change_std * se).tolist())

    def _maybe_swap(self, result: EstimateResult) -> None:
        pi = result.pi
        assert pi is not None
        # Cheap test first: an estimate equal to the model (to min_relative_change) has nothing to
        # adopt.  Every evaluation, also one that ends here, restarts the skip count of _unchanged.
        self._remember_evaluated(result)
        lo, hi = self._mass_bounds
        if self._close_to_model(pi):
            return
        ls_in = lo < pi[9] < hi  # outside notify_change's bounds: no least-squares candidate, but
        if not ls_in:  # the instrumented fit is asked regardless
            if self._iv is None:
                return
            full, mass_com = False, False
        elif self._precise_fit:  # sticky: see _sticky
            full, mass_com = True, True
        else:
            full, mass_com = self._precision(result)
            self._precise_fit = full and self._sticky
        partial = not full and mass_com and self._partial_ok and pi[9] > 0.0
        better = via_iv = False
        candidate = iv = fit = None
        if not full and self._iv is not None and self.estimator is not None:
            tol = min(self.max_relative_std or math.inf, self.partial_max_relative_std)
            iv = self._iv.usable_mass_com(self.estimator, self._model_pi[:6], tol)
            fit = strong_iv_fit(self._iv.last_fit)
        # a strong instrumented fit that rejects the least-squares mass and CoM shows them biased;
        # an instrumented model in force gives way to least squares only where an instrument can check
        ls_ok = ls_in and (fit is not None or not self._model_from_iv)
        ls_ok = ls_ok and not (fit is not None and iv_wald_statistic(fit, pi[6:10]) > self._iv_chi2)
        if iv is not None and lo < iv[0] < hi:
            candidate = self._composed_pi([0.0] * 6 + [*iv[1:], iv[0]], self._iv.mass_se)
            partial = via_iv = True
        elif ls_ok and partial:
            candidate = self._composed_pi(pi.tolist(), _mass_se(result))
            rejected = self.adopt_rejected_inertia and (
                inertia_mahalanobis2(result, candidate[:6]) > INERTIA_TEST_CHI2
            )
            if rejected:  # the data reject the composed inertia: adopt the fit's
                full, partial = True, False
        elif ls_ok and not full and self._partial_ok and pi[9] > 0.0 and self._better_chi2 < math.inf:
            composed = self._composed_pi(pi.tolist(), _mass_se(result))
            if residual_reduction(result, self._model_pi, composed) > self._better_chi2:
                candidate, better, partial = composed, True, True
        if candidate is None and not full and fit is not None and lo < fit.pi[3] < hi:  # the instrumented
            theta = iv_replacement(fit, self._model_pi[6:10], self._iv_chi2)  # better-than-the-model test
            if theta is not None:
                candidate = self._composed_pi([0.0] * 6 + theta, float(fit.standard_errors[3]))
                partial = via_iv = True
        if full:
            candidate = self._consistent_pi(result)
        elif not partial:
            return
        if candidate is None or (partial and self._close_to_model(candidate)):
            return
        try:
            self.controller.set_model_pi(candidate)
        except ValueError:  # inconsistent within the controller's own test: keep the current model
            return
        self._set_model_pi(candidate)  # (results and candidates are never changed afterwards)
        self.n_model_updates += 1
        self.n_partial_updates += int(partial)
        self.n_better_updates += int(better)
        self.n_iv_updates += int(via_iv)
        self._model_from_iv = via_iv
        if full:
            self._base_pi = None  # a body known in full: partial adoption shifts its inertia again

    def notify_change(self, t_change: float | None = None, kind: str | None = None) -> None:
        """A known change of the body at ``t_change`` [s] (default: the latest sample's time), e.g.
        the gripper's contact switch at a grasp or release: passed to the estimator
        (:meth:`OnlineEstimator.declare_change`), which then restarts its fit at the change
        instead of waiting to detect it.  The controller keeps its model until the new fit passes
        the acceptance tests.  ``kind="grasp"`` (``"release"``): the body can only have become
        heavier (lighter), so until the next notified change estimates whose mass is not above
        (below) the model's mass now are not adopted.  No effect without an estimator."""
        if kind not in (None, "grasp", "release"):
            raise ValueError(f"kind: expected None, 'grasp' or 'release', got {kind!r}")
        if self.estimator is None:
            return
        self.estimator.declare_change(t_change)
        self._model_from_iv = False
        mass = float(self._model_pi[9])
        self._mass_bounds = {None: (0.0, math.inf), "grasp": (mass, math.inf), "release": (0.0, mass)}[kind]

    def set_model(self, params: object) -> None:
        """Replace the controller's model from outside (e.g. the oracle's true parameters)."""
        self.controller.set_model(params)
        self._set_model_pi(self.controller.model_pi)

    def _set_model_pi(self, pi: FloatArray) -> None:
        """The model's π as the agent tracks it, and the squared tolerance of :meth:`_close_to_model`."""
        self._model_pi = pi
        self._close_tol2 = self.min_relative_change**2 * float(pi @ pi)


class EstimatorChoice(NamedTuple):
    """What :func:`make_estimator` built."""

    estimator: OnlineEstimator
    description: str
    """How parameter changes are handled, e.g. ``"change detection"``."""
    max_residual_rms: float | None
    """The fit-quality gate to give :class:`AdaptiveTrackingAgent` (None: not needed)."""


def make_estimator(
    method: str,
    h: float,
    prior: object,
    *,
    detect_changes: bool = True,
    forgetting: float = 0.8,
    residual_gate: float | None = 1e-3,
    **kwargs: object,
) -> EstimatorChoice:
    """An :class:`OnlineEstimator` for an adaptive agent, and how it handles parameter changes.

    ``detect_changes=True`` (default): the estimator's change detection (reset on a detected
    change; no fit gate needed).  ``detect_changes=False`` is the explicit alternative (an ablation,
    or for slow drifts only): exponential forgetting with factor ``forgetting`` (per sample;
    memory ≈ ``h / (1 − λ)``, 0.25 s at the defaults) and the recommended fit-quality gate
    ``residual_gate`` for :class:`AdaptiveTrackingAgent` (the default 1e-3 suits noise-free data
    only).  Other keyword arguments go to the estimator (with change detection, ``forgetting=λ``
    among them adds forgetting on top).
    """
    if detect_changes:
        est = OnlineEstimator(method, h, prior=prior, detect_changes=True, **kwargs)  # type: ignore[arg-type]
        return EstimatorChoice(est, "change detection", None)
    est = OnlineEstimator(method, h, prior=prior, forgetting=forgetting, **kwargs)  # type: ignore[arg-type]
    gate = "" if residual_gate is None else f", fit-residual gate {residual_gate:g}"
    description = f"forgetting lambda={forgetting:g}{gate} (change detection off)"
    return EstimatorChoice(est, description, residual_gate)
