"""Parameter changes in the streaming estimator: detected (docs/changes.md#residual-test,
docs/changes.md#cusum), declared (docs/changes.md#declared-changes), and the recall of earlier fits
after a change (docs/changes.md#restart-and-recall).

:class:`ChangeManager` owns the current :class:`~adaptive.fit.Fit`, the detector
(:class:`adaptive.changes.ResidualChangeDetector`), the bank of fits of earlier parameter states
(:class:`BankedFit`) and the candidates being tested against the new data (:class:`RecallCandidate`).
Every change goes through one restart routine (:meth:`ChangeManager._restart`): record the event,
bank the fit, drop the blocks whose stencils may straddle the change, start a new fit.  It never
builds results: its methods say what the estimator should return (:data:`FIT`, :data:`SKIP`,
:data:`WARM`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.changes import ChangeEvent, ResidualChangeDetector, Verdict
from adaptive.fit import Fit
from adaptive.outliers import BlockHoldOut
from adaptive.results import DetectorStatistics
from adaptive.stencil import NODE_LAG, STENCIL_SPAN, Stencil

FloatArray = NDArray[np.float64]

__all__ = ["FIT", "SKIP", "WARM", "BankedFit", "ChangeManager", "RecallCandidate"]

#: What the estimator returns after a block: the solve of the fit, the previous result re-stamped
#: (no new rows), or the fallback while a new fit warms up.
FIT, SKIP, WARM = "fit", "skip", "warm"
#: Stored fits of earlier parameter states (recall).
BANK_SIZE = 4
#: Recent fitted blocks kept for a restart after a CUSUM alarm (the excursion's blocks were fitted).
RECENT_BLOCKS = 64
#: Recall: new blocks a candidate must explain, and the bound on their mean normalised innovation
#: (≈ 1 for the right parameters; a change the detector can see gives ≥ its threshold).
RECALL_BLOCKS = 8
RECALL_MEAN = 3.0


@dataclass
class BankedFit:
    """The fit of an earlier parameter state, left at the change dated ``t_change``."""

    fit: Fit
    t_change: float


@dataclass
class RecallCandidate:
    """A copy of the banked fit ``bank[bank_index]`` absorbing the new blocks, with the sum of their
    statistics ``total`` over ``n_blocks`` blocks."""

    fit: Fit
    bank_index: int
    total: float = 0.0
    n_blocks: int = 0


class ChangeManager:
    """Declared and detected changes, the bank and the recall (module doc).

    Arguments:
        method, h, forgetting: the estimator's.
        detector: None without ``detect_changes``.
        recall_fits, keep_rows: the estimator's options.
        instruments: the IV lag [blocks] or None.
        stencil: the estimator's stencil (its block views, its t0).
        front: the smoothing front end (its ``delay`` [samples]: a smoothed pose mixes the raw
            poses within ± the delay, which widens the blocks a change may straddle).
    """

    def __init__(
        self,
        method: str,
        h: float,
        forgetting: float,
        detector: ResidualChangeDetector | None,
        recall_fits: bool,
        keep_rows: bool,
        instruments: int | None,
        iv_memory: int | None,
        stencil: Stencil,
        front: Any,
    ) -> None:
        self.h = h
        self.forgetting = forgetting
        self.span = STENCIL_SPAN[method]
        self.node_lag = NODE_LAG[method]
        self.detector = detector
        self.recall_fits = recall_fits
        self.keep_rows = keep_rows
        self.instruments = instruments
        self.stencil = stencil
        self.front = front
        self.fit = Fit(forgetting, iv_memory)
        #: confirmed parameter changes and resumed earlier fits ``(t, t_change)``, oldest first
        self.changes: list[ChangeEvent] = []
        self.recalls: list[tuple[float, float]] = []
        #: with keep_rows: every fitted block ``(node_time, H̄, T̄)``
        self.rows: list[tuple[float, FloatArray, FloatArray]] = []
        self.n_held_out = 0
        self.n_dropped = 0
        self.n_outlier_blocks = 0
        #: blocks not fitted (after a change, around an outlier sample): the one hold-out mechanism
        self.hold = BlockHoldOut()
        self.bank: list[BankedFit] = []
        self.candidates: list[RecallCandidate] = []
        #: declared changes not yet applied in the stream (sorted), and all of them (for a replay)
        self.declared: deque[float] = deque()
        self.declared_all: list[float] = []
        self.clear_stream()

    # ------------------------------------------------------------------ state
    def clear_stream(self) -> None:
        """Forget the per-stream state (a new sample stream starts; the fit is not touched)."""
        self.hold.clear()  # blocks of nodes <= hold.until are dropped, outlier ranges held out
        self.signal_sum = 0.0  # Σ λ^j ‖T̄‖² of the blocks seen (the detector's model-error floor)
        self.signal_rows = 0.0
        self.run_start_node = -1  # node of the first block of the current run of failures
        #: ``(node, [H̄ | T̄])`` of the recent fitted blocks (copies)
        self.recent: deque[tuple[int, FloatArray]] = deque(maxlen=RECENT_BLOCKS)
        self.pre_excursion: tuple[Any, int] | None = None
        if self.detector is not None:
            self.detector.clear()

    def clear(self, replay: bool = False) -> None:
        """Forget every fit, the bank and the stream.  ``replay=False`` (reset): also the declared
        changes.  ``replay=True`` (the auto smoothing decision replays the stream): also the records
        and the detector's all-time statistics, and the declared changes are applied again."""
        self.fit.reset()
        self.bank, self.candidates = [], []
        if replay:
            self.changes, self.recalls, self.rows = [], [], []
            self.n_held_out = self.n_dropped = self.n_outlier_blocks = 0
            det = self.detector
            if det is not None:
                self.detector = ResidualChangeDetector(
                    det.threshold,
                    det.confirm,
                    det.min_dof,
                    det.cusum_drift,
                    det.cusum_threshold,
                    det.relative_floor,
                )
            self.declared = deque(sorted(self.declared_all))
        else:
            self.declared, self.declared_all = deque(), []
        self.clear_stream()

    @property
    def drop_until_node(self) -> int:
        """Blocks of nodes up to this are dropped (their stencils may straddle a change)."""
        return self.hold.until

    @property
    def delay(self) -> int:
        """The smoothing delay [samples] of the stream."""
        return self.front.delay

    @property
    def iv_lag(self) -> int:
        """The instrument's lag [blocks]: ``instruments`` plus twice the smoothing delay."""
        assert self.instruments is not None
        return self.instruments + 2 * self.delay

    def statistics(self) -> DetectorStatistics | None:
        det = self.detector
        if det is None:
            return None
        return DetectorStatistics(
            det.threshold,
            det.max_passing_statistic,
            det.last_statistic,
            tuple(det.run),
            det.cusum,
            det.max_cusum,
            det.n_tested,
            det.n_failed,
            det.n_outliers,
        )

    def _restart(self, event: ChangeEvent, drop_until_node: int, banked: Fit | None) -> None:
        """The one restart routine: record ``event``, bank ``banked`` (the fit of the parameters
        before the change, None: nothing to bank), drop the blocks up to ``drop_until_node`` (they
        may straddle the change) and start a new fit."""
        self.changes.append(event)
        self.hold.drop_until(drop_until_node)
        if self.detector is not None:
            self.detector.clear()
        if banked is not None:
            self.bank.insert(0, BankedFit(banked, event.t_change))
            del self.bank[BANK_SIZE:]
            # the fits before the previous ones, as candidates for the new data (not the one just left)
            self.candidates = [RecallCandidate(b.fit.copy(), i) for i, b in enumerate(self.bank) if i > 0]
        else:
            self.candidates = []
        self.fit.reset()
        self.recent.clear()
        self.pre_excursion = None

    def _row_time(self, t: float) -> float:
        """Node time [s] of the block the stencil completed at (stream) time t: ``t − lag·h`` while
        the steps are uniform, the node's recorded time otherwise."""
        st = self.stencil
        return t - self.node_lag * self.h if st.irregular_from is None else st.node_time()

    def _bankable(self) -> Fit | None:
        return self.fit.copy() if self.recall_fits and self.fit.excited else None

    # ------------------------------------------------------------------ declared changes
    def declare(self, t_change: float) -> None:
        self.declared.append(t_change)
        self.declared = deque(sorted(self.declared))
        self.declared_all.append(t_change)

    def apply_declared(self, t: float, node: int, messages: list[str]) -> ChangeEvent | None:
        """Start the new fit of the first pending declared change that the block of ``node`` sees
        (its stencil's last pose sample is after the change); None if there is none.  The block
        itself is dropped (counted)."""
        a, b = self.span
        d = self.delay
        h = self.h
        st = self.stencil
        t_c = self.declared[0]
        if not st.time_of(node + b + 1 + d) > t_c + 1e-9 * h:
            return None
        self.declared.popleft()
        # the first node whose stencil (poses from node − a − d on) starts at or after t_c
        first_clean = st.first_index_at(t_c) + a + d
        event = ChangeEvent(
            t_detected=t + d * h,
            t_change=t_c,
            t_first_failure=t_c,
            statistics=(),
            n_held_out=0,
            test="declared",
        )
        self._restart(event, first_clean - 1, self._bankable())
        messages.append(
            f"parameter change declared at t = {t_c:.6g} s: the fit restarts and the last good estimate "
            "is kept until the new data determine the parameters"
        )
        self.n_dropped += 1  # this block sees the new body through its stencil: not fitted
        return event

    # ------------------------------------------------------------------ detected changes
    def detect(self, t: float, node: int, messages: list[str]) -> tuple[str, ChangeEvent | None]:
        """Test the stencil's block against the fit, then add it, hold it out, or restart the fit.
        Returns what the estimator should return (:data:`FIT`, :data:`SKIP`, :data:`WARM`) and the
        change confirmed at this block, if any."""
        det = self.detector
        assert det is not None
        st = self.stencil
        node_t = st.t0 + node * self.h if st.irregular_from is None else st.time_of(node)
        H, T = st.block_H, st.block_T
        # the rows' signal power (mean square of T̄ per row, with forgetting): the model-error floor
        lam = self.forgetting
        self.signal_sum = lam * self.signal_sum + float(T.dot(T))
        self.signal_rows = lam * self.signal_rows + 6.0
        if node <= self.hold.until:  # may straddle the change just detected
            self.n_dropped += 1
            return SKIP, None
        if self.candidates and self._test_candidates(t, messages):
            return FIT, None
        fit = self.fit
        qr = fit.qr
        rows_before = qr.effective_rows
        rss_before = qr.rss
        state = qr.snapshot() if fit.excited else None
        if not fit.add_block(st.block, st.block_flat, t, messages):
            return SKIP, None
        verdict = Verdict.UNTESTED
        if state is not None:
            det.correlation_time = self.front.correlation_time
            verdict = det.test(
                qr.rss - lam * rss_before,
                lam * rss_before,
                lam * rows_before - 10.0,
                6,
                node_t,
                self.signal_sum / self.signal_rows,
            )
        else:
            det.clear()
        if det.excursion_started:
            self.pre_excursion = (state, node)  # the fit before the CUSUM's excursion began
        if verdict is Verdict.UNTESTED or verdict is Verdict.PASS:
            blk = st.block.copy()  # one copy of [H̄ | T̄] shared by the records (never written to)
            if self.keep_rows:
                self.rows.append((node_t, blk[:, :10], blk[:, 10]))
            self.recent.append((node, blk))
            if fit.iv is not None:
                fit.iv.add(H, T, self.iv_lag)
            return FIT, None
        assert state is not None
        if verdict is Verdict.DRIFT:
            return self._restart_after_drift(t, node, state, messages)
        qr.restore(state)  # held out (and stays out)
        self.n_held_out += 1
        if len(det.run) == 1:
            self.run_start_node = node
        if verdict is Verdict.FAIL:
            return SKIP, None
        # confirmed: restart the fit after the stencil of the first failing block
        a, b = self.span
        k_f = self.run_start_node
        d = self.delay
        event = ChangeEvent(
            t_detected=t + d * self.h,  # t is the (delayed) time of the smoothed stream
            t_change=st.time_of(k_f + b + d),
            t_first_failure=st.time_of(k_f),
            statistics=tuple(det.run),
            n_held_out=len(det.run),
        )
        self._restart(event, k_f + a + b + 2 * d, self._bankable())
        messages.append(
            f"parameter change detected at t = {event.t_detected:.6g} s (near t = {event.t_change:.6g} s); "
            "the fit restarts "
            "and the last good estimate is kept until the new data determine the parameters"
        )
        return WARM, event

    def _restart_after_drift(
        self, t: float, node: int, state: Any, messages: list[str]
    ) -> tuple[str, ChangeEvent | None]:
        """CUSUM alarm: the change began with the excursion's first block k_f; restart the fit with
        the recent blocks whose stencils lie after k_f's (they were fitted into the old fit)."""
        det = self.detector
        assert det is not None
        st = self.stencil
        fit = self.fit
        pre_state, k_f = self.pre_excursion if self.pre_excursion is not None else (state, node)
        a, b = self.span
        d = self.delay
        event = ChangeEvent(
            t_detected=t + d * self.h,
            t_change=st.time_of(k_f + b + d),
            t_first_failure=st.time_of(k_f),
            statistics=tuple(det.excursion),
            n_held_out=0,
            test="cusum",
        )
        drop_until = k_f + a + b + 2 * d
        banked = None
        if self.recall_fits and fit.excited and pre_state is not None:
            # the fit before the excursion (no IV sums from then are kept: a recalled IV fit restarts them)
            banked = fit.copy(with_iv=False)
            banked.qr.restore(pre_state)
        reuse = [blk for blk in self.recent if blk[0] > drop_until]
        n_recent = len(self.recent) + 1
        if node > drop_until:
            reuse.append((node, st.block.copy()))
        self._restart(event, drop_until, banked)
        for blk in reuse:
            H_r, T_r = blk[1][:, :10], blk[1][:, 10]
            fit.qr.update(H_r, T_r)
            self.recent.append(blk)
            if fit.iv is not None:
                fit.iv.add(H_r, T_r, self.iv_lag)
        self.n_dropped += n_recent - len(reuse)
        messages.append(
            f"parameter change detected at t = {event.t_detected:.6g} s by the CUSUM (began near t = "
            f"{event.t_change:.6g} s); the fit restarts from {len(reuse)} recent block(s) after it"
        )
        return (FIT if reuse else WARM), event

    def _test_candidates(self, t: float, messages: list[str]) -> bool:
        """Recall (after a change): test the new block against the stored fits of earlier
        parameter states; once one has explained :data:`RECALL_BLOCKS` new blocks with a mean
        normalised innovation below :data:`RECALL_MEAN` (and none above the threshold) it becomes
        the fit again, with the new blocks added.  True when a fit was resumed."""
        det = self.detector
        assert det is not None
        H, T = self.stencil.block_H, self.stencil.block_T
        lam = self.forgetting
        keep = []
        for cand in self.candidates:
            cqr = cand.fit.qr
            rows_before, rss_before = cqr.effective_rows, cqr.rss
            try:
                cqr.update(H, T)
            except ValueError:
                continue
            if cand.fit.iv is not None:
                cand.fit.iv.add(H, T, self.iv_lag)
            s = det.statistic(
                cqr.rss - lam * rss_before,
                lam * rss_before,
                lam * rows_before - 10.0,
                6,
                self.signal_sum / self.signal_rows,
            )
            if not s <= det.threshold:
                continue
            cand.total += s
            cand.n_blocks += 1
            keep.append(cand)
        self.candidates = keep
        done = [c for c in keep if c.n_blocks >= RECALL_BLOCKS]
        if not done:
            return False
        self.candidates = []
        best = min(done, key=lambda c: c.total)
        if best.total / best.n_blocks >= RECALL_MEAN:
            return False
        t_old = self.bank.pop(best.bank_index).t_change
        # the current (young) fit's rows are a subset of the new blocks the candidate absorbed
        resumed = best.fit
        if self.fit.iv is not None and resumed.iv is None:
            self.fit.iv.reset()
            resumed.iv = self.fit.iv
        resumed.excited = False
        self.fit = resumed
        self.recalls.append((t, t_old))
        mean = best.total / best.n_blocks
        messages.append(
            f"t = {t:.6g} s: the new data match the parameters fitted before t = {t_old:.6g} s; that fit "
            f"is resumed ({RECALL_BLOCKS} new blocks, mean normalised innovation {mean:.3g})"
        )
        if self.keep_rows:
            self.rows.append((self._row_time(t), H.copy(), T.copy()))
        return True
