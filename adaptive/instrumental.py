"""Recursive instrumental-variable (IV) least squares for regressors that are noisy themselves.

Least squares on rows ``H_k π ≈ T_k`` is unbiased when the noise is in ``T_k`` only (wrench
*measurement* noise, docs/experiments.md#noise-model). When the noise moves the body instead
(actuation noise: the applied wrench differs randomly from the commanded one the estimator is given;
or process noise), the poses, hence the regressor ``H_k`` built from them, are correlated with the
residual of the same rows, and least squares is biased: it shrinks the inertia of light robots
(README, "Known limits"). An instrument ``Z_k`` correlated with ``H_k`` but not with that residual
removes the bias. Here ``Z_k = H_{k−L}``: the regressor block ``L`` blocks earlier, whose poses end
before the noise in block k's residual begins (``L`` larger than the block's stencil plus twice any
pose-smoothing delay), while a smooth excitation keeps it correlated with ``H_k``.

With the sums ``S_zz = Σ λ^j Z_jᵀZ_j``, ``S_zh = Σ λ^j Z_jᵀH_j``, ``S_zt = Σ λ^j Z_jᵀT_j`` and the
Cholesky factor ``S_zz = L Lᵀ``, the (just-identified) IV estimate ``π = S_zh⁻¹ S_zt`` minimises

    ‖A π − b‖²,    A = L⁻¹ S_zh,  b = L⁻¹ S_zt,

so ``(R, z)`` from the QR of ``A`` (``A = Q R``, ``z = Qᵀ b``) play the part of the LS factors:
the consistent estimate is the SDP ``min ‖Rπ − z‖ s.t. P(π) ⪰ εI`` in this metric, and
``σ² (RᵀR)⁻¹ = σ² S_zh⁻¹ S_zz S_zh⁻ᵀ`` is the IV estimate's covariance for white rows.
The price of removing the bias is variance: IV is less efficient than least squares where least
squares is unbiased.

**Instruments from the reference trajectory** (:class:`ReferenceInstruments`, for the docking
agent's mass and CoM).

In closed loop the least-squares fit on noisy poses is biased (errors in variables made worse by
the feedback: the controller pushes the body after the noisy measured pose, so the regressor's
noise correlates with the true motion and with the commanded wrench;
docs/docking.md#where-the-excess-error-comes-from).  The rows of the *reference* trajectory are
known to the agent and free of that noise: they are an instrument.  For the fit's row blocks
``H_j``, ``T_j`` at node times ``t_j`` and the reference's regressor ``Z_j`` at the same nodes,
the just-identified IV estimate is

    θ_IV = (Σ Z_jᵀ H_j)⁻¹ Σ Z_jᵀ T_j.

:class:`ReferenceInstruments` fits the four parameters ``θ = [m c, m]`` this way, with the
inertia columns moved to the right-hand side at the model's inertia, and ``Z_j`` the Newton–Euler
columns of ``[m c, m]`` of the reference motion (:func:`reference_mass_columns`, the limit of the
DQVI4 rows): the docking reference rotates too little to instrument the inertia.

**Honest precision.**  The rows' errors are correlated over the smoother's window and the stencil
(a moving average of the pose noise of ``q`` samples), and the closed loop adds its own slow
correlation, so the white-row covariance is far too small for young fits.  The covariance here is
the heteroskedasticity-and-autocorrelation-consistent sandwich

    V = A⁻¹ Ŝ A⁻ᵀ,   A = Σ Z_jᵀ H_j,   Ŝ = Γ₀ + Σ_{l=1..L} (1 − l/(L+1)) (Γ_l + Γ_lᵀ),
    Γ_l = Σ_j s_j s_{j+l}ᵀ,   s_j = Z_jᵀ (T_j − H_j π_IV)

(Newey–West, Bartlett weights: positive semidefinite by construction), with the bandwidth ``L``
in blocks given by the caller (the rows' correlation span).

**Weak instruments.**  Early after a change the reference has moved little and ``Z`` barely
predicts ``H``: the IV estimate is then biased towards least squares and its sandwich too small.
The test is the first stage's smallest canonical F statistic (Cragg–Donald form for ``K``
endogenous columns): ``F = λ_min((HᵀP_Z H)(HᵀM_Z H)⁻¹) (n_eff − K)/K``; the instrument is used
only when ``F`` exceeds the Staiger–Stock level 10 (the instrument explains the regressor ten
times better than chance, which bounds the IV bias to about a tenth of the least-squares bias).
``n_eff`` is the number of rows divided by a correlation time the caller gives: the first
stage's noise enters through ``Zᵀv``, a low-frequency projection of the rows' errors, and the
DQVI4 stencil's second difference leaves white pose noise almost no power there
(docs/docking.md#where-the-excess-error-comes-from), so counting the rows as white (1) does not
overstate F; dividing by the correlation time of the squared noise would.

**Bandwidth and the fixed-b correction.**  For a just-identified fit the scores sum to zero, so
a Bartlett estimate over a bandwidth that is a sizeable fraction ``b = L/n`` of the sample is
biased low by the factor ``1 − b + b²/3``; :func:`bartlett_long_run` divides it out, and no fit is
returned with fewer blocks than the bandwidth.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

FloatArray = NDArray[np.float64]


def _plain(value: object) -> str:
    """A numpy scalar as the Python number it holds (messages never print ``np.int64(3)``)."""
    return repr(value.item() if isinstance(value, np.generic) else value)


__all__ = [
    "WEAK_INSTRUMENT_F",
    "IVFit",
    "LaggedInstruments",
    "ReferenceInstruments",
    "bartlett_long_run",
    "iv_fit",
    "reference_mass_columns",
]


class LaggedInstruments:
    """Recursive IV sums with lagged regressor blocks as instruments (see the module docstring).

    Arguments:
        n_params: columns of H (10 for π).
        forgetting: λ ∈ (0, 1] of the sums (as :class:`adaptive.recursive.RecursiveQR`).
        max_lag: the largest lag [blocks] :meth:`add` may be asked for (the memory of past blocks).
    """

    def __init__(self, n_params: int = 10, forgetting: float = 1.0, max_lag: int = 128) -> None:
        if not isinstance(n_params, (int, np.integer)) or n_params < 1:
            raise ValueError(f"n_params: expected a positive integer, got {_plain(n_params)}")
        forgetting = float(forgetting)
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting: expected a factor in (0, 1], got {forgetting!r}")
        if not isinstance(max_lag, (int, np.integer)) or max_lag < 1:
            raise ValueError(f"max_lag: expected a positive integer, got {_plain(max_lag)}")
        self._n = int(n_params)
        self._lam = forgetting
        self._past: deque[FloatArray] = deque(maxlen=int(max_lag))
        self.reset()

    def reset(self) -> None:
        """Forget the sums and the past blocks."""
        n = self._n
        self._S_zz = np.zeros((n, n))
        self._S_zh = np.zeros((n, n))
        self._S_zt = np.zeros(n)
        self._past.clear()
        self.n_rows = 0

    def copy(self) -> LaggedInstruments:
        """An independent copy (sums and past blocks)."""
        out = LaggedInstruments.__new__(LaggedInstruments)
        out._n, out._lam = self._n, self._lam
        out._past = deque(self._past, maxlen=self._past.maxlen)  # the blocks themselves are never mutated
        out._S_zz, out._S_zh, out._S_zt = self._S_zz.copy(), self._S_zh.copy(), self._S_zt.copy()
        out.n_rows = self.n_rows
        return out

    def add(self, H: FloatArray, T: FloatArray, lag: int) -> None:
        """Add the block ``(H (k, n), T (k,))`` with the block ``lag`` blocks before it as its
        instrument (a block without one, near the start, only enters the memory)."""
        if not 1 <= lag <= self._past.maxlen:
            raise ValueError(f"lag: expected 1 … {self._past.maxlen} blocks, got {_plain(lag)}")
        past = self._past
        if len(past) >= lag:
            Z = past[-lag]
            if Z.shape != H.shape:
                raise ValueError(f"H: expected shape {Z.shape} like the earlier blocks, got {H.shape}")
            lam = self._lam
            ZT = Z.T
            if lam != 1.0:
                self._S_zz *= lam
                self._S_zh *= lam
                self._S_zt *= lam
            self._S_zz += ZT.dot(Z)
            self._S_zh += ZT.dot(H)
            self._S_zt += ZT.dot(T)
            self.n_rows += H.shape[0]
        past.append(np.array(H, dtype=float))

    def factors(self) -> tuple[FloatArray, FloatArray] | None:
        """``(R, z)`` (R upper triangular, C-ordered, (n, n); z (n,)) with ``‖Rπ − z‖²`` the IV
        objective, or None while the instruments do not determine π (no rows yet, or ``S_zz`` not
        positive definite)."""
        if self.n_rows < self._n:
            return None
        L, info = lapack.dpotrf(self._S_zz, 1, 0)  # lower, no clean (the upper part is unused)
        if info != 0:
            return None
        A, info = lapack.dtrtrs(L, self._S_zh, 1)
        if info != 0:
            return None
        b, info = lapack.dtrtrs(L, self._S_zt, 1)
        if info != 0:
            return None
        Q, R = np.linalg.qr(A)
        return np.ascontiguousarray(R), Q.T.dot(b)


# ============================================================ reference instruments
#: The first-stage F level below which the instrument is weak (Staiger–Stock rule of thumb).
WEAK_INSTRUMENT_F = 10.0


class IVFit:
    """An IV estimate: ``pi`` (10,), its sandwich covariance ``cov`` (10, 10), the first-stage
    ``first_stage_f`` and the number of blocks; :attr:`relative_std` as the LS result's."""

    __slots__ = ("cov", "first_stage_f", "n_blocks", "pi")

    def __init__(self, pi: FloatArray, cov: FloatArray, first_stage_f: float, n_blocks: int) -> None:
        self.pi, self.cov, self.first_stage_f, self.n_blocks = pi, cov, first_stage_f, n_blocks

    @property
    def standard_errors(self) -> FloatArray:
        return np.sqrt(np.maximum(np.diag(self.cov), 0.0))

    @property
    def relative_std(self) -> dict[str, float]:
        """``inertia`` ‖se(J₆)‖/‖Ĵ₆‖, ``mass`` se(m)/m̂, ``com_m`` ‖se(m r)‖/m̂ [m] (as
        :attr:`adaptive.results.EstimateResult.relative_std`)."""
        se, pi = self.standard_errors, self.pi
        m = abs(float(pi[9]))
        return {
            "inertia": float(np.linalg.norm(se[:6]) / np.linalg.norm(pi[:6])),
            "mass": float(se[9] / m) if m > 0 else math.inf,
            "com_m": float(np.linalg.norm(se[6:9]) / m) if m > 0 else math.inf,
        }


