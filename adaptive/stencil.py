"""The regressor stencil of the streaming estimator: constant tables per (method, h), the sample
rings and shift register, the step guard, and :meth:`Stencil.push`, which returns the block
``[H̄ | T̄]`` (6 × 11) that a new sample completes.

A DQVI row is ``H̄_k = (2/h²)(U(f_k) − V(f_{k−1}))`` where ``U``/``V`` are the parts of the row's
blocks that depend on one relative pose ``f = (Φ, Ψ, c, s)`` only (docs/dqvi.md#regressor-rows).
Every entry of ``U`` and ``V`` is a homogeneous quadratic in ``z = [c, s, Φ, Ψ]``: a constant
matrix times the 24 products ``z_i z_j`` that occur, built once, at import, by polarisation of the
readable reference :func:`adaptive.regressors.dqvi_half_blocks`.  The products of each relative
pose are computed once
per sample (scalar arithmetic) into a shift register, and the whole block of a DQVI or DQVI4 row
(steps h and 2h and the node wrench, docs/richardson.md#richardson-rows) is one matrix–vector
product with a constant matrix cached per (method, h).  The FD-forward row (docs/fd.md#fd-schemes)
uses the same trick on :func:`~adaptive.rigid_body.newton_euler_regressor`.  The tests check the
fast rows against the batch regressors of :mod:`adaptive.regressors`.

Step rejection (docs/dqvi.md#step-rejection).  A step ``k → k+1`` is *rejected*, and no row whose
stencil touches it is formed, when its relative rotation angle ``θ_k = 2 atan2(|Φ_k|, c_k)``
exceeds ``max_step_rotation_rad``, or (when twists are given at both ends) ``|ω| h`` at either
end does.  ``|Φ|`` near 1 does not catch aliasing (a true rotation θ > π per step looks like
2π − θ), which is why the twist test exists; without twists, only steps whose apparent angle
exceeds the threshold are caught.  Every rejected step is recorded and a
:class:`~adaptive.results.RejectedStepWarning` is issued at the first step of each run of
consecutive rejected steps.
"""

from __future__ import annotations

import functools
import math
import operator
import struct
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.irregular_stencil import dqvi4_block, dqvi_block
from adaptive.regressors import dqvi_half_blocks
from adaptive.results import GapWarning, RejectedStep, RejectedStepWarning
from adaptive.rigid_body import newton_euler_regressor

FloatArray = NDArray[np.float64]

__all__ = [
    "FIRST_ROW_SAMPLE",
    "GAP_FACTOR_ASYNC",
    "GAP_FACTOR_SYNC",
    "MAX_REJECTED_RECORDS",
    "NODE_LAG",
    "STENCIL_SPAN",
    "TIME_STEP_RTOL",
    "Stencil",
    "row_noise_inflation",
]

#: Relative tolerance on a step ``t_{j+1} − t_j`` against ``h`` within which it counts as uniform (the
#: precomputed uniform rows are used; same tolerance as the log reader).
TIME_STEP_RTOL = 1e-4
#: A step longer than this many typical steps is a gap: in synchronous data a missing row (the
#: command there is unknown), in asynchronous streams a pose outage (docs/irregular.md#variable-step-rows).
GAP_FACTOR_SYNC = 1.5
GAP_FACTOR_ASYNC = 3.0
#: Times kept for :meth:`Stencil.time_of` once the steps are not uniform.
_HISTORY = 256

#: Rejected-step records kept (memory stays bounded on endless streams; older ones are counted).
MAX_REJECTED_RECORDS = 10_000


