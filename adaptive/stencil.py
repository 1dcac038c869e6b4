"""The regressor stencil of the streaming estimator: the sample rings and shift register, the step
guard, and :meth:`Stencil.push`, which returns the block ``[H̄ | T̄]`` (6 × 11) that a new sample
completes.

The constant tables (the polarised quadratic maps of the half blocks, the register layout and the
block matrices cached per (method, h)) are in :mod:`adaptive.stencil_tables`; the variable-step
blocks in :mod:`adaptive.irregular_stencil`.  The tests check the fast rows against the batch
regressors of :mod:`adaptive.regressors` and :mod:`adaptive.irregular`.

Step rejection (docs/dqvi.md#step-rejection).  A step ``k → k+1`` is *rejected*, and no row whose
stencil touches it is formed, when its relative rotation angle ``θ_k = 2 atan2(|Φ_k|, c_k)``
exceeds ``max_step_rotation_rad``, or (when twists are given at both ends) ``|ω| h`` at either
end does.  ``|Φ|`` near 1 does not catch aliasing (a true rotation θ > π per step looks like
2π − θ), which is why the twist test exists; without twists, only steps whose apparent angle
exceeds the threshold are caught.  Every rejected step is recorded (the most recent
:data:`MAX_REJECTED_RECORDS`), its run of consecutive rejected steps is aggregated
(:class:`RejectedRun`: exact count, span, worst angle and first reason however long the run), and a
:class:`~adaptive.results.RejectedStepWarning` is issued at the first step of each run.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.irregular_stencil import dqvi4_block, dqvi_block
from adaptive.results import GapWarning, RejectedStep, RejectedStepWarning
from adaptive.row_weights import RowVarianceModel
from adaptive.stencil_tables import (
    _GATHER,
    _PACK_U,
    _REGISTER,
    _SPREAD,
    _UNIFORM,
    _VALID,
    _ZERO6,
    _ZERO8,
    FIRST_ROW_SAMPLE,
    NODE_LAG,
    STENCIL_SPAN,
    TIME_STEP_RTOL,
    _rotated_block_matrices,
    _rotated_unit_matrices,
    row_noise_inflation,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "FIRST_ROW_SAMPLE",
    "GAP_FACTOR_ASYNC",
    "GAP_FACTOR_SYNC",
    "MAX_REJECTED_RECORDS",
    "NODE_LAG",
    "STENCIL_SPAN",
    "TIME_STEP_RTOL",
    "WEIGHTED_METHODS",
    "RejectedRun",
    "Stencil",
    "row_noise_inflation",
]

#: A step longer than this many typical steps is a gap: in synchronous data a missing row (the
#: command there is unknown), in asynchronous streams a pose outage (docs/irregular.md#variable-step-rows).
GAP_FACTOR_SYNC = 1.5
GAP_FACTOR_ASYNC = 3.0
#: The methods whose variable-step rows take residual-variance weights (docs/irregular.md#row-weights;
#: DQVI always, the step-ratio DQVI4 rows by measurement).
WEIGHTED_METHODS = ("dqvi", "dqvi4")
#: Times kept for :meth:`Stencil.time_of` once the steps are not uniform.
_HISTORY = 256

#: Rejected-step records kept (memory stays bounded on endless streams; older ones are counted).
MAX_REJECTED_RECORDS = 10_000


@dataclass(slots=True)
class RejectedRun:
    """A run of consecutive rejected steps (each starting within h/2 of the previous one's end):
    how many, from ``t_start`` (the first step's start) to ``t_end`` (the last step's end) [s], the
    largest pose rotation per sample [rad] and the first step's reason.  Kept per run, so the
    summary is exact however many steps the run has (the step records themselves are capped)."""

    count: int
    t_start: float
    t_end: float
    worst_angle_rad: float
    first_reason: str

    def joins(self, t_a: float, h: float) -> bool:
        """Whether a rejected step starting at ``t_a`` [s] extends this run (typical step ``h``)."""
        return abs(t_a - self.t_end) <= 0.5 * h

    def extend(self, t_b: float, angle_rad: float) -> None:
        """Add a rejected step ending at ``t_b`` [s] with pose rotation ``angle_rad``."""
        self.count += 1
        self.t_end = t_b
        self.worst_angle_rad = max(self.worst_angle_rad, angle_rad)


def step_rotation_reason(omega_h: float | None, angle: float, limit: float) -> str | None:
    """Why a step's rotation makes the rows touching it unusable, or ``None``: the rate bound
    ``omega_h = |ω| h`` [rad] beyond π (the step is aliased) or beyond ``limit`` (the
    ``max_step_rotation_rad``), or the rotation between the two samples ``angle`` [rad] beyond it."""
    if omega_h is not None and omega_h > math.pi:
        return f"|omega| h = {omega_h:.3g} rad > pi: the step is aliased"
    if omega_h is not None and omega_h > limit:
        return f"|omega| h = {omega_h:.3g} rad > max_step_rotation_rad = {limit:g}"
    if angle > limit:
        return f"rotation per sample {angle:.3g} rad > max_step_rotation_rad = {limit:g}"
    return None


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
        self._gather_a, self._gather_b = self._gather
        self._u = np.empty(int(self._gather[0][-1]) + 2)  # u = [z…, W (6), 1.0] of _slot_gather
        self.block = np.empty((6, 11))
        # the scaled register of variable-step blocks (DQVI4: its used segments only) and the coefficients
        self._scaled = np.empty(120 if method == "dqvi4" else n_slots * width)
        self._coef = np.empty({"dqvi": 4, "dqvi4": 8}.get(method, 0))
        #: the variable-step rows' residual-variance model (docs/irregular.md#row-weights)
        self.row_variance = RowVarianceModel() if method in WEIGHTED_METHODS else None
        self._kernel: Any = None  # the compiled register-and-block kernel (use_kernels)
        self._make_views()
        #: the most recent rejected steps (at most MAX_REJECTED_RECORDS) and the count of all
        self.rejected_steps: deque[RejectedStep] = deque(maxlen=MAX_REJECTED_RECORDS)
        self.n_rejected_steps = 0
        #: the runs of rejected steps (the most recent MAX_REJECTED_RECORDS) and the count of all
        self.rejected_runs: deque[RejectedRun] = deque(maxlen=MAX_REJECTED_RECORDS)
        self.n_rejected_runs = 0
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
        if self.row_variance is not None:
            self.row_variance.clear()

    def use_kernels(self, enable: bool = True) -> None:
        """Form the DQVI4 register slots and uniform blocks with the compiled kernel
        (:func:`adaptive._estimator_kernels.dqvi4_register_block`; imports numba) or, with
        ``enable=False``, with the numpy path.  The other methods keep the numpy path."""
        if not enable or self.method != "dqvi4":
            self._kernel = None
            return
        from adaptive._estimator_kernels import attach_stencil_kernel

        attach_stencil_kernel(self)

    def clear_records(self) -> None:
        """Forget the rejected-step and gap records."""
        self.rejected_steps.clear()
        self.n_rejected_steps = 0
        self.rejected_runs.clear()
        self.n_rejected_runs = 0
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
        # arrays): drop them and rebuild them from their bases in __setstate__; the compiled
        # kernel is set up again from the pose ring.
        out = {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}
        out["_kernel"] = self._kernel is not None
        return out

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._make_views()
        compiled = bool(state.get("_kernel", False))
        self._kernel = None
        if compiled:
            self.use_kernels()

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
        if self._kernel is not None:
            self._pose_ring[j % 3] = p
        twists[j % 2] = twist
        w_prev, self._w_pending = self._w_pending, wrench
        history = self._history
        history[j & 255] = t  # (_HISTORY = 256)
        if j == 0:
            self.t0 = t
            self.missed = False
            return None
        dt = t - history[(j - 1) & 255]
        # z_f = [c, s, Φ, Ψ] of the step's relative pose f = p_{j−1}* ⊗ p_j: the arithmetic of
        # stencil_tables._relative_pose_z (the reference; same operations in the same order, so the
        # same doubles), inline: no call, no list, the floats go straight to the packer.
        lbx, lby, lbz, bw, bx, by, bz = p
        lax, lay, laz, aw, ax, ay, az = poses[(j - 1) % 3]  # type: ignore[misc]
        c = aw * bw + ax * bx + ay * by + az * bz
        fx = aw * bx - ax * bw - ay * bz + az * by
        fy = aw * by + ax * bz - ay * bw - az * bx
        fz = aw * bz - ax * by + ay * bx - az * bw
        if c < 0.0:
            c, fx, fy, fz = -c, -fx, -fy, -fz
        angle = 2.0 * math.atan2(math.sqrt(fx * fx + fy * fy + fz * fz), c)  # of the step, [rad]
        twist_prev = twists[(j - 1) % 2]
        if self._dt_lo <= dt <= self._dt_hi:  # a uniform step of a synchronous stream
            if angle <= self.max_step_rotation_rad and (twist is None or twist_prev is None):
                ok = 3  # _UNIFORM (fast path of _check_step)
                self._in_rejected_run = False
            else:
                ok = _uniform_step_code(self, t, dt, angle, twist_prev, twist, messages)
        elif (
            w_prev is not None
            and self._first_pending is None
            and dt <= self.max_gap
            and angle <= self.max_step_rotation_rad
            and (twist is None or twist_prev is None)
            and self.irregular_from is not None
        ):  # a valid step of one held wrench, not uniform (the common case of _general_step)
            self._means[(j - 1) & 3] = w_prev
            self._firsts[(j - 1) & 3] = None
            ok = 3 if -self._uniform_tol <= dt - self.h <= self._uniform_tol else 1  # _UNIFORM, _VALID
            self._in_rejected_run = False
        else:
            ok, w_prev = self._general_step(j, t, dt, angle, twist_prev, twist, w_prev, messages)
        step_ok[(j - 1) % 4] = ok
        # this sample's slot of the register (_REGISTER: the products p(z) and the wrench W_{j−1})
        # from u = [z…, W_{j−1}, 1.0], packed straight into its buffer
        u_arr, pack = self._u, self._pack_u
        method = self.method
        if self._kernel is not None:  # DQVI4, compiled (docs/estimation.md#the-compiled-path)
            return _compiled_push(self, j, ok, w_prev)  # type: ignore[arg-type]
        if method == "fd":  # z = [1, V_{j−1}, (V_j − V_{j−1})/h]
            inv_h = 1.0 / self.h if ok == 3 else 1.0 / dt  # a uniform step counts as h
            a0, a1, a2, a3, a4, a5 = twist_prev  # type: ignore[misc]
            b0, b1, b2, b3, b4, b5 = twist  # type: ignore[misc]
            pack(
                u_arr, 0, 1.0, a0, a1, a2, a3, a4, a5, (b0 - a0) * inv_h, (b1 - a1) * inv_h,
                (b2 - a2) * inv_h, (b3 - a3) * inv_h, (b4 - a4) * inv_h, (b5 - a5) * inv_h, *w_prev, 1.0,
            )  # fmt: skip
            code = _UNIFORM if ok else 0  # the FD matrix does not depend on the step
        else:
            # the rest of z_f: t = R(q_a)ᵀ d = d − 2w (u×d) + 2 u×(u×d), u = vec(q_a), d = l_b − l_a;
            # Ψ = ½ (c t − Φ×t), s = −½ Φ·t
            dx, dy, dz = lbx - lax, lby - lay, lbz - laz
            cx, cy, cz = ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx
            ccx, ccy, ccz = ay * cz - az * cy, az * cx - ax * cz, ax * cy - ay * cx
            tx = dx - 2.0 * aw * cx + 2.0 * ccx
            ty = dy - 2.0 * aw * cy + 2.0 * ccy
            tz = dz - 2.0 * aw * cz + 2.0 * ccz
            psx = 0.5 * (c * tx - (fy * tz - fz * ty))
            psy = 0.5 * (c * ty - (fz * tx - fx * tz))
            psz = 0.5 * (c * tz - (fx * ty - fy * tx))
            sf = -0.5 * (fx * tx + fy * ty + fz * tz)
            if method == "dqvi":
                pack(u_arr, 0, c, sf, fx, fy, fz, psx, psy, psz, *w_prev, 1.0)  # type: ignore[misc]
                # node k = j − 1: steps k−1, k
                code = ok & step_ok[(j - 2) % 4] if j >= 2 else 0
            else:
                if j >= 2:  # z_g of the two-step relative pose g = p_{j−2}* ⊗ p_j (as above)
                    lax, lay, laz, aw, ax, ay, az = poses[(j - 2) % 3]  # type: ignore[misc]
                    gc = aw * bw + ax * bx + ay * by + az * bz
                    gx = aw * bx - ax * bw - ay * bz + az * by
                    gy = aw * by + ax * bz - ay * bw - az * bx
                    gz = aw * bz - ax * by + ay * bx - az * bw
                    if gc < 0.0:
                        gc, gx, gy, gz = -gc, -gx, -gy, -gz
                    dx, dy, dz = lbx - lax, lby - lay, lbz - laz
                    cx, cy, cz = ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx
                    ccx, ccy, ccz = ay * cz - az * cy, az * cx - ax * cz, ax * cy - ay * cx
                    tx = dx - 2.0 * aw * cx + 2.0 * ccx
                    ty = dy - 2.0 * aw * cy + 2.0 * ccy
                    tz = dz - 2.0 * aw * cz + 2.0 * ccz
                    pack(
                        u_arr, 0, c, sf, fx, fy, fz, psx, psy, psz,
                        gc, -0.5 * (gx * tx + gy * ty + gz * tz), gx, gy, gz,
                        0.5 * (gc * tx - (gy * tz - gz * ty)), 0.5 * (gc * ty - (gz * tx - gx * tz)),
                        0.5 * (gc * tz - (gx * ty - gy * tx)), *w_prev, 1.0,  # type: ignore[misc]
                    )  # fmt: skip
                else:
                    pack(u_arr, 0, c, sf, fx, fy, fz, psx, psy, psz, *_ZERO8, *w_prev, 1.0)  # type: ignore[misc]
                # node k = j − 2: steps k−2 … k+1 (step_ok[j % 4] holds step j − 4)
                code = ok & step_ok[(j - 2) % 4] & step_ok[(j - 3) % 4] & step_ok[j % 4] if j >= 4 else 0
        slot = j % self._n_slots
        np.multiply(u_arr[self._gather_a], u_arr[self._gather_b], self._register_rows[slot])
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
        reason = step_rotation_reason(omega_h, angle, self.max_step_rotation_rad)
        if reason is None:
            self._in_rejected_run = False
            return _UNIFORM if uniform and held else _VALID
        self.rejected_steps.append(RejectedStep(t_a, t_b, angle, omega_h, reason))
        self.n_rejected_steps += 1
        runs = self.rejected_runs
        if runs and runs[-1].joins(t_a, self.h):
            runs[-1].extend(t_b, angle)
        else:
            runs.append(RejectedRun(1, t_a, t_b, angle, reason))
            self.n_rejected_runs += 1
        msg = f"rejected step t = {t_a:.6g} .. {t_b:.6g} s ({reason}); rows touching it not formed"
        messages.append(msg)
        if not self._in_rejected_run:
            warnings.warn(msg, RejectedStepWarning, stacklevel=4)
        self._in_rejected_run = True
        return 0


def _uniform_step_code(
    st: Stencil,
    t: float,
    dt: float,
    angle: float,
    twist_a: list[float] | None,
    twist_b: list[float] | None,
    messages: list[str],
) -> int:
    """:meth:`Stencil._check_step` of a uniform synchronous step, its common outcome first (twists
    at both ends, ``|ω| h`` and the angle within the limits: FD's every step)."""
    if twist_a is not None and twist_b is not None:
        ax, ay, az = twist_a[:3]
        bx, by, bz = twist_b[:3]
        omega_h = st.h * math.sqrt(max(ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz))
        limit = st.max_step_rotation_rad
        if omega_h <= math.pi and omega_h <= limit and angle <= limit:
            st._in_rejected_run = False
            return _UNIFORM
    return st._check_step(t - st.h, t, dt, True, True, angle, twist_a, twist_b, True, messages)


def _compiled_push(st: Stencil, j: int, ok: int, w_prev: list[float]) -> FloatArray | None:
    """The end of :meth:`Stencil.push` for sample j with the compiled kernel (DQVI4): the block
    code of node j − 2 from the step codes, the register slot and the uniform block in one call
    (:func:`adaptive._estimator_kernels.dqvi4_register_block`), a variable-step block from the
    register as on the numpy path."""
    step_ok = st._step_ok
    code = ok & step_ok[(j - 2) % 4] & step_ok[(j - 3) % 4] & step_ok[j % 4] if j >= 4 else 0
    st._u[16:22] = w_prev
    index, values = st._tables
    st._kernel(st._work, j, index, values, code == 3)
    if code:
        if code != 3:
            dqvi4_block(st, j)
        st.node = j - st._lag
        return st.block
    st.missed = (not ok or j >= st._first_row) and j > st._quiet_until
    return None