def bartlett_long_run(scores: FloatArray, bandwidth: int) -> FloatArray:
    """``Ŝ = Γ₀ + Σ_{l=1..L} (1 − l/(L+1)) (Γ_l + Γ_lᵀ)`` of ``scores (n, k)`` (Newey–West), in
    O(n k²) as ``Σ_j W_j W_jᵀ / (L+1)`` with ``W_j`` the sums of ``L+1`` consecutive zero-padded
    scores (each pair ``i, i'`` shares ``L + 1 − |i − i'|`` windows), divided by the fixed-b mean
    ``1 − b + b²/3`` (``b = L/n``) of the Bartlett estimator of mean-zero scores (Kiefer &
    Vogelsang), so that it stays unbiased when the bandwidth is a sizeable part of the sample."""
    n, k = scores.shape
    L = min(int(bandwidth), n - 1)
    padded = np.zeros((n + 2 * L + 1, k))
    padded[L + 1 : L + 1 + n] = scores
    c = np.cumsum(padded, axis=0)
    W = c[L + 1 :] - c[: -L - 1]
    b = L / n
    return (W.T @ W) / ((L + 1.0) * (1.0 - b + b * b / 3.0))


def _generalized_eigvals(a: FloatArray, b: FloatArray) -> FloatArray:
    """Eigenvalues (ascending) of ``a x = λ b x`` (symmetric ``a``, positive definite ``b``):
    the LAPACK call ``scipy.linalg.eigh(a, b, eigvals_only=True)`` makes (``dsygvd``, lower
    triangle), without its argument handling.  ValueError for non-finite entries, LinAlgError
    when LAPACK fails (``b`` not positive definite), as ``eigh``."""
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("array must not contain infs or NaNs")
    w, _, info = lapack.dsygvd(a, b, itype=1, jobz="N", uplo="L")
    if info != 0:
        raise np.linalg.LinAlgError(f"dsygvd info={info}")
    return w


