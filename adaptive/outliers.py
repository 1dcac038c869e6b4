"""Outlier screen of the streaming estimator: isolated pose glitches and wrench spikes found on the
raw samples, with one sample of lag (docs/outliers.md).

* :class:`BlockHoldOut`: the one hold-out mechanism of the estimator.  Blocks (by node index of the
  stencil) that are not fitted: every node up to ``until`` (after a change, set by
  :class:`~adaptive.change_manager.ChangeManager`: their stencils may straddle it) and the node
  ranges of the outlier samples (every block whose stencil touches the sample).
* :class:`OutlierScreen`: per raw sample, a cheap *suspicion* test (the sample is far from the
  extrapolation of the samples before it); a suspicious sample is held back one sample, and the
  next sample *decides*: a pose glitch when the next sample is back on the curve of the samples
  before the suspect, a wrench spike when the next wrench is back near the one before and the
  motion showed no response.  Anything else (a grasp's velocity jump, a command step) is released
  unchanged.

Thresholds (docs/outliers.md#threshold-rule): the scale of each channel is a running mean square
of its test statistic over the samples that were not outliers (a suspicious sample enters it
clipped at the threshold), the suspicion level a chi-square quantile of that scale at the rate
:data:`SUSPECT_RATE`, with a floor :data:`RELATIVE_FLOOR` relative to the motion per sample (the
model-accuracy floor of docs/changes.md#residual-test) and one at the rounding of the inputs.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from typing import Any

import numpy as np
from scipy.stats import chi2

from adaptive.results import restamp, with_fields

_dist = math.dist

__all__ = [
    "HOLD_OFFSETS",
    "OUTLIER_MODES",
    "RELATIVE_FLOOR",
    "SPIKE_FACTOR",
    "SUSPECT_RATE",
    "BlockHoldOut",
    "CommandScreen",
    "OutlierScreen",
    "cubic_extrapolation_weights",
    "hold_offsets",
    "is_spike",
    "lagrange_weights",
]

#: ``outliers=`` of :class:`~adaptive.estimator.OnlineEstimator`.
OUTLIER_MODES = ("hold_out", "off")
#: Probability that a clean sample with Gaussian test statistics is suspected (held one sample).
SUSPECT_RATE = 1e-4
#: Suspicion thresholds: chi-square quantiles at SUSPECT_RATE (3 components: the position, and the
#: quaternion's vector part, whose scalar part moves at second order only).
_Q_POS = float(chi2.isf(SUSPECT_RATE, 3))
_Q_ATT = float(chi2.isf(SUSPECT_RATE, 3))
_Q_WRENCH = float(chi2.isf(SUSPECT_RATE, 6))
#: Deviations below this fraction of the motion per sample are model error, never an outlier
#: (the change detector's model-accuracy floor δ, docs/changes.md#residual-test).
RELATIVE_FLOOR = 1e-3
#: A wrench sample is a spike candidate when it is this many times the command's rms away from
#: both neighbours (beyond what a command within its range does in one sample; docs/outliers.md).
SPIKE_FACTOR = 10.0
#: Running scales: memory [samples] of the mean squares, and samples to start them (their median).
SCALE_MEMORY = 16
WARMUP = 9
_ALPHA = 1.0 / SCALE_MEMORY
_SPIKE2 = SPIKE_FACTOR * SPIKE_FACTOR
#: The inline wrench test's level: a relative margin of 1e-12 below ``_SPIKE2`` covers the rounding
#: of ``math.dist`` squared (a few ulps), so a sample it passes passes the general (exactly
#: rounded) test too; a sample within the margin takes the general path.
_SPIKE2_FAST = _SPIKE2 * (1.0 - 1e-12)
#: A glitch: the next sample's deviation from the curve before the suspect is at most this
#: fraction of the suspect's own (a velocity jump gives at least 2, docs/outliers.md#pose-glitches).
RETURN_RATIO = 0.5
_EPS = 2.220446049250313e-16
#: The decision's local model: a cubic fitted by least squares to up to this many samples before
#: the suspect (more samples than the cubic's 4 parameters average the pose noise down).
FIT_SAMPLES = 8
_RING = FIT_SAMPLES + 1


def lagrange_weights(nodes: list[float], x: float) -> list[float]:
    """Weights ``L_i(x)`` of the interpolating polynomial through ``nodes`` (distinct times)."""
    out = []
    for i, xi in enumerate(nodes):
        w = 1.0
        for j, xj in enumerate(nodes):
            if j != i:
                w *= (x - xj) / (xi - xj)
        out.append(w)
    return out


def cubic_extrapolation_weights(times: list[float]) -> list[float]:
    """Weights of ``p_k − P(t_k)`` with P the quadratic through the three samples before k
    (``times = [t_{k−3}, t_{k−2}, t_{k−1}, t_k]``): the third difference ``(−1, 3, −3, 1)`` on a
    uniform grid; the suspicion statistic."""
    L = lagrange_weights(times[:3], times[3])
    return [-L[0], -L[1], -L[2], 1.0]


def _combine(weights: list[float], values: list[list[float]], lo: int, hi: int) -> list[float]:
    return [math.fsum(w * v[i] for w, v in zip(weights, values, strict=True)) for i in range(lo, hi)]


def _norm2(v: list[float]) -> float:
    return math.fsum(x * x for x in v)


#: Nodes whose blocks use sample k, as offsets ``(lo, hi)`` from k, per method and what is wrong
#: with the sample: its pose enters the blocks whose pose stencil holds it (DQVI4 poses
#: k−2 … k+2 of node k, DQVI k−1 … k+1; FD's rows use the twists, not the poses), its wrench the
#: blocks whose node wrench weighs it (DQVI4 W_{k−2} … W_{k+1}, DQVI W_{k−1}, W_k, FD W_k;
#: docs/richardson.md#richardson-rows, docs/dqvi.md#regressor-rows, docs/fd.md#fd-schemes).
HOLD_OFFSETS: dict[str, dict[str, tuple[int, int] | None]] = {
    "dqvi4": {"pose": (-2, 2), "wrench": (-1, 2)},
    "dqvi": {"pose": (-1, 1), "wrench": (0, 1)},
    "fd": {"pose": None, "wrench": (0, 0)},
}


def hold_offsets(method: str, kind: str) -> tuple[int, int] | None:
    """The node offsets of :data:`HOLD_OFFSETS` for an outlier ``kind`` ("pose", "wrench" or
    "pose+wrench": the union); None: no block uses the sample."""
    spans = [HOLD_OFFSETS[method][k] for k in kind.split("+")]
    spans = [s for s in spans if s is not None]
    if not spans:
        return None
    return min(s[0] for s in spans), max(s[1] for s in spans)


class BlockHoldOut:
    """Blocks not fitted, by node index of the stencil: nodes ``<= until`` (dropped after a change)
    and the ranges ``[lo, hi]`` of outlier samples; ``pending`` holds outlier samples
    ``(t, offsets)`` not yet given an index (the stencil lags the raw samples by the smoothing
    delay)."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.until = -1
        self.ranges: deque[tuple[int, int]] = deque()
        self.pending: deque[tuple[float, tuple[int, int]]] = deque()

    def drop_until(self, node: int) -> None:
        """Nodes up to ``node`` are dropped (a change: their stencils may straddle it)."""
        if node > self.until:
            self.until = node

    def hold_sample(self, index: int, offsets: tuple[int, int]) -> None:
        """Hold out the blocks of nodes ``index + lo … index + hi`` (those that use sample ``index``)."""
        self.ranges.append((index + offsets[0], index + offsets[1]))

    def index_pending(self, t: float, index: int) -> None:
        """The stencil takes the sample at time ``t`` as sample ``index``: hold out the blocks that
        use it if it is a pending outlier."""
        pending = self.pending
        while pending and pending[0][0] <= t:
            self.hold_sample(index, pending.popleft()[1])

    def is_held(self, node: int) -> bool:
        """True if the block of ``node`` is held out by an outlier range (ranges passed are pruned)."""
        ranges = self.ranges
        while ranges and ranges[0][1] < node:
            ranges.popleft()
        return any(lo <= node <= hi for lo, hi in ranges)


