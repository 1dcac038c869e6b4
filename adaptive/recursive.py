"""Recursive economy QR least squares with exponential forgetting (docs/estimation.md#recursive-qr).

The estimator stacks regressor rows ``H_k`` (k × n) and targets ``T_k`` (k,) one block per control
step and needs ``π̂ = argmin Σ_k λ^(K−1−k) ‖H_k π − T_k‖²`` after every block.  Instead of keeping
the rows, :class:`RecursiveQR` keeps the upper-triangular factor of the *augmented* data matrix

    R_aug = [[R, z], [0, ρ]]   (n+1 × n+1),   with   ‖Hπ − T‖² = ‖Rπ − z‖² + ρ²,

so ``rss = ρ²`` is the residual sum of squares of the LS solution ``π̂ = R⁻¹ z``.  Each block is
one Householder QR (LAPACK ``dgeqrf``) of ``[√λ R_aug; H_k T_k]``, which is the update
``[√λR; H_k] = Q R'``, ``z' = Q₁ᵀ[√λz; T_k]``, ``rss' = λ rss + ‖[√λz; T_k]‖² − ‖z'‖²`` written
without the cancellation of the last formula (the new residual is read off the factor).

For a hot loop that validates its own data, :meth:`RecursiveQR.update_unchecked` takes a ready
``[H | T]`` block (LAPACK called with positional arguments, cheaper than keywords) and
:meth:`RecursiveQR.factors_view` reads ``(R, z)`` without copies; benchmarks/bench_sdp.py times
them against ``np.linalg.qr`` on the same stack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

FloatArray = NDArray[np.float64]

__all__ = ["DEFAULT_RCOND_TOL", "LeastSquaresSolution", "QRState", "RecursiveQR"]

#: Default threshold on the reciprocal condition number of R (LAPACK ``dtrcon``, 1-norm estimate
#: of ``1/(‖R‖₁‖R⁻¹‖₁)``, within a factor n of ``σ_min(R)/σ_max(R)``).  Below it the information
#: matrix ``RᵀR`` (condition number ≈ rcond⁻²) is numerically singular for double precision and
#: :meth:`RecursiveQR.solve` reports rank deficiency instead of returning a solution.  A robot at
#: rest or translating without rotating gives rcond = 0 (exactly zero columns); an excited fit
#: is many orders of magnitude above it within a few blocks (docs/estimation.md#excitation-test).
#: An estimator wanting an "insufficient excitation" threshold passes a larger ``rcond_tol``.
DEFAULT_RCOND_TOL = 1e-10

_dgeqrf = lapack.dgeqrf
_dtrtrs = lapack.dtrtrs
_dtrcon = lapack.dtrcon


@dataclass(slots=True)
class LeastSquaresSolution:
    """Result of :meth:`RecursiveQR.solve`.

    ``pi`` is the unconstrained LS solution ``R⁻¹ z`` (n,), or ``None`` when R is rank deficient
    (``rank_ok`` False: ``rcond < rcond_tol`` or no rows yet); ``rcond`` is the reciprocal
    condition-number estimate of R (0 when R is singular).  (A slots dataclass, cheap to create
    on the hot path: treat it as read-only.)
    """

    pi: FloatArray | None
    rank_ok: bool
    rcond: float


class QRState(NamedTuple):
    """Immutable snapshot of a :class:`RecursiveQR` (see :meth:`RecursiveQR.snapshot`): the
    augmented factor (read-only, (n+1) × (n+1)) and the row counts.  (A named tuple: built on
    every tentative update of the change detector, and cheaper to build than a frozen dataclass.)"""

    r_aug: FloatArray
    n_rows: int
    effective_rows: float


class _Stack(NamedTuple):
    """Fortran-ordered work stack ``[R_aug; H_k T_k]`` ((n+1+k) × (n+1)) for blocks of k rows and
    its precomputed views (creating a view is not free, so the hot path reuses these)."""

    W: FloatArray
    flat: FloatArray  # all of W, 1-D in memory order
    lower: NDArray[np.intp]  # flat indices of the strictly lower triangle of the top (n+1)×(n+1)
    bottom: FloatArray  # W[n+1:], the block rows [H_k T_k]
    block_shape: tuple[int, int]  # (k, n+1)
    views: tuple[FloatArray, FloatArray]  # read-only (R, z) = (W[:n, :n], W[:n, n])
    top: FloatArray  # W[:n+1], the augmented factor R_aug

    @staticmethod
    def zeros(n: int, k: int) -> _Stack:
        n1 = n + 1
        W = np.zeros((n1 + k, n1), order="F")
        rows, cols = np.tril_indices(n1, -1)
        R_view, z_view = W[:n, :n], W[:n, n]
        R_view.flags.writeable = False
        z_view.flags.writeable = False
        lower = (cols * (n1 + k) + rows).astype(np.intp)
        return _Stack(W, W.T.reshape(-1), lower, W[n1:], (k, n1), (R_view, z_view), W[:n1])


class RecursiveQR:
    """Recursive economy QR of the stacked regressor with exponential forgetting.

    Arguments:
        n_params: number of parameters n (columns of H); 10 for π.
        forgetting: factor λ ∈ (0, 1]; before each block, R, z are scaled by √λ and rss by λ, so a
            block added j steps ago has weight λ^j in the squared residual.  1 = no forgetting.
        rcond_tol: threshold of :meth:`solve`'s rank test (see :data:`DEFAULT_RCOND_TOL`).

    State: ``R`` (n×n, upper triangular), ``z`` (n,), ``rss`` (residual sum of squares of the
    current LS solution, including forgetting), ``n_rows`` (rows added since the last reset) and
    ``effective_rows`` (their forgetting-weighted count, Σ λ^j k_j).
    """

    def __init__(self, n_params: int = 10, forgetting: float = 1.0, rcond_tol: float = DEFAULT_RCOND_TOL):
        if not isinstance(n_params, (int, np.integer)) or n_params < 1:
            raise ValueError(f"n_params: expected a positive integer, got {n_params!r}")
        forgetting = float(forgetting)
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting: expected a factor in (0, 1], got {forgetting!r}")
        rcond_tol = float(rcond_tol)
        if not 0.0 <= rcond_tol < 1.0:
            raise ValueError(f"rcond_tol: expected a value in [0, 1), got {rcond_tol!r}")
        self._n = int(n_params)
        self._lam = forgetting
        self._sqrt_lam = math.sqrt(forgetting)
        self._rcond_tol = rcond_tol
        self._n_rows = 0
        self._effective_rows = 0.0
        # The augmented factor [[R, z], [0, ρ]] lives in the top n+1 rows of a Fortran-ordered work
        # stack [R_aug; H_k T_k] (one per block size k, switched rarely), so an update is three
        # copies, one dgeqrf and one scatter that re-zeroes the top's strictly lower triangle.
        self._stacks: dict[int, _Stack] = {}
        self._backup = np.zeros((self._n + 1, self._n + 1), order="F")
        self._k = 0
        self._switch_stack(6)
        self._kernel: Any = None  # the compiled update (use_kernels)

    def use_kernels(self, enable: bool = True) -> None:
        """Make :meth:`update_unchecked` the compiled structured Householder update
        (:func:`adaptive._estimator_kernels.qr_update_block`; imports numba;
        docs/estimation.md#the-compiled-path) or, with ``enable=False``, LAPACK ``dgeqrf`` again.
        The factor agrees with ``dgeqrf``'s to rounding (not bit for bit)."""
        if not enable:
            self._kernel = None
            return
        from adaptive._estimator_kernels import qr_update_block

        self._kernel = qr_update_block

    @property
    def work_stack(self) -> FloatArray:
        """The live work stack ``[R_aug; block]`` ((n+1+k) × (n+1), Fortran order; its top n+1 rows
        are the augmented factor) for the compiled kernels: read it, never write it."""
        return self._W

    @property
    def compiled(self) -> bool:
        """Whether :meth:`update_unchecked` runs the compiled kernel (:meth:`use_kernels`)."""
        return self._kernel is not None

    def _switch_stack(self, k: int) -> None:
        """Move the factor to the (cached, created zeroed) work stack for blocks of k rows."""
        stack = self._stacks.get(k)
        if stack is None:
            stack = self._stacks[k] = _Stack.zeros(self._n, k)
        if self._k:
            stack.W[: self._n + 1] = self._W[: self._n + 1]
        self._W, self._W_flat, self._lower, self._k = stack.W, stack.flat, stack.lower, k
        self._stack = stack
        self._r_aug = stack.top  # (a view: kept with the stack it belongs to)

    # ------------------------------------------------------------------ properties
    @property
    def n_params(self) -> int:
        return self._n

    @property
    def forgetting(self) -> float:
        return self._lam

    @property
    def rcond_tol(self) -> float:
        return self._rcond_tol

    @property
    def R(self) -> FloatArray:
        """Upper-triangular factor R (n×n, a C-ordered copy, so ``R.T`` is a Fortran-ordered lower
        factor for LAPACK); ``RᵀR`` is the (weighted) information matrix."""
        return self._W[: self._n, : self._n].copy(order="C")

    @property
    def z(self) -> FloatArray:
        """``z = Q₁ᵀ T`` (n,, a copy): ``‖Hπ − T‖² = ‖Rπ − z‖² + rss``."""
        return self._W[: self._n, self._n].copy()

    def factors(self) -> tuple[FloatArray, FloatArray]:
        """Copies of ``(R, z)``, R Fortran-ordered (for LAPACK) with its lower triangle exactly 0."""
        n = self._n
        return self._W[:n, :n].copy(order="F"), self._W[:n, n].copy()

    def factors_view(self) -> tuple[FloatArray, FloatArray]:
        """Read-only views ``(R, z)`` of the live factor, without copying (hot path).

        ``R`` (n×n, upper triangular, lower triangle exactly 0) and ``z`` (n,) are strided views
        into the work stack (R is Fortran-strided with leading dimension n+1+k, so neither is
        contiguous; LAPACK wrappers copy them internally).  They are **invalidated by the next
        update, reset or restore**: their contents then change in place, and after a change of
        block size they no longer track the state at all.  Copy them (or use :attr:`R`, :attr:`z`,
        :meth:`factors`) to keep the values.
        """
        return self._stack.views

    @property
    def rss(self) -> float:
        """Residual sum of squares ``min_π Σ λ^j ‖H_j π − T_j‖²`` of the rows so far."""
        rho = self._W.item(self._n, self._n)
        return rho * rho

    @property
    def n_rows(self) -> int:
        """Number of rows added since construction or the last :meth:`reset`."""
        return self._n_rows

    @property
    def effective_rows(self) -> float:
        """Forgetting-weighted number of rows ``Σ λ^j k_j`` (= n_rows without forgetting)."""
        return self._effective_rows

    # ------------------------------------------------------------------ updates
    def _check_block(self, H: ArrayLike, T: ArrayLike) -> tuple[FloatArray, FloatArray]:
        H = H if type(H) is np.ndarray else np.asarray(H, dtype=float)
        T = T if type(T) is np.ndarray else np.asarray(T, dtype=float)
        if H.ndim != 2 or H.shape[1] != self._n or H.shape[0] < 1:
            raise ValueError(f"H: expected shape (k, {self._n}) with k >= 1, got {H.shape}")
        if T.shape != (H.shape[0],):
            raise ValueError(f"T: expected shape ({H.shape[0]},) to match H, got {T.shape}")
        return H, T

    def update(self, H: ArrayLike, T: ArrayLike) -> None:
        """Add the block ``H π ≈ T`` (H of shape (k, n), T of shape (k,)), after forgetting.

        Raises ValueError (and leaves the state unchanged) for a bad shape or non-finite data.
        """
        H, T = self._check_block(H, T)
        k = H.shape[0]
        n = self._n
        if k != self._k:
            self._switch_stack(k)
        W = self._W
        if self._lam != 1.0:
            W[: n + 1] *= self._sqrt_lam
        W[n + 1 :, :n] = H
        W[n + 1 :, n] = T
        backup = self._backup
        backup[:] = W[: n + 1]
        info = _dgeqrf(W, n + 1, 1)[3]  # (lwork, overwrite_a) positional: cheaper in f2py
        # Any NaN/inf in H or T reaches the last Householder step, hence ρ' (checked in the tests).
        if info != 0 or not math.isfinite(W[n, n]):
            W[: n + 1] = backup
            if self._lam != 1.0:
                W[: n + 1] /= self._sqrt_lam
            if not (np.all(np.isfinite(H)) and np.all(np.isfinite(T))):
                raise ValueError("H, T: contain non-finite values")
            raise ValueError(f"H, T: QR update failed (LAPACK dgeqrf info={info})")
        self._W_flat[self._lower] = 0.0
        self._n_rows += k
        self._effective_rows = self._lam * self._effective_rows + k

    def update_unchecked(self, block: FloatArray) -> None:
        """:meth:`update` for a ready block ``[H | T]`` (k × (n+1) float64 ndarray: H in the first n
        columns, T in the last), without validation or rollback (the hot path).

        The caller is responsible for the block being a float64 ndarray of that shape (any memory
        order) with **finite** entries; only the shape is compared (cheaply, ValueError).  A
        non-finite block (or an overflow) is still detected after the QR and raises ValueError,
        but then, unlike :meth:`update`, the state is *not* rolled back: the factor is left
        non-finite and every later update raises again until :meth:`reset` or :meth:`restore`.
        Same arithmetic as :meth:`update`: the results are bit-for-bit identical.  With
        :meth:`use_kernels` the update is the compiled kernel instead (equal to rounding), which
        tests the block's entries first and raises with the state unchanged.
        """
        stack = self._stack
        kernel = self._kernel
        if kernel is not None and block.shape == stack.block_shape == (6, self._n + 1):
            rho = kernel(stack.W, block, self._sqrt_lam)
            if not math.isfinite(rho):
                raise ValueError("block: non-finite or overflowing entries (the state is unchanged)")
            self._n_rows += 6
            self._effective_rows = self._lam * self._effective_rows + 6
            return
        if block.shape != stack.block_shape:
            shape = block.shape
            if len(shape) != 2 or shape[1] != self._n + 1 or shape[0] < 1:
                raise ValueError(f"block: expected an array [H | T] of shape (k, {self._n + 1}), got {shape}")
            self._switch_stack(shape[0])
            stack = self._stack
        W = stack.W
        if self._lam != 1.0:
            # the whole (contiguous) stack: 2.5x faster than its strided top; the bottom is overwritten
            np.multiply(stack.flat, self._sqrt_lam, out=stack.flat)
        stack.bottom[...] = block
        # positional (lwork, overwrite_a): f2py's keyword parsing is slower
        n = self._n
        info = _dgeqrf(W, n + 1, 1)[3]
        if info != 0 or not math.isfinite(W.item(n, n)):
            raise ValueError(
                f"block: QR update gave a non-finite factor (non-finite or overflowing entries, LAPACK "
                f"info={info}); the state is invalid until reset() or restore()"
            )
        # No re-zeroing of the top's strictly lower triangle (one pass less): its entries enter the QR
        # as exact zeros, each Householder vector is zero there (a multiple of the zero input), so
        # the reflections only add exact products 0·w and the stored vector parts stay ±0.0 for
        # finite data (checked in the tests against update(), which zeroes them).
        k = self._k
        self._n_rows += k
        self._effective_rows = self._lam * self._effective_rows + k

    def reset(self) -> None:
        """Forget every row (R = 0, z = 0, rss = 0)."""
        self._r_aug[:] = 0.0
        self._n_rows = 0
        self._effective_rows = 0.0

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> QRState:
        """Immutable copy of the state, for :meth:`restore` (tentative updates, hold-outs)."""
        r_aug = self._r_aug.copy(order="F")
        r_aug.setflags(write=False)
        return QRState(r_aug, self._n_rows, self._effective_rows)

    def restore(self, state: QRState) -> None:
        """Return to a state taken by :meth:`snapshot` of an instance of the same size."""
        if state.r_aug.shape != self._r_aug.shape:
            raise ValueError(
                f"state: expected a snapshot with r_aug of shape {self._r_aug.shape}, got {state.r_aug.shape}"
            )
        self._r_aug[:] = state.r_aug
        self._n_rows = state.n_rows
        self._effective_rows = state.effective_rows

    def __getstate__(self) -> dict[str, object]:
        # The work stacks hold views into one another (see _Stack); pickling or deep-copying them
        # member by member would turn the views into independent arrays and silently break the
        # factor, so only the settings and the state are stored and the stacks are rebuilt.
        return {
            "n_params": self._n,
            "forgetting": self._lam,
            "rcond_tol": self._rcond_tol,
            "r_aug": self._r_aug.copy(order="F"),
            "n_rows": self._n_rows,
            "effective_rows": self._effective_rows,
            "compiled": self._kernel is not None,
        }

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__init__(state["n_params"], state["forgetting"], state["rcond_tol"])  # type: ignore[misc]
        self._r_aug[:] = state["r_aug"]
        self._n_rows = int(state["n_rows"])  # type: ignore[call-overload]
        self._effective_rows = float(state["effective_rows"])  # type: ignore[arg-type]
        if state.get("compiled", False):
            self.use_kernels()

    def copy(self) -> RecursiveQR:
        """Independent copy (same settings and state)."""
        out = RecursiveQR(self._n, self._lam, self._rcond_tol)
        out._r_aug[:] = self._r_aug
        out._n_rows = self._n_rows
        out._effective_rows = self._effective_rows
        if self._kernel is not None:
            out.use_kernels()
        return out

    # ------------------------------------------------------------------ solutions and statistics
    def rcond(self) -> float:
        """Reciprocal condition-number estimate of R (LAPACK ``dtrcon``, 1-norm); 0 if singular."""
        n = self._n
        rcond, info = _dtrcon(self._W[:n, :n], norm="1", uplo="U", diag="N")
        return float(rcond) if info == 0 else 0.0

    def rank_ok(self) -> bool:
        """True iff rows were added and ``rcond() >= rcond_tol`` (so :meth:`solve` returns π)."""
        rcond = self.rcond()
        return self._n_rows > 0 and rcond > 0.0 and rcond >= self._rcond_tol

    def solve(self) -> LeastSquaresSolution:
        """Unconstrained LS solution ``π̂ = R⁻¹ z``; ``pi`` is None when R is rank deficient."""
        n = self._n
        W = self._W
        R = W[:n, :n].copy(order="F")  # one contiguous copy for both LAPACK calls
        rcond, info = _dtrcon(R, norm="1", uplo="U", diag="N")
        rcond = float(rcond) if info == 0 else 0.0
        if self._n_rows == 0 or rcond == 0.0 or rcond < self._rcond_tol:
            return LeastSquaresSolution(None, False, rcond)
        pi, info = _dtrtrs(R, W[:n, n], lower=0, overwrite_b=0)
        # A non-finite π (overflow) is as unusable as a singular R.
        if info != 0 or not math.isfinite(float(pi @ pi)):
            return LeastSquaresSolution(None, False, rcond)
        return LeastSquaresSolution(pi, True, rcond)

    def information_eigenvalues(self) -> FloatArray:
        """Eigenvalues of the information matrix ``RᵀR`` (n,), ascending (squared singular values
        of R, which is more accurate than forming ``RᵀR``)."""
        n = self._n
        s = np.linalg.svd(self._r_aug[:n, :n], compute_uv=False)
        return (s * s)[::-1].copy()

    def innovation(self, H: ArrayLike, T: ArrayLike, pi: ArrayLike | None = None) -> FloatArray:
        """Residual ``T − H π`` of new rows against ``pi`` (default: the current LS solution),
        without adding them.  Raises ValueError if ``pi`` is None and R is rank deficient."""
        H, T = self._check_block(H, T)
        if pi is None:
            sol = self.solve()
            if sol.pi is None:
                raise ValueError(
                    f"pi: no LS solution to compare with (R is rank deficient, rcond={sol.rcond:.3g}); "
                    "pass pi explicitly"
                )
            pi = sol.pi
        pi = np.asarray(pi, dtype=float)
        if pi.shape != (self._n,):
            raise ValueError(f"pi: expected shape ({self._n},), got {pi.shape}")
        return T - H @ pi

    def rss_increase(self, H: ArrayLike, T: ArrayLike) -> float:
        """Increase of the LS cost if the block were added now, without adding it:
        ``rss(after update) − λ·rss(before)``, i.e. ``eᵀ(I + H (RᵀR)⁻¹ Hᵀ)⁻¹ e`` with ``e`` the
        innovation (for a change detector's test statistic).  State unchanged."""
        state = self.snapshot()
        before = self._lam * self.rss
        try:
            self.update(H, T)
            return self.rss - before
        finally:
            self.restore(state)

    def __repr__(self) -> str:
        return (
            f"RecursiveQR(n_params={self._n}, forgetting={self._lam}, n_rows={self._n_rows}, "
            f"rss={self.rss:.6g})"
        )
