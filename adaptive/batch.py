"""The streaming estimate of many robots at once: DQVI4 rows, recursive QR and the LS solution for
B robots in one set of numpy calls (docs/vector_env.md#batched-estimator).

:class:`BatchEstimator` is what B :class:`~adaptive.estimator.OnlineEstimator` instances with
``method="dqvi4"``, ``consistency="lazy"``, ``smooth="none"``, no change detection, no forgetting
and uniformly stamped synchronous samples (``t_k = k h``) compute, with the same rules:

* rows: the Richardson DQVI4 block ``[H̄ | T̄]`` (6 × 11) of node ``k = j − 2`` completed by sample j
  (docs/richardson.md#richardson-rows), built from :func:`adaptive.regressors.dqvi_half_blocks`,
  the one definition of the rows; a step whose rotation exceeds ``max_step_rotation_rad`` is
  rejected and no block whose stencil touches it is formed (docs/dqvi.md#step-rejection);
* fit: the recursive QR of the augmented factor ``[[R, z], [0, ρ]]`` (docs/estimation.md#recursive-qr),
  one Householder QR of ``[R_aug; H̄ T̄]`` per robot with a new block, all in one stacked call;
* estimate: after ``min_rows`` rows and the excitation test (rcond of the column-equilibrated R,
  docs/estimation.md#excitation-test, sticky once passed), ``π = R⁻¹ z`` and the Cholesky test of
  ``P(π) − εI``; before that the prior (or the last estimate from data);
* consistency on read: :meth:`consistent_estimate` runs the same
  :class:`~adaptive.sdp.ConsistentLeastSquares` path as ``OnlineEstimator.consistent_estimate``
  (one solver per robot, so its warm starts follow the same history).

Every robot has its own sample count: robots are restarted individually (:meth:`reset`), as the
sub-environments of a vector env are.  Samples are given for all robots at every call.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from adaptive.accelerate import resolve_backend
from adaptive.consistent_solve import MASS_SIGNIFICANCE, SdpSolver
from adaptive.inertia import CONSISTENCY_EPS
from adaptive.recursive import QRState, RecursiveQR
from adaptive.regressors import DEFAULT_MAX_STEP_ANGLE, dqvi_half_blocks
from adaptive.results import SolverStats, Status
from adaptive.stencil_tables import row_noise_inflation

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["STATUS_CODES", "BatchEstimator", "batch_is_pd_pseudo_inertia", "batch_relative_pose_z"]

#: Status of each robot's latest estimate, by code: ``STATUS_CODES[code]``.
STATUS_CODES: tuple[Status, ...] = (
    Status.WARMING_UP,
    Status.INSUFFICIENT_EXCITATION,
    Status.CONVERGED,
    Status.REJECTED_STEP,
)
_WARMING_UP, _INSUFFICIENT, _CONVERGED, _REJECTED = range(4)
#: Robots per block product: a BLAS may start threads for larger products, which costs far more
#: than it saves at these sizes (and much more on a loaded machine).
_GEMM_ROWS = 32
#: Node-wrench weights of the DQVI4 rule on the wrenches ``W_{k−2} … W_{k+1}``.
_DQVI4_WRENCH_WEIGHTS = np.array([-1.0 / 24.0, 13.0 / 24.0, 13.0 / 24.0, -1.0 / 24.0])
_dtrcon = lapack.dtrcon


def _quadratic_pairs() -> tuple[FloatArray, list[tuple[int, int]]]:
    """``A`` (120, P) and the index pairs (i ≤ j) with ``[U.ravel(), V.ravel()] = A p(z)``,
    ``p(z) = [z_i z_j]`` for ``z = [c, s, Φ, Ψ]``: :func:`adaptive.regressors.dqvi_half_blocks` is
    a homogeneous quadratic in z, so A is exact by polarisation (``F(e_i)`` and
    ``F(e_i + e_j) − F(e_i) − F(e_j)``); only the products that occur are kept."""

    def uv(z: FloatArray) -> FloatArray:
        U, V = dqvi_half_blocks(z[2:5], z[5:8], z[0], z[1])
        return np.concatenate([U.ravel(), V.ravel()])

    eye = np.eye(8)
    diag = [uv(eye[i]) for i in range(8)]
    cols, pairs = [], []
    for i in range(8):
        for j in range(i, 8):
            col = diag[i] if i == j else uv(eye[i] + eye[j]) - diag[i] - diag[j]
            if np.any(col != 0.0):
                cols.append(col)
                pairs.append((i, j))
    A = np.array(cols).T
    z = np.linspace(-0.7, 0.9, 8)
    if not np.allclose(A @ np.array([z[i] * z[j] for i, j in pairs]), uv(z), rtol=1e-12, atol=1e-14):
        raise AssertionError("dqvi_half_blocks is not a homogeneous quadratic in z")  # pragma: no cover
    return A, pairs


def _dqvi4_block_matrix(h: float) -> tuple[FloatArray, NDArray[np.intp], NDArray[np.intp]]:
    """``M`` (66, 4 · (2P + 6)) with ``[H̄ | T̄].ravel() = M @ window`` for the window of the last
    four samples (oldest first), sample j contributing ``[p(f_{j−1}), p(g_{j−2}), W_{j−1}]``, and
    the index pairs ``(I1, I2)`` with that slot ``= u[I1] * u[I2]`` for ``u = [z_f, z_g, W, 1]``.

    Node k = j − 2 (docs/richardson.md#richardson-rows): ``a (U(f_k) − V(f_{k−1})) − b (U(g_k) −
    V(g_{k−2}))`` with ``a = 8/(3h²)``, ``b = 1/(6h²)``, and the node wrench of the n = 2 rule."""
    A, pairs = _quadratic_pairs()
    P = len(pairs)
    A_U, A_V = A[:60], A[60:]
    width = 2 * P + 6
    M = np.zeros((66, 4 * width))
    a, b = 8.0 / (3.0 * h * h), 1.0 / (6.0 * h * h)
    for slot, offset, coef in ((1, 0, -a * A_V), (2, 0, a * A_U), (1, P, b * A_V), (3, P, -b * A_U)):
        c0 = slot * width + offset
        for i in range(6):
            M[i * 11 : i * 11 + 10, c0 : c0 + P] += coef[i * 10 : (i + 1) * 10]
    for slot, weight in enumerate(_DQVI4_WRENCH_WEIGHTS):
        c0 = (slot + 1) * width - 6
        for i in range(6):
            M[i * 11 + 10, c0 + i] += weight
    first = [i for i, _ in pairs] + [i + 8 for i, _ in pairs] + list(range(16, 22))
    second = [j for _, j in pairs] + [j + 8 for _, j in pairs] + [22] * 6
    return np.ascontiguousarray(M.T), np.array(first, dtype=np.intp), np.array(second, dtype=np.intp)


def _relative_pose_tensors() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Constant tensors of :func:`batch_relative_pose_z`'s polynomials (the stencil's scalar
    formulas, docs/dqvi.md#relative-pose): ``f = a* ∘ b`` from ``a ⊗ b`` (16, 4);
    ``t − d = −2 a_w (a_v × d) + 2 a_v × (a_v × d)`` from ``a ⊗ a ⊗ d`` (48, 3); ``[s, Ψ]`` (as
    columns of z) from ``f ⊗ t`` (12, 8) and ``[c, Φ]`` from f (4, 8)."""
    eye3 = np.eye(3)
    F = np.zeros((4, 4, 4))
    F[0, 0, 0] = F[1, 1, 0] = F[2, 2, 0] = F[3, 3, 0] = 1.0  # c = a·b
    for m in range(3):  # Φ = a_w b_v − b_w a_v − a_v × b_v
        F[0, 1 + m, 1 + m] = 1.0
        F[1 + m, 0, 1 + m] = -1.0
        for n in range(3):
            F[1 + m, 1 + n, 1:] -= np.cross(eye3[m], eye3[n])
    Tt = np.zeros((4, 4, 3, 3))
    for m in range(3):
        Cm = np.array([np.cross(eye3[m], eye3[k]) for k in range(3)])  # row k: e_m × e_k
        Tt[0, 1 + m] -= 2.0 * Cm
        for b in range(3):
            Tt[1 + b, 1 + m] += 2.0 * np.array([np.cross(eye3[b], Cm[k]) for k in range(3)])
    S = np.zeros((4, 3, 8))
    for k in range(3):
        S[1 + k, k, 1] = -0.5  # s = −½ Φ·t
        S[0, k, 5 + k] = 0.5  # Ψ = ½ (c t − Φ × t)
        for m in range(3):
            S[1 + m, k, 5:] -= 0.5 * np.cross(eye3[m], eye3[k])
    E = np.zeros((4, 8))
    E[0, 0] = E[1, 2] = E[2, 3] = E[3, 4] = 1.0
    return F.reshape(16, 4), Tt.reshape(48, 3), S.reshape(12, 8), E


