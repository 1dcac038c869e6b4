"""Certified active-set Newton for the consistency SDP ``min ‖Rπ − z‖₂ s.t. P(π) ⪰ εI``.

At the optimum the r smallest eigenvalues of ``P(π)`` equal ε (a face of rank r, usually 1;
2–3 when the data are very inconsistent), and the optimum solves the smooth KKT system
``RᵀRπ − Rᵀz = A*(U S Uᵀ)``, ``Uᵀ(P(π) − εI)U = 0`` (U the r smallest eigenvectors,
``A*(Z)_i = tr(E_i Z)``, ``P(π) = Σ π_i E_i`` with the basis of
:func:`adaptive.inertia.pseudo_inertia_basis`), which a few Newton steps solve
(docs/consistency.md#active-set-newton).  An answer is returned only with a *certificate* of
global optimality for the convex SDP: ``S ⪰ 0``, the r smallest eigenvalues equal ε to 1e-12
(relative to max(1, λ_max)), the next one separated, and a relative stationarity residual
≤ 1e-10.  With ``Z = U S Uᵀ ⪰ 0`` these are the SDP's optimality conditions (primal
feasibility, dual feasibility, complementarity); without a certificate the caller falls back to
the conic solver.

P(π) is evaluated here as ``Σ π_i E_i`` (one matrix-vector product, Fortran order for LAPACK),
the same linear map as :func:`adaptive.inertia.pseudo_inertia`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from adaptive.inertia import pseudo_inertia_basis

FloatArray = NDArray[np.float64]

__all__ = ["ActiveSetNewton", "NewtonAnswer", "pseudo_inertia_linear"]

_N = 10  # parameters

_dtrtrs = lapack.dtrtrs
_dsyev = lapack.dsyev
_dgesv = lapack.dgesv

#: ``(π, U, newton_steps, λ_min)``: a certified optimum, its face (4×r) and λ_min(P(π)).
NewtonAnswer = tuple[FloatArray, FloatArray, int, float]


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

_E = pseudo_inertia_basis()
_E_FLAT = np.ascontiguousarray(_E.reshape(10, 16).T)  # (16, 10): vec(P(π)) = _E_FLAT @ π
_E_U = np.ascontiguousarray(_E.transpose(1, 0, 2).reshape(4, 40))  # (u @ _E_U)[4k + j] = (uᵀE_k)_j


def pseudo_inertia_linear(pi: FloatArray) -> FloatArray:
    """``P(π) = Σ π_i E_i`` (4×4, Fortran order), the basis expansion used by the Newton steps."""
    return (_E_FLAT @ pi).reshape(4, 4, order="F")


class ActiveSetNewton:
    """Face-Newton solver with certificate (see the module doc).

    Arguments:
        eps: margin ε of the constraint.
        max_iter: Newton steps per attempt.

    ``last_mu`` is the multiplier of the last certified rank-one answer (a warm start the caller
    may pass back through :meth:`try_faces`); it is updated by every certified answer.
    """

    def __init__(self, eps: float, max_iter: int = 8):
        self.eps = float(eps)
        self.newton_max_iter = int(max_iter)
        self.last_mu: float | None = None
        self._K11 = np.zeros((_N + 1, _N + 1), order="F")  # rank-one Newton work arrays and views
        K = self._K11
        self._K11_tl, self._K11_col, self._K11_row = K[:_N, :_N], K[:_N, _N], K[_N, :_N]
        self._rhs11 = np.empty(_N + 1)
        self._rhs11_top = self._rhs11[:_N]

    def try_faces(
        self,
        G: FloatArray,
        Rtz: FloatArray,
        Rf: FloatArray,
        pi_ls: FloatArray,
        U_last: FloatArray | None,
        pi_last: FloatArray | None,
    ) -> NewtonAnswer | None:
        """Face-Newton attempts for ``G = RᵀR``, ``Rtz = Rᵀz`` (``Rf``: R in Fortran order, upper
        triangle read; ``pi_ls = R⁻¹z``), cheapest first, each abandoned as soon as Newton stops
        converging fast: after a rank-one answer (``U_last`` 4×1, ``pi_last`` and
        :attr:`last_mu`), Newton from it (π, μ); then the LS restricted to the last face (rank r₀;
        1 without one) from π_ls; then rank r₀ + 1 if r₀ = 1 else r₀ − 1, with the r smallest
        eigenvectors of the last answer's P (of P(π_ls) without one) as the face guess."""
        r0 = 1 if U_last is None else U_last.shape[1]
        if r0 == 1 and U_last is not None and pi_last is not None and self.last_mu is not None:
            out = self.newton_rank1(G, Rtz, Rf, pi_ls, U_last[:, 0], start=(pi_last, self.last_mu))
            if out is not None:
                return out
        basis = pi_last if U_last is not None and pi_last is not None else pi_ls
        V = None
        for r in (r0, 2 if r0 == 1 else r0 - 1):
            if r == r0 and U_last is not None:
                U0 = U_last
            else:
                if V is None:
                    _, V, info = _dsyev(pseudo_inertia_linear(basis))
                    if info != 0:
                        return None
                U0 = V[:, :r]
            if r == 1:
                out = self.newton_rank1(G, Rtz, Rf, pi_ls, U0[:, 0])
            else:
                out = self.face_newton(G, Rtz, pi_ls, r, U0)
            if out is not None:
                return out
        return None

    def polish(self, R: FloatArray, z: FloatArray, x: FloatArray) -> NewtonAnswer | None:
        """Face-Newton from a conic solution x of ``min ‖Rπ − z‖`` (R upper triangular; entries
        below the diagonal ignored): the face rank is the number of eigenvalues of P(x) within
        1e-5·max(1, λ_max) of ε; S is fitted to the stationarity equation at x."""
        lam, _, info = _dsyev(pseudo_inertia_linear(x), compute_v=0)
        if info != 0:
            return None
        r = int(np.sum(lam - self.eps <= 1e-5 * max(1.0, abs(float(lam[3])))))
        if not 1 <= r <= 3:
            return None
        Ru = np.triu(R)
        return self.face_newton(Ru.T @ Ru, Ru.T @ z, x, r, fit_multiplier=True)

    def newton_rank1(
        self,
        G: FloatArray,
        Rtz: FloatArray,
        Rf: FloatArray,
        pi_ls: FloatArray,
        u: FloatArray,
        start: tuple[FloatArray, float] | None = None,
    ) -> NewtonAnswer | None:
        """:meth:`face_newton` for r = 1 (the common case), written with few array operations.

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
                self.last_mu = mu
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

    def face_newton(
        self,
        G: FloatArray,
        Rtz: FloatArray,
        pi: FloatArray,
        r: int,
        U0: FloatArray | None = None,
        fit_multiplier: bool = False,
    ) -> NewtonAnswer | None:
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
                    self.last_mu = float(S[0, 0]) if r == 1 else None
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
