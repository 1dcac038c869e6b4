"""Physically consistent least squares: ``min ‖Rπ − z‖₂ s.t. P(π) ⪰ εI`` (ESTIMATOR_SPEC §6).

``R`` (10×10, upper triangular) and ``z`` come from :class:`adaptive.recursive.RecursiveQR`; ``P(π)``
is the 4×4 pseudo-inertia, linear in π, and ``P(π) ≻ 0`` is full physical consistency.
:class:`ConsistentLeastSquares` solves it per control step in up to three stages, cheapest first:

1. **LS** — if the unconstrained solution ``π_ls = R⁻¹z`` passes a Cholesky test of
   ``P(π_ls) − εI`` it *is* the SDP's solution (the constraint is inactive).
2. **Active-set Newton** (``active_set=True``, default) — at the optimum the r smallest
   eigenvalues of ``P`` equal ε (a face of rank r, usually 1; 2–3 when the data are very
   inconsistent) and the optimum solves the smooth KKT system
   ``RᵀRπ − Rᵀz = A*(U S Uᵀ)``, ``Uᵀ(P(π) − εI)U = 0`` (U the r smallest eigenvectors,
   ``A*(Z)_i = tr(E_i Z)``, ``P(π) = Σ π_i E_i``), which a few Newton steps solve.  Attempts,
   each abandoned as soon as Newton stops converging fast: from the previous step's answer
   (π, μ) when its face had rank 1; the LS restricted to the previous face (or to the LS
   solution's smallest eigenvector) from ``π_ls``; the neighbouring face rank.  The answer is accepted
   only with a *certificate* of global optimality for the convex SDP: ``S ⪰ 0``, the r smallest
   eigenvalues equal ε to 1e-12 (relative to max(1, λ_max)), the next one separated, and a
   relative stationarity residual ≤ 1e-10.  With ``Z = U S Uᵀ ⪰ 0`` these are the SDP's
   optimality conditions (primal feasibility, dual feasibility, complementarity).  Streaming
   (warm), this costs 2–3 Newton steps (≈ 200 µs); clarabel ≈ 11 interior-point iterations
   (≈ 550 µs).
3. **clarabel** (called directly, never through cvxpy) — the conic form of §6 with ``x = [π; t]``,
   ``min t`` s.t. ``[t; Rπ − z] ∈ SOC(11)`` and ``svec(P(π) − εI) ∈ PSDTriangle(4)``.  The CSC
   pattern of ``A`` (upper-triangular R block with explicit zeros, the −1 of t, the constant −B
   block) is built once; each solve writes the 55 R entries and the 10 −z entries into the
   existing arrays and calls ``solver.update(A=…, b=…)`` (clarabel ≥ 0.7 with presolve and chordal
   decomposition disabled), so the KKT structure is never rebuilt.  R and z are divided by
   ``s = ‖R‖_F/√10`` first (same minimiser) so the data the solver sees stay O(1) whatever the number
   of rows, because clarabel's equilibration is computed once, from the first problem.  With
   ``polish=True`` (default) clarabel's answer is then polished by the face Newton of stage 2
   (face rank = number of eigenvalues within 1e-5 of ε); a certified polish makes the status
   ``solved`` (to ≈ 1e-14) whatever clarabel's own status, otherwise clarabel's answer stands.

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
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import blas, lapack

from adaptive.inertia import CONSISTENCY_EPS, is_pd_pseudo_inertia, pseudo_inertia, pseudo_inertia_basis
from adaptive.recursive import RecursiveQR

FloatArray = NDArray[np.float64]

__all__ = [
    "SVEC_I4",
    "ConsistentLSResult",
    "ConsistentLSStatus",
    "ConsistentLeastSquares",
    "default_clarabel_settings",
    "pseudo_inertia_svec_matrix",
]

_SQRT2 = math.sqrt(2.0)
_N = 10  # parameters
#: Regularisation weight of the rank-deficient solve, relative to ‖R‖_F/√10 (module doc).
_RANK_DEFICIENT_DELTA = 1e-4

#: ``svec(I₄)`` in clarabel's order (upper triangle column by column).
SVEC_I4 = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])

_dtrtrs = lapack.dtrtrs
_dtrcon = lapack.dtrcon
_dsyev = lapack.dsyev
_dgesv = lapack.dgesv
_dtrmv = blas.dtrmv
_TRIU_MASK = np.triu(np.ones((_N, _N)))


def _face_pairs(
    r: int,
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray, FloatArray, NDArray[np.intp]]:
    """Index pairs (a ≤ b) of an r×r symmetric S, the weights of ``A*(U S Uᵀ) = Σ w g_ab S_ab``
    (1 on, 2 off the diagonal), the diagonal indicator and the columns ``4a + b``."""
    pairs = [(a, b) for a in range(r) for b in range(a, r)]
    pa = np.array([a for a, _ in pairs], dtype=np.intp)
    pb = np.array([b for _, b in pairs], dtype=np.intp)
    is_diag = (pa == pb).astype(float)
    return pa, pb, 2.0 - is_diag, is_diag, 4 * pa + pb


_FACE_PAIRS = {r: _face_pairs(r) for r in (1, 2, 3)}


#: clarabel's svec order of a symmetric 4×4 matrix: the upper triangle column by column.
_SVEC_ORDER = [(i, j) for j in range(4) for i in range(j + 1)]


def pseudo_inertia_svec_matrix() -> FloatArray:
    """The 10×10 matrix B with ``svec(P(π)) = B π`` (docs/consistency.md#clarabel-form), from the
    basis of :func:`adaptive.inertia.pseudo_inertia`: clarabel's svec order
    (0,0),(0,1),(1,1),(0,2),(1,2),(2,2),(0,3),(1,3),(2,3),(3,3), off-diagonals times √2."""
    return np.array([[E[i, j] * (1.0 if i == j else _SQRT2) for E in _E] for i, j in _SVEC_ORDER])


_E = pseudo_inertia_basis()
_E_FLAT = np.ascontiguousarray(_E.reshape(10, 16).T)  # (16, 10): vec(P(π)) = _E_FLAT @ π
_E_U = np.ascontiguousarray(_E.transpose(1, 0, 2).reshape(4, 40))  # (u @ _E_U)[4k + j] = (uᵀE_k)_j


def default_clarabel_settings() -> clarabel.DefaultSettings:
    """clarabel settings used by :class:`ConsistentLeastSquares` (measured on the 30 T9 problems of
    tests/adaptive/test_sdp.py against cvxpy/SCS at eps 1e-10; see the report in bench_sdp.py).

    * ``presolve_enable = False``, ``chordal_decomposition_enable = False`` and
      ``input_sparse_dropzeros = False``: required for in-place data updates.
    * ``tol_gap_abs = tol_gap_rel = tol_feas = 1e-10`` (defaults 1e-8): with the defaults the
      objective was off by up to 3.6e-7 (relative) and λ_min(P) by 1.5e-7, outside T9's 1e-8 and
      5e-8; with 1e-9, 2.7e-8 and 3.1e-8; with 1e-10, 1.6e-9 and 3.6e-9, for ≈ 2.3 more iterations
      (11.4 instead of 9.1 on average).  Optimal faces of rank 2–3 (common when the data are very
      inconsistent) then sometimes end as ``AlmostSolved``: accepted after the λ_min check.
    * iterative refinement stays on (default): turning it off saved ≈ 10 % per solve but made
      a third of the degenerate problems end ``InsufficientProgress``/``NumericalError``.
    * equilibration stays on: off was slightly faster but gave more ``AlmostSolved`` at 1e-10.
    * ``verbose = False``; ``max_iter = 50`` (typical 9–14), so a stalled solve fails fast.
    """
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.presolve_enable = False
    st.chordal_decomposition_enable = False
    st.input_sparse_dropzeros = False
    st.tol_gap_abs = 1e-10
    st.tol_gap_rel = 1e-10
    st.tol_feas = 1e-10
    st.max_iter = 50
    return st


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
            self._lambda_min = (
                math.nan if self.pi is None else float(np.linalg.eigvalsh(pseudo_inertia(self.pi))[0])
            )
        return self._lambda_min  # type: ignore[return-value]


class _ClarabelConsistentLS:
    """One clarabel instance for ``min ‖Mπ − y‖ s.t. P(π) ⪰ εI`` with a fixed pattern of M:
    the upper triangle of the top 10×10 block, plus (``with_prior_rows``) a diagonal 10×10 block
    below it for the rank-deficient regularisation."""

    def __init__(self, eps: float, settings: clarabel.DefaultSettings, with_prior_rows: bool):
        n = _N
        m = 2 * n if with_prior_rows else n
        self.m = m
        B = pseudo_inertia_svec_matrix()
        rows: list[int] = []
        r_slots: list[int] = []  # position in A.data of −R[i, j] (column-major over the upper triangle)
        d_slots: list[int] = []  # position of −δ (prior rows)
        nnz = 0
        indptr = [0]
        for j in range(n):
            for i in range(j + 1):  # SOC rows 1..n: −R[i, j]
                rows.append(1 + i)
                r_slots.append(nnz)
                nnz += 1
            if with_prior_rows:
                rows.append(1 + n + j)
                d_slots.append(nnz)
                nnz += 1
            for i in range(10):  # PSD rows: −B[:, j]
                if B[i, j] != 0.0:
                    rows.append(1 + m + i)
                    nnz += 1
            indptr.append(nnz)
        rows.append(0)  # t column: −1 in the SOC's first row
        nnz += 1
        indptr.append(nnz)
        data = np.zeros(nnz)
        k = 0
        for j in range(n):
            k += j + 1 + (1 if with_prior_rows else 0)
            for i in range(10):
                if B[i, j] != 0.0:
                    data[k] = -B[i, j]
                    k += 1
        data[-1] = -1.0
        # Representative data for the first build (equilibration): R = I, z = 0.
        self.data = data
        self.r_slots = np.asarray(r_slots, dtype=np.intp)
        self.d_slots = np.asarray(d_slots, dtype=np.intp)
        self.triu_rows, self.triu_cols = np.triu_indices(n)  # same order as r_slots (column-major)
        order = np.lexsort((self.triu_rows, self.triu_cols))
        self.triu_rows, self.triu_cols = self.triu_rows[order], self.triu_cols[order]
        self.A = sp.csc_matrix(
            (data, np.asarray(rows, dtype=np.int64), np.asarray(indptr, dtype=np.int64)),
            shape=(1 + m + 10, n + 1),
        )
        self.b = np.zeros(1 + m + 10)
        self.b[1 + m :] = -eps * SVEC_I4
        self.q = np.zeros(n + 1)
        self.q[n] = 1.0
        self.P = sp.csc_matrix((n + 1, n + 1))
        self.cones = [clarabel.SecondOrderConeT(1 + m), clarabel.PSDTriangleConeT(4)]
        self.settings = settings
        self.solver: clarabel.DefaultSolver | None = None

    def solve(self, M_top: FloatArray, y: FloatArray, delta: float = 0.0):
        """Solve with the top block ``M_top`` (upper triangle used) and right-hand side ``y``
        (length m; for prior rows ``y[n:] = δ π_prior``).  Returns the clarabel solution."""
        self.data[self.r_slots] = -M_top[self.triu_rows, self.triu_cols]
        if self.d_slots.size:
            self.data[self.d_slots] = -delta
        self.b[1 : 1 + self.m] = -y
        if self.solver is None:
            self.solver = clarabel.DefaultSolver(self.P, self.q, self.A, self.b, self.cones, self.settings)
            if not self.solver.is_data_update_allowed():  # pragma: no cover - settings are ours
                raise RuntimeError("clarabel refuses data updates with these settings")
        else:
            self.solver.update(A=self.data, b=self.b)
        return self.solver.solve()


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
        self.newton_max_iter = int(newton_max_iter)
        self.polish = bool(polish)
        self.settings = settings
        self._full = _ClarabelConsistentLS(eps, settings, with_prior_rows=False)
        self._regularised: _ClarabelConsistentLS | None = None
        self._last_u: FloatArray | None = None  # active eigenvector of the last constrained answer
        self._last_pi: FloatArray | None = None
        self._last_mu: float | None = None  # multiplier of the last rank-one answer
        self._K11 = np.zeros((_N + 1, _N + 1), order="F")  # rank-one Newton work arrays and views
        K = self._K11
        self._K11_tl, self._K11_col, self._K11_row = K[:_N, :_N], K[:_N, _N], K[_N, :_N]
        self._rhs11 = np.empty(_N + 1)
        self._rhs11_top = self._rhs11[:_N]

    # Pickling: clarabel's solver and settings objects cannot be pickled, and the Newton work
    # arrays are views of one another; store the arguments and the warm-start state, rebuild the rest.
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
            "warm": (self._last_u, self._last_pi, self._last_mu),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        settings = clarabel.DefaultSettings()
        for name, value in state["settings"].items():
            setattr(settings, name, value)
        eps, lambda_tol, rcond_tol, active_set = state["args"]
        self.__init__(  # type: ignore[misc]
            eps, lambda_tol, rcond_tol, active_set, settings, state["newton_max_iter"], state["polish"]
        )
        self._last_u, self._last_pi, self._last_mu = state["warm"]

    def reset(self) -> None:
        """Forget the warm-start state (last answer, its face and multiplier; the default prior
        of rank-deficient solves), e.g. after a detected change of the body."""
        self._last_u = None
        self._last_pi = None
        self._last_mu = None

    # ------------------------------------------------------------------ helpers
    def pseudo_inertia(self, pi: FloatArray) -> FloatArray:
        """``P(π)`` (4×4, Fortran order)."""
        return (_E_FLAT @ pi).reshape(4, 4, order="F")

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
        w, _, info = _dsyev(self.pseudo_inertia(pi), compute_v=0)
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
    def solve_recursive(self, qr: RecursiveQR, prior: ArrayLike | None = None) -> ConsistentLSResult:
        """:meth:`solve` for the current ``qr.R``, ``qr.z`` of a
        :class:`~adaptive.recursive.RecursiveQR`, with the cheapest possible LS path (the hot
        path of an estimator whose LS solution is consistent): one rank test and back
        substitution (``qr.solve()``, so ``qr.rcond_tol`` decides rank deficiency), one Cholesky
        test, no copies of R.  On that path ``objective`` is reported as 0.0 (R is square and
        invertible, so ``Rπ_ls = z`` up to rounding)."""
        t0 = time.perf_counter()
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
            method: ``"auto"`` (LS test, then active-set Newton if enabled, then clarabel) or
                ``"clarabel"`` (always the conic solve: for tests and benchmarks).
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
            G, Rtz = RuT.dot(Ru), RuT.dot(z)  # (ndarray.dot: ≈ 1 µs cheaper per call than @ on these)
            newton = self._try_faces(G, Rtz, Rf, pi_ls)
            if newton is not None:
                pi, U, iters, lam0 = newton
                self._last_u, self._last_pi = U, pi
                return self._result(pi, ConsistentLSStatus.SOLVED, "active_set", iters, Rf, z, t0, lam=lam0)
        return self._solve_clarabel(Rf, z, t0)

    def _try_faces(
        self, G: FloatArray, Rtz: FloatArray, Rf: FloatArray, pi_ls: FloatArray
    ) -> tuple[FloatArray, FloatArray, int, float] | None:
        """Face-Newton attempts, cheapest first: after a rank-one answer, Newton from it (π, μ);
        then the LS restricted to the last face (rank r₀; 1 without one) from π_ls; then rank
        r₀ + 1 if r₀ = 1 else r₀ − 1, with the r smallest eigenvectors of the last answer's P (of
        P(π_ls) without one) as the face guess."""
        U_last = self._last_u
        r0 = 1 if U_last is None else U_last.shape[1]
        if r0 == 1 and U_last is not None and self._last_pi is not None and self._last_mu is not None:
            out = self._newton_rank1(G, Rtz, Rf, pi_ls, U_last[:, 0], start=(self._last_pi, self._last_mu))
            if out is not None:
                return out
        basis = self._last_pi if U_last is not None and self._last_pi is not None else pi_ls
        V = None
        for r in (r0, 2 if r0 == 1 else r0 - 1):
            if r == r0 and U_last is not None:
                U0 = U_last
            else:
                if V is None:
                    _, V, info = _dsyev(self.pseudo_inertia(basis))
                    if info != 0:
                        return None
                U0 = V[:, :r]
            if r == 1:
                out = self._newton_rank1(G, Rtz, Rf, pi_ls, U0[:, 0])
            else:
                out = self._face_newton(G, Rtz, pi_ls, r, U0)
            if out is not None:
                return out
        return None

    def _solve_clarabel(self, R: FloatArray, z: FloatArray, t0: float) -> ConsistentLSResult:
        scale = float(np.linalg.norm(np.triu(R))) / math.sqrt(_N)
        scale = scale if scale > 0.0 else 1.0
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
            polished = self._polish(R, z, x)
            if polished is not None:
                # certified optimal (face-Newton certificate), whatever clarabel's status said
                pi, U, _, _ = polished
                status = ConsistentLSStatus.SOLVED
        result = self._result(pi, status, "sdp", int(sol.iterations), R, z, t0, rank_def, name)
        if result.ok:
            self._last_pi = result.pi
            self._last_u = U
        return result

    def _polish(self, R, z, x) -> tuple[FloatArray, FloatArray, int, float] | None:
        """Face-Newton from a conic solution x: the face rank is the number of eigenvalues of P(x)
        within 1e-5·max(1, λ_max) of ε."""
        lam, _, info = _dsyev(self.pseudo_inertia(x), compute_v=0)
        if info != 0:
            return None
        r = int(np.sum(lam - self.eps <= 1e-5 * max(1.0, abs(float(lam[3])))))
        if not 1 <= r <= 3:
            return None
        Ru = np.triu(R)
        return self._face_newton(Ru.T @ Ru, Ru.T @ z, x, r, fit_multiplier=True)

    def _solve_rank_deficient(self, R, z, prior, t0) -> ConsistentLSResult:
        if prior is None:
            prior = self._last_pi if self._last_pi is not None else np.zeros(_N)
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (_N,) or not np.all(np.isfinite(prior)):
            raise ValueError(f"prior: expected a finite vector of shape (10,), got {prior.shape}")
        if self._regularised is None:
            self._regularised = _ClarabelConsistentLS(self.eps, self.settings, with_prior_rows=True)
        scale = float(np.linalg.norm(np.triu(R))) / math.sqrt(_N)
        scale = scale if scale > 0.0 else 1.0
        delta = _RANK_DEFICIENT_DELTA  # in the scaled problem, i.e. δ = 1e-4·‖R‖_F/√10
        y = np.concatenate([z / scale, delta * prior])
        sol = self._regularised.solve(R / scale, y, delta=delta)
        result = self._finish_clarabel(sol, R, z, t0, rank_def=True)
        return result

    # ------------------------------------------------------------------ active-set Newton
    def _newton_rank1(
        self,
        G: FloatArray,
        Rtz: FloatArray,
        Rf: FloatArray,
        pi_ls: FloatArray,
        u: FloatArray,
        start: tuple[FloatArray, float] | None = None,
    ) -> tuple[FloatArray, FloatArray, int, float] | None:
        """:meth:`_face_newton` for r = 1 (the common case), written with few array operations.

        First iterate: the LS restricted to ``uᵀP(π)u = ε`` in closed form,
        ``π = π_ls + μ G⁻¹a``, ``μ = (ε − aᵀπ_ls)/(aᵀG⁻¹a)``, with ``G⁻¹a`` from two triangular
        solves; then Newton on ``[Gπ − Rᵀz − μa(π); λ₁(P(π)) − ε] = 0`` with the Jacobian
        ``[[G + 2μ Σ_{j>1} c_j c_jᵀ/(λ_j − λ₁), −a], [aᵀ, 0]]``.  Same certificate.  With
        ``start = (π, μ)`` (the previous step's answer) Newton starts there instead."""
        eps = self.eps
        E_flat, E_u, dsyev, dgesv = _E_FLAT, _E_U, _dsyev, _dgesv
        if start is not None:
            pi, mu = start
        else:
            a = u.dot(E_u).reshape(_N, 4).dot(u)  # ∇_π uᵀP(π)u
            w_, info = _dtrtrs(Rf, a, 0, 1)  # R⁻ᵀ a (lower=0, trans=1; positional: cheaper in f2py)
            if info != 0:
                return None
            Ginv_a, info = _dtrtrs(Rf, w_, 0)
            denom = float(w_.dot(w_))
            if not denom > 0.0:
                return None
            mu = (eps - float(a.dot(pi_ls))) / denom
            pi = pi_ls + mu * Ginv_a
        K, K_tl, K_col, K_row = self._K11, self._K11_tl, self._K11_col, self._K11_row
        rhs, rhs_top = self._rhs11, self._rhs11_top
        rtz_norm = math.sqrt(float(Rtz.dot(Rtz)))
        prev_err = math.inf
        for it in range(1, self.newton_max_iter + 1):
            lam, V, info = dsyev(E_flat.dot(pi).reshape(4, 4, order="F"))
            if info != 0:
                return None
            lam0, lam1, lam2, lam3 = lam.tolist()
            lam_max = max(1.0, abs(lam3))
            if not lam1 - lam0 > 1e-9 * lam_max:
                return None  # multiple smallest eigenvalue (or NaN): not a rank-one face
            C = V[:, 0].dot(E_u).reshape(_N, 4).dot(V)  # C[:, j] = c_j, C[:, 0] = a
            a = C[:, 0]
            stat = G.dot(pi) - (Rtz + mu * a)
            feas = lam0 - eps
            stat_norm = math.sqrt(float(stat.dot(stat)))
            if (  # the certificate, evaluated at this π
                abs(feas) <= 1e-12 * lam_max
                and mu >= 0.0
                and stat_norm <= 1e-10 * (rtz_norm + mu * math.sqrt(float(a.dot(a))))
            ):
                self._last_mu = mu
                return pi, V[:, :1], it, lam0
            # Newton converges fast near a solution; give up early on a wrong face guess
            err = abs(feas) / lam_max + stat_norm / (rtz_norm + 1e-300)
            if it >= 4 and not err <= 0.5 * prev_err:
                return None
            prev_err = err
            if it == self.newton_max_iter:
                return None
            Cw = C[:, 1:]
            two_mu = 2.0 * mu
            curv = np.array([two_mu / (lam1 - lam0), two_mu / (lam2 - lam0), two_mu / (lam3 - lam0)])
            np.add(G, (Cw * curv).dot(Cw.T), out=K_tl)
            np.negative(a, out=K_col)
            K_row[:] = a
            np.negative(stat, out=rhs_top)
            rhs[_N] = -feas
            _, _, step, info = dgesv(K, rhs)
            if info != 0:
                return None
            pi = pi + step[:_N]
            mu += float(step[_N])
        return None  # pragma: no cover - the loop returns

    def _face_newton(
        self,
        G: FloatArray,
        Rtz: FloatArray,
        pi: FloatArray,
        r: int,
        U0: FloatArray | None = None,
        fit_multiplier: bool = False,
    ) -> tuple[FloatArray, FloatArray, int, float] | None:
        """Newton on the KKT system of the SDP restricted to an optimal face of rank r, with a
        certificate; returns ``(π, U, newton_steps, λ_min)`` or None.

        Unknowns π and the dual ``Z = U S Uᵀ`` (S ⪰ 0, r×r) on the span U of the r smallest
        eigenvectors of P(π).  Equations: ``Gπ − Rᵀz = A*(Z)`` (``A*(Z)_i = tr(E_i Z)``) and
        ``Uᵀ(P(π) − εI)U = 0``.  The Jacobian includes the curvature of the eigenspace,
        ``2 Σ_{j∉U} D_j S D_jᵀ/(λ_j − λ̄_U)`` with ``D_j[i, a] = u_aᵀE_i w_j``.  Start: at π with
        ``Z = 0`` (then the first step is the LS restricted to the face ``U0``: the fast path from
        ``π_ls``), or with S fitted to the stationarity equation (``fit_multiplier``: polishing a
        conic solution).  Accepted iterate (certificate, checked at that very π): the r smallest
        eigenvalues equal ε to 1e-12 (relative to max(1, λ_max)), the next one is separated by more
        than 1e-9, S ⪰ 0 and the stationarity residual is ≤ 1e-10 relative.  These are the
        optimality conditions of the convex SDP (primal feasible, dual Z ⪰ 0, complementary).
        """
        eps = self.eps
        pa, pb, weight, is_diag, flat_cols = _FACE_PAIRS[r]
        m = len(pa)
        K = np.zeros((_N + m, _N + m), order="F")
        rhs = np.empty(_N + m)
        rtz_norm = math.sqrt(float(Rtz @ Rtz))
        Z: FloatArray | None = None
        prev_err = math.inf
        for it in range(self.newton_max_iter + 1):
            P = (_E_FLAT @ pi).reshape(4, 4, order="F")
            lam, V, info = _dsyev(P)
            if info != 0:
                return None
            lam_l = lam.tolist()
            lam_max = max(1.0, abs(lam_l[3]))
            if r < 4 and not lam_l[r] - eps > 1e-9 * lam_max:
                return None  # the face guess is too small (or NaN)
            first = it == 0 and U0 is not None
            if first:  # the LS restricted to the given face U0 (S = 0: no curvature term)
                U = U0
                T = (U.T @ _E_U).reshape(r, _N, 4) @ np.column_stack([U0, V[:, r:]])
            else:
                U = V[:, :r]
                T = (U.T @ _E_U).reshape(r, _N, 4) @ V  # T[a, i, j] = u_aᵀ E_i v_j
            gmat = T.transpose(1, 0, 2).reshape(_N, 4 * r)[:, flat_cols] * weight  # (10, m)
            if Z is None:
                if fit_multiplier:
                    s_vec = np.linalg.lstsq(gmat, G @ pi - Rtz, rcond=None)[0]
                else:
                    s_vec = np.zeros(m)
                S = np.zeros((r, r))
                S[pa, pb] = s_vec
                S[pb, pa] = s_vec
            else:
                S = U.T @ Z @ U
                s_vec = S[pa, pb]
            stat = G @ pi - (Rtz + gmat @ s_vec)
            if first:
                M = U.T @ P @ U
                feas = (M[pa, pb] - eps * is_diag) * weight
            else:
                feas = (lam[pa] - eps) * is_diag  # U are eigenvectors: M = diag(λ₁ … λ_r)
            stat_norm = math.sqrt(float(stat @ stat))
            stat_scale = rtz_norm + math.sqrt(float(s_vec @ (gmat.T @ gmat) @ s_vec))
            feas_max = float(np.abs(feas).max())
            if not first:
                if r == 1:
                    s_min = float(S[0, 0])
                elif r == 2:
                    s_min = 0.5 * (S[0, 0] + S[1, 1]) - math.hypot(0.5 * (S[0, 0] - S[1, 1]), S[0, 1])
                else:
                    s_min = float(_dsyev(S, compute_v=0)[0][0])
                if (
                    feas_max <= 1e-12 * lam_max
                    and s_min >= -1e-12 * max(1.0, float(np.abs(S).max()))
                    and stat_norm <= 1e-10 * stat_scale
                ):
                    self._last_mu = float(S[0, 0]) if r == 1 else None
                    return pi, U, it, lam_l[0]
                # Newton converges fast near a solution; give up early on a wrong face guess
                err = feas_max / lam_max + stat_norm / max(stat_scale, 1e-300)
                if it >= 4 and not err <= 0.5 * prev_err:
                    return None
                prev_err = err
            if it == self.newton_max_iter:
                return None
            # Jacobian: [[G + Σ_j 2 D_j S D_jᵀ/(λ_j − λ̄), −gmat], [gmatᵀ, 0]]
            if first or r == 4:
                K[:_N, :_N] = G
            else:
                L = T[:, :, r:].transpose(1, 2, 0).reshape(_N, (4 - r) * r)  # [i, j r + a] = D_j[i, a]
                w = 2.0 / (lam[r:] - sum(lam_l[:r]) / r)
                np.add(G, L @ np.kron(np.diag(w), S) @ L.T, out=K[:_N, :_N])
            K[:_N, _N:] = -gmat
            K[_N:, :_N] = gmat.T
            rhs[:_N] = -stat
            rhs[_N:] = -feas
            _, _, step, info = _dgesv(K, rhs)
            if info != 0:
                return None
            pi = pi + step[:_N]
            s_vec = s_vec + step[_N:]
            S = np.zeros((r, r))
            S[pa, pb] = s_vec
            S[pb, pa] = s_vec
            Z = U @ S @ U.T
        return None  # pragma: no cover - the loop returns
