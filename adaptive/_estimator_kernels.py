"""Compiled (numba) kernels of the single-robot :class:`~adaptive.estimator.OnlineEstimator`'s
per-sample path (docs/estimation.md#the-compiled-path).

Three kernels, each replacing a run of numpy calls of the hot path by one compiled call:

* :func:`dqvi4_register_block`: the DQVI4 stencil's relative poses ``z_f``, ``z_g`` of the newest
  sample (the scalar formulas of :func:`adaptive.stencil_tables._relative_pose_z`), its slot of
  the shift register (the products ``u[I1] u[I2]`` of :data:`adaptive.stencil_tables._GATHER`) and,
  for a uniform block, the block ``[H̄ | T̄]`` as the product with the rotated block matrix of
  that slot applied through its non-zeros (:func:`uniform_block_tables`).  The relative poses and
  the register are the numpy path's doubles (the same operations in the same order, no fused
  multiply-adds); the block's sums run in another order than BLAS ``dgemv``'s, so the block
  agrees with the numpy path's to rounding only.
* :func:`sticky_solution` (through :class:`CompiledSolve`): the least-squares solution of a fit
  whose excitation test is sticky (no forgetting, once passed; docs/estimation.md#excitation-test)
  by back substitution, the mass rule and the Cholesky test of ``P(π) − εI``, as
  :meth:`adaptive.consistent_solve.ConsistentSolve.solve` does them between its rcond re-tests.
* :func:`qr_update_block`: the recursive QR's update (docs/estimation.md#recursive-qr) as the
  structured Householder QR of the batched estimator (:func:`adaptive.batch_kernels._qr_update`:
  the top of the stack is upper triangular, so each reflector touches its diagonal row and the
  block's rows only; LAPACK ``dlarfg``'s sign convention), after the forgetting scale.

The backend is chosen by :func:`adaptive.accelerate.resolve_backend` (the estimator's ``backend``
argument); this module imports numba, so it is imported only when the numba backend is resolved.
The kernels are compiled with ``cache=True`` (the first run compiles them, later processes load
them from numba's cache).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from adaptive.batch_kernels import _is_pd, _qr_update, _relative_pose_list, sparse_by_output
from adaptive.consistent_solve import RCOND_REPORT_EVERY, ConsistentSolve
from adaptive.fit import Fit
from adaptive.results import EstimateResult, Status
from adaptive.stencil_tables import _GATHER, _rotated_block_matrices

FloatArray = NDArray[np.float64]

__all__ = [
    "WORK_SIZE",
    "CompiledSolve",
    "attach_stencil_kernel",
    "dqvi4_register_block",
    "qr_update_block",
    "sticky_solution",
    "uniform_block_tables",
    "warm_up",
    "work_views",
]

# the slot gather of the DQVI4 register (compile-time constants of the kernel)
_I1, _I2 = (np.ascontiguousarray(g, dtype=np.int64) for g in _GATHER["dqvi4"])


#: The layout of the stencil's work buffer (:func:`work_views`): the pose ring (3 × 7), the
#: vector u = [z_f, z_g, W, 1] (23), the register (4 × 54) and the block (6 × 11), one float64
#: array, so that the kernel takes one array for all of them.
_POSES, _U, _REG, _BLOCK = 0, 21, 44, 260
WORK_SIZE = 326


def work_views(work: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(pose ring (3, 7), u (23,), register (4, 54), block (6, 11))``: views into ``work``."""
    return (
        work[_POSES:_U].reshape(3, 7),
        work[_U:_REG],
        work[_REG:_BLOCK].reshape(4, 54),
        work[_BLOCK:WORK_SIZE].reshape(6, 11),
    )


@functools.lru_cache(maxsize=16)
def uniform_block_tables(h: float) -> tuple[NDArray[np.int64], FloatArray]:
    """The non-zeros of the rotated DQVI4 block matrices of step ``h`` (one row per register slot
    s = 0 … 3, :func:`adaptive.stencil_tables._rotated_block_matrices`), grouped by output entry
    of the block (:func:`adaptive.batch_kernels.sparse_by_output`): ``(index (4, 67 + nnz), values
    (4, nnz))``, the output o of slot s summing ``register[index[s, 67 + t]] * values[s, t]`` over
    ``index[s, o] ≤ t < index[s, o + 1]`` (register entries in flat C order)."""
    tables = [sparse_by_output(M.T) for M in _rotated_block_matrices("dqvi4", h)]
    index = np.ascontiguousarray(np.stack([np.concatenate([t[0], t[1]]) for t in tables]))
    values = np.ascontiguousarray(np.stack([t[2] for t in tables]))
    index.flags.writeable = False
    values.flags.writeable = False
    return index, values