def iv_fit(
    Z: FloatArray,
    H: FloatArray,
    T: FloatArray,
    bandwidth: int,
    correlation_time: float = 1.0,
) -> IVFit | None:
    """The IV fit of blocks ``H (n, k, K)``, ``T (n, k)`` with instruments ``Z (n, k, K)`` (module
    docstring), the HAC covariance with ``bandwidth`` blocks (:func:`bartlett_long_run`) and the
    first-stage F with ``n_eff = k n / correlation_time``.  None when the instruments do not
    determine π (singular ``ZᵀH`` or ``ZᵀZ``), with fewer blocks than ``bandwidth`` or too few
    effective rows."""
    if Z.shape != H.shape or H.ndim != 3 or T.shape != H.shape[:2]:
        raise ValueError(
            f"Z, H, T: expected (n, k, K), (n, k, K), (n, k), got {Z.shape}, {H.shape}, {T.shape}"
        )
    if int(bandwidth) != bandwidth or bandwidth < 0:
        raise ValueError(f"bandwidth: expected an integer >= 0 [blocks], got {bandwidth!r}")
    n, K = H.shape[0], H.shape[2]
    n_eff = H.shape[1] * n / max(float(correlation_time), 1.0)
    if n_eff <= K + 1 or n < max(int(bandwidth), 1):
        return None
    Zs, Hs, Ts = Z.reshape(-1, K), H.reshape(-1, K), T.reshape(-1)
    A = Zs.T @ Hs
    try:
        pi = np.linalg.solve(A, Zs.T @ Ts)
        HPH = A.T @ np.linalg.solve(Zs.T @ Zs, A)  # Hᵀ P_Z H
        A_inv = np.linalg.inv(A)
        lam = _generalized_eigvals(HPH, Hs.T @ Hs - HPH)  # against Hᵀ M_Z H
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not (np.all(np.isfinite(pi)) and np.all(np.isfinite(lam))):
        return None
    e = T - np.einsum("nij,j->ni", H, pi)  # (n, k)
    scores = np.einsum("nij,ni->nj", Z, e)  # (n, K)
    cov = A_inv @ bartlett_long_run(scores, int(bandwidth)) @ A_inv.T
    f_stat = float(lam[0]) * (n_eff - K) / K
    return IVFit(pi, 0.5 * (cov + cov.T), f_stat, n)


