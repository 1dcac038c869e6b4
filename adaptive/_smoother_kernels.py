"""Compiled (numba) streaming pose smoother of the estimator's smoothing front end
(docs/estimation.md#the-compiled-path).

:class:`CompiledPoseSmoother` is :class:`adaptive.smoothing.PoseSmoother` with
``attitude="chart"`` whose per-sample step (the ring buffer's write, the local chart's logs about
the centre sample, the weighted sums and the exponential back) is one compiled call,
:func:`chart_smoother_step`, instead of a dozen small numpy calls.  The arithmetic is the numpy
path's, written out per sample: the quaternion products ``q_base* ∘ q_j`` as the rows of
``buf_q @ L(base)``, ``atan2(|v|, w) v/|v|`` per sample, then the same scalar formulas.  The
weighted sums run in index order instead of BLAS ``dgemv``'s order, so the outputs agree with the
numpy path's to rounding (not bit for bit; tests/adaptive/test_smoother_backends.py).

This module imports numba; :class:`adaptive.smoothing_frontend.SmoothingFrontEnd` imports it only
when the estimator's backend is ``"numba"``.  The kernel is compiled with ``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from adaptive.smoothing import PoseSmoother
from adaptive.smoothing._checks import DEFAULT_KERNEL, checked_continuous_pose

FloatArray = NDArray[np.float64]

__all__ = ["CompiledPoseSmoother", "chart_smoother_step", "warm_up"]


@njit(cache=True, nogil=True)
def chart_smoother_step(
    ring: FloatArray,
    c2: FloatArray,
    n_pushed: int,
    delay: int,
    px: float,
    py: float,
    pz: float,
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    out: FloatArray,
) -> bool:
    """Write pose ``n_pushed`` (position, unit sign-continuous quaternion) into slot
    ``n_pushed % W`` of ``ring`` (W, 7); once the ring is full (``n_pushed + 1 >= W``) put the
    smoothed pose of sample ``n_pushed − delay`` into ``out`` (7,) and return True (else False).

    ``c2`` (2W,) is the centre coefficients twice (``PoseSmoother._c2``): the weights of the
    samples in ring order are ``c2[W − s : 2W − s]`` with ``s = (n_pushed + 1) % W``.  The
    attitude is the local-chart mean about the centre sample (``PoseSmoother`` with
    ``attitude="chart"``)."""
    w = ring.shape[0]
    slot = n_pushed % w
    ring[slot, 0] = px
    ring[slot, 1] = py
    ring[slot, 2] = pz
    ring[slot, 3] = qw
    ring[slot, 4] = qx
    ring[slot, 5] = qy
    ring[slot, 6] = qz
    n = n_pushed + 1
    if n < w:
        return False
    s = n % w
    base = (n + delay) % w
    bw = ring[base, 3]
    bx = ring[base, 4]
    by = ring[base, 5]
    bz = ring[base, 6]
    ux = 0.0
    uy = 0.0
    uz = 0.0
    ox = 0.0
    oy = 0.0
    oz = 0.0
    for j in range(w):
        c = c2[w - s + j]
        aw = ring[j, 3]
        ax = ring[j, 4]
        ay = ring[j, 5]
        az = ring[j, 6]
        # row j of buf_q @ L(base): q_base* ∘ q_j
        rw = aw * bw + ax * bx + ay * by + az * bz
        r1 = -aw * bx + ax * bw + ay * bz - az * by
        r2 = -aw * by - ax * bz + ay * bw + az * bx
        r3 = -aw * bz + ax * by - ay * bx + az * bw
        vn = math.sqrt(r1 * r1 + r2 * r2 + r3 * r3)
        k = c * math.atan2(vn, rw) / max(vn, 1e-300)
        ux += k * r1
        uy += k * r2
        uz += k * r3
        ox += c * ring[j, 0]
        oy += c * ring[j, 1]
        oz += c * ring[j, 2]
    a = math.sqrt(ux * ux + uy * uy + uz * uz)
    sa = math.sin(a) / a if a > 1e-8 else 1.0 - a * a / 6.0
    ew = math.cos(a)
    ex = sa * ux
    ey = sa * uy
    ez = sa * uz
    hw = bw * ew - bx * ex - by * ey - bz * ez  # base ∘ exp(u)
    hx = bw * ex + bx * ew + by * ez - bz * ey
    hy = bw * ey - bx * ez + by * ew + bz * ex
    hz = bw * ez + bx * ey - by * ex + bz * ew
    inv = 1.0 / math.sqrt(hw * hw + hx * hx + hy * hy + hz * hz)
    out[0] = ox
    out[1] = oy
    out[2] = oz
    out[3] = hw * inv
    out[4] = hx * inv
    out[5] = hy * inv
    out[6] = hz * inv
    return True


class CompiledPoseSmoother(PoseSmoother):
    """:class:`~adaptive.smoothing.PoseSmoother` (``attitude="chart"``, a window: an odd integer > polyorder)
    whose step is :func:`chart_smoother_step` (module docstring).  Same validation, delay and
    outputs to rounding; the ring buffer is one (W, 7) array."""

    def __init__(self, window: int, polyorder: int = 3, kernel: str = DEFAULT_KERNEL) -> None:
        super().__init__(window, polyorder, "chart", kernel)
        if not self.window:
            raise ValueError(
                f"window: the compiled smoother needs a window (an odd integer > polyorder), got {window!r}"
            )

    def reset(self) -> None:
        super().reset()
        self._ring = np.zeros((max(self.window, 1), 7))
        self._ring[:, 3] = 1.0
        self._out = np.empty(7)

    def push_list(self, pose: ArrayLike) -> list[float] | None:
        """:meth:`push` as a list of 7 floats (None before the window is full)."""
        _, px, py, pz, q = checked_continuous_pose(pose, self._last_q)
        self._last_q = q
        n = self.n_pushed
        self.n_pushed = n + 1
        out = self._out
        if chart_smoother_step(self._ring, self._c2, n, self.delay, px, py, pz, *q, out):
            return out.tolist()
        return None

    def push(self, pose: ArrayLike) -> FloatArray | None:
        out = self.push_list(pose)
        return None if out is None else np.array(out)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel for the layout the smoother passes it."""
    s = CompiledPoseSmoother(5)
    for _ in range(5):
        s.push_list([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
