"""The IV fit's first-stage eigenvalues, taken from LAPACK directly
(:func:`adaptive.instrumental._generalized_eigvals`), equal scipy.linalg.eigh's bit for bit, with
the same errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eigh

from adaptive.instrumental import _generalized_eigvals, iv_fit


def _blocks(rng: np.random.Generator, n: int, strength: float = 1.0):
    """Instruments Z, endogenous H = strength·Z·M + noise correlated with T's error, T."""
    Z = rng.normal(size=(n, 6, 4)).cumsum(axis=0) * 0.1  # slowly varying, as a reference motion
    v = rng.normal(size=(n, 6))
    H = strength * Z @ rng.normal(size=(4, 4)) + 0.3 * v[:, :, None] * rng.normal(size=(1, 1, 4))
    H = H + 0.2 * rng.normal(size=H.shape)
    T = H @ np.array([0.2, -0.1, 0.05, 3.0]) + 0.5 * v + 0.1 * rng.normal(size=(n, 6))
    return Z, H, T


def test_generalized_eigvals_equal_scipy_eigh_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(50):
        X, Y = rng.normal(size=(6, 4)), rng.normal(size=(9, 4))
        a, b = X.T @ X, Y.T @ Y + 0.1 * np.eye(4)
        assert np.array_equal(_generalized_eigvals(a, b), eigh(a, b, eigvals_only=True))
    with pytest.raises(ValueError):
        _generalized_eigvals(np.full((4, 4), np.nan), np.eye(4))
    with pytest.raises(np.linalg.LinAlgError):
        _generalized_eigvals(np.eye(4), -np.eye(4))


def test_iv_fit_first_stage_f_as_with_scipy_eigh():
    Z, H, T = _blocks(np.random.default_rng(4), 200)
    fit = iv_fit(Z, H, T, 12)
    assert fit is not None
    Zs, Hs = Z.reshape(-1, 4), H.reshape(-1, 4)
    A = Zs.T @ Hs
    HPH = A.T @ np.linalg.solve(Zs.T @ Zs, A)
    lam = eigh(HPH, Hs.T @ Hs - HPH, eigvals_only=True)
    assert fit.first_stage_f == float(lam[0]) * (6 * 200 - 4) / 4