class _Channel:
    """One test statistic's running scale: the median of the first :data:`WARMUP` values, then a
    mean square with memory :data:`SCALE_MEMORY` (values above ``q × scale`` enter clipped)."""

    __slots__ = ("q", "s2", "warm")

    def __init__(self, q: float) -> None:
        self.q = q
        self.s2 = 0.0
        self.warm: list[float] | None = []

    def threshold(self) -> float | None:
        """``q × s2``, None while warming up."""
        return None if self.warm is not None else self.q * self.s2

    def add(self, e2: float) -> None:
        warm = self.warm
        if warm is not None:
            warm.append(e2)
            if len(warm) >= WARMUP:
                self.s2 = statistics.median(warm)
                self.warm = None
            return
        lim = self.q * self.s2
        self.s2 += _ALPHA * ((e2 if e2 < lim else lim) - self.s2)


class OutlierScreen:
    """The suspicion and decision tests on raw samples (module doc).

    :meth:`observe` takes every sample in time order (wrench None for pose-only streams) and says
    whether it is suspicious; the estimator then holds it back and calls :meth:`decide` with the
    next sample, before observing that one.  The ring keeps the last 6 samples as the screen sees
    them (an outlier pose replaced by its prediction, a spike wrench by the previous one).

    Arguments:
        h: the typical step [s] (steps within ``rtol`` of it use the uniform third difference).
    """

    def __init__(self, h: float, rtol: float = 1e-4) -> None:
        self.h = h
        self.tol = rtol * h
        self.pos = _Channel(_Q_POS)
        self.att = _Channel(_Q_ATT)
        self.wr = _Channel(_Q_WRENCH)
        self.clear()

    def clear(self) -> None:
        """A new stream (the scales stay)."""
        self.times: deque[float] = deque(maxlen=_RING)
        self.poses: deque[list[float]] = deque(maxlen=_RING)
        self.wrenches: deque[list[float] | None] = deque(maxlen=_RING)
        self.n_uniform = 0  # consecutive uniform steps up to the newest sample
        self._ready = False
        self._fast = False  # the inline test applies: _ready and not skip_next
        self.pose_suspect = False
        self.wrench_suspect = False
        self.pending_e2: tuple[float, float] = (0.0, 0.0)
        self._skip_next = False  # the previous suspect was a real motion change

    @property
    def skip_next(self) -> bool:
        """The next sample is not suspected (the previous suspect was a real motion change, or a
        declared change explains a jump)."""
        return self._skip_next

    @skip_next.setter
    def skip_next(self, value: bool) -> None:
        self._skip_next = value
        self._fast = self._ready and not value

    # ------------------------------------------------------------------ suspicion
    def observe(self, t: float, p: list[float], wrench: list[float] | None) -> bool:
        """Add sample ``(t, p, wrench)``; True if it is suspicious (hold it, :meth:`decide` next)."""
        times = self.times
        # The common case, inline (a uniform step of a synchronous stream, the scales started, the
        # previous sample not a released motion change): a sufficient test for "not suspicious"
        # under the general path's rule (docs/outliers.md#cost); anything else goes to _observe.
        if self._fast and wrench is not None and abs(t - times[-1] - self.h) <= self.tol:
            poses = self.poses
            c0, c1, c2, c3, c4, c5, c6 = poses[-1]
            p0, p1, p2, p3, p4, p5, p6 = p
            if p3 * c3 + p4 * c4 + p5 * c5 + p6 * c6 >= 0.0:
                a0, a1, a2, _, a4, a5, a6 = poses[-3]
                b0, b1, b2, _, b4, b5, b6 = poses[-2]
                # the third difference; of the quaternion its vector part only (its scalar part
                # moves at second order)
                e0 = p0 - a0 + 3.0 * (b0 - c0)
                e1 = p1 - a1 + 3.0 * (b1 - c1)
                e2 = p2 - a2 + 3.0 * (b2 - c2)
                e_pos = e0 * e0 + e1 * e1 + e2 * e2
                pos = self.pos
                s2p = pos.s2
                if e_pos <= _Q_POS * s2p:
                    e4 = p4 - a4 + 3.0 * (b4 - c4)
                    e5 = p5 - a5 + 3.0 * (b5 - c5)
                    e6 = p6 - a6 + 3.0 * (b6 - c6)
                    e_att = e4 * e4 + e5 * e5 + e6 * e6
                    att = self.att
                    s2a = att.s2
                    if e_att <= _Q_ATT * s2a:
                        wrenches = self.wrenches
                        wr = self.wr
                        s2w = wr.s2
                        d = _dist(wrench, wrenches[-1])
                        if d * d <= _SPIKE2_FAST * s2w:
                            pos.s2 = s2p + _ALPHA * (e_pos - s2p)
                            att.s2 = s2a + _ALPHA * (e_att - s2a)
                            w0, w1, w2, w3, w4, w5 = wrench
                            ww = w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3 + w4 * w4 + w5 * w5
                            wr.s2 = s2w + _ALPHA * (ww - s2w)
                            times.append(t)  # (n_uniform stays >= 2: enough for the general path's test)
                            poses.append(p)
                            wrenches.append(wrench)
                            return False
        return self._observe(t, p, wrench)

    def _observe(self, t: float, p: list[float], wrench: list[float] | None) -> bool:
        """:meth:`observe` in general (the first samples, irregular steps, pose-only streams, and
        every sample the inline test finds above a threshold)."""
        if self.times and t - self.times[-1] > 3.0 * self.h:  # a gap: the curve before says nothing
            self.clear()
        poses = self.poses
        times = self.times
        if poses:
            last = poses[-1]
            if p[3] * last[3] + p[4] * last[4] + p[5] * last[5] + p[6] * last[6] < 0.0:
                p = [p[0], p[1], p[2], -p[3], -p[4], -p[5], -p[6]]  # the previous quaternion's sign
            self.n_uniform = self.n_uniform + 1 if abs(t - times[-1] - self.h) <= self.tol else 0
        times.append(t)
        poses.append(p)
        self.wrenches.append(wrench)
        self._ready = self.n_uniform >= 2 and self.wr.warm is None and self.pos.warm is None
        suspect = self.pose_suspect = len(poses) >= 4 and self._pose_suspect()
        self._fast = self._ready and not self._skip_next
        if wrench is not None and len(poses) >= 2:
            self.wrench_suspect = self._wrench_suspect(wrench)
            return suspect or self.wrench_suspect
        self.wrench_suspect = False
        return suspect

    def _pose_suspect(self) -> bool:
        poses = self.poses
        a, b, c, d = poses[-4], poses[-3], poses[-2], poses[-1]
        if self.n_uniform >= 3:
            e = [d[i] - 3.0 * c[i] + 3.0 * b[i] - a[i] for i in range(7)]
        else:
            w = cubic_extrapolation_weights(list(self.times)[-4:])
            e = [w[0] * a[i] + w[1] * b[i] + w[2] * c[i] + w[3] * d[i] for i in range(7)]
        e_pos = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        e_att = e[4] * e[4] + e[5] * e[5] + e[6] * e[6]
        skip, self.skip_next = self.skip_next, False
        if not skip and (_exceeds(self.pos, e_pos, c, b, 0, 3) or _exceeds(self.att, e_att, c, b, 3, 7)):
            self.pending_e2 = (e_pos, e_att)  # enters the scales once decided (not if a glitch)
            return True
        self.pos.add(e_pos)
        self.att.add(e_att)
        return False

    def _wrench_suspect(self, w: list[float]) -> bool:
        prev = self.wrenches[-2]
        ch = self.wr
        lim = ch.threshold()
        if lim is not None and prev is not None:
            d2 = _dist2(w, prev)
            tiny = (64.0 * _EPS * (1.0 + max(map(abs, w)))) ** 2
            if d2 > SPIKE_FACTOR * SPIKE_FACTOR * ch.s2 and d2 > tiny:
                return True
        ch.add(w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + w[3] * w[3] + w[4] * w[4] + w[5] * w[5])
        return False

    # ------------------------------------------------------------------ decision
    def decide(
        self, t: float, p: list[float], wrench: list[float] | None
    ) -> tuple[str | None, list[float] | None, list[float] | None]:
        """The held suspect (the newest observed sample), given the next sample ``(t, p, wrench)``
        (not yet observed): ``(kind, pose, wrench)`` with kind ``"pose"`` (a glitch; ``pose`` its
        prediction), ``"wrench"`` (a spike; ``wrench`` the previous one), ``"pose+wrench"``, or None
        (a real change: the sample stands, pose and wrench None).  The ring keeps the cleaned values."""
        poses = self.poses
        p = self._aligned(p)
        glitch = changed = False
        predicted = None
        if self.pose_suspect:
            if len(poses) >= 4:
                glitch, changed, predicted = self._pose_glitch(t, p)
            else:
                changed = True
            if not glitch:
                e_pos, e_att = self.pending_e2
                self.pos.add(e_pos)
                self.att.add(e_att)
        if glitch:
            poses[-1] = predicted  # type: ignore[assignment]
        spike = False
        w_k = self.wrenches[-1]
        if self.wrench_suspect and wrench is not None and w_k is not None:
            prev = self.wrenches[-2]
            assert prev is not None
            spike = is_spike(prev, w_k, wrench, self.wr.s2)
            # a real pulse moves the robot: the next pose leaves the curve of the ones before
            spike = spike and not changed and not self._moved(t, p)
            if not spike:
                self.wr.add(_norm2(w_k))
        new_wrench = None
        if spike:
            new_wrench = list(self.wrenches[-2])  # type: ignore[arg-type]
            self.wrenches[-1] = new_wrench
        self.skip_next = changed
        self.pose_suspect = self.wrench_suspect = False
        kind = "pose+wrench" if glitch and spike else "pose" if glitch else "wrench" if spike else None
        return kind, predicted if glitch else None, new_wrench

    def _pose_glitch(self, t: float, p: list[float]) -> tuple[bool, bool, list[float]]:
        """``(glitch, motion changed, prediction)`` for the suspect k (the newest sample) given
        sample k+1 ``(t, p)``.  A cubic fitted by least squares to the samples before k (up to
        :data:`FIT_SAMPLES`) predicts both: ``e_k`` and ``e_{k+1}`` are their deviations from it.
        A glitch: ``e_k`` significant and ``|e_{k+1}| ≤ RETURN_RATIO |e_k|`` (k+1 is back on the
        curve); a velocity jump at or before k gives ``|e_{k+1}| ≥ 2 |e_k|``
        (docs/outliers.md#pose-glitches).  The prediction (the same fit with k+1 added, at t_k)
        replaces the glitch."""
        poses, times = self.poses, self.times
        n_past = len(poses) - 1
        t_k = times[-1]
        x = (np.array([times[i] for i in range(n_past)]) - t_k) / self.h
        past = np.array([poses[i] for i in range(n_past)])
        degree = min(3, n_past - 1)
        x_next = (t - t_k) / self.h
        coef = np.linalg.lstsq(np.vander(x, degree + 1), past, rcond=None)[0]
        e_k = np.asarray(poses[-1]) - coef[-1]
        e_next = np.asarray(p) - np.vander([x_next], degree + 1)[0] @ coef
        both = np.vander(np.append(x, x_next), degree + 1)
        pred = (np.linalg.lstsq(both, np.vstack([past, p]), rcond=None)[0][-1]).tolist()
        glitch = changed = False
        for lo, hi, ch in ((0, 3, self.pos), (4, 7, self.att)):
            r2, c2 = float(e_k[lo:hi] @ e_k[lo:hi]), float(e_next[lo:hi] @ e_next[lo:hi])
            lim = ch.threshold() or 0.0
            step2 = _dist2(poses[-2][lo:hi], poses[-3][lo:hi])
            # the fit's prediction is less noisy than the third difference (docs/outliers.md)
            significant = r2 > 0.5 * lim and r2 > RELATIVE_FLOOR * RELATIVE_FLOOR * step2
            if significant and c2 <= RETURN_RATIO * RETURN_RATIO * r2:
                glitch = True
            elif significant or c2 > lim:
                changed = True
        qn = math.sqrt(_norm2(pred[3:]))
        return glitch and not changed, changed, pred[:3] + [x / qn for x in pred[3:]]

    def _aligned(self, p: list[float]) -> list[float]:
        last = self.poses[-1] if self.poses else None
        if last is not None and p[3] * last[3] + p[4] * last[4] + p[5] * last[5] + p[6] * last[6] < 0.0:
            return [p[0], p[1], p[2], -p[3], -p[4], -p[5], -p[6]]
        return p

    def _moved(self, t: float, p: list[float]) -> bool:
        """The next pose ``(t, p)`` is off the quadratic through the three samples before it."""
        if len(self.poses) < 3:
            return False
        w = cubic_extrapolation_weights([self.times[-3], self.times[-2], self.times[-1], t])
        a, b, c = self.poses[-3], self.poses[-2], self.poses[-1]
        e = [w[0] * a[i] + w[1] * b[i] + w[2] * c[i] + w[3] * p[i] for i in range(7)]
        for lo, hi, ch in ((0, 3, self.pos), (4, 7, self.att)):
            lim = ch.threshold()
            if lim is not None and _norm2(e[lo:hi]) > lim:
                return True
        return False