_REL_F, _REL_T, _REL_S, _REL_E = _relative_pose_tensors()


def batch_relative_pose_z(pose_a: FloatArray, pose_b: FloatArray) -> FloatArray:
    """``z = [c, s, Φ, Ψ]`` (n, 8) of ``f = p_a* ⊗ p_b`` for poses (n, 7) ``[p_I, q_IB]`` with unit
    quaternions (sign with ``c ≥ 0``; docs/dqvi.md#relative-pose): the stencil's scalar polynomials
    as a few products with constant tensors (:func:`_relative_pose_tensors`)."""
    n = len(pose_a)
    qa, qb = pose_a[:, 3:], pose_b[:, 3:]
    f = np.dot((qa[:, :, None] * qb[:, None, :]).reshape(n, 16), _REL_F)
    f *= np.where(f[:, :1] < 0.0, -1.0, 1.0)
    d = pose_b[:, :3] - pose_a[:, :3]
    t = np.dot(((qa[:, :, None] * qa[:, None, :]).reshape(n, 16, 1) * d[:, None, :]).reshape(n, 48), _REL_T)
    t += d
    z = np.dot((f[:, :, None] * t[:, None, :]).reshape(n, 12), _REL_S)
    z += np.dot(f, _REL_E)
    return z


def batch_is_pd_pseudo_inertia(pi: FloatArray, eps: float = 0.0) -> BoolArray:
    """:func:`adaptive.inertia.is_pd_pseudo_inertia` for the rows of ``pi`` (n, 10): the same 4×4
    Cholesky written out on columns (NaN gives False)."""
    jxx, jyy, jzz, jxy, jxz, jyz, hx, hy, hz, m = pi.T
    with np.errstate(invalid="ignore", divide="ignore"):
        half_trace = 0.5 * (jxx + jyy + jzz)
        d0 = half_trace - jxx - eps
        ok = d0 > 0.0
        l00 = np.sqrt(np.where(ok, d0, 1.0))
        l10, l20, l30 = -jxy / l00, -jxz / l00, hx / l00
        d1 = half_trace - jyy - eps - l10 * l10
        ok &= d1 > 0.0
        l11 = np.sqrt(np.where(ok, d1, 1.0))
        l21 = (-jyz - l20 * l10) / l11
        l31 = (hy - l30 * l10) / l11
        d2 = half_trace - jzz - eps - l20 * l20 - l21 * l21
        ok &= d2 > 0.0
        l32 = (hz - l30 * l20 - l31 * l21) / np.sqrt(np.where(ok, d2, 1.0))
        ok &= m - eps - l30 * l30 - l31 * l31 - l32 * l32 > 0.0
    return ok


