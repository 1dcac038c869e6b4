"""The consistency SDP in clarabel's conic form, built once and updated in place.

``min ‖Mπ − y‖₂ s.t. P(π) ⪰ εI`` becomes, with ``x = [π; t]`` (docs/consistency.md#clarabel-form),
``min t`` s.t. ``[t; Mπ − y] ∈ SOC`` and ``svec(P(π) − εI) ∈ PSDTriangle(4)``.  The CSC pattern of
``A`` (upper-triangular M block with explicit zeros, the −1 of t, the constant −B block of
:func:`pseudo_inertia_svec_matrix`) is built once; each solve writes the 55 entries of M and the
right-hand side into the existing arrays and calls ``solver.update(A=…, b=…)`` (clarabel ≥ 0.7
with presolve and chordal decomposition disabled), so the KKT structure is never rebuilt.
clarabel is called directly, never through cvxpy.
"""

from __future__ import annotations

import math

import clarabel
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from adaptive.inertia import pseudo_inertia_basis

FloatArray = NDArray[np.float64]

__all__ = ["SVEC_I4", "ClarabelProblem", "default_clarabel_settings", "pseudo_inertia_svec_matrix"]

_SQRT2 = math.sqrt(2.0)
_N = 10  # parameters

#: ``svec(I₄)`` in clarabel's order (upper triangle column by column).
SVEC_I4 = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])

#: clarabel's svec order of a symmetric 4×4 matrix: the upper triangle column by column.
_SVEC_ORDER = [(i, j) for j in range(4) for i in range(j + 1)]


def pseudo_inertia_svec_matrix() -> FloatArray:
    """The 10×10 matrix B with ``svec(P(π)) = B π`` (docs/consistency.md#clarabel-form), from the
    basis of :func:`adaptive.inertia.pseudo_inertia`: clarabel's svec order
    (0,0),(0,1),(1,1),(0,2),(1,2),(2,2),(0,3),(1,3),(2,3),(3,3), off-diagonals times √2."""
    basis = pseudo_inertia_basis()
    return np.array([[E[i, j] * (1.0 if i == j else _SQRT2) for E in basis] for i, j in _SVEC_ORDER])


def default_clarabel_settings() -> clarabel.DefaultSettings:
    """clarabel settings used by :class:`~adaptive.sdp.ConsistentLeastSquares`.

    * ``presolve_enable``, ``chordal_decomposition_enable`` and ``input_sparse_dropzeros`` off:
      required for in-place data updates.
    * ``tol_gap_abs = tol_gap_rel = tol_feas = 1e-10`` (defaults 1e-8): with the defaults the
      objective and λ_min(P) miss the tolerances of the cvxpy/SCS comparison
      (docs/consistency.md#checks); the tighter gap costs about two interior-point iterations.
      Optimal faces of rank 2–3 (very inconsistent data) then sometimes end ``AlmostSolved``,
      which the caller accepts after its λ_min check.
    * iterative refinement and equilibration stay on (defaults): without them degenerate problems
      end ``InsufficientProgress``, ``NumericalError`` or ``AlmostSolved`` more often.
    * ``verbose = False``; ``max_iter = 50`` (a handful more than a normal solve needs), so a
      stalled solve fails fast.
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


class ClarabelProblem:
    """One clarabel instance (built at the first solve, which also fixes clarabel's
    equilibration; updated in place afterwards) for ``min ‖Mπ − y‖ s.t. P(π) ⪰ εI`` with a fixed pattern of M:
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