@njit(cache=True, error_model="numpy")
def _z_into(P, ia, ib, u, o):
    """``u[o:o + 8] = z`` of the relative pose ``P[ia]* ⊗ P[ib]``: the stencil's own formulas
    (``adaptive.stencil_tables._relative_pose_z``, compiled once in ``adaptive.batch_kernels``),
    so the scalar, batched and compiled paths share one source."""
    v = _relative_pose_list(P[ia], P[ib])
    for k in range(8):
        u[o + k] = v[k]


@njit(cache=True, error_model="numpy")
def dqvi4_register_block(work, j, index, values, want_block):
    """Sample ``j ≥ 1`` of a DQVI4 stencil, on the work buffer (:func:`work_views`):
    ``u[0:16] = [z_f, z_g]`` from the pose ring (sample i in row i mod 3; ``z_g = 0`` for j = 1),
    the register's slot ``j mod 4`` ``= u[I1] u[I2]`` (``u[16:22]``, the held wrench, and ``u[22]
    = 1`` are set by the caller) and, with ``want_block``, the uniform block from the tables of
    :func:`uniform_block_tables` for that slot."""
    P = work[_POSES:_U].reshape(3, 7)
    u = work[_U:_REG]
    reg = work[_REG:_BLOCK]
    _z_into(P, (j - 1) % 3, j % 3, u, 0)
    if j >= 2:
        _z_into(P, (j - 2) % 3, j % 3, u, 8)
    else:
        for k in range(8, 16):
            u[k] = 0.0
    slot = j % 4
    base = slot * 54
    for t in range(54):
        reg[base + t] = u[_I1[t]] * u[_I2[t]]
    if want_block:
        ix, val = index[slot], values[slot]
        for o in range(66):
            acc = 0.0
            for t in range(ix[o], ix[o + 1]):
                acc += reg[ix[67 + t]] * val[t]
            work[_BLOCK + o] = acc


@njit(cache=True, error_model="numpy")
def qr_update_block(W, block, sqrt_lam):
    """The recursive QR's update in place on its work stack ``W`` ((n+1+k) × (n+1)): the top
    ``W[:n+1]`` (the upper-triangular augmented factor ``[[R, z], [0, ρ]]``) ← the R factor of
    ``[√λ top; block]`` (block (k, n+1) ``[H | T]``, copied into the bottom rows of W first: the
    caller's block is not changed).  Returns the new ``ρ``; NaN, with the state unchanged, when
    the block's squared entries do not sum to a finite value (non-finite or overflowing data)."""
    n1 = W.shape[1]
    ssq = 0.0
    for r in range(block.shape[0]):
        for c in range(n1):
            ssq += block[r, c] * block[r, c]
    if not math.isfinite(ssq):
        return math.nan
    top = W[:n1]
    if sqrt_lam != 1.0:
        for c in range(n1):
            for r in range(c + 1):
                top[r, c] *= sqrt_lam
    bottom = W[n1:]
    for r in range(block.shape[0]):
        for c in range(n1):
            bottom[r, c] = block[r, c]
    _qr_update(top, bottom)
    return top[n1 - 1, n1 - 1]


@njit(cache=True, error_model="numpy")
def sticky_solution(W, R, pi, eps, mass_z2, n_rows):
    """From the QR work stack ``W`` (its top ``[[R, z], [0, ρ]]``, n = 10): ``R`` (10, 10) ← the
    factor (lower triangle 0), ``pi`` (10,) ← ``R⁻¹ z`` (back substitution).  Returns 0 when π is
    not finite (a zero pivot, overflow), 1 when the mass rule finds the mass undetermined
    (:func:`adaptive.consistent_solve._mass_determined` with ``mass_z2 = (z c)²``), else 2 (π
    passes) or 3 (π fails) the Cholesky test of ``P(π) − εI``."""
    n = 10
    for r in range(n):
        for c in range(n):
            R[r, c] = W[r, c] if c >= r else 0.0
    total = 0.0
    for k in range(n - 1, -1, -1):
        d = W[k, k]
        if d == 0.0:
            return 0
        acc = W[k, n]
        for c in range(k + 1, n):
            acc -= W[k, c] * pi[c]
        pi[k] = acc / d
        total += pi[k]
    if not math.isfinite(total):
        return 0
    rho = W[n, n]
    excess = pi[9] - eps
    r_mass = W[9, 9]
    if not (excess > 0.0 and excess * excess * r_mass * r_mass * max(n_rows - 10, 1) > mass_z2 * rho * rho):
        return 1
    return 2 if _is_pd(pi, eps) else 3