def _solve_equilibrated(R: FloatArray, z: FloatArray, d: FloatArray) -> FloatArray:
    """``π = D⁻¹ (R D⁻¹)⁻¹ z`` per robot (R (k, 10, 10) upper triangular, d its column norms);
    NaN rows where R D⁻¹ is singular."""
    Rs = R / d[:, None, :]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        try:
            return np.linalg.solve(Rs, z[:, :, None])[:, :, 0] / d
        except np.linalg.LinAlgError:  # some factor is exactly singular: robot by robot
            out = np.full(z.shape, np.nan)
            for i in range(len(z)):
                y, info = lapack.dtrtrs(Rs[i], z[i], 0, 0)
                if info == 0:
                    out[i] = y / d[i]
            return out


class BatchEstimator:
    """DQVI4 rows, recursive QR and lazy-consistency LS estimates of ``n`` robots at once.

    Arguments:
        n: number of robots B.
        h: the sample step [s] (every sample is one step after the previous one of its robot).
        min_rows, excitation_rcond, eps, max_step_rotation_rad: as
            :class:`~adaptive.estimator.OnlineEstimator` (defaults 30, 1e-6, 1e-6, 0.35 rad).
        backend: ``"auto"``, ``"numba"`` or ``"numpy"`` (:func:`adaptive.accelerate.resolve_backend`):
            the compiled per-robot update of :mod:`adaptive.batch_kernels` or the stacked numpy
            calls below (the same rules; the estimates agree to rounding).

    Per robot (arrays over robots): :attr:`pi` (n, 10) the latest estimate (the prior or the last
    estimate from data while the data do not determine π), :attr:`from_data`, :attr:`ls_consistent`
    (the Cholesky test of ``P(π) − εI``), :attr:`status` (codes of :data:`STATUS_CODES`),
    :attr:`n_samples`, :attr:`n_rows`.
    """

    def __init__(
        self,
        n: int,
        h: float,
        *,
        min_rows: int = 30,
        excitation_rcond: float = 1e-6,
        eps: float = CONSISTENCY_EPS,
        max_step_rotation_rad: float = DEFAULT_MAX_STEP_ANGLE,
        backend: str | None = "auto",
    ) -> None:
        self.backend = resolve_backend(backend)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"n: expected a positive number of robots, got {n!r}")
        h = float(h)
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"h: expected a positive sample period in seconds, got {h!r}")
        if isinstance(min_rows, bool) or not isinstance(min_rows, int | np.integer) or min_rows < 10:
            raise ValueError(f"min_rows: expected an integer >= 10, got {min_rows!r}")
        rc = float(excitation_rcond)
        if not 0.0 <= rc < 1.0:
            raise ValueError(f"excitation_rcond: expected a value in [0, 1), got {rc!r}")
        eps = float(eps)
        if not (eps >= 0.0 and math.isfinite(eps)):
            raise ValueError(f"eps: expected a non-negative margin, got {eps!r}")
        rot = float(max_step_rotation_rad)
        if not 0.0 < rot <= math.pi / 2:
            raise ValueError(f"max_step_rotation_rad: expected a value in (0, pi/2], got {rot!r}")
        self.n, self.h = int(n), h
        self.min_rows, self.excitation_rcond, self.eps, self.max_step_rotation_rad = (
            int(min_rows),
            rc,
            eps,
            rot,
        )
        self._mass_z2 = (MASS_SIGNIFICANCE * row_noise_inflation("dqvi4")) ** 2  # (z c)² of the mass rule
        self._a = 8.0 / (3.0 * h * h)  # weight of the h rows
        self._b = 1.0 / (6.0 * h * h)  # weight of the 2h rows
        B = self.n
        self.pi = np.zeros((B, 10))
        self.prior_pi = np.zeros((B, 10))
        self.last_good = np.zeros((B, 10))
        self.has_last_good = np.zeros(B, dtype=bool)
        self.from_data = np.zeros(B, dtype=bool)
        self.ls_consistent = np.zeros(B, dtype=bool)
        self.status = np.zeros(B, dtype=np.int8)
        self.n_samples = np.zeros(B, dtype=np.int64)
        self.n_rows = np.zeros(B, dtype=np.int64)
        self.excited = np.zeros(B, dtype=bool)
        self.r_aug = np.zeros((B, 11, 11))
        # the last three poses (oldest first), the last wrench, the last four step flags (oldest
        # first), and the products and wrench of the last four samples (the rows' register)
        self._poses = np.zeros((B, 3, 7))
        self._w_prev = np.zeros((B, 6))
        self._step_ok = np.zeros((B, 4), dtype=bool)
        self._MT, self._I1, self._I2 = _dqvi4_block_matrix(h)
        self._width = len(self._I1)
        self._register = np.zeros((B, 4 * self._width))  # the window of the last four slots
        self._u = np.ones((B, 23))  # [z_f, z_g, W_{j−1}, 1]
        self._solvers: list[SdpSolver | None] = [None] * B
        self._lazy: list[tuple[int, FloatArray | None] | None] = [None] * B
        self._compiled = _CompiledUpdate(self) if self.backend == "numba" else None

    # ------------------------------------------------------------------ state
    def reset(self, index: ArrayLike, prior_pi: ArrayLike) -> None:
        """Restart the robots ``index`` (indices or a bool mask) with the priors ``prior_pi``
        (k, 10) or (10,) (physically consistent π vectors): a new stream, no rows, the prior."""
        idx = np.flatnonzero(index) if np.asarray(index).dtype == bool else np.asarray(index, dtype=np.intp)
        prior = np.broadcast_to(np.asarray(prior_pi, dtype=float), (len(idx), 10))
        if not np.all(np.isfinite(prior)) or not np.all(batch_is_pd_pseudo_inertia(prior, self.eps)):
            raise ValueError("prior_pi: expected physically consistent, finite pi 10-vectors")
        self.prior_pi[idx] = prior
        self.pi[idx] = prior
        self.has_last_good[idx] = False
        self.from_data[idx] = False
        self.ls_consistent[idx] = False
        self.status[idx] = _WARMING_UP
        self.n_samples[idx] = 0
        self.n_rows[idx] = 0
        self.excited[idx] = False
        self.r_aug[idx] = 0.0
        self._step_ok[idx] = False
        self._register[idx] = 0.0
        self._poses[idx] = 0.0
        for i in idx.tolist():
            self._solvers[i] = None
            self._lazy[i] = None

    # ------------------------------------------------------------------ update
    def update(self, poses: ArrayLike, wrenches: ArrayLike) -> BoolArray:
        """Add one synchronous sample per robot: ``poses`` (n, 7) ``[p_I, q_IB]`` and the commanded
        wrenches ``[τ_B; F_B]`` (n, 6) held until the next sample.  Returns the robots whose
        estimate is a new fit from data (CONVERGED this sample).  ValueError (state unchanged) for a
        bad shape, a non-finite value or a quaternion norm off 1 by more than 1e-6."""
        P = np.array(poses, dtype=float)
        W = np.asarray(wrenches, dtype=float)
        B = self.n
        if P.shape != (B, 7) or W.shape != (B, 6):
            raise ValueError(
                f"poses, wrenches: expected shapes ({B}, 7) and ({B}, 6), got {P.shape}, {W.shape}"
            )
        if self._compiled is not None:
            return self._compiled.update(P, np.ascontiguousarray(W))
        if not (np.isfinite(P).all() and np.isfinite(W).all()):
            raise ValueError("poses, wrenches: expected finite values")
        qn = np.sqrt(np.einsum("ij,ij->i", P[:, 3:], P[:, 3:]))
        off = np.abs(qn - 1.0) > 1e-6
        if off.any():
            raise ValueError(f"poses: quaternion norm off 1 in rows {np.flatnonzero(off)}")
        P[:, 3:] /= qn[:, None]
        j = self.n_samples.copy()  # this sample's index per robot
        self.n_samples += 1
        # shift the histories by one sample (oldest dropped)
        self._poses[:, :2] = self._poses[:, 1:]
        self._poses[:, 2] = P
        self._step_ok[:, :3] = self._step_ok[:, 1:]
        # relative poses f_{j−1} (one step) and g_{j−2} (two steps) of every robot in one call
        z = batch_relative_pose_z(
            np.concatenate([self._poses[:, 1], self._poses[:, 0]]), np.concatenate([P, P])
        )
        u = self._u
        u[:, :8] = z[:B]
        u[:, 8:16] = z[B:]
        u[:, 16:22] = self._w_prev  # W_{j−1}
        self._w_prev = W.copy()
        width = self._width
        reg = self._register
        reg[:, :-width] = reg[:, width:]
        reg[:, -width:] = u[:, self._I1] * u[:, self._I2]
        zf = z[:B]
        phi = zf[:, 2:5]
        angle = 2.0 * np.arctan2(np.sqrt(np.einsum("ij,ij->i", phi, phi)), zf[:, 0])
        first = j == 0
        ok = (angle <= self.max_step_rotation_rad) & ~first
        self._step_ok[:, 3] = ok
        full = j >= 4
        has_block = full & self._step_ok.all(axis=1)
        no_block = ~(has_block | first)
        # no block: the previous estimate (REJECTED_STEP when a stencil was broken by a rejection)
        missed = no_block & (~ok | full)
        self.status[missed] = _REJECTED
        self.status[first] = _WARMING_UP
        new = np.zeros(B, dtype=bool)
        if has_block.any():
            new = self._fit(np.flatnonzero(has_block), j)
        return new

    def _blocks(self, idx: NDArray[np.intp] | slice) -> FloatArray:
        """The blocks ``[H̄ | T̄]`` (k, 6, 11) of node j − 2 of the robots ``idx`` (indices, or
        ``slice(None)`` for all)."""
        reg = self._register[idx]
        out = np.empty((len(reg), 66))
        for start in range(0, len(reg), _GEMM_ROWS):  # (small products: BLAS stays single-threaded)
            stop = start + _GEMM_ROWS
            np.matmul(reg[start:stop], self._MT, out=out[start:stop])
        return out.reshape(len(reg), 6, 11)

    def _fit(self, idx: NDArray[np.intp], j: NDArray[np.int64]) -> BoolArray:
        """One recursive-QR step and the LS solution for the robots ``idx`` that have a new block.
        When a set is every robot (the steady state of a batch) it is indexed as a slice: the
        same values, without the copies of fancy indexing."""
        B = self.n
        sel: NDArray[np.intp] | slice = slice(None) if len(idx) == B else idx
        blocks = self._blocks(sel)
        stack = np.concatenate([self.r_aug[sel], blocks], axis=1)  # (k, 17, 11)
        if not np.isfinite(np.einsum("kij,kij->k", blocks, blocks)).all():
            raise ValueError("poses, wrenches: regressor blocks overflowed (check the units)")
        self.r_aug[sel] = np.linalg.qr(stack, mode="r")  # (upper triangular: numpy zeroes the rest)
        self.n_rows[sel] += 6
        new = np.zeros(B, dtype=bool)
        is_ready = self.n_rows[sel] >= self.min_rows
        if is_ready.all():
            ready, rsel = idx, sel
        else:
            ready = idx[is_ready]
            rsel = ready
            self._fallback(idx[~is_ready], _WARMING_UP)
        if len(ready) == 0:
            return new
        R = self.r_aug[rsel, :10, :10]
        zvec = self.r_aug[rsel, :10, 10]
        d = np.sqrt(np.einsum("kij,kij->kj", R, R))  # column norms
        sticky = self.excited[rsel]
        # the excitation test until it first passes (sticky without forgetting): column-equilibrated
        # R (units-independent), LAPACK's rcond estimate, as ConsistentSolve.solve
        if sticky.all():
            good = np.ones(len(ready), dtype=bool)
        else:
            good = sticky | (d.min(axis=1) > 1e-150 * d.max(axis=1))
            for pos in np.flatnonzero(~sticky & good).tolist():
                Rs = R[pos] / d[pos]  # C order: Rs.T is the Fortran-ordered lower factor
                rcond, info = _dtrcon(Rs.T, "I", "L", "N")
                rcond = float(rcond) if info == 0 else 0.0
                if rcond < self.excitation_rcond or rcond == 0.0:
                    good[pos] = False
                    self.excited[ready[pos]] = False
        if good.all():
            pi = _solve_equilibrated(R, zvec, d)
        else:
            pi = np.full((len(ready), 10), np.nan)
            sel_good = np.flatnonzero(good)
            if len(sel_good):
                pi[sel_good] = _solve_equilibrated(R[sel_good], zvec[sel_good], d[sel_good])
        good &= np.isfinite(pi).all(axis=1)
        # the excitation test passed: sticky, as in ConsistentSolve.solve, before the mass rule
        self.excited[ready[good]] = True
        # the data determine the mass (docs/estimation.md#identifiability-from-the-data): the LS mass
        # exceeds the margin by more than MASS_SIGNIFICANCE standard errors, as _mass_determined
        excess = pi[:, 9] - self.eps
        r_mass = R[:, 9, 9]
        dof = np.maximum(self.n_rows[rsel] - 10, 1)
        rss = self.r_aug[rsel, 10, 10] ** 2
        with np.errstate(invalid="ignore"):
            good &= (excess > 0.0) & (excess * excess * r_mass * r_mass * dof > self._mass_z2 * rss)
        if good.all():
            ok = rsel
        else:
            self._fallback(ready[~good], _INSUFFICIENT)
            ok = ready[good]
            pi = pi[good]
        self.pi[ok] = pi
        self.from_data[ok] = True
        self.ls_consistent[ok] = batch_is_pd_pseudo_inertia(pi, self.eps)
        self.status[ok] = _CONVERGED
        nz = pi[:, 9] != 0.0
        if nz.all():
            self.last_good[ok] = pi
            self.has_last_good[ok] = True
        else:
            ok_idx = np.arange(B)[ok]
            self.last_good[ok_idx[nz]] = pi[nz]
            self.has_last_good[ok_idx[nz]] = True
        new[ok] = True
        return new

    def _fallback(self, idx: NDArray[np.intp], code: int) -> None:
        """The robots ``idx`` report the last estimate from data (else the prior), not from data."""
        if len(idx) == 0:
            return
        self.pi[idx] = np.where(self.has_last_good[idx, None], self.last_good[idx], self.prior_pi[idx])
        self.from_data[idx] = False
        self.ls_consistent[idx] = False
        self.status[idx] = code

    # ------------------------------------------------------------------ reading
    def factors(self, i: int) -> tuple[FloatArray, FloatArray]:
        """Copies of robot i's ``(R, z)``: its fit's cost is ``‖Rπ − z‖² + rss``."""
        return self.r_aug[i, :10, :10].copy(), self.r_aug[i, :10, 10].copy()

    def information_singular_values(
        self, scale: ArrayLike | None = None, index: ArrayLike | None = None
    ) -> FloatArray:
        """Singular values (k, 10), descending, of ``R S`` per robot (``S = diag(scale)``, scale
        (10,) or (k, 10)) for the robots ``index`` (default all): their squares are the
        eigenvalues of the scaled information matrix ``S RᵀR S`` (docs/information.md#fisher-information)."""
        idx = np.arange(self.n) if index is None else np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        R = self.r_aug[idx, :10, :10]
        if scale is not None:
            s = np.asarray(scale, dtype=float)
            if s.shape not in ((10,), (len(idx), 10)) or not np.all(np.isfinite(s)):
                raise ValueError(f"scale: expected 10 finite column scales per robot, got shape {s.shape}")
            R = R * (s[:, None, :] if s.ndim == 2 else s)
        return np.linalg.svd(R, compute_uv=False)

    def consistent_estimate(self, i: int, prior: ArrayLike) -> FloatArray | None:
        """Robot i's physically consistent estimate of the current fit: the latest estimate if it
        passes the Cholesky test, else the pseudo-inertia SDP on its (R, z)
        (docs/consistency.md#the-sdp) with ``prior`` as the pull in unexcited directions; None
        without an estimate from data or when the solve fails (the caller keeps its last one).
        Cached until the robot's next fit."""
        if not self.from_data[i]:
            return None
        if self.ls_consistent[i]:
            return self.pi[i]
        version = int(self.n_samples[i])  # (a new sample: a new latest result, as the estimator's cache)
        cached = self._lazy[i]
        if cached is not None and cached[0] == version:
            return cached[1]
        solver = self._solvers[i]
        if solver is None:
            solver = self._solvers[i] = SdpSolver(self.eps)
        qr = RecursiveQR(10)
        r_aug = np.asfortranarray(self.r_aug[i])
        qr.restore(QRState(r_aug, int(self.n_rows[i]), float(self.n_rows[i])))
        # (the estimator's lazy path: ConsistentLeastSquares.solve_recursive, counted)
        out = solver.solve_lazy(qr, None, self.pi[i], np.asarray(prior, dtype=float))
        self._lazy[i] = (version, out)
        return out

    def solver_stats(self, i: int) -> SolverStats:
        """Counts and total time of robot i's SDP solves since its last :meth:`reset`."""
        solver = self._solvers[i]
        return (solver or SdpSolver(self.eps)).stats()


