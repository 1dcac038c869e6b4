"""Constant tables of the streaming stencil (:class:`adaptive.stencil.Stencil`): the polarised
quadratic maps of the DQVI half blocks and of the FD row, the layout of the shift register, the
block matrices per (method, h) rotated with the register ring, and the scalar relative pose.

A DQVI row is ``H̄_k = (2/h²)(U(f_k) − V(f_{k−1}))`` where ``U``/``V`` are the parts of the row's
blocks that depend on one relative pose ``f = (Φ, Ψ, c, s)`` only (docs/dqvi.md#regressor-rows).
Every entry of ``U`` and ``V`` is a homogeneous quadratic in ``z = [c, s, Φ, Ψ]``: a constant
matrix times the 24 products ``z_i z_j`` that occur, built once, at import, by polarisation of the
readable reference :func:`adaptive.regressors.dqvi_half_blocks`.  The products of each relative
pose are computed once per sample (scalar arithmetic) into a shift register, and the whole block of
a DQVI or DQVI4 row (steps h and 2h and the node wrench, docs/richardson.md#richardson-rows) is one
matrix–vector product with a constant matrix cached per (method, h).  The FD-forward row
(docs/fd.md#fd-schemes) uses the same trick on :func:`~adaptive.rigid_body.newton_euler_regressor`.
"""

from __future__ import annotations

import functools
import math
import operator
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.regressors import dqvi_half_blocks
from adaptive.rigid_body import newton_euler_regressor

FloatArray = NDArray[np.float64]

__all__ = ["FIRST_ROW_SAMPLE", "NODE_LAG", "STENCIL_SPAN", "TIME_STEP_RTOL", "row_noise_inflation"]

#: Relative tolerance on a step ``t_{j+1} − t_j`` against ``h`` within which it counts as uniform (the
#: precomputed uniform rows are used; same tolerance as the log reader).
TIME_STEP_RTOL = 1e-4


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


#: The segments of the window that a variable-step DQVI4 block uses, as indices into the
#: coefficient list of :func:`_spread` (window position i, segment g → 3 i + g): ``p(f_{k−1})``,
#: ``p(g_{k−2})`` (the V parts), ``p(f_k)``, ``p(g_k)`` (the U parts) and the four held wrenches.
_DQVI4_USED = (3, 4, 6, 10, 2, 5, 8, 11)


@functools.lru_cache(maxsize=1)
def _compact_dqvi4() -> tuple[tuple[NDArray[np.intp], ...], NDArray[np.intp], tuple[FloatArray, ...]]:
    """``(gather_s, expand, M_s)`` for the variable-step DQVI4 block without the register's unused
    segments (96 of its 216 entries): ``block = M_s (register[gather_s] ∘ c[expand])`` with the
    eight coefficients c in the order of :data:`_DQVI4_USED`; ``M_s`` are the columns ``gather_s``
    of the rotated unit matrices, so the block is the same sum without its zero terms."""
    gathers, mats = [], []
    expand = None
    for spread, M in zip(_SPREAD["dqvi4"], _rotated_unit_matrices("dqvi4"), strict=True):
        parts = [np.flatnonzero(spread == c) for c in _DQVI4_USED]
        gather = np.concatenate(parts)
        expand = np.repeat(np.arange(len(parts)), [len(p) for p in parts])
        gathers.append(gather)
        Ms = np.ascontiguousarray(M[:, gather])
        Ms.flags.writeable = False
        mats.append(Ms)
    assert expand is not None
    return tuple(gathers), expand, tuple(mats)
