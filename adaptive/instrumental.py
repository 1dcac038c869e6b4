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
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

FloatArray = NDArray[np.float64]


def _plain(value: object) -> str:
    """A numpy scalar as the Python number it holds (messages never print ``np.int64(3)``)."""
    return repr(value.item() if isinstance(value, np.generic) else value)


__all__ = ["LaggedInstruments"]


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