def _cross_rows(x: FloatArray, y: FloatArray) -> FloatArray:
    """``x × y`` of each row of ``x, y (n, 3)``: the products and differences of ``np.cross``
    (the same doubles) without its axis handling."""
    out = np.empty((len(x), 3))
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    y0, y1, y2 = y[:, 0], y[:, 1], y[:, 2]
    out[:, 0] = x1 * y2 - x2 * y1
    out[:, 1] = x2 * y0 - x0 * y2
    out[:, 2] = x0 * y1 - x1 * y0
    return out


def _skew(x: FloatArray) -> FloatArray:
    """``[x]×`` of each row of ``x (n, 3)``: (n, 3, 3)."""
    out = np.zeros((len(x), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -x[:, 2], x[:, 1], -x[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = x[:, 2], -x[:, 1], x[:, 0]
    return out


def reference_mass_columns(
    omega: FloatArray, v: FloatArray, omega_dot: FloatArray, v_dot: FloatArray
) -> FloatArray:
    """``(n, 6, 4)``: the Newton–Euler regressor's columns of ``[m c, m]`` for the body wrench
    ``[τ about B; F]`` of the reference motion (body frame, B's velocity ``v``):
    ``F = m a + (ω̇× + ω×ω×) c`` and ``τ = J ω̇ + ω×Jω + c × a`` with ``a = v̇ + ω × v``.  The
    instrument of :class:`ReferenceInstruments` (the estimator's DQVI4 rows are the discrete
    form of the same equations)."""
    a = v_dot + _cross_rows(omega, v)
    W = _skew(omega)
    Z = np.zeros((len(a), 6, 4))
    Z[:, :3, :3] = -_skew(a)
    Z[:, 3:, :3] = _skew(omega_dot) + W @ W
    Z[:, 3:, 3] = a
    return Z


class ReferenceInstruments:
    """Reference-instrumented mass and first moment of an estimator's current fit (module docstring).

    The agent gives it the reference pose of every control step (:meth:`record`), the start of each
    new fit (:meth:`restart`), and asks for :meth:`fit` with the estimator's kept rows
    (``OnlineEstimator(keep_rows=True).rows``) and the inertia about B of the model in force.  The
    inertia columns go to the right-hand side with that inertia (the docking motion hardly
    rotates, so the inertia is the weak part and partial adoption takes only mass and CoM), and
    the IV fit is over the four columns ``[m c, m]`` with the reference's own four columns as
    instruments.

    Arguments:
        h: the control interval [s] (regular steps ``t = k h``).
        refit_every: :meth:`usable_mass_com` fits again after this many recorded steps (and
            repeats its last answer in between).
    """

    def __init__(self, h: float, refit_every: int = 20) -> None:
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"h: expected a positive sample interval [s], got {h!r}")
        if int(refit_every) != refit_every or refit_every < 1:
            raise ValueError(f"refit_every: expected a positive integer [steps], got {refit_every!r}")
        self.h = float(h)
        self.refit_every = int(refit_every)
        self._age = self.refit_every
        self._usable: tuple[float, ...] | None = None
        #: the sandwich standard error [kg] of the mass of the last usable fit (0 before one)
        self.mass_se = 0.0
        #: the last IV fit of :meth:`usable_mass_com`, usable or not (None before one, or undetermined)
        self.last_fit: IVFit | None = None
        self._states: dict[int, tuple[float, ...]] = {}
        self._t_from = math.inf
        self._rows_ref: object = None
        self._next = 0
        self._clear_blocks()

    def _clear_blocks(self) -> None:
        self._n = 0
        self._Z = np.empty((256, 6, 4))  # the reference's [m c, m] columns, grown by doubling
        # the rows' inertia and [m c, m] columns apart (contiguous: the fit reads them as they are)
        self._HJ = np.empty((256, 6, 6))
        self._Hm = np.empty((256, 6, 4))
        self._T = np.empty((256, 6))

    def _append(self, Z: FloatArray, H: FloatArray, T: FloatArray) -> None:
        n, k = self._n, len(Z)
        if n + k > len(self._T):
            cap = 2 * (n + k)
            self._Z = np.concatenate([self._Z[:n], np.empty((cap - n, 6, 4))])
            self._HJ = np.concatenate([self._HJ[:n], np.empty((cap - n, 6, 6))])
            self._Hm = np.concatenate([self._Hm[:n], np.empty((cap - n, 6, 4))])
            self._T = np.concatenate([self._T[:n], np.empty((cap - n, 6))])
        self._Z[n : n + k], self._T[n : n + k] = Z, T
        self._HJ[n : n + k], self._Hm[n : n + k] = H[:, :, :6], H[:, :, 6:]
        self._n = n + k

    def record(self, t: float, twist_B: Sequence[float], twist_dot_B: Sequence[float]) -> None:
        """The reference's body twist ``[ω; v]`` and its derivative at step time ``t`` [s]."""
        self._states[round(t / self.h)] = (*twist_B, *twist_dot_B)
        self._age += 1

    def restart(self, t_from: float) -> None:
        """A new fit from rows after ``t_from`` [s] (a change); forgets the blocks gathered."""
        self._t_from = float(t_from)
        k_from = round(self._t_from / self.h) if math.isfinite(self._t_from) else 0
        self._states = {k: x for k, x in self._states.items() if k >= k_from}  # older: never read
        self._usable = None
        self.last_fit = None
        self._clear_blocks()
        self._rows_ref = None

    def _sync(self, rows: list[tuple[float, FloatArray, FloatArray]]) -> None:
        """Take the rows added since the last call (all of them after a replay, a new list)."""
        if rows is not self._rows_ref or self._next > len(rows):
            self._rows_ref, self._next = rows, 0
            self._clear_blocks()
        new = [r for r in rows[self._next :] if r[0] > self._t_from]
        self._next = len(rows)
        if not new:
            return
        h, states = self.h, self._states
        keep = [i for i, r in enumerate(new) if round(r[0] / h) in states]
        if not keep:
            return
        X = np.array([states[round(new[i][0] / h)] for i in keep])
        self._append(
            reference_mass_columns(X[:, 0:3], X[:, 3:6], X[:, 6:9], X[:, 9:12]),
            np.array([new[i][1] for i in keep]),
            np.array([new[i][2] for i in keep]),
        )

    def fit(
        self,
        rows: list[tuple[float, FloatArray, FloatArray]],
        inertia6: Sequence[float],
        bandwidth: int,
        correlation_time: float,
    ) -> IVFit | None:
        """The IV fit of ``θ = [m c, m]`` (``pi`` (4,)) on the current fit's rows, with the inertia
        columns at ``inertia6`` (see the class docstring); None while undetermined."""
        if not math.isfinite(self._t_from):
            return None
        self._sync(rows)
        n = self._n
        if n == 0:
            return None
        T4 = self._T[:n] - self._HJ[:n].reshape(-1, 6).dot(np.asarray(inertia6, dtype=float)).reshape(n, 6)
        return iv_fit(self._Z[:n], self._Hm[:n], T4, bandwidth, correlation_time)

    def usable_mass_com(
        self, estimator: object, inertia6: Sequence[float], tol: float
    ) -> tuple[float, ...] | None:
        """``(m, c_x, c_y, c_z)`` of the IV fit of ``estimator``'s current fit (an
        :class:`~adaptive.estimator.OnlineEstimator` with ``keep_rows``) when it is usable: a
        strong instrument (F ≥ :data:`WEAK_INSTRUMENT_F`), ``m > 0`` and sandwich standard errors
        ``se(m)/m`` and ``‖se(m c)‖/m`` [m] at most ``tol``; else None.  Fitted again every
        ``refit_every`` steps.  The bandwidth is twice the rows' noise span (the smoother's
        window plus the DQVI4 stencil's 4 intervals: Bartlett's weights stay ≥ ½ across it); the
        first-stage F counts the rows as white (module docstring)."""
        if self._age < self.refit_every:
            return self._usable
        self._age = 0
        window = estimator.row_noise_span[0]  # type: ignore[attr-defined]
        fit = self.fit(estimator.rows, inertia6, 2 * (window + 4), 1.0)  # type: ignore[attr-defined]
        self._usable, self.last_fit = None, fit
        if fit is None or not fit.first_stage_f >= WEAK_INSTRUMENT_F or not fit.pi[3] > 0.0:
            return None
        se = fit.standard_errors
        m = float(fit.pi[3])
        if se[3] / m <= tol and float(np.linalg.norm(se[:3])) / m <= tol:
            self._usable = (m, *fit.pi[:3].tolist())
            self.mass_se = float(se[3])
        return self._usable