def is_spike(prev: list[float], w: list[float], nxt: list[float], s2: float) -> bool:
    """``w`` is a spike between ``prev`` and ``nxt``: farther than :data:`SPIKE_FACTOR` times the rms
    ``√s2`` of the commands from both, while ``nxt`` is back near ``prev`` (within
    :data:`RETURN_RATIO` of the jump); a step stays, so it is none."""
    d_prev, d_next, d_back = _dist2(w, prev), _dist2(w, nxt), _dist2(nxt, prev)
    far = _SPIKE2 * s2
    return d_prev > far and d_next > far and d_back < RETURN_RATIO * RETURN_RATIO * min(d_prev, d_next)


class CommandScreen:
    """The spike test on an asynchronous command stream (``add_command``): a command far from the
    previous one is held until the next command decides (:func:`is_spike`; no motion check, the
    poses have their own stamps)."""

    def __init__(self) -> None:
        self.scale = _Channel(_Q_WRENCH)
        self.prev: list[float] | None = None

    def suspect(self, w: list[float]) -> bool:
        """Command ``w`` arrives (after the previous one was decided); True: hold it."""
        prev, ch = self.prev, self.scale
        if prev is not None and ch.warm is None and _dist2(w, prev) > _SPIKE2 * ch.s2:
            return True
        ch.add(_norm2(w))
        self.prev = w
        return False

    def decide(self, w: list[float], nxt: list[float]) -> bool:
        """The held command ``w`` given the next one: True if a spike (then unknown over its interval)."""
        assert self.prev is not None
        spike = is_spike(self.prev, w, nxt, self.scale.s2)
        if not spike:
            self.scale.add(_norm2(w))
            self.prev = w
        return spike


