"""One fit of the streaming estimator: the recursive QR of the rows (docs/estimation.md#recursive-qr),
the optional instrumental-variable sums (docs/estimation.md#instrumental-variables) and whether the
fit is excited, as one copyable object.  The change manager banks fits and resumes them as a whole,
so the IV sums always follow the least-squares rows they belong to.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from adaptive.instrumental import LaggedInstruments
from adaptive.recursive import RecursiveQR

FloatArray = NDArray[np.float64]

__all__ = ["Fit"]


class Fit:
    """The recursive QR ``qr`` (10 parameters, forgetting λ), the IV sums ``iv`` (None: least
    squares only) and ``excited`` (the last solve found the fit determined; used to skip the
    excitation test without forgetting and to decide whether a fit is worth banking).

    Arguments:
        forgetting: λ ∈ (0, 1] (validated by the estimator).
        iv_memory: None (no instruments) or the memory [blocks] of the lagged instruments.
    """

    def __init__(self, forgetting: float, iv_memory: int | None = None) -> None:
        self.qr = RecursiveQR(10, forgetting)
        self.iv = None if iv_memory is None else LaggedInstruments(10, forgetting, max_lag=iv_memory)
        self.excited = False

    @property
    def n_rows(self) -> int:
        return self.qr.n_rows

    @property
    def rss(self) -> float:
        return self.qr.rss

    def reset(self) -> None:
        """Forget every row (QR and IV sums)."""
        self.qr.reset()
        if self.iv is not None:
            self.iv.reset()
        self.excited = False

    def copy(self, with_iv: bool = True) -> Fit:
        """An independent copy (``with_iv=False``: without IV sums, which a resumed copy restarts)."""
        out = Fit.__new__(Fit)
        out.qr = self.qr.copy()
        out.iv = self.iv.copy() if with_iv and self.iv is not None else None
        out.excited = self.excited
        return out

    def add_block(self, block: FloatArray, flat: FloatArray, t: float, messages: list[str]) -> bool:
        """Add the block ``[H̄ | T̄]`` (6 × 11; ``flat``: its (66,) view) to the QR; False (and a
        message) if it is not fitted.

        A block whose squared entries sum to a finite value goes through the unchecked update
        (its QR cannot overflow then); anything else (non-finite or overflowing rows from absurd
        inputs) through the checked :meth:`RecursiveQR.update`, which rolls back and raises.  A
        compiled QR (:meth:`RecursiveQR.use_kernels`) makes that test itself.
        """
        qr = self.qr
        if qr._kernel is not None:  # compiled: the kernel tests the entries first
            try:
                qr.update_unchecked(block)
                return True
            except ValueError as exc:
                if math.isfinite(flat.dot(flat)):  # the QR itself failed: the factor is invalid
                    qr.reset()
                    self.excited = False
                    messages.append(f"t = {t:.6g} s: regressor block not fitted ({exc}); the fit was reset")
                    return False
                # non-finite entries (the state is unchanged): the checked update below reports them
        elif math.isfinite(flat.dot(flat)):  # (ndarray.dot: cheaper than ``@`` here)
            try:
                self.qr.update_unchecked(block)
            except ValueError as exc:  # not expected for such a block; the factor is invalid now
                self.qr.reset()
                self.excited = False
                messages.append(f"t = {t:.6g} s: regressor block not fitted ({exc}); the fit was reset")
                return False
            return True
        try:
            self.qr.update(block[:, :10], block[:, 10])
        except ValueError as exc:  # non-finite row (overflow of absurd inputs): not fitted
            messages.append(f"t = {t:.6g} s: regressor block not fitted ({exc})")
            return False
        return True

    def add_instruments(self, H: FloatArray, T: FloatArray, lag: int) -> None:
        """Add a fitted block to the IV sums (no-op without instruments)."""
        if self.iv is not None:
            self.iv.add(H, T, lag)
