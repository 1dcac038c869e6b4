"""Physically consistent least squares: ``min ‖Rπ − z‖₂ s.t. P(π) ⪰ εI`` (docs/consistency.md#the-sdp).

``R`` (10×10, upper triangular) and ``z`` come from :class:`adaptive.recursive.RecursiveQR`; ``P(π)``
is the 4×4 pseudo-inertia of :func:`adaptive.inertia.pseudo_inertia`, linear in π, and
``P(π) ≻ 0`` is full physical consistency.  :class:`ConsistentLeastSquares` solves it per control
step in up to three stages, cheapest first:

1. **LS** — if the unconstrained solution ``π_ls = R⁻¹z`` passes the Cholesky test of
   ``P(π_ls) − εI`` (:func:`adaptive.inertia.is_pd_pseudo_inertia`) it *is* the SDP's solution
   (the constraint is inactive).
2. **Active-set Newton** (``active_set=True``, default; :mod:`adaptive.sdp_newton`) — Newton on
   the KKT system restricted to a guessed optimal face, accepted only with a certificate of
   global optimality (docs/consistency.md#active-set-newton).  Attempts, each abandoned as soon
   as Newton stops converging fast: from the previous step's answer (π, μ) when its face had
   rank 1; the LS restricted to the previous face (or to the LS solution's smallest
   eigenvector) from ``π_ls``; the neighbouring face rank.  Streaming (warm) it needs 2–3 Newton
   steps, several times cheaper than an interior-point solve.
3. **clarabel** (:mod:`adaptive.sdp_clarabel`, built once and updated in place;
   docs/consistency.md#clarabel-form).  R and z are divided by ``s = ‖R‖_F/√10`` first (same
   minimiser) so the data the solver sees stay O(1) whatever the number of rows, because
   clarabel's equilibration is computed once, from the first problem.  With ``polish=True``
   (default) clarabel's answer is then polished by the face Newton of stage 2 (face rank =
   number of eigenvalues within 1e-5 of ε); a certified polish makes the status ``solved``
   whatever clarabel's own status, otherwise clarabel's answer stands.

``method="clarabel"`` (:meth:`ConsistentLeastSquares.solve`, :meth:`~ConsistentLeastSquares.solve_recursive`)
skips stages 1–2 and always solves the conic problem, to compare the solvers.

Every returned π is checked: ``λ_min(P(π)) ≥ ε − lambda_tol``; otherwise the status is ``failed``,
``pi`` is None and the caller keeps its last good estimate.  clarabel's ``AlmostSolved`` (reduced
tolerances met) is accepted as ``almost_solved`` only if that check passes; every other clarabel
status (MaxIterations, InsufficientProgress, NumericalError, infeasibility claims…) is a failure
unless the polish certifies an optimum.

:meth:`ConsistentLeastSquares.solve_recursive` takes a :class:`~adaptive.recursive.RecursiveQR`
directly (the estimator's hot path: no copies of R when the LS solution is consistent).

Rank-deficient R (rcond < ``rcond_tol``, e.g. a robot at rest): the SDP's minimisers form a set
that may be unbounded, so the solve is regularised: ``min ‖Rπ − z‖² + δ²‖π − π_prior‖²`` with
``δ = 1e-4·‖R‖_F/√10`` (1e-4 if R = 0) and ``π_prior`` the caller's prior (default: the last good answer,
else 0), solved by a second, lazily built clarabel instance of the same form with 20 SOC rows.
The result is consistent (and flagged ``rank_deficient=True``); in the unexcited directions it
sits at the prior's projection onto the consistent set, so an estimator should report
"insufficient excitation" rather than trust it.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass
from typing import Any

import clarabel
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import blas, lapack

from adaptive.inertia import CONSISTENCY_EPS, is_pd_pseudo_inertia, pseudo_inertia_lambda_min
from adaptive.recursive import RecursiveQR
from adaptive.sdp_clarabel import (
    SVEC_I4,
    ClarabelProblem,
    default_clarabel_settings,
    pseudo_inertia_svec_matrix,
)
from adaptive.sdp_newton import ActiveSetNewton, pseudo_inertia_linear

FloatArray = NDArray[np.float64]

__all__ = [
    "SVEC_I4",
    "ConsistentLSResult",
    "ConsistentLSStatus",
    "ConsistentLeastSquares",
    "default_clarabel_settings",
    "pseudo_inertia_svec_matrix",
]

_N = 10  # parameters
#: Regularisation weight of the rank-deficient solve, relative to ‖R‖_F/√10 (module doc).
_RANK_DEFICIENT_DELTA = 1e-4

_dtrtrs = lapack.dtrtrs
_dtrcon = lapack.dtrcon
_dsyev = lapack.dsyev
_dtrmv = blas.dtrmv
_TRIU_MASK = np.triu(np.ones((_N, _N)))


def _data_scale(R: FloatArray) -> float:
    """``s = ‖triu(R)‖_F/√10`` (1 if R = 0): clarabel sees ``R/s``, ``z/s`` (same minimiser), data
    of order one whatever the number of rows, as its equilibration is fixed at the first solve."""
    scale = float(np.linalg.norm(np.triu(R))) / math.sqrt(_N)
    return scale if scale > 0.0 else 1.0


class ConsistentLSStatus(str, enum.Enum):
    """Outcome of :meth:`ConsistentLeastSquares.solve`."""

    SOLVED = "solved"  #: optimal (LS, certified Newton or clarabel ``Solved``) and checked
    ALMOST_SOLVED = "almost_solved"  #: clarabel ``AlmostSolved``; π passed the λ_min check
    FAILED = "failed"  #: no usable π (solver failure or check failed): keep the last estimate


@dataclass(slots=True)
class ConsistentLSResult:
    """Result of :meth:`ConsistentLeastSquares.solve`.

    ``pi`` (10,) is physically consistent (``lambda_min ≥ ε − lambda_tol``) or None when
    ``status`` is ``failed``.  ``solved_by``: ``"ls"`` (constraint inactive, no solve),
    ``"active_set"`` (certified Newton) or ``"sdp"`` (clarabel, also when it failed).
    ``iterations``: Newton steps or clarabel iterations (0 for ``ls``; polish steps not counted).
    ``rank_deficient``: R was rank deficient and the regularised problem was solved.
    ``objective = ‖Rπ − z‖₂`` (the full LS cost is ``objective² + rss``).
    ``solver_status``: clarabel's status name, or "" if not called.  (A plain slots dataclass,
    cheaper to create than a frozen one on the hot path: treat it as read-only.)
    """

    pi: FloatArray | None
    status: ConsistentLSStatus
    solved_by: str
    iterations: int
    _lambda_min: float | None  # None: not computed yet (LS path; see lambda_min)
    objective: float
    solve_time_s: float
    rank_deficient: bool = False
    solver_status: str = ""

    @property
    def ok(self) -> bool:
        """True iff ``pi`` is usable (status solved or almost_solved)."""
        return self.status is not ConsistentLSStatus.FAILED

    @property
    def lambda_min(self) -> float:
        """``λ_min(P(π))`` (NaN when failed); on the LS path computed on first access (the
        Cholesky test already established ``P(π) − εI ≻ 0``)."""
        if self._lambda_min is None:
            self._lambda_min = math.nan if self.pi is None else pseudo_inertia_lambda_min(self.pi)
        return self._lambda_min  # type: ignore[return-value]


class ConsistentLeastSquares:
    """Solver of ``min ‖Rπ − z‖₂ s.t. P(π) ⪰ εI`` for a stream of (R, z) (see the module doc).

    Arguments:
        eps: margin ε of the constraint (units of π), default 1e-6.
        lambda_tol: an answer is accepted only if ``λ_min(P(π)) ≥ eps − lambda_tol``
            (default ``eps/2``, so every accepted π is strictly consistent).
        polish: polish clarabel's answers with the certified face Newton (default True).
        newton_max_iter: Newton steps per attempt (default 8).
        rcond_tol: R counts as rank deficient below this reciprocal condition number (LAPACK
            ``dtrcon`` 1-norm estimate), default 1e-10 as :class:`~adaptive.recursive.RecursiveQR`.
        active_set: try the certified active-set Newton before clarabel (default True).
        settings: clarabel settings (default :func:`default_clarabel_settings`); presolve and
            chordal decomposition must be off (checked).

    The options are fixed at construction (the clarabel problems are built with ε).
    """

    def __init__(
        self,
        eps: float = CONSISTENCY_EPS,
        lambda_tol: float | None = None,
        rcond_tol: float = 1e-10,
        active_set: bool = True,
        settings: clarabel.DefaultSettings | None = None,
        newton_max_iter: int = 8,
        polish: bool = True,
    ):
        eps = float(eps)
        if not (eps >= 0.0 and math.isfinite(eps)):
            raise ValueError(f"eps: expected a finite margin >= 0, got {eps!r}")
        lambda_tol = 0.5 * eps if lambda_tol is None else float(lambda_tol)
        if not lambda_tol >= 0.0:
            raise ValueError(f"lambda_tol: expected a tolerance >= 0, got {lambda_tol!r}")
        settings = default_clarabel_settings() if settings is None else settings
        if (
            settings.presolve_enable
            or settings.chordal_decomposition_enable
            or settings.input_sparse_dropzeros
        ):
            raise ValueError(
                "settings: presolve_enable, chordal_decomposition_enable and input_sparse_dropzeros "
                "must be False (in-place data updates)"
            )
        self.eps = eps
        self.lambda_tol = lambda_tol
        self.rcond_tol = float(rcond_tol)
        self.active_set = bool(active_set)
        self.polish = bool(polish)
        self.settings = settings
        self._full = ClarabelProblem(eps, settings, with_prior_rows=False)
        self._regularised: ClarabelProblem | None = None
        self._newton = ActiveSetNewton(eps, newton_max_iter)  # holds the last multiplier μ
        self._last_u: FloatArray | None = None  # active eigenvector of the last constrained answer
        self._last_pi: FloatArray | None = None

    @property
    def newton_max_iter(self) -> int:
        """Newton steps per attempt (fixed at construction)."""
        return self._newton.newton_max_iter

    # Pickling: clarabel's solver and settings objects cannot be pickled, and the Newton work
    # arrays are views of one another; store the arguments and the warm-start state,
    # rebuild the rest (clarabel's instance at its next solve, which fixes its equilibration anew).
    def __getstate__(self) -> dict[str, Any]:
        settings = {
            name: getattr(self.settings, name)
            for name in dir(self.settings)
            if not name.startswith("_") and isinstance(getattr(self.settings, name), (bool, int, float, str))
        }
        return {
            "args": (self.eps, self.lambda_tol, self.rcond_tol, self.active_set),
            "newton_max_iter": self.newton_max_iter,
            "polish": self.polish,
            "settings": settings,
            "warm": (self._last_u, self._last_pi, self._newton.last_mu),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        settings = clarabel.DefaultSettings()
        for name, value in state["settings"].items():
            setattr(settings, name, value)
        eps, lambda_tol, rcond_tol, active_set = state["args"]
        self.__init__(  # type: ignore[misc]
            eps, lambda_tol, rcond_tol, active_set, settings, state["newton_max_iter"], state["polish"]
        )
        self._last_u, self._last_pi, self._newton.last_mu = state["warm"]

    def reset(self) -> None:
        """Forget the warm-start state (last answer, its face and multiplier; the default prior
        of rank-deficient solves), e.g. after a detected change of the body."""
        self._last_u = None
        self._last_pi = None
        self._newton.last_mu = None

    # ------------------------------------------------------------------ helpers
    def pseudo_inertia(self, pi: FloatArray) -> FloatArray:
        """``P(π)`` (4×4, Fortran order) as the solver evaluates it
        (:func:`adaptive.sdp_newton.pseudo_inertia_linear`); π is not validated."""
        return pseudo_inertia_linear(pi)

    def is_consistent(self, pi: ArrayLike) -> bool:
        """Cholesky test of ``P(π) − εI`` (:func:`adaptive.inertia.is_pd_pseudo_inertia`): True iff
        positive definite; π is checked for shape (10,) (ValueError)."""
        arr = pi if type(pi) is np.ndarray and pi.dtype == np.float64 else np.asarray(pi, dtype=float)
        values = arr.tolist()
        if len(values) != _N or not isinstance(values[0], float):
            raise ValueError(f"pi: expected a vector of shape (10,), got {np.shape(pi)}")
        return is_pd_pseudo_inertia(values, self.eps)

    def lambda_min(self, pi: FloatArray) -> float:
        """``λ_min(P(π))``."""
        w, _, info = _dsyev(pseudo_inertia_linear(pi), compute_v=0)
        return float(w[0]) if info == 0 else math.nan

    @staticmethod
    def _validate(R: ArrayLike, z: ArrayLike) -> tuple[FloatArray, FloatArray]:
        R = R if type(R) is np.ndarray else np.asarray(R, dtype=float)
        z = z if type(z) is np.ndarray else np.asarray(z, dtype=float)
        if R.shape != (_N, _N):
            raise ValueError(f"R: expected an upper-triangular matrix of shape (10, 10), got {R.shape}")
        if z.shape != (_N,):
            raise ValueError(f"z: expected shape (10,), got {z.shape}")
        if not math.isfinite(float(R.sum()) + float(z.sum())):
            raise ValueError("R, z: contain non-finite (or overflowing) values")
        return R, z

    def _result(
        self, pi, status, by, iters, Rf, z, t0, rank_def=False, solver_status="", lam=None
    ) -> ConsistentLSResult:
        """Final check (λ_min ≥ ε − lambda_tol, else failed) and the result record; ``Rf`` is R in
        Fortran order (only its upper triangle is read)."""
        if by == "ls":  # passed the Cholesky test of P(π) − εI: λ_min computed on demand
            lam = None
        elif lam is None:  # (known from the Newton certificate otherwise)
            lam = self.lambda_min(pi) if pi is not None else math.nan
        if pi is not None and lam is not None and not (lam >= self.eps - self.lambda_tol):
            pi, status = None, ConsistentLSStatus.FAILED
        if status is ConsistentLSStatus.FAILED:
            pi = None
            obj = math.nan
        else:
            res = _dtrmv(Rf, pi) - z  # upper-triangular R π
            obj = math.sqrt(float(res @ res))
        return ConsistentLSResult(
            pi, status, by, iters, lam, obj, time.perf_counter() - t0, rank_def, solver_status
        )

    # ------------------------------------------------------------------ the solve
    def solve_recursive(
        self, qr: RecursiveQR, prior: ArrayLike | None = None, method: str = "auto"
    ) -> ConsistentLSResult:
        """:meth:`solve` for the current ``qr.R``, ``qr.z`` of a
        :class:`~adaptive.recursive.RecursiveQR`, with the cheapest possible LS path (the hot
        path of an estimator whose LS solution is consistent): one rank test and back
        substitution (``qr.solve()``, so ``qr.rcond_tol`` decides rank deficiency), one Cholesky
        test, no copies of R.  On that path ``objective`` is reported as 0.0 (R is square and
        invertible, so ``Rπ_ls = z`` up to rounding).  ``prior`` and ``method`` as in
        :meth:`solve` (``method="clarabel"`` is ``solve(qr.R, qr.z, method="clarabel")``)."""
        t0 = time.perf_counter()
        if method != "auto":
            if method != "clarabel":
                raise ValueError(f"method: expected 'auto' or 'clarabel', got {method!r}")
            return self.solve(qr.R, qr.z, prior=prior, method=method, _t0=t0)
        ls = qr.solve()
        if ls.pi is None:
            return self.solve(qr.R, qr.z, prior=prior, _rank_deficient=True, _t0=t0)
        if self.is_consistent(ls.pi):
            self._last_u = None
            self._last_pi = ls.pi
            return ConsistentLSResult(
                ls.pi,
                ConsistentLSStatus.SOLVED,
                "ls",
                0,
                None,
                0.0,
                time.perf_counter() - t0,
            )
        Rf, z = qr.factors()  # finite by construction, strictly lower part zero
        return self._solve_constrained(Rf, z, ls.pi, t0, lower_is_zero=True)

    def solve(
        self,
        R: ArrayLike,
        z: ArrayLike,
        pi_ls: ArrayLike | None = None,
        prior: ArrayLike | None = None,
        method: str = "auto",
        *,
        _rank_deficient: bool = False,
        _t0: float | None = None,
    ) -> ConsistentLSResult:
        """Solve ``min ‖Rπ − z‖₂ s.t. P(π) ⪰ εI``.

        Arguments:
            R: (10, 10) upper triangular (entries below the diagonal are ignored).
            z: (10,).
            pi_ls: the unconstrained solution ``R⁻¹z`` if the caller has it (saves the rank test
                and a solve): passing it asserts that R is full rank, as when it comes from
                :meth:`RecursiveQR.solve <adaptive.recursive.RecursiveQR.solve>` (which returns
                π only then).
            prior: π pulled toward in the unexcited directions when R is rank deficient
                (default: the last good answer, else 0).
            method: the solver: ``"auto"`` (LS test, then the active-set Newton if
                ``active_set``, then clarabel) or ``"clarabel"`` (always the conic solve, polished
                if ``polish``: to compare the solvers).  Both give the same optimum up to the
                solvers' tolerances.
        """
        if method not in ("auto", "clarabel"):
            raise ValueError(f"method: expected 'auto' or 'clarabel', got {method!r}")
        t0 = time.perf_counter() if _t0 is None else _t0
        R, z = self._validate(R, z)
        R = Rf = np.asfortranarray(R)
        if _rank_deficient:
            return self._solve_rank_deficient(R, z, prior, t0)
        if pi_ls is not None and method == "auto":
            # the caller vouches for full rank (RecursiveQR.solve returns pi only then)
            pi_ls = pi_ls if type(pi_ls) is np.ndarray else np.asarray(pi_ls, dtype=float)
            if pi_ls.shape != (_N,):
                raise ValueError(f"pi_ls: expected shape (10,), got {pi_ls.shape}")
        else:
            rcond, info = _dtrcon(Rf, norm="1", uplo="U", diag="N")
            if not (info == 0 and rcond > 0.0 and rcond >= self.rcond_tol):
                return self._solve_rank_deficient(R, z, prior, t0)
            if method == "clarabel":
                return self._solve_clarabel(R, z, t0)
            pi_ls, info = _dtrtrs(Rf, z, lower=0)
            if info != 0:  # pragma: no cover - excluded by the rcond test
                return self._solve_rank_deficient(R, z, prior, t0)
        if self.is_consistent(pi_ls):
            self._last_u = None
            self._last_pi = pi_ls
            return self._result(pi_ls, ConsistentLSStatus.SOLVED, "ls", 0, R, z, t0)
        return self._solve_constrained(Rf, z, pi_ls, t0, lower_is_zero=False)

    def _solve_constrained(
        self, Rf: FloatArray, z: FloatArray, pi_ls: FloatArray, t0: float, lower_is_zero: bool
    ) -> ConsistentLSResult:
        """The constraint is active at ``pi_ls``: active-set Newton, else clarabel (+ polish)."""
        if self.active_set:
            Ru = Rf if lower_is_zero else Rf * _TRIU_MASK  # entries below the diagonal are ignored
            RuT = Ru.T
            G, Rtz = RuT.dot(Ru), RuT.dot(z)  # (ndarray.dot: cheaper than @ on small arrays)
            newton = self._newton.try_faces(G, Rtz, Rf, pi_ls, self._last_u, self._last_pi)
            if newton is not None:
                pi, U, iters, lam0 = newton
                self._last_u, self._last_pi = U, pi
                return self._result(pi, ConsistentLSStatus.SOLVED, "active_set", iters, Rf, z, t0, lam=lam0)
        return self._solve_clarabel(Rf, z, t0)

    def _solve_clarabel(self, R: FloatArray, z: FloatArray, t0: float) -> ConsistentLSResult:
        scale = _data_scale(R)
        sol = self._full.solve(R / scale, z / scale)
        return self._finish_clarabel(sol, R, z, t0, rank_def=False, polish=self.polish)

    def _finish_clarabel(self, sol, R, z, t0, rank_def, polish=False) -> ConsistentLSResult:
        name = str(sol.status).rsplit(".", 1)[-1]
        if name == "Solved":
            status = ConsistentLSStatus.SOLVED
        elif name == "AlmostSolved":
            status = ConsistentLSStatus.ALMOST_SOLVED
        else:
            status = ConsistentLSStatus.FAILED
        x = np.array(sol.x[:_N])
        pi = x if status is not ConsistentLSStatus.FAILED else None
        if pi is not None and not np.all(np.isfinite(pi)):
            pi, status = None, ConsistentLSStatus.FAILED
        U = None
        if polish and np.all(np.isfinite(x)):
            polished = self._newton.polish(R, z, x)
            if polished is not None:
                # certified optimal (face-Newton certificate), whatever clarabel's status said
                pi, U, _, _ = polished
                status = ConsistentLSStatus.SOLVED
        result = self._result(pi, status, "sdp", int(sol.iterations), R, z, t0, rank_def, name)
        if result.ok:
            self._last_pi = result.pi
            self._last_u = U
        return result

    def _solve_rank_deficient(self, R, z, prior, t0) -> ConsistentLSResult:
        if prior is None:
            prior = self._last_pi if self._last_pi is not None else np.zeros(_N)
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (_N,) or not np.all(np.isfinite(prior)):
            raise ValueError(f"prior: expected a finite vector of shape (10,), got {prior.shape}")
        if self._regularised is None:
            self._regularised = ClarabelProblem(self.eps, self.settings, with_prior_rows=True)
        scale = _data_scale(R)
        delta = _RANK_DEFICIENT_DELTA  # in the scaled problem, i.e. δ = 1e-4·‖R‖_F/√10
        y = np.concatenate([z / scale, delta * prior])
        sol = self._regularised.solve(R / scale, y, delta=delta)
        return self._finish_clarabel(sol, R, z, t0, rank_def=True)