class _QuadraticMap:
    """Evaluate a homogeneous quadratic map ``F: Rⁿ → R^m`` as ``F(z) = A p(z)``, where
    ``p(z) = [z_i z_j for (i, j) in pairs]`` are the products that occur (i ≤ j) and A (m, len(pairs))
    is built once by polarisation: ``F(e_i)`` for i = j and ``F(e_i + e_j) − F(e_i) − F(e_j)`` for
    i < j.  Exact for quadratic F (the check in ``__init__`` guards that).  Only 24 of the 36
    products of ``z = [c, s, Φ, Ψ]`` occur in the DQVI blocks, 18 of 91 in the FD row."""

    def __init__(self, func: Callable[[FloatArray], FloatArray], n: int) -> None:
        eye = np.eye(n)
        diag = [np.asarray(func(eye[i]), dtype=float).ravel() for i in range(n)]
        cols: list[FloatArray] = []
        pairs: list[tuple[int, int]] = []
        for i in range(n):
            for j in range(i, n):
                if i == j:
                    col = diag[i]
                else:
                    col = np.asarray(func(eye[i] + eye[j]), dtype=float).ravel() - diag[i] - diag[j]
                if np.any(col != 0.0):
                    cols.append(col)
                    pairs.append((i, j))
        self.A = np.ascontiguousarray(np.array(cols).T)
        self.pairs = pairs
        self.n = n
        self._first = operator.itemgetter(*[i for i, _ in pairs])
        self._second = operator.itemgetter(*[j for _, j in pairs])
        z = np.linspace(-0.7, 0.9, n)
        if not np.allclose(self(z), np.asarray(func(z), dtype=float).ravel(), rtol=1e-12, atol=1e-14):
            raise AssertionError("_QuadraticMap: the map is not a homogeneous quadratic")

    def products(self, z: Any) -> list[float]:
        """``p(z)`` for a sequence z of length n (Python floats: the hot path)."""
        return list(map(operator.mul, self._first(z), self._second(z)))

    def __call__(self, z: FloatArray) -> FloatArray:
        return self.A @ np.array(self.products(list(z)))


def _dqvi_uv_of_z(z: FloatArray) -> FloatArray:
    """``[U.ravel(), V.ravel()]`` (120,) of ``z = [c, s, Φ(3), Ψ(3)]``."""
    U, V = dqvi_half_blocks(z[2:5], z[5:8], z[0], z[1])
    return np.concatenate([U.ravel(), V.ravel()])


def _fd_row_of_z(z: FloatArray) -> FloatArray:
    """Homogenised Newton–Euler regressor: ``Y(ω, v, z0 ω̇, z0 v̇)`` for ``z = [z0, ω, v, ω̇, v̇]``
    (degree 2: Y is quadratic in the twist and linear in the accelerations, with no cross terms)."""
    z0 = z[0]
    return newton_euler_regressor(z[1:4], z[4:7], z0 * z[7:10], z0 * z[10:13]).ravel()


_DQVI_UV = _QuadraticMap(_dqvi_uv_of_z, 8)
_FD_ROW = _QuadraticMap(_fd_row_of_z, 13)
_NP_DQVI = len(_DQVI_UV.pairs)  # 24
_NP_FD = len(_FD_ROW.pairs)  # 18


#: The stencil's inputs are one shift register of per-sample slots (oldest first).  The slot
#: written at sample j holds the products p(z) (:class:`_QuadraticMap`) of the relative pose(s)
#: that sample completes and the wrench W_{j−1} that became known: dqvi ``[p(f_{j−1}), W_{j−1}]``
#: (2 slots), dqvi4 ``[p(f_{j−1}), p(g_{j−2}), W_{j−1}]`` (4 slots; g = two-step relative pose),
#: fd ``[p([1, V_{j−1}, (V_j − V_{j−1})/h]), W_{j−1}]`` (1 slot).  ``(n_slots, slot width)``:
_REGISTER: dict[str, tuple[int, int]] = {
    "dqvi": (2, _NP_DQVI + 6),
    "dqvi4": (4, 2 * _NP_DQVI + 6),
    "fd": (1, _NP_FD + 6),
}