def _dist2(a: list[float], b: list[float]) -> float:
    return math.fsum((x - y) * (x - y) for x, y in zip(a, b, strict=True))


def _exceeds(ch: _Channel, e2: float, c: list[float], b: list[float], lo: int, hi: int) -> bool:
    """``e2`` above the channel's threshold and above the floors: relative to the previous step's
    motion ``c − b`` and to the rounding of values of the size of ``c``."""
    lim = ch.threshold()
    if lim is None or not e2 > lim:
        return False
    step2 = math.fsum((c[i] - b[i]) ** 2 for i in range(lo, hi))
    size = max(abs(c[i]) for i in range(lo, hi)) + 1.0
    return e2 > max(RELATIVE_FLOOR * RELATIVE_FLOOR * step2, (64.0 * _EPS * size) ** 2)


class ScreenMethods:
    """The screen in front of :class:`adaptive.estimator.OnlineEstimator`'s pipeline (a mixin on
    its collaborators): a suspicious sample is held back one sample and released, cleaned and
    marked when it is an outlier, before the next one (docs/outliers.md#hold-out)."""

    _screen: OutlierScreen | None
    _held: tuple[Any, ...] | None
    _held_command: tuple[float, list[float], list[Any]] | None
    _command_screen: CommandScreen
    _outliers: list[tuple[float, str]]
    _n_raw: int
    _latest: Any
    _front: Any
    _stencil: Any
    _changes: Any
    method: str

    def _screened(
        self, t: float, p: list[float], wrench: list[float] | None, twist: list[float] | None, interval: Any
    ) -> Any:
        """Sample ``(t, p, wrench, twist)`` through the screen into the pipeline (``interval``: for
        ``add_pose``, the command moments of the pose interval it closes, else None)."""
        scr = self._screen
        assert scr is not None
        found: tuple[float, ...] = ()
        messages: list[str] = []
        held, self._held = self._held, None
        if held is not None:
            t_k, p_k, w_k, tw_k, interval_k = held
            kind, pose, w_new = scr.decide(t, p, wrench)
            if kind is not None:
                found = (t_k,)
                self._outliers.append((t_k, kind))
                offsets = hold_offsets(self.method, kind)
                if offsets is not None:
                    self._changes.hold.pending.append((t_k, offsets))
                what = _KINDS[kind]
                messages.append(f"outlier at t = {t_k:.6g} s ({what}): its rows are held out")
                p_k = p_k if pose is None else pose
                w_k = w_k if w_new is None else w_new
            first = self._pipeline(t_k, p_k, w_k, tw_k, interval_k)
            messages[:0] = first.warnings
        if self._changes.declared:  # a declared change explains a jump of the motion after it
            scr.skip_next = True
        if scr.observe(t, p, wrench):
            result = self._hold(t, p, wrench, twist, interval, messages)
        else:
            result = self._pipeline(t, p, wrench, twist, interval)
        if held is not None:  # the released sample's change and messages go out with this result
            was_latest = result is self._latest
            result = _merged(result, first, found, messages)
            if was_latest:
                self._latest = result
        return result

    def _hold(
        self, t: float, p: list[float], wrench: Any, twist: Any, interval: Any, messages: Any = ()
    ) -> Any:
        """Hold back the suspicious sample just observed; the previous result, re-stamped."""
        self._held = (t, p, wrench, twist, interval)
        self._latest = restamp(self._latest, t, None, self._n_raw, messages)
        return self._latest

    def _pipeline(
        self, t: float, p: list[float], wrench: list[float] | None, twist: Any, interval: Any
    ) -> Any:
        """A screened sample into the front end (smoothing) or straight into the stencil."""
        if interval is not None:  # add_pose: the command interval this pose closes
            self._stencil.set_interval(*interval)
            return self._ingest(t, p, None, twist, t)  # type: ignore[attr-defined]
        front = self._front
        if front.state is None:
            return self._ingest(t, p, wrench, twist, t)  # type: ignore[attr-defined]
        if front.state == "on":
            return front.push_smoothed(self, t, p, wrench, twist, t)
        return front.push(self, t, p, wrench, twist)

    def _command_screened(self, t: float, wrench: list[float]) -> Any:
        """``add_command`` through the command screen: a suspicious command is held, with the poses
        after it, until the next command decides; a spike's interval then has no known command
        (no row crosses it, as a missing row)."""
        inp = self._input  # type: ignore[attr-defined]
        held = self._held_command
        result = self._latest
        if held is not None:
            t_c, w_c, queued = held
            self._held_command = None
            spike = self._command_screen.decide(w_c, wrench)
            inp.accept_command(t_c, w_c)
            if spike:
                inp.hold.wrench = None  # the command over [t_c, t) is unknown
                self._outliers.append((t_c, "command"))
            for t_p, p, twist in queued:
                result = self._add_pose_accepted(t_p, p, twist)  # type: ignore[attr-defined]
            if spike:
                msg = f"outlier at t = {t_c:.6g} s (command spike): no row crosses its interval"
                was_latest = result is self._latest
                result = _merged(result, result, (t_c,), [msg])
                if was_latest:
                    self._latest = result
        if self._command_screen.suspect(wrench):
            self._held_command = (t, wrench, [])
        else:
            inp.accept_command(t, wrench)
        return result

    def flush(self) -> Any:
        """End of a stream: release a sample the screen still holds back, as it is (no next sample
        can decide it), and return the latest result."""
        held, self._held = self._held, None
        if held is not None:
            t_k, p_k, w_k, tw_k, interval_k = held
            if self._screen is not None:
                self._screen.pose_suspect = self._screen.wrench_suspect = False
            self._pipeline(t_k, p_k, w_k, tw_k, interval_k)
        return self._latest

    @property
    def outliers(self) -> list[tuple[float, str]]:
        """``(t, kind)`` of every sample found to be an outlier, oldest first (kind ``"pose"``,
        ``"wrench"``, ``"pose+wrench"``, or ``"command"``: a spike of an asynchronous command
        stream); their rows are held out (docs/outliers.md)."""
        return list(self._outliers)

    @property
    def n_outlier_blocks(self) -> int:
        """Blocks held out because their stencils touch an outlier sample."""
        return int(self._changes.n_outlier_blocks)


_KINDS = {"pose": "pose glitch", "wrench": "wrench spike", "pose+wrench": "pose glitch and wrench spike"}


def _merged(result: Any, first: Any, found: tuple[float, ...], messages: list[str]) -> Any:
    """``result`` with the messages, the change and the outliers of the sample released before it."""
    if not (messages or found or first.change is not None) or result is first:
        return result
    warnings = tuple(messages) if result.warnings == tuple(messages) else (*messages, *result.warnings)
    change = first.change if result.change is None else None
    return with_fields(result, warnings=warnings, change=change, outliers=found or None)
