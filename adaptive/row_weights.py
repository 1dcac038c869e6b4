"""Residual-variance weights of the variable-step DQVI and DQVI4 rows (docs/irregular.md#row-weights).

The residual of a variable-step row at a node with steps ``h₀`` before and ``h₁`` after is
``R̄ = 2 d₂ (h₁ − h₀) + 2 d₃ (h₀² − h₀h₁ + h₁²) + …`` plus the pose and wrench noise filtered into
the row (docs/irregular.md#fourth-order-on-irregular-grids).  The jitter and the lost samples are
independent of the motion, so the first term adds variance in proportion to ``(h₁ − h₀)²``:

    Var(R̄ | h₀, h₁) = σ_u² (1 + λ δ²),      δ = (h₁ − h₀)/h,

with ``h`` the typical step, ``σ_u²`` the residual variance of a row with equal steps and
``λ = 4 E|d₂|² h² / σ_u²`` the relative scale of the first-order term.  λ depends on the motion,
on h and on the noise (large for exact poses, small when pose noise dominates the rows), so it is
estimated from the data: :class:`RowVarianceModel` refits it from the recent rows' residuals
(feasible generalised least squares, λ by maximum likelihood).  Each row enters the least
squares multiplied by
:func:`row_weight` ``= 1/sqrt(1 + λ δ²)``, which is exactly 1 at equal steps, so a uniform log's
rows are unchanged.  The step-ratio DQVI4 rows take the same model with their own λ (measured:
what they leave of the truncation also grows with the step differences).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.stencil_tables import TIME_STEP_RTOL

FloatArray = NDArray[np.float64]

#: ``|δ|`` up to which two steps count as equal (δ = 0): each step within ``TIME_STEP_RTOL · h``
#: of h is uniform for the stencil, so two such steps differ by at most twice that; below it the
#: difference is rounding of the time stamps, not a longer or shorter step.
EQUAL_STEPS_DELTA = 2.0 * TIME_STEP_RTOL

__all__ = [
    "EQUAL_STEPS_DELTA",
    "RowVarianceModel",
    "batch_row_weights",
    "fit_row_variance",
    "row_weight",
    "step_difference",
]


def step_difference(h0: float, h1: float, h: float) -> float:
    """``δ = (h₁ − h₀)/h``: the difference of the steps after and before a node [s] in typical
    steps ``h`` [s] (the first-order term of the row's residual is proportional to it); 0 where
    ``|δ| ≤`` :data:`EQUAL_STEPS_DELTA` (equal steps up to the rounding of the stamps)."""
    d = (h1 - h0) / h
    return 0.0 if -EQUAL_STEPS_DELTA <= d <= EQUAL_STEPS_DELTA else d


def row_weight(h0: float, h1: float, h: float, lam: float) -> float:
    """``1/sqrt(1 + λ δ²)``, ``δ`` of :func:`step_difference`: the weight that makes the row's
    residual variance ``σ_u² (1 + λ δ²)`` equal to ``σ_u²``.  Exactly 1 at ``h₀ == h₁`` and for
    ``λ = 0``; unchanged when all three steps are scaled by one factor."""
    if not (h > 0.0 and h0 > 0.0 and h1 > 0.0):
        raise ValueError(f"h0, h1, h: expected positive steps in s, got {h0!r}, {h1!r}, {h!r}")
    if not lam >= 0.0:
        raise ValueError(f"lam: expected a finite scale >= 0, got {lam!r}")
    d = step_difference(h0, h1, h)
    return 1.0 / math.sqrt(1.0 + lam * d * d)


#: The coarse grid of ``λ · mean(δ²)`` (the share of the mean row variance due to the first-order
#: term, over that of equal steps) on which :func:`fit_row_variance` searches the likelihood: 0 and
#: 10⁻³ … 10⁶ in steps of 10^0.25, refined by golden sections to 10^0.02 around the best point.
_SHARE_GRID = np.concatenate([[0.0], 10.0 ** np.arange(-3.0, 6.0 + 1e-9, 0.25)])
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def _profile(lam: float, d2: FloatArray, y: FloatArray) -> float:
    """The negative log-likelihood of λ with σ_u² profiled out, up to constants (fit_row_variance)."""
    v = 1.0 + lam * d2
    return len(d2) * math.log(float(np.mean(y / v))) + float(np.sum(np.log(v)))


def fit_row_variance(delta2: ArrayLike, r2: ArrayLike, dof: int = 6) -> tuple[float, float]:
    """``(σ_u², λ)`` of the variance model ``E[r²] = dof · σ_u² (1 + λ δ²)`` by maximum likelihood
    from rows' squared residual norms ``r2`` (K,) and their ``δ²`` (K,).

    Each row's residual is taken as ``dof`` independent Gaussian components of variance
    ``σ_u² (1 + λ δ²)``, so ``r²`` is that variance times a χ² with ``dof`` degrees of freedom.  For
    a given λ the likelihood is maximal at ``σ_u² = mean(r²/(1 + λδ²))/dof``, which leaves the
    profile ``K log mean(r²/(1 + λδ²)) + Σ log(1 + λδ²)`` to minimise over λ ≥ 0: a global search
    on the grid :data:`_SHARE_GRID` of ``λ mean(δ²)`` (the profile need not be convex, and an
    iteration from one start can stop at λ = 0), then golden sections in log λ between the best
    point's neighbours.  Without spread in δ² (all steps equal) λ = 0.
    """
    d2 = np.asarray(delta2, dtype=float)
    y = np.asarray(r2, dtype=float)
    if d2.ndim != 1 or d2.shape != y.shape or len(d2) == 0:
        raise ValueError(f"delta2, r2: expected 1-D arrays of one non-zero length, got {d2.shape}, {y.shape}")
    if not (np.all(np.isfinite(d2)) and np.all(np.isfinite(y)) and np.all(d2 >= 0.0) and np.all(y >= 0.0)):
        raise ValueError("delta2, r2: expected finite values >= 0")
    if not (isinstance(dof, int) and dof >= 1):
        raise ValueError(f"dof: expected an integer >= 1, got {dof!r}")
    mean_d2 = float(np.mean(d2))
    if not mean_d2 > 0.0 or not float(np.mean(y)) > 0.0:
        return float(np.mean(y)) / dof, 0.0
    grid = _SHARE_GRID / mean_d2
    v = 1.0 + np.outer(grid, d2)  # (G, K) relative variances
    profile = len(d2) * np.log(np.mean(y / v, axis=1)) + np.sum(np.log(v), axis=1)
    best = int(np.argmin(profile))
    lam = float(grid[best])
    if best > 0:  # golden sections in log λ on [grid[best − 1], grid[best + 1]] (λ = 0 excluded)
        lo = math.log(grid[max(best - 1, 1)])
        hi = math.log(grid[min(best + 1, len(grid) - 1)])
        a, b = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
        fa, fb = _profile(math.exp(a), d2, y), _profile(math.exp(b), d2, y)
        while hi - lo > 0.05:
            if fa < fb:
                hi, b, fb = b, a, fa
                a = hi - _GOLDEN * (hi - lo)
                fa = _profile(math.exp(a), d2, y)
            else:
                lo, a, fa = a, b, fb
                b = lo + _GOLDEN * (hi - lo)
                fb = _profile(math.exp(b), d2, y)
        mid = math.exp(0.5 * (lo + hi))
        if _profile(mid, d2, y) < float(profile[best]):
            lam = mid
    return float(np.mean(y / (1.0 + lam * d2))) / dof, lam


class RowVarianceModel:
    """The online estimate of λ (:attr:`lam`, 0 until the first fit) for one stream.

    :meth:`observe` takes every ``stride``-th variable-step block ``[H̄ | T̄]`` as it entered the fit
    (multiplied by its weight) into a ring of the last ``capacity``.  Once ``min_blocks`` are in, and
    again each time the count doubles (then every ``capacity`` blocks), :meth:`refit` fits π to the
    ring by weighted least squares, takes each block's residual, and fits the variance model to
    them (:func:`fit_row_variance`).  The ring forgets old rows, so λ follows the motion.  A ring that
    does not determine π (no excitation yet) leaves λ unchanged.
    """

    def __init__(self, stride: int = 4, capacity: int = 128, min_blocks: int = 32) -> None:
        if not (stride >= 1 and capacity >= min_blocks >= 4):
            raise ValueError(
                f"stride, capacity, min_blocks: expected stride >= 1 and capacity >= min_blocks >= 4, "
                f"got {stride!r}, {capacity!r}, {min_blocks!r}"
            )
        self.stride, self.capacity, self.min_blocks = stride, capacity, min_blocks
        self._blocks = np.zeros((capacity, 6, 11))
        self._weights = np.ones(capacity)
        self._delta2 = np.zeros(capacity)
        self.clear()

    def clear(self) -> None:
        """Forget every block (λ back to 0)."""
        self.lam = 0.0
        self.mean_variance = 1.0  # 1 + λ mean(δ²): the mean row variance in units of σ_u²
        self.n_seen = 0  # blocks offered to observe
        self.n_kept = 0  # blocks stored
        self._next_fit = self.min_blocks

    def observe(self, block: FloatArray, weight: float, delta2: float) -> None:
        """Offer a fitted block (6, 11) with its weight and ``δ²``; every ``stride``-th is kept
        (:meth:`keep`; the stencil inlines this test)."""
        seen = self.n_seen
        self.n_seen = seen + 1
        if not seen % self.stride:
            self.keep(block, weight, delta2)

    def keep(self, block: FloatArray, weight: float, delta2: float) -> None:
        """Store a block in the ring (and refit when due)."""
        i = self.n_kept % self.capacity
        self._blocks[i] = block
        self._weights[i] = weight
        self._delta2[i] = delta2
        self.n_kept += 1
        if self.n_kept >= self._next_fit:
            self.refit()
            self._next_fit = min(2 * self._next_fit, self._next_fit + self.capacity)

    def refit(self) -> None:
        """Refit π and λ to the kept blocks (see the class docstring)."""
        n = min(self.n_kept, self.capacity)
        B = self._blocks[:n].reshape(-1, 11)
        G = B.T @ B  # the augmented Gram matrix [A | y]ᵀ [A | y]
        AtA = G[:10, :10]
        eig = np.linalg.eigvalsh(AtA)
        if not eig[0] > 1e-12 * eig[-1]:  # π not determined (condition number of A above 1e6)
            return
        pi = np.linalg.solve(AtA, G[:10, 10])
        r = (B[:, :10] @ pi - B[:, 10]).reshape(n, 6)
        r2 = np.einsum("ij,ij->i", r, r) / self._weights[:n] ** 2  # the unweighted rows' residuals
        _, self.lam = fit_row_variance(self._delta2[:n], r2)
        self.mean_variance = 1.0 + self.lam * float(np.mean(self._delta2[:n]))


def batch_row_weights(H: ArrayLike, T: ArrayLike, delta: ArrayLike) -> tuple[FloatArray, float]:
    """The weights of :class:`RowVarianceModel` for a whole log at once: ``(w (K,), λ)`` for rows
    ``H`` (K, 6, 10), ``T`` (K, 6) with step differences ``delta`` (K,) (:func:`step_difference`).

    Feasible generalised least squares in one pass: the unweighted least-squares π, the rows'
    squared residual norms, λ by :func:`fit_row_variance`, and ``w = sqrt((1 + λ mean δ²)/(1 + λ δ²))``
    (the online normalisation, so that the mean row keeps its scale).  Multiply each row of H and T
    by its weight before the least squares.
    """
    Hs = np.asarray(H, dtype=float)
    Ts = np.asarray(T, dtype=float)
    d = np.asarray(delta, dtype=float)
    if Hs.ndim != 3 or Hs.shape[1:] != (6, 10) or Ts.shape != (len(Hs), 6) or d.shape != (len(Hs),):
        raise ValueError(
            f"H, T, delta: expected shapes (K, 6, 10), (K, 6), (K,), got {Hs.shape}, {Ts.shape}, {d.shape}"
        )
    if not np.all(np.isfinite(d)):
        raise ValueError("delta: expected finite step differences")
    d2 = np.where(np.abs(d) <= EQUAL_STEPS_DELTA, 0.0, d * d)
    pi = np.linalg.lstsq(Hs.reshape(-1, 10), Ts.reshape(-1), rcond=None)[0]
    r = Hs @ pi - Ts
    _, lam = fit_row_variance(d2, np.einsum("ij,ij->i", r, r))
    return np.sqrt((1.0 + lam * float(np.mean(d2))) / (1.0 + lam * d2)), lam