def _slot_gather(method: str) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Index pairs ``(I1, I2)`` with ``slot = u[I1] * u[I2]`` (:data:`_REGISTER`'s slot, all at once)
    for ``u = [z…, W (6), 1.0]``: ``z = z_f`` (dqvi), ``z_f + z_g`` (dqvi4) or the FD vector (13);
    the wrench entries are multiplied by 1.0 (exact), so the slot equals the scalar products."""
    qmap = _FD_ROW if method == "fd" else _DQVI_UV
    n_z = {"dqvi": 8, "dqvi4": 16, "fd": 13}[method]
    first = [i for i, _ in qmap.pairs]
    second = [j for _, j in qmap.pairs]
    if method == "dqvi4":  # the products of g follow those of f
        first, second = first + [i + 8 for i in first], second + [j + 8 for j in second]
    first += list(range(n_z, n_z + 6))
    second += [n_z + 6] * 6
    return np.array(first, dtype=np.intp), np.array(second, dtype=np.intp)


_GATHER = {method: _slot_gather(method) for method in _REGISTER}
#: Writes ``u = [z…, W (6), 1.0]`` of :func:`_slot_gather` straight into the float64 buffer (one C
#: call, no intermediate list: faster than ``u[:] = list``; the same doubles).
_PACK_U = {method: struct.Struct(f"{int(g[0][-1]) + 2}d").pack_into for method, g in _GATHER.items()}
#: Weights of the wrench samples in a row's node wrench (``T̄_k = Σ w_i W_{k−a+i}``, _block_matrix).
_NODE_WRENCH_WEIGHTS = {
    "dqvi": (0.5, 0.5),
    "dqvi4": (-1.0 / 24.0, 13.0 / 24.0, 13.0 / 24.0, -1.0 / 24.0),
    "fd": (1.0,),
}


def row_noise_inflation(method: str) -> float:
    """``|Σw| / ‖w‖`` for the node-wrench weights w of ``method``: the factor by which white
    wrench noise, filtered by w into the rows, inflates the OLS standard errors over the white-row
    formula when the regressors vary slowly against the sample rate (the noise's spectrum at low
    frequency is ``(Σw)² σ²`` while the rows' marginal variance, which ``rss`` estimates, is
    ``‖w‖² σ²``).  DQVI4: √(576/340) ≈ 1.302; DQVI: √2; FD: 1."""
    w = _NODE_WRENCH_WEIGHTS[method]
    return abs(math.fsum(w)) / math.sqrt(math.fsum(x * x for x in w))


#: 0-based index of the first sample that completes a row.
FIRST_ROW_SAMPLE = {"dqvi": 2, "dqvi4": 4, "fd": 1}
#: Samples between a row's node and the sample that completes it.
NODE_LAG = {"dqvi": 1, "dqvi4": 2, "fd": 1}
#: The block of node k depends on the motion over the intervals ``[k − a, k + b]`` (``(a, b)``);
#: FD's b = 1 covers the twist sample at the end of its interval.
STENCIL_SPAN = {"dqvi": (1, 0), "dqvi4": (2, 1), "fd": (0, 1)}


def _block_matrix(method: str, h: float) -> FloatArray:
    """M (66, n_slots · width) with ``[H̄ | T̄].ravel() = M @ register`` (rows in wrench units, scaled as in
    docs/dqvi.md#regressor-rows) for the register of :data:`_REGISTER`.

    dqvi (node k = j − 1): ``H̄_k = (2/h²)(U(f_k) − V(f_{k−1}))``, ``T̄_k = ½(W_{k−1} + W_k)``.
    dqvi4 (node k = j − 2): ``(4 H̄(h) − H̄(2h))/3`` with ``H̄(2h) = (1/(2h²))(U(g_k) − V(g_{k−2}))``,
    i.e. weights ``a = 8/(3h²)`` on the h row and ``−b = −1/(6h²)`` on the 2h row;
    ``T̃ = (4 T̄(h) − T̄(2h))/3 = (13/24)(W_{k−1} + W_k) − (1/24)(W_{k−2} + W_{k+1})`` (node
    wrench of the n = 2 rule, docs/richardson.md#richardson-rows).  fd (node k = j − 1):
    ``Y(V_k, (V_{k+1} − V_k)/h) = W_k``.
    """
    A_U, A_V = _DQVI_UV.A[:60], _DQVI_UV.A[60:]
    n_slots, width = _REGISTER[method]
    M = np.zeros((66, n_slots * width))

    def put_H(slot: int, offset: int, coef: FloatArray) -> None:
        c0 = slot * width + offset
        for i in range(6):
            M[i * 11 : i * 11 + 10, c0 : c0 + coef.shape[1]] += coef[i * 10 : (i + 1) * 10]

    def put_T(slot: int, weight: float) -> None:
        c0 = (slot + 1) * width - 6
        for i in range(6):
            M[i * 11 + 10, c0 + i] += weight

    P = _NP_DQVI
    if method == "dqvi":  # slots: [f_{k−1}, W_{k−1}], [f_k, W_k]
        put_H(0, 0, -(2.0 / h**2) * A_V)
        put_H(1, 0, (2.0 / h**2) * A_U)
        put_T(0, _NODE_WRENCH_WEIGHTS["dqvi"][0])
        put_T(1, _NODE_WRENCH_WEIGHTS["dqvi"][1])
    elif method == "dqvi4":  # slot s = 0 … 3 holds [p(f_{k−2+s}), p(g_{k−3+s}), W_{k−2+s}]
        a, b = 8.0 / (3.0 * h * h), 1.0 / (6.0 * h * h)
        put_H(1, 0, -a * A_V)  # f_{k−1}
        put_H(2, 0, a * A_U)  # f_k
        put_H(1, P, b * A_V)  # g_{k−2}
        put_H(3, P, -b * A_U)  # g_k
        for slot, weight in enumerate(_NODE_WRENCH_WEIGHTS["dqvi4"]):
            put_T(slot, weight)
    else:  # fd: [p(1, V_k, (V_{k+1} − V_k)/h), W_k]
        put_H(0, 0, _FD_ROW.A)
        put_T(0, 1.0)
    return np.ascontiguousarray(M)


#: Step codes in the ring; a block's code is the AND of its steps' codes (uniform only if all are).
_UNIFORM, _VALID = 3, 1


def _unit_block_matrix(method: str) -> FloatArray:
    """M (66, n_slots · width) of the variable-step blocks (adaptive.irregular_stencil): the layout
    of :func:`_block_matrix` with unit coefficients, ``+A_U`` on the products of the relative poses
    after the node, ``−A_V`` on those before it and the identity on every wrench slot; the row's
    coefficients scale the register's segments instead (:data:`_SEGMENTS`)."""
    n_slots, width = _REGISTER[method]
    M = np.zeros((66, n_slots * width))
    A_U, A_V, P = _DQVI_UV.A[:60], _DQVI_UV.A[60:], _NP_DQVI
    placed = (
        [(0, 0, -A_V), (1, 0, A_U)]
        if method == "dqvi"  # f_{k−1}, f_k
        else [(1, 0, -A_V), (2, 0, A_U), (1, P, -A_V), (3, P, A_U)]  # f_{k−1}, f_k, g_{k−2}, g_k
    )
    for slot, offset, coef in placed:
        c0 = slot * width + offset
        for i in range(6):
            M[i * 11 : i * 11 + 10, c0 : c0 + coef.shape[1]] += coef[i * 10 : (i + 1) * 10]
    for slot in range(n_slots):
        c0 = (slot + 1) * width - 6
        for i in range(6):
            M[i * 11 + 10, c0 + i] = 1.0
    return M


def _spread(method: str) -> tuple[NDArray[np.intp], ...]:
    """Per newest ring row s: the index, for every register entry, of its segment's coefficient in
    the window-ordered list (oldest sample first; per slot ``[p(f), W]`` or ``[p(f), p(g), W]``)."""
    n_slots, _ = _REGISTER[method]
    lengths = [_NP_DQVI, 6] if method == "dqvi" else [_NP_DQVI, _NP_DQVI, 6]
    per = len(lengths)
    out = []
    for s in range(n_slots):
        index = []
        for r in range(n_slots):  # ring row r holds window position (r − s − 1) mod n_slots
            i = (r - s - 1) % n_slots
            for g, length in enumerate(lengths):
                index += [i * per + g] * length
        out.append(np.array(index, dtype=np.intp))
    return tuple(out)


_SPREAD = {"dqvi": _spread("dqvi"), "dqvi4": _spread("dqvi4")}


def _rotate(M: FloatArray, method: str) -> tuple[FloatArray, ...]:
    """``M_s`` for s = 0 … n_slots − 1 (see :func:`_rotated_block_matrices`), read-only."""
    n_slots, width = _REGISTER[method]
    out = []
    for s in range(n_slots):
        Ms = np.empty_like(M)
        for i in range(n_slots):
            r = (s + 1 + i) % n_slots
            Ms[:, r * width : (r + 1) * width] = M[:, i * width : (i + 1) * width]
        Ms.flags.writeable = False
        out.append(Ms)
    return tuple(out)


@functools.lru_cache(maxsize=4)
def _rotated_unit_matrices(method: str) -> tuple[FloatArray, ...]:
    return _rotate(_unit_block_matrix(method), method)


@functools.lru_cache(maxsize=16)
def _rotated_block_matrices(method: str, h: float) -> tuple[FloatArray, ...]:
    """``M_s`` (s = 0 … n_slots − 1, read-only, shared by all estimators of this method and h) with
    ``M_s @ ring.ravel() = M @ window`` (M of :func:`_block_matrix`) when the register is a ring whose
    newest slot is row s (sample j writes row ``j mod n_slots``): window position i (oldest first) is
    ring row ``(s + 1 + i) mod n_slots``, so M's column blocks are rotated.  (Cheaper than shifting
    the register or keeping it twice.)"""
    return _rotate(_block_matrix(method, h), method)


_ZERO8 = [0.0] * 8
_ZERO6 = [0.0] * 6


def _relative_pose_z(pose_a: list[float], pose_b: list[float]) -> list[float]:
    """``z = [c, s, Φ, Ψ]`` of ``f = p_a* ⊗ p_b`` (sign with ``c ≥ 0``); poses as lists
    ``[p_I, q_IB]`` with unit quaternions.  The rotation angle of f is ``2 atan2(|Φ|, c)`` (the
    step guard computes it in :meth:`Stencil.push`, for the one-step poses only).

    ``f_a = q_a*∘q_b``, ``t = R_aᵀ(l_b − l_a)``, ``Ψ = ½ (c t − Φ×t)``, ``s = −½ Φ·t``
    (docs/dqvi.md#relative-pose).
    Scalar arithmetic: this runs once per sample in the hot path.
    """
    lax, lay, laz, aw, ax, ay, az = pose_a
    lbx, lby, lbz, bw, bx, by, bz = pose_b
    # f_a = q_a* ∘ q_b
    c = aw * bw + ax * bx + ay * by + az * bz
    fx = aw * bx - ax * bw - ay * bz + az * by
    fy = aw * by + ax * bz - ay * bw - az * bx
    fz = aw * bz - ax * by + ay * bx - az * bw
    if c < 0.0:
        c, fx, fy, fz = -c, -fx, -fy, -fz
    # t = R(q_a)ᵀ d = d − 2w (u×d) + 2 u×(u×d), u = vec(q_a), d = l_b − l_a
    dx, dy, dz = lbx - lax, lby - lay, lbz - laz
    cx, cy, cz = ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx
    ccx, ccy, ccz = ay * cz - az * cy, az * cx - ax * cz, ax * cy - ay * cx
    tx = dx - 2.0 * aw * cx + 2.0 * ccx
    ty = dy - 2.0 * aw * cy + 2.0 * ccy
    tz = dz - 2.0 * aw * cz + 2.0 * ccz
    # Ψ = ½ (c t − Φ×t), s = −½ Φ·t
    psx = 0.5 * (c * tx - (fy * tz - fz * ty))
    psy = 0.5 * (c * ty - (fz * tx - fx * tz))
    psz = 0.5 * (c * tz - (fx * ty - fy * tx))
    s = -0.5 * (fx * tx + fy * ty + fz * tz)
    return [c, s, fx, fy, fz, psx, psy, psz]


class Stencil:
    """The sample history of one stream: rings of the last poses and twists, the validity and length
    of the last steps, the held wrench of the last intervals, and the shift register of per-sample
    products (:data:`_REGISTER`).

    :meth:`push` takes one validated sample and returns the block ``[H̄ | T̄]`` (6 × 11, a view
    reused at the next push: copy it to keep it) of the node it completes, or None.  After a push,
    :attr:`node` is the node index of the block and :attr:`missed` tells whether a sample that
    should have completed a block did not (a rejected step in its stencil).

    Steps.  A step within ``TIME_STEP_RTOL`` of ``h`` with one wrench held over it is *uniform*; a
    block whose steps are all uniform is the precomputed product with the matrices cached per
    (method, h).  Any other block is the variable-step row (:mod:`adaptive.irregular_stencil`,
    docs/irregular.md#variable-step-rows); FD's difference quotient uses each step's own length.
    A step longer than ``max_gap`` [s] is a gap (:attr:`gaps`, a :class:`GapWarning` each): no
    block crosses it, and the blocks after it are formed as usual.
    """

    def __init__(
        self, method: str, h: float, max_step_rotation_rad: float, max_gap: float | None = None
    ) -> None:
        self.method = method
        self.h = h
        self.max_step_rotation_rad = max_step_rotation_rad
        self.max_gap = GAP_FACTOR_SYNC * h if max_gap is None else max_gap
        self._uniform_tol = TIME_STEP_RTOL * h
        #: the hot path's uniform-step bounds (empty for command streams: never uniform)
        self._dt_lo, self._dt_hi = h - self._uniform_tol, h + self._uniform_tol
        self.asynchronous = False
        self._lag = NODE_LAG[method]
        self._first_row = FIRST_ROW_SAMPLE[method]
        n_slots, width = _REGISTER[method]
        self._n_slots = n_slots
        self._register = np.zeros((n_slots, width))
        self._gather = _GATHER[method]
        self._u = np.empty(int(self._gather[0][-1]) + 2)  # u = [z…, W (6), 1.0] of _slot_gather
        self.block = np.empty((6, 11))
        self._scaled = np.empty(n_slots * width)  # the scaled register of variable-step blocks
        self._coef = np.empty({"dqvi": 4, "dqvi4": 12}.get(method, 0))
        self._make_views()
        #: the most recent rejected steps (at most MAX_REJECTED_RECORDS) and the count of all
        self.rejected_steps: deque[RejectedStep] = deque(maxlen=MAX_REJECTED_RECORDS)
        self.n_rejected_steps = 0
        #: gaps ``(t_start, t_end)`` [s] (at most MAX_REJECTED_RECORDS) and the count of all
        self.gaps: deque[tuple[float, float]] = deque(maxlen=MAX_REJECTED_RECORDS)
        self.n_gaps = 0
        self.clear()

    def clear(self) -> None:
        """Forget the sample history (the next sample is sample 0 of a new stream)."""
        self.n = 0  # samples pushed
        self.t0 = 0.0  # time of sample 0
        self.node = -1
        self.missed = False
        # rings indexed by sample number modulo their length (plain lists: the hot path)
        self._poses: list[list[float] | None] = [None] * 3
        self._twists: list[list[float] | None] = [None] * 2
        #: step k → k+1, stored at k: _UNIFORM, _VALID (variable-step rows) or 0 (rejected, gap)
        self._step_ok = [0] * 4
        #: interval k (its length from the times ring); with a command stream, its mean wrench and
        #: first moment (None: one wrench held over it, first = mean/2)
        self._means: list[list[float]] = [_ZERO6] * 4
        self._firsts: list[list[float] | None] = [None] * 4
        self._w_pending: list[float] | None = None  # the newest wrench, not yet in any stencil
        self._first_pending: list[float] | None = None
        self._in_rejected_run = False
        self._quiet_until = -1  # after a gap: samples that complete no block are not "missed"
        #: the sample from which the times are not uniform (None: all uniform so far), and their ring
        self.irregular_from: int | None = None
        self._history = [0.0] * _HISTORY  # times by sample number modulo _HISTORY
        self._register.fill(0.0)

    def clear_records(self) -> None:
        """Forget the rejected-step and gap records."""
        self.rejected_steps.clear()
        self.n_rejected_steps = 0
        self.gaps.clear()
        self.n_gaps = 0

    def _make_views(self) -> None:
        """The hot path's views into the register and the block, and the shared block matrices
        (rebuilt after unpickling)."""
        self._register_flat = self._register.reshape(-1)
        self._register_rows = tuple(self._register)  # one view per slot
        self._pack_u = _PACK_U[self.method]
        self._M_rot = _rotated_block_matrices(self.method, self.h)
        self._M_unit = _rotated_unit_matrices(self.method) if self.method != "fd" else ()
        self._spread = _SPREAD.get(self.method, ())
        self.block_flat = self.block.reshape(66)
        self.block_H = self.block[:, :10]
        self.block_T = self.block[:, 10]

    _VIEWS = (
        "_register_flat", "_register_rows", "_pack_u", "block_flat", "block_H", "block_T", "_M_rot",
        "_M_unit", "_spread",
    )  # fmt: skip

    def __getstate__(self) -> dict[str, Any]:
        # Views would be pickled as independent copies (the hot path would then write into dead
        # arrays): drop them and rebuild them from their bases in __setstate__.
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._make_views()

    # ------------------------------------------------------------------ times
    def time_of(self, i: int) -> float:
        """Time [s] of sample ``i`` of this stream: ``t0 + i h`` while the steps are uniform, the
        recorded time for the last samples otherwise (extrapolated by ``h`` beyond them)."""
        start = self.irregular_from
        if start is None or i < start:
            return self.t0 + i * self.h
        last = self.n - 1
        if i > last:
            return self._history[last % _HISTORY] + (i - last) * self.h
        if last - i >= _HISTORY:
            i = last - _HISTORY + 1
        return self._history[i % _HISTORY]

    def first_index_at(self, t: float) -> int:
        """Index of the first sample at or after ``t`` [s] (up to 1e-9 h; beyond the newest sample:
        extrapolated by h)."""
        if self.irregular_from is None or t < self.time_of(self.irregular_from):
            return math.ceil((t - self.t0) / self.h - 1e-9)
        i = max(self.irregular_from, self.n - _HISTORY)
        while i < self.n and self.time_of(i) < t - 1e-9 * self.h:
            i += 1
        if i == self.n:
            return self.n - 1 + math.ceil((t - self._history[(self.n - 1) % _HISTORY]) / self.h - 1e-9)
        return i

    def last_sample(self) -> tuple[list[float] | None, list[float] | None, list[float] | None] | None:
        """``(pose, wrench, twist)`` of the newest synchronous sample, None before any."""
        n = self.n
        return (self._poses[(n - 1) % 3], self._w_pending, self._twists[(n - 1) % 2]) if n else None

    def set_asynchronous(self) -> None:
        """A separate command stream (:meth:`set_interval` before each push): every step takes the
        general classification, and gaps are pose outages (``GAP_FACTOR_ASYNC`` h)."""
        self._dt_lo, self._dt_hi = 1.0, -1.0
        self.max_gap = GAP_FACTOR_ASYNC * self.h
        self.asynchronous = True

    def set_interval(self, mean: list[float] | None, first: list[float] | None) -> None:
        """Asynchronous streams: the wrench of the pose interval that the next :meth:`push` closes,
        as its mean and first moment (docs/irregular.md#node-impulse; ``first`` None: one wrench
        held over the whole interval, first = mean/2; ``mean`` None: unknown, before the first
        command).  Call :meth:`push` with ``wrench=None`` next."""
        self._w_pending = mean
        self._first_pending = first

    # ------------------------------------------------------------------ push
    def push(
        self,
        t: float,
        p: list[float],
        wrench: list[float] | None,
        twist: list[float] | None,
        messages: list[str],
    ) -> FloatArray | None:
        """Add sample ``(t, pose p, wrench, twist)`` (validated lists; ``wrench`` held from t on, or
        None after :meth:`set_interval`); the completed block or None."""
        j = self.n
        self.n = j + 1
        poses, twists, step_ok = self._poses, self._twists, self._step_ok
        poses[j % 3] = p
        twists[j % 2] = twist
        w_prev, self._w_pending = self._w_pending, wrench
        history = self._history
        history[j & 255] = t  # (_HISTORY = 256)
        if j == 0:
            self.t0 = t
            self.missed = False
            return None
        dt = t - history[(j - 1) & 255]
        z_f = _relative_pose_z(poses[(j - 1) % 3], p)  # type: ignore[arg-type]
        c, _, fx, fy, fz = z_f[:5]
        angle = 2.0 * math.atan2(math.sqrt(fx * fx + fy * fy + fz * fz), c)  # of the step, [rad]
        twist_prev = twists[(j - 1) % 2]
        if self._dt_lo <= dt <= self._dt_hi:  # a uniform step of a synchronous stream
            if angle <= self.max_step_rotation_rad and (twist is None or twist_prev is None):
                ok = 3  # _UNIFORM (fast path of _check_step)
                self._in_rejected_run = False
            else:
                ok = self._uniform_step_code(t, dt, angle, twist_prev, twist, messages)
        else:
            ok, w_prev = self._general_step(j, t, dt, angle, twist_prev, twist, w_prev, messages)
        step_ok[(j - 1) % 4] = ok
        # this sample's slot of the register (_REGISTER: the products p(z) and the wrench W_{j−1})
        # from u = [z…, W_{j−1}, 1.0], packed straight into its buffer
        u_arr, pack = self._u, self._pack_u
        method = self.method
        if method == "fd":  # z = [1, V_{j−1}, (V_j − V_{j−1})/h]
            inv_h = 1.0 / self.h if ok == 3 else 1.0 / dt  # a uniform step counts as h
            a0, a1, a2, a3, a4, a5 = twist_prev  # type: ignore[misc]
            b0, b1, b2, b3, b4, b5 = twist  # type: ignore[misc]
            pack(
                u_arr, 0, 1.0, a0, a1, a2, a3, a4, a5, (b0 - a0) * inv_h, (b1 - a1) * inv_h,
                (b2 - a2) * inv_h, (b3 - a3) * inv_h, (b4 - a4) * inv_h, (b5 - a5) * inv_h, *w_prev, 1.0,
            )  # fmt: skip
            code = _UNIFORM if ok else 0  # the FD matrix does not depend on the step
        elif method == "dqvi":
            pack(u_arr, 0, *z_f, *w_prev, 1.0)  # type: ignore[misc]
            # node k = j − 1: steps k−1, k
            code = ok & step_ok[(j - 2) % 4] if j >= 2 else 0
        else:
            z_g = _relative_pose_z(poses[(j - 2) % 3], p) if j >= 2 else _ZERO8  # type: ignore[arg-type]
            pack(u_arr, 0, *z_f, *z_g, *w_prev, 1.0)  # type: ignore[misc]
            # node k = j − 2: steps k−2 … k+1 (step_ok[j % 4] holds step j − 4)
            code = ok & step_ok[(j - 2) % 4] & step_ok[(j - 3) % 4] & step_ok[j % 4] if j >= 4 else 0
        slot = j % self._n_slots
        gather = self._gather
        np.multiply(u_arr[gather[0]], u_arr[gather[1]], self._register_rows[slot])
        if code:
            if code == 3:  # _UNIFORM
                self._M_rot[slot].dot(self._register_flat, out=self.block_flat)
            elif method == "dqvi":
                dqvi_block(self, j)
            else:
                dqvi4_block(self, j)
            self.node = j - self._lag
            return self.block
        self.missed = (not ok or j >= self._first_row) and j > self._quiet_until
        return None

    def _general_step(
        self,
        j: int,
        t: float,
        dt: float,
        angle: float,
        twist_prev: list[float] | None,
        twist: list[float] | None,
        w_prev: list[float] | None,
        messages: list[str],
    ) -> tuple[int, list[float]]:
        """The code of a step that is not a uniform synchronous one (times not uniform, or a command
        stream), and the wrench for the register (zeros when unknown)."""
        if self.irregular_from is None:
            self.irregular_from = j - 1
        first, self._first_pending = self._first_pending, None
        known = w_prev is not None
        w = w_prev if known else _ZERO6
        self._means[(j - 1) % 4] = w  # type: ignore[assignment]
        self._firsts[(j - 1) % 4] = first
        uniform = abs(dt - self.h) <= self._uniform_tol
        if not known:
            self._quiet_until = j + 4
        held = first is None
        fine = angle <= self.max_step_rotation_rad and (twist is None or twist_prev is None)
        if fine and dt <= self.max_gap and known:
            self._in_rejected_run = False
            return (_UNIFORM if uniform and held else _VALID), w
        t_a = t - self.h if uniform else t - dt
        return self._check_step(t_a, t, dt, uniform, held, angle, twist_prev, twist, known, messages), w

    def node_time(self) -> float:
        """Time [s] of the node of the block the last push completed."""
        return self.time_of(self.node)

    def _uniform_step_code(
        self,
        t: float,
        dt: float,
        angle: float,
        twist_a: list[float] | None,
        twist_b: list[float] | None,
        messages: list[str],
    ) -> int:
        """:meth:`_check_step` of a uniform synchronous step, its common outcome first (twists at
        both ends, ``|ω| h`` and the angle within the limits: FD's every step)."""
        if twist_a is not None and twist_b is not None:
            ax, ay, az = twist_a[:3]
            bx, by, bz = twist_b[:3]
            omega_h = self.h * math.sqrt(max(ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz))
            limit = self.max_step_rotation_rad
            if omega_h <= math.pi and omega_h <= limit and angle <= limit:
                self._in_rejected_run = False
                return _UNIFORM
        return self._check_step(t - self.h, t, dt, True, True, angle, twist_a, twist_b, True, messages)

    def _check_step(
        self,
        t_a: float,
        t_b: float,
        dt: float,
        uniform: bool,
        held: bool,
        angle: float,
        twist_a: list[float] | None,
        twist_b: list[float] | None,
        known: bool,
        messages: list[str],
    ) -> int:
        """The step's code for the ring (2 uniform, 1 valid, 0 not usable), recording rejections
        and gaps."""
        if not known:  # before the first command: no row, nothing to report
            return 0
        if dt > self.max_gap:
            self.gaps.append((t_a, t_b))
            self.n_gaps += 1
            self._quiet_until = self.n - 1 + 4
            msg = (
                f"gap t = {t_a:.6g} .. {t_b:.6g} s (step {dt:.4g} s > {self.max_gap:.4g} s); "
                "no row crosses it"
            )
            messages.append(msg)
            warnings.warn(msg, GapWarning, stacklevel=4)
            return 0
        omega_h = None
        if twist_a is not None and twist_b is not None:
            ax, ay, az = twist_a[:3]
            bx, by, bz = twist_b[:3]
            step = self.h if uniform else dt
            omega_h = step * math.sqrt(max(ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz))
        limit = self.max_step_rotation_rad
        reason = None
        if omega_h is not None and omega_h > math.pi:
            reason = f"|omega| h = {omega_h:.3g} rad > pi: the step is aliased"
        elif omega_h is not None and omega_h > limit:
            reason = f"|omega| h = {omega_h:.3g} rad > max_step_rotation_rad = {limit:g}"
        elif angle > limit:
            reason = f"rotation per sample {angle:.3g} rad > max_step_rotation_rad = {limit:g}"
        if reason is None:
            self._in_rejected_run = False
            return _UNIFORM if uniform and held else _VALID
        self.rejected_steps.append(RejectedStep(t_a, t_b, angle, omega_h, reason))
        self.n_rejected_steps += 1
        msg = f"rejected step t = {t_a:.6g} .. {t_b:.6g} s ({reason}); rows touching it not formed"
        messages.append(msg)
        if not self._in_rejected_run:
            warnings.warn(msg, RejectedStepWarning, stacklevel=4)
        self._in_rejected_run = True
        return 0