class CompiledSolve(ConsistentSolve):
    """:class:`~adaptive.consistent_solve.ConsistentSolve` whose common step runs
    :func:`sticky_solution`: a fit of a compiled QR (:meth:`adaptive.recursive.RecursiveQR.use_kernels`)
    that is excited without forgetting, between the rcond re-tests, without instruments, with
    ``max_relative_std`` None and ``consistency`` "lazy" or "none".  Every other step, and a
    step whose mass the kernel finds undetermined (for the message), is the parent's."""

    def solve(
        self,
        fit: Fit,
        t: float,
        messages: list[str],
        n_samples: int,
        n_stencil: int,
        prev_rcond: float,
        t_out: float,
    ) -> EstimateResult:
        qr = fit.qr
        n_rows = qr.n_rows
        if not (
            fit.excited
            and n_stencil % RCOND_REPORT_EVERY != 0
            and self.forgetting == 1.0
            and fit.iv is None
            and self.max_relative_std is None
            and self.mode != "always"
            and n_rows >= self.min_rows
            and qr.compiled
        ):
            return super().solve(fit, t, messages, n_samples, n_stencil, prev_rcond, t_out)
        R = np.empty((10, 10))
        pi = np.empty(10)
        code = sticky_solution(qr.work_stack, R, pi, self.eps, self._mass_z2, n_rows)
        if code == 0:
            return self.fallback(fit, t_out, Status.INSUFFICIENT_EXCITATION, messages, n_samples, prev_rcond)
        if code == 1:
            return super().solve(fit, t, messages, n_samples, n_stencil, prev_rcond, t_out)
        self._undetermined_noted = False
        if pi[9] != 0.0:
            self.last_good = pi
        return EstimateResult(
            t_out,
            pi,
            Status.CONVERGED,
            n_samples,
            n_rows,
            qr.rss,
            prev_rcond,
            False,
            True,
            tuple(messages) if messages else (),
            R,
            None,
            self.noise_inflation,
            (code == 2) if self.mode == "lazy" else None,
        )


def attach_stencil_kernel(st: Any) -> None:
    """Put a DQVI4 :class:`~adaptive.stencil.Stencil` on the compiled path: one work buffer whose
    views replace its pose ring, u vector, register and block (their values copied), the block
    tables of its step, and the kernel (:meth:`adaptive.stencil.Stencil.use_kernels`)."""
    st._tables = uniform_block_tables(st.h)
    st._work = np.zeros(WORK_SIZE)
    ring, u, register, block = work_views(st._work)
    for i, p in enumerate(st._poses):
        if p is not None:
            ring[i] = p
    u[:] = st._u
    u[22] = 1.0
    register[:] = st._register
    block[:] = st.block
    st._pose_ring, st._u, st._register, st.block = ring, u, register, block
    st._make_views()
    st._kernel = dqvi4_register_block


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels for the array layouts the estimator passes
    them, so that the first sample does not pay for it: these, and the streaming pose smoother's
    (:mod:`adaptive._smoother_kernels`)."""
    from adaptive._smoother_kernels import warm_up as warm_up_smoother

    warm_up_smoother()
    work = np.zeros(WORK_SIZE)
    poses, u, _, _ = work_views(work)
    poses[:, 3] = 1.0
    u[22] = 1.0
    index, values = uniform_block_tables(0.05)
    dqvi4_register_block(work, 2, index, values, True)
    W = np.zeros((17, 11), order="F")
    W[:11] = np.eye(11)
    qr_update_block(W, work_views(work)[3], 1.0)
    assert math.isfinite(W[10, 10])
    sticky_solution(W, np.empty((10, 10)), np.empty(10), 1e-6, 1.0, 36)