class _CompiledUpdate:
    """:meth:`BatchEstimator.update` through :mod:`adaptive.batch_kernels` (numba imported here,
    on the first compiled estimator): the kernels write the estimator's arrays in place."""

    def __init__(self, est: BatchEstimator) -> None:
        from adaptive import batch_kernels

        self.k = batch_kernels
        self.est = est
        self.sparse = batch_kernels.sparse_by_output(est._MT)
        B = est.n
        self.blocks = np.zeros((B, 6, 11))
        self.pending = np.zeros(B, dtype=bool)
        self.new = np.zeros(B, dtype=bool)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["k"]  # (a module: imported again when unpickled)
        return state

    def __setstate__(self, state: dict) -> None:
        from adaptive import batch_kernels

        self.__dict__.update(state)
        self.k = batch_kernels

    def update(self, P: FloatArray, W: FloatArray) -> BoolArray:
        est, k = self.est, self.k
        code = k.sample_rows_qr(
            P, W, est._poses, est._w_prev, est._step_ok, est._register, est._u, est._I1, est._I2,
            *self.sparse, est.n_samples, est.n_rows, est.r_aug, self.blocks, est.max_step_rotation_rad,
            est.min_rows, est.eps, est._mass_z2, est.excited, est.pi, est.from_data, est.ls_consistent,
            est.status, est.last_good, est.has_last_good, est.prior_pi, self.pending, self.new,
        )  # fmt: skip
        if code != k.OK:
            if code == k.BLOCK_OVERFLOW:
                raise ValueError("poses, wrenches: regressor blocks overflowed (check the units)")
            if code == k.BAD_QUATERNION:
                qn = np.sqrt(np.einsum("ij,ij->i", P[:, 3:], P[:, 3:]))
                rows = np.flatnonzero(np.abs(qn - 1.0) > 1e-6)
                raise ValueError(f"poses: quaternion norm off 1 in rows {rows}")
            raise ValueError("poses, wrenches: expected finite values")
        if self.pending.any():
            self._excitation_tests(np.flatnonzero(self.pending))
        return self.new.copy()

    def _excitation_tests(self, idx: NDArray[np.intp]) -> None:
        """The excitation test of the robots ``idx`` (not yet excited, enough rows), as the numpy
        path: column-equilibrated R, LAPACK's rcond estimate; then their solve or fallback."""
        est = self.est
        passed, failed = [], []
        for i in idx.tolist():
            R = est.r_aug[i, :10, :10]
            d = np.sqrt(np.einsum("ij,ij->j", R, R))
            if not d.min() > 1e-150 * d.max():
                failed.append(i)
                continue
            rcond, info = _dtrcon((R / d).T, "I", "L", "N")
            rcond = float(rcond) if info == 0 else 0.0
            if rcond < est.excitation_rcond or rcond == 0.0:
                est.excited[i] = False
                failed.append(i)
            else:
                passed.append(i)
        if passed:
            self.k.solve_robots(
                np.array(passed, dtype=np.int64), est.r_aug, est.n_rows, est.excited, est.eps,
                est._mass_z2, est.pi, est.from_data, est.ls_consistent, est.status, est.last_good,
                est.has_last_good, est.prior_pi, self.new,
            )  # fmt: skip
        if failed:
            est._fallback(np.array(failed, dtype=np.intp), _INSUFFICIENT)
