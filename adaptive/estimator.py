"""Online inertial-parameter estimation from a stream of poses and commanded wrenches.

:class:`OnlineEstimator` takes one sample per control step, ``update(t, pose, wrench_B, twist_B)``,
forms the regressor rows that the new sample completes (DQVI §3.5, Richardson DQVI4 §11 or FD
forward §4 of ESTIMATOR_SPEC), adds them to a recursive QR (§6) and returns an
:class:`EstimateResult`: the current :class:`~adaptive.inertia.InertialParameters` and a
:class:`Status`.  With ``consistency=True`` every estimate it ever returns satisfies
``P(π) ≻ 0``: the LS solution when it passes a Cholesky test of ``P(π) − εI``, else the solution of
the SDP ``min ‖Rπ − z‖ s.t. P(π) ⪰ εI`` (:class:`adaptive.sdp.ConsistentLeastSquares`: certified
active-set Newton, else clarabel with its problem built once), checked again by a strict Cholesky
test of ``P(π)``, else the last good estimate / the prior (status SOLVER_FAILURE).

Sample convention (ARCHITECTURE.md §2, §4.1): ``pose = [p_I (3), q_IB (4, w first)]``, the
commanded body wrench ``[τ_B; F_B]`` (torque about B) is held over ``[t, t + h)``, the optional
body twist is ``[ω_B; v_B]``.

Hot path.  A DQVI row is ``H̄_k = (2/h²)(U(f_k) − V(f_{k−1}))`` where ``U``/``V`` are the parts of
§3.5's blocks that depend on one relative pose ``f = (Φ, Ψ, c, s)`` only (the ``Y, Q`` side and the
``X, P`` side).  Every entry of ``U`` and ``V`` is a homogeneous quadratic in
``z = [c, s, Φ, Ψ]``: a constant matrix times the 24 products ``z_i z_j`` that occur, the matrix
built once, at import, by polarisation of the readable reference :func:`dqvi_half_blocks`.  The
products of each relative pose are computed once per sample (scalar arithmetic) into a shift
register, and the whole block ``[H̄ | T̄]`` (6 × 11) of a DQVI or DQVI4 row (steps h and 2h and
the node wrench) is one matrix–vector product with a constant matrix built at construction.
The FD-forward row uses the same trick on :func:`~adaptive.rigid_body.newton_euler_regressor`.
The tests check the fast rows against the batch regressors of :mod:`adaptive.regressors`.

Step rejection (§8 implementation notes).  A step ``k → k+1`` is *rejected*, and no row whose
stencil touches it is formed, when its relative rotation angle ``θ_k = 2 atan2(|Φ_k|, c_k)``
exceeds ``max_step_rotation_rad``, or (when twists are given at both ends) ``|ω| h`` at either
end does.  ``|Φ|`` near 1 does not catch aliasing (a true rotation θ > π per step looks like
2π − θ), which is why the twist test exists; without twists, only steps whose apparent angle
exceeds the threshold are caught (aliased steps of true angle in ``(π, 2π − threshold)``).
Every rejected step is recorded (:attr:`OnlineEstimator.rejected_steps`, the result's
``warnings``) and a :class:`RejectedStepWarning` is issued at the first step of each run of
consecutive rejected steps.

Excitation.  The fit is used once ``min_rows`` rows exist and the column-equilibrated R is well
conditioned (``excitation_rcond``).  That detects rank deficiency (at rest, translation without
rotation, rotation about one axis), not a fit dominated by noise: noisy poses of a robot at rest
give full-rank garbage rows (pose noise is the subject of the ``smooth`` option).

Pose smoothing (``smooth``; ESTIMATOR_SPEC §10). Noisy poses are smoothed on the fly by
:class:`adaptive.smoothing.PoseSmoother` (biweight-weighted cubic local fit, on the manifold for the
attitude) before they enter the stencils; each smoothed pose is paired with its own sample's wrench
and twist, so the rows equal those of the batch-smoothed poses (tested). **Rows, hence estimates,
are delayed by ``window // 2`` samples** (the result's ``t`` stays the newest input time).
``smooth="auto"`` (default) decides once, from the first samples, which it also fits as given
meanwhile (provisionally): poses whose noise (:func:`~adaptive.smoothing.estimate_pose_noise`) would
put less than :data:`AUTO_EXACT_ACCEL` into the rows are used as given, decided after
:data:`AUTO_EARLY_SAMPLES` samples (the results are then identical to ``smooth="none"``'s from that
sample on; before it the status is WARMING_UP with the prior). Otherwise the provisional fit is
hidden (WARMING_UP, prior) until, after :data:`AUTO_SMOOTH_SECONDS` (10 s: 200 samples at h = 0.05
s, 1000 at h = 0.01 s), the window of :func:`~adaptive.smoothing.choose_smoothing` for the observed
noise and motion is chosen, with the CoM bias weight from the prior's |r| or a first fit of the
buffer (unless its error model predicts < :data:`AUTO_MIN_ERROR` without smoothing: then the poses
are used as given); the fit then restarts and the buffered samples are replayed through the smoother
(one burst of work at the decision, ≈ 0.1 s at h = 0.05 s, proportional to the 10 s of samples). The
rule cannot tell unmodelled process disturbance from pose noise: exact poses at 10× the §7
acceleration disturbance get window 5 (errors unchanged within seeds). ``method="fd"`` uses the
given twists and never smooths. Measured (benchmarks/bench_pose_noise.py, main set, 30 s, 10 seeds):
see that script's output.

Change detection (``detect_changes``; ESTIMATOR_SPEC §10, :mod:`adaptive.changes`): each new
block is tested against the fit before it enters it; failing blocks are held out, two in a row
restart the fit (the old estimate is kept until the new data determine π), dropping the blocks
whose stencils may straddle the change (with smoothing, widened by the smoothing window), and
earlier fits are recalled when the new data match them (a release).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import operator
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from adaptive.changes import (
    DEFAULT_CONFIRM,
    DEFAULT_CUSUM_THRESHOLD,
    DEFAULT_RELATIVE_FLOOR,
    DEFAULT_THRESHOLD,
    ChangeEvent,
    ResidualChangeDetector,
    Verdict,
)
from adaptive.dualquat import QUAT_NORM_TOL, skew
from adaptive.inertia import CONSISTENCY_EPS, InertialParameters
from adaptive.instrumental import LaggedInstruments
from adaptive.recursive import RecursiveQR
from adaptive.regressors import DEFAULT_MAX_STEP_ANGLE
from adaptive.rigid_body import G_matrix, newton_euler_regressor
from adaptive.sdp import ConsistentLeastSquares
from adaptive.smoothing import (
    EXACT_POSE_THRESHOLD,
    PoseSmoother,
    choose_smoothing,
    com_bias_weight,
    detect_velocity_jumps,
    estimate_motion_scale,
    estimate_pose_noise,
    smoothing_error_model,
)

FloatArray = NDArray[np.float64]
_dtrtrs = lapack.dtrtrs
_dtrcon = lapack.dtrcon

__all__ = [
    "CONSISTENCY_MODES",
    "METHODS",
    "SDP_SOLVERS",
    "ChangeEvent",
    "DetectorStatistics",
    "EstimateResult",
    "EstimationRun",
    "OnlineEstimator",
    "RejectedStep",
    "RejectedStepWarning",
    "SolverStats",
    "Status",
    "auto_max_window",
    "auto_smooth_samples",
    "dqvi_half_blocks",
    "estimate_from_log",
    "row_noise_inflation",
]

#: Regressor methods: Richardson DQVI (§11, default), DQVI (§3.5), FD forward (§4, needs twists).
METHODS = ("dqvi4", "dqvi", "fd")
#: Relative tolerance on each time step ``t_k − t_{k−1}`` against ``h`` (same as the log reader).
TIME_STEP_RTOL = 1e-4
#: A pose quaternion whose norm differs from 1 by more than this is an error (else renormalised).
#: ``smooth="auto"``: time [s] of samples buffered before the window is chosen (the motion
#: spectra, hence the CoM bias weight, need that much: their resolution is 1/(this) Hz whatever the
#: sample rate); an early check after AUTO_EARLY_SAMPLES lets poses whose noise is negligible
#: through with little delay (see :data:`AUTO_EXACT_ACCEL`).  The buffer holds
#: :func:`auto_smooth_samples` samples (200 at h = 0.05 s, the value these were measured at).
AUTO_SMOOTH_SECONDS = 10.0
AUTO_EARLY_SAMPLES = 12
#: The buffer at h = 0.05 s (kept for reference; the estimator uses :func:`auto_smooth_samples`).
AUTO_SMOOTH_SAMPLES = 200
#: Early "no smoothing": the acceleration noise ``3 σ / h²`` the pose noise σ would put into the
#: rows is below this [m/s², rad/s²] for both channels (h = 0.05 s: σ < 8e-7 m / rad).
AUTO_EXACT_ACCEL = 1e-3
#: ``smooth="auto"`` smooths only when the model of :func:`adaptive.smoothing.choose_smoothing`
#: predicts a relative parameter error above this without smoothing (0.1 %).
AUTO_MIN_ERROR = 1e-3
#: Largest window [s] ``smooth="auto"`` may choose (61 samples at h = 0.05 s).  In time, not samples:
#: the window the error model wants spans about the same time at every rate (the biweight's noise
#: gain per window falls like w⁻⁵ while the rows' noise per sample grows like h⁻⁴), so a cap in
#: samples starves fast rates (measured, main set, h = 0.01 s, 1 mm / 0.1°: capped at 61 the errors
#: are 3 %; the model's choice 75–91 and windows ≈ 101 give 0.2–0.5 %).
AUTO_MAX_WINDOW_SECONDS = 3.05
#: ``smooth="auto"`` without a prior: the first fit's CoM offset |r̂| sets the CoM bias weight
#: (:func:`~adaptive.smoothing.com_bias_weight`, κ ∝ 1/|r|) only when it exceeds this many of its own
#: standard errors (``relative_std["com_m"]``); else r is treated as unknown and κ = 1.  Without the
#: test a robot with r = 0 (set (iii), Astrobee) under 1 mm / 0.1° pose noise got |r̂| = 0.7–2.5 mm
#: of pure noise (0.4–2.6 standard errors), κ ≈ 10², half the window, and 4–8 % inertia / mass
#: errors instead of 0.3–1.8 % (robots with a real offset: |r̂| = 29–540 standard errors).
AUTO_COM_SIGNIFICANCE = 3.0
#: The cap at h = 0.05 s (kept for reference; the estimator uses :func:`auto_max_window`).
AUTO_MAX_WINDOW = 61
#: Rejected-step records kept (memory stays bounded on endless streams; older ones are counted).
MAX_REJECTED_RECORDS = 10_000


def auto_smooth_samples(h: float) -> int:
    """Samples ``smooth="auto"`` buffers before it chooses a window: :data:`AUTO_SMOOTH_SECONDS` at
    step ``h`` [s] (200 at h = 0.05 s), at least ``2 · AUTO_EARLY_SAMPLES``."""
    return max(2 * AUTO_EARLY_SAMPLES, round(AUTO_SMOOTH_SECONDS / h))


def auto_max_window(h: float) -> int:
    """Largest odd window [samples] ``smooth="auto"`` may choose at step ``h`` [s]:
    :data:`AUTO_MAX_WINDOW_SECONDS` (61 at h = 0.05 s), at least 5."""
    n = max(5, round(AUTO_MAX_WINDOW_SECONDS / h))
    return n if n % 2 else n - 1


class Status(str, Enum):
    """Status of an :class:`EstimateResult` (the value is the lower-case name, used in traces)."""

    #: Fewer rows than ``min_rows`` so far: the prior (or None) is returned.
    WARMING_UP = "warming_up"
    #: Rows are rank deficient / ill-conditioned (e.g. a robot at rest, or rotating about one axis):
    #: the last good estimate or the prior is returned, never the fit.
    INSUFFICIENT_EXCITATION = "insufficient_excitation"
    #: The data determine π; the returned estimate is this step's fit (consistent if requested).
    CONVERGED = "converged"
    #: The SDP did not return a consistent solution: the last good estimate or the prior is kept.
    SOLVER_FAILURE = "solver_failure"
    #: The newest sample completed no row because a step in the stencil was rejected (aliasing /
    #: rotation per sample above the threshold); the estimate is the previous one.
    REJECTED_STEP = "rejected_step"


class RejectedStepWarning(UserWarning):
    """A sample step rotated too far to be represented or fitted; its rows were not formed."""


@dataclass(frozen=True)
class RejectedStep:
    """A rejected step ``[t_start, t_end]``: rotation angle ``angle_rad`` of the poses, the larger
    ``|ω| h`` of the two ends (None without twists) and the reason."""

    t_start: float
    t_end: float
    angle_rad: float
    omega_h_rad: float | None
    reason: str


@dataclass(eq=False)
class EstimateResult:
    """One estimate (treat as read-only; not frozen only because that is cheaper to build).

    Attributes:
        t: time [s] of the newest sample (None before the first update).
        pi: the estimate's π (10,) or None (no prior and no estimate yet).
        status: see :class:`Status`.
        n_samples: samples received; ``n_rows``: regressor rows (6 per block) in the fit.
        rss: residual sum of squares of the LS fit (wrench units², with forgetting).
        lambda_min_P: ``λ_min(P(pi))`` of the returned estimate (None if ``pi`` is None).
        excitation_rcond: reciprocal condition estimate of the column-equilibrated R (0 … 1); with
            ``forgetting = 1`` and once excited it is re-evaluated every 20 samples only (the last
            value is repeated in between), because the test can then no longer fail.
        constraint_active: True when this step's estimate came from the SDP (LS was inconsistent).
        from_data: True when ``pi`` is this step's fit; False when it is the prior / last good one.
        warnings: messages issued during this update (e.g. a rejected step).
        R: the fit's triangular factor (10×10) when ``from_data`` (else None); used by
            :attr:`standard_errors`.
        noise_inflation: the factor c of :attr:`standard_errors` for the method's correlated row
            noise (:func:`row_noise_inflation`; 1 for white rows).
        change: the :class:`~adaptive.changes.ChangeEvent` confirmed at this update (change
            detection), else None.
        ls_consistent: for a fit from data with ``consistency`` "always" or "lazy": whether the
            least-squares π passed the Cholesky test of ``P(π) − εI`` (None when not tested).

    CONVERGED means "the data determine π and the answer is consistent", not "accurate": right
    after the excitation starts the fit rests on few rows.  :attr:`relative_std` quantifies it.
    """

    t: float | None
    pi: FloatArray | None
    status: Status
    n_samples: int
    n_rows: int
    rss: float
    excitation_rcond: float
    constraint_active: bool
    from_data: bool
    warnings: tuple[str, ...] = ()
    R: FloatArray | None = None
    change: ChangeEvent | None = None
    noise_inflation: float = 1.0
    ls_consistent: bool | None = None

    @cached_property
    def standard_errors(self) -> FloatArray | None:
        """Standard errors of the LS fit's π (10,): ``c σ̂ ‖row_i(R⁻¹)‖`` with
        ``σ̂² = rss/(n_rows − 10)`` and ``c`` = :attr:`noise_inflation`; None without a fit from data.

        ``σ̂ ‖row_i(R⁻¹)‖`` is the OLS standard error for white rows.  The rows' wrench noise is
        not white: the node wrench of neighbouring nodes shares samples (DQVI4's weights
        ``[−1, 13, 13, −1]/24``), and for regressors that vary slowly against the sample rate the
        OLS covariance is then ``c²`` times the white-row one, ``c = |Σw| / ‖w‖``
        (:func:`row_noise_inflation`: 1.30 for DQVI4, √2 for DQVI, 1 for FD).  Measured on the §7
        main set (30 s): the exact sandwich standard errors ``(HᵀH)⁻¹ Hᵀ V H (HᵀH)⁻¹`` (V from
        the weights) are 1.3007–1.3014 (DQVI4) and 1.412–1.414 (DQVI) times the white-row ones on
        every component, and with the §7 noise the DQVI4 errors over 40 seeds have rms 0.97 in
        units of these standard errors (1.26 without c).  GLS with that V is no better than OLS
        there (standard errors equal within 0.2 %): the regressors are slow.  Valid for wrench noise; not
        calibrated for pose noise (errors in the regressors, or smoothed poses) or for
        bias-limited fits (DQVI and FD at the §7 noise, ESTIMATOR_SPEC §9).
        """
        if self.R is None or self.n_rows <= 10:
            return None
        R_inv, info = lapack.dtrtri(self.R, lower=0)
        if info != 0:
            return None
        sigma = self.noise_inflation * math.sqrt(self.rss / (self.n_rows - 10))
        return sigma * np.sqrt(np.einsum("ij,ij->i", R_inv, R_inv))

    @cached_property
    def relative_std(self) -> dict[str, float] | None:
        """Group uncertainties from :attr:`standard_errors`: ``inertia`` ‖se(J₆)‖/‖Ĵ₆‖, ``mass``
        se(m)/m̂ (relative) and ``com_m`` ‖se(m r)‖/m̂ [m] (absolute, as r may be 0)."""
        se = self.standard_errors
        if se is None or self.pi is None:
            return None
        pi = self.pi
        m = abs(float(pi[9]))
        return {
            "inertia": float(np.linalg.norm(se[:6]) / np.linalg.norm(pi[:6])),
            "mass": float(se[9] / m),
            "com_m": float(np.linalg.norm(se[6:9]) / m),
        }

    @cached_property
    def lambda_min_P(self) -> float | None:
        """``λ_min(P(pi))`` of the returned estimate (None if ``pi`` is None); computed on access."""
        return None if self.pi is None else float(np.linalg.eigvalsh(_pseudo_inertia(self.pi))[0])

    @cached_property
    def params(self) -> InertialParameters | None:
        """The estimate as :class:`InertialParameters` (None if there is none)."""
        return None if self.pi is None else InertialParameters.from_pi(self.pi)

    @property
    def physically_consistent(self) -> bool:
        """True iff there is an estimate and ``P(π) ≻ 0``."""
        return self.lambda_min_P is not None and self.lambda_min_P > 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            "t": self.t,
            "status": self.status.value,
            "estimate": None if self.params is None else self.params.to_dict(),
            "physically_consistent": self.physically_consistent,
            "n_samples": self.n_samples,
            "n_rows": self.n_rows,
            "rss": self.rss,
            "lambda_min_P": self.lambda_min_P,
            "excitation_rcond": self.excitation_rcond,
            "constraint_active": self.constraint_active,
            "from_data": self.from_data,
            "relative_std": self.relative_std,
            "warnings": list(self.warnings),
            "change": None if self.change is None else self.change.to_dict(),
        }


# ============================================================================ fast row maps
def dqvi_half_blocks(phi: ArrayLike, psi: ArrayLike, c: float, s: float) -> tuple[FloatArray, FloatArray]:
    """The two one-interval parts ``(U, V)`` (each 6×10) of the DQVI row of ESTIMATOR_SPEC §3.5.

    For the relative pose ``f = (Φ, Ψ, c, s)`` with ``X = cI − S(Φ)``, ``Y = cI + S(Φ)``,
    ``P = sI − S(Ψ)``, ``Q = sI + S(Ψ)``:

        U(f) = [[Y G(Φ), Q S(Φ) − Y S(Ψ), sΨ], [0, Y S(Φ), YΨ]]
        V(f) = [[X G(Φ), P S(Φ) − X S(Ψ), sΨ], [0, X S(Φ), XΨ]]

    and the (unscaled) row is ``H_k = U(f_k) − V(f_{k−1})``, which reproduces ``A_k … E_k``.
    This is the readable reference; the estimator evaluates it through :class:`_QuadraticMap`.
    """
    phi = np.asarray(phi, dtype=float)
    psi = np.asarray(psi, dtype=float)
    I3 = np.eye(3)
    S_phi, S_psi = skew(phi), skew(psi)
    X, Y = c * I3 - S_phi, c * I3 + S_phi
    P, Q = s * I3 - S_psi, s * I3 + S_psi
    G = G_matrix(phi)
    U = np.zeros((6, 10))
    V = np.zeros((6, 10))
    U[:3, :6], V[:3, :6] = Y @ G, X @ G
    U[:3, 6:9], V[:3, 6:9] = Q @ S_phi - Y @ S_psi, P @ S_phi - X @ S_psi
    U[:3, 9] = V[:3, 9] = s * psi
    U[3:, 6:9], V[3:, 6:9] = Y @ S_phi, X @ S_phi
    U[3:, 9], V[3:, 9] = Y @ psi, X @ psi
    return U, V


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
_ONE = [1.0]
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
_FIRST_ROW_SAMPLE = {"dqvi": 2, "dqvi4": 4, "fd": 1}
#: With λ = 1, once excited, the (then purely informative) excitation rcond is re-evaluated only
#: every this many samples.
_RCOND_REPORT_EVERY = 20
#: Samples between a row's node and the sample that completes it.
_NODE_LAG = {"dqvi": 1, "dqvi4": 2, "fd": 1}
#: The block of node k depends on the motion over the intervals ``[k − a, k + b]`` (``(a, b)``);
#: FD's b = 1 covers the twist sample at the end of its interval.
_STENCIL_SPAN = {"dqvi": (1, 0), "dqvi4": (2, 1), "fd": (0, 1)}
#: Recall of earlier fits after a change: stored fits, new blocks a candidate must explain, and
#: the bound on their mean normalised innovation (≈ 1 for the right parameters; a change the
#: detector can see gives ≥ its threshold).
_BANK_SIZE = 4
#: Recent fitted blocks kept for a restart after a CUSUM alarm (the excursion's blocks were fitted).
_RECENT_BLOCKS = 64
_RECALL_BLOCKS = 8
_RECALL_MEAN = 3.0


def _block_matrix(method: str, h: float) -> FloatArray:
    """M (66, n_slots · width) with ``[H̄ | T̄].ravel() = M @ register`` (rows in wrench units, §3.5
    scaling) for the register of :data:`_REGISTER`.

    dqvi (node k = j − 1): ``H̄_k = (2/h²)(U(f_k) − V(f_{k−1}))``, ``T̄_k = ½(W_{k−1} + W_k)``.
    dqvi4 (node k = j − 2): ``(4 H̄(h) − H̄(2h))/3`` with ``H̄(2h) = (1/(2h²))(U(g_k) − V(g_{k−2}))``,
    i.e. weights ``a = 8/(3h²)`` on the h row and ``−b = −1/(6h²)`` on the 2h row;
    ``T̃ = (4 T̄(h) − T̄(2h))/3 = (13/24)(W_{k−1} + W_k) − (1/24)(W_{k−2} + W_{k+1})`` (node wrench of
    §8's n = 2 rule).  fd (node k = j − 1): ``Y(V_k, (V_{k+1} − V_k)/h) = W_k``.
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


@functools.lru_cache(maxsize=16)
def _rotated_block_matrices(method: str, h: float) -> tuple[FloatArray, ...]:
    """``M_s`` (s = 0 … n_slots − 1, read-only, shared by all estimators of this method and h) with
    ``M_s @ ring.ravel() = M @ window`` (M of :func:`_block_matrix`) when the register is a ring whose
    newest slot is row s (sample j writes row ``j mod n_slots``): window position i (oldest first) is
    ring row ``(s + 1 + i) mod n_slots``, so M's column blocks are rotated.  (Cheaper than shifting
    the register or keeping it twice: ≈ 2.5 µs per update measured.)"""
    M = _block_matrix(method, h)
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


_ZERO8 = [0.0] * 8


def _relative_pose_z(pose_a: list[float], pose_b: list[float]) -> tuple[list[float], float]:
    """``z = [c, s, Φ, Ψ]`` of ``f = p_a* ⊗ p_b`` (sign with ``c ≥ 0``) and its rotation angle [rad];
    poses as lists ``[p_I, q_IB]`` with unit quaternions.

    ``f_a = q_a*∘q_b``, ``t = R_aᵀ(l_b − l_a)``, ``Ψ = ½ (c t − Φ×t)``, ``s = −½ Φ·t`` (§3.1).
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
    angle = 2.0 * math.atan2(math.sqrt(fx * fx + fy * fy + fz * fz), c)
    return [c, s, fx, fy, fz, psx, psy, psz], angle


# ============================================================================ consistency
#: ``consistency`` modes: enforce at every update, on read (:meth:`OnlineEstimator.consistent_estimate`)
#: or never.  True and False mean "always" and "none".
CONSISTENCY_MODES = ("always", "lazy", "none")
#: ``sdp_solver`` choices: the certified active-set Newton with clarabel as its fallback, or clarabel
#: for every constrained solve.
SDP_SOLVERS = ("auto", "clarabel")


@dataclass(frozen=True)
class SolverStats:
    """Counts of the estimator's SDP solves: ``n_solves``, their total wall time ``time_s`` [s] and
    how they were answered (``solved_by``: ``{"ls" | "active_set" | "sdp" | "none": count}``)."""

    n_solves: int
    time_s: float
    solved_by: dict[str, int]


@dataclass(frozen=True)
class DetectorStatistics:
    """Read-only view of the change detector (:class:`adaptive.changes.ResidualChangeDetector`):
    its threshold, the largest statistic of a passing block, the statistic of the last tested
    block (None before any), the current run of failing statistics, the CUSUM and its largest
    value that raised no alarm, and the counts of tested / failed blocks and single outliers."""

    threshold: float
    max_passing_statistic: float
    last_statistic: float | None
    run: tuple[float, ...]
    cusum: float
    max_cusum: float
    n_tested: int
    n_failed: int
    n_outliers: int


def _consistency_mode(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "always" if value else "none"
    if isinstance(value, str) and value in CONSISTENCY_MODES:
        return value
    modes = ", ".join(CONSISTENCY_MODES)
    raise ValueError(f"consistency: expected True, False or one of {modes}, got {value!r}")


class _SdpAdapter:
    """Adapter to :class:`adaptive.sdp.ConsistentLeastSquares`: ``solve(R, z, pi_ls)`` →
    ``(π or None, status text)``; a rank-deficient solve counts as a failure here (the estimator
    checks excitation itself and never uses a regularised answer)."""

    def __init__(self, eps: float, method: str = "auto") -> None:
        self.eps = eps
        self.method = method
        self._cls: ConsistentLeastSquares | None = None  # built at the first solve (clarabel set-up)
        #: number of solves and their total wall time [ns]
        self.n_solves = 0
        self.time_ns = 0
        #: how the solves were answered: {"ls" | "active_set" | "sdp" | "none": count}
        self.solved_by: dict[str, int] = {}

    @property
    def _solver(self) -> ConsistentLeastSquares:
        if self._cls is None:
            self._cls = ConsistentLeastSquares(self.eps)
        return self._cls

    def _count(self, t0: int, solved_by: str) -> None:
        self.time_ns += time.perf_counter_ns() - t0
        self.n_solves += 1
        self.solved_by[solved_by] = self.solved_by.get(solved_by, 0) + 1

    def stats(self) -> SolverStats:
        return SolverStats(self.n_solves, self.time_ns * 1e-9, dict(self.solved_by))

    def solve_lazy(
        self, qr: RecursiveQR, iv: tuple[FloatArray, FloatArray] | None, pi_ls: FloatArray, prior: Any
    ) -> FloatArray | None:
        """The consistent estimate of a fit whose LS (or IV) solution ``pi_ls`` failed the Cholesky
        test: :meth:`ConsistentLeastSquares.solve_recursive` on the fit's QR (as a caller holding the
        fit would do), or :meth:`~ConsistentLeastSquares.solve` on the IV factors; None on failure."""
        t0 = time.perf_counter_ns()
        if iv is None and self.method == "auto":
            res = self._solver.solve_recursive(qr, prior=prior)
        else:
            R, z = (qr.R, qr.z) if iv is None else iv
            res = self._solver.solve(R, z, pi_ls=pi_ls, prior=prior, method=self.method)
        self._count(t0, res.solved_by)
        return res.pi if res.ok else None

    def solve(self, R: FloatArray, z: FloatArray, pi_ls: FloatArray) -> tuple[FloatArray | None, str]:
        t0 = time.perf_counter_ns()
        res = self._solver.solve(R, z, pi_ls=pi_ls, method=self.method)
        self._count(t0, res.solved_by)
        status = f"{res.status.value} by {res.solved_by} {res.solver_status}".strip()
        if not res.ok or res.rank_deficient:
            return None, status
        return res.pi, status


# ============================================================================ the estimator
_F64 = np.dtype(np.float64)


def _sample_list(value: ArrayLike, n: int, name: str) -> list[float]:
    """Validate a sample vector of shape (n,) with finite values; return its values as a (new) list."""
    if type(value) is np.ndarray and value.dtype is _F64 and value.shape == (n,):
        values = value.tolist()  # the hot path: a float64 ndarray of the right shape
    else:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: expected {n} numbers, got {value!r} ({exc})") from None
        if arr.shape != (n,):
            raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
        values = arr.tolist()
    if not math.isfinite(sum(values)):  # NaN or ±inf (or values so large that their sum overflows)
        raise ValueError(f"{name}: expected finite values, got {values}")
    return values


class OnlineEstimator:
    """Streaming inertial-parameter estimator (DQVI / DQVI4 / FD rows, recursive QR, SDP).

    Arguments:
        method: ``"dqvi4"`` (Richardson DQVI, §11; default), ``"dqvi"`` (§3.5) or ``"fd"`` (FD
            forward, §4; needs ``twist_B`` at every sample).
        h: sample period [s]; consecutive ``t`` must differ by h within ``TIME_STEP_RTOL``.
        consistency: ``"always"`` (or True, default): enforce ``P(π) ⪰ εI`` at every update (every
            returned estimate is then physically consistent); ``"lazy"``: :meth:`update` returns the
            least-squares fit (with its Cholesky test in ``ls_consistent``) and
            :meth:`consistent_estimate` solves the SDP when it is read; ``"none"`` (or False): no
            constraint.
        prior: parameters returned until the data determine π (and kept when they stop doing so);
            an :class:`InertialParameters`, a mapping or a π 10-vector.  It is a fallback only (no
            regularisation).  Must be physically consistent when ``consistency`` is True.
        forgetting: exponential forgetting factor λ ∈ (0, 1] of the recursive QR (1 = none); a
            block j steps old has weight λ^j.
        detect_changes: test every new block against the fit before it enters it
            (:mod:`adaptive.changes`): a failing block is held out; ``change_confirm`` consecutive
            failures confirm a change, which restarts the fit (the last good estimate is kept as the
            prior until the new data determine π; blocks whose stencils may straddle the change are
            dropped).  Confirmed changes are in :attr:`changes` and in the result's ``change``.
        change_threshold, change_confirm: the detector's threshold on the normalised innovation
            (default 30) and the number of consecutive failing blocks that confirm a change
            (default 2); see :class:`adaptive.changes.ResidualChangeDetector`.
        change_cusum: the alarm level of the detector's CUSUM (drift 3 per block, statistics clipped
            at half the threshold) for changes too small for the per-block threshold, default 30;
            None = off.  It catches e.g. light releases seen through smoothed noisy poses, which
            the per-block test misses (the soak, benchmarks/bench_soak.py); no false detection in
            the 60 s no-event runs (20 seeds, §7 noise and 10×; 10 seeds with 0.1 mm / 1 mm pose
            noise: max CUSUM 4.8); after a CUSUM alarm the fit restarts from the recent blocks
            after the excursion's start.
        change_relative_floor: the detector's model-error floor δ (default 1e-3): residuals below δ
            times the rms of the rows' right-hand side count as model error, not as a change (on
            exact poses the truncation residual is far from stationary and raised 2–11 false CUSUM
            alarms per 30 s on every noise-free run without it); 0 = off.  See :mod:`adaptive.changes`.
        recall_fits: with change detection, keep the fits of the last few parameter states (up to
            4) and, after a change, test the first new blocks against them as well: when one of
            them explains 8 new blocks (mean normalised innovation < 3, none above the threshold),
            e.g. the robot without its payload after a release, that fit is resumed with the new
            blocks added, instead of a fit from scratch (:attr:`recalls`).  Default True.
        smooth: pose smoothing, ``"auto"`` (default; module doc) | ``"none"`` | an odd window
            length ≥ 5 (cubic biweight fit; rows delayed by ``window // 2`` samples).
            :attr:`smoothing_window` / :attr:`smoothing_delay` give the window in use and the delay,
            :attr:`smoothing_messages` the auto decision.  Not available with ``method="fd"``.
        max_step_rotation_rad: reject steps whose rotation per sample exceeds this (0, π/2]; the
            spec found 0.25–0.5 rad necessary on fast-spinning data (§8 notes).  Default
            :data:`adaptive.regressors.DEFAULT_MAX_STEP_ANGLE` (0.35 rad).
        min_rows: rows needed before the first estimate from data (default 30, i.e. 5 blocks).
        excitation_rcond: the fit is used only while the reciprocal condition number (LAPACK
            ``dtrcon``) of the column-equilibrated R is at least this (default 1e-6); below it the
            status is INSUFFICIENT_EXCITATION.  Equilibration makes the test independent of units.
            Without forgetting the test is sticky once passed (information only grows: more rows
            never make π less determined); with forgetting it is evaluated at every sample.
        eps: the margin ε of ``P(π) ⪰ εI`` (default 1e-6, units of π).
        keep_rows: keep a copy of every block added to the fit in :attr:`rows` as
            ``(node_time, H̄ (6, 10), T̄ (6,))`` (for analysis and tests; off by default).
        max_relative_std: if set, a fit is used (CONVERGED) only once its
            :attr:`EstimateResult.relative_std` of the inertia and of the mass are both at most
            this; before, the status is WARMING_UP and the prior / last good estimate is returned.
            Default None (off): the fit is used as soon as it is determined.
        instruments: None (default: least squares) or a lag L ≥ 4 [blocks]: fit by instrumental
            variables (:mod:`adaptive.instrumental`) with the regressor block ``L + 2·d`` blocks
            earlier as the instrument (d: the pose-smoothing delay), for data whose *applied*
            wrench is noisy while the estimator gets the commanded one (actuation noise), where
            least squares underestimates the inertia of light robots.  Less efficient than least
            squares on measurement noise.  With ``detect_changes`` the detector still tests the
            least-squares fit (its statistics are calibrated for it); the IV sums follow the fit
            through hold-outs, restarts and recalls.
        sdp_solver: ``"auto"`` (default: the certified active-set Newton, clarabel as its fallback)
            or ``"clarabel"`` (every constrained solve by clarabel; for comparisons).  Counts and
            time of the solves: :attr:`solver_stats`.
    """

    def __init__(
        self,
        method: str = "dqvi4",
        h: float = 0.05,
        *,
        consistency: bool | str = True,
        prior: Any = None,
        forgetting: float = 1.0,
        detect_changes: bool = False,
        smooth: str | int = "auto",
        max_step_rotation_rad: float = DEFAULT_MAX_STEP_ANGLE,
        min_rows: int = 30,
        excitation_rcond: float = 1e-6,
        eps: float = CONSISTENCY_EPS,
        keep_rows: bool = False,
        max_relative_std: float | None = None,
        change_threshold: float = DEFAULT_THRESHOLD,
        change_confirm: int = DEFAULT_CONFIRM,
        recall_fits: bool = True,
        change_cusum: float | None = DEFAULT_CUSUM_THRESHOLD,
        change_relative_floor: float = DEFAULT_RELATIVE_FLOOR,
        instruments: int | None = None,
        sdp_solver: str = "auto",
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
        h = float(h)
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"h: expected a positive sample period in seconds, got {h!r}")
        forgetting = float(forgetting)
        if not (0.0 < forgetting <= 1.0):
            raise ValueError(f"forgetting: expected a factor lambda in (0, 1], got {forgetting!r}")
        if not isinstance(detect_changes, (bool, np.bool_)):
            raise ValueError(f"detect_changes: expected a bool, got {detect_changes!r}")
        if instruments is not None:
            if (
                isinstance(instruments, bool)
                or not isinstance(instruments, (int, np.integer))
                or instruments < 4
            ):
                raise ValueError(
                    f"instruments: expected None or a lag of at least 4 blocks, got {instruments!r}"
                )
        self.instruments = None if instruments is None else int(instruments)
        self.smooth = _validate_smooth(smooth)
        self._iv: LaggedInstruments | None = None
        if self.instruments is not None:  # memory for the lag plus twice the largest smoothing delay
            widest = self.smooth if isinstance(self.smooth, int) else auto_max_window(h)
            self._iv = LaggedInstruments(10, forgetting, max_lag=self.instruments + 2 * (widest // 2) + 1)
        if isinstance(self.smooth, int) and method == "fd":
            raise ValueError(
                f"smooth: method 'fd' uses the given twists, not the poses, so smooth={self.smooth} does "
                "nothing; differentiate noisy poses with adaptive.smoothing.twists_from_poses instead"
            )
        max_rot = float(max_step_rotation_rad)
        if not (0.0 < max_rot <= math.pi / 2):
            raise ValueError(f"max_step_rotation_rad: expected a value in (0, pi/2], got {max_rot!r}")
        if not isinstance(min_rows, (int, np.integer)) or min_rows < 10:
            raise ValueError(f"min_rows: expected an integer >= 10, got {min_rows!r}")
        excitation_rcond = float(excitation_rcond)
        if not (0.0 <= excitation_rcond < 1.0):
            raise ValueError(f"excitation_rcond: expected a value in [0, 1), got {excitation_rcond!r}")
        eps = float(eps)
        if not (eps >= 0.0 and math.isfinite(eps)):
            raise ValueError(f"eps: expected a non-negative margin, got {eps!r}")
        self.method = method
        self.h = h
        self._noise_inflation = row_noise_inflation(method)
        #: "always", "lazy" or "none" (module doc)
        self.consistency = _consistency_mode(consistency)
        if sdp_solver not in SDP_SOLVERS:
            raise ValueError(f"sdp_solver: expected one of {', '.join(SDP_SOLVERS)}, got {sdp_solver!r}")
        self.sdp_solver = sdp_solver
        self.forgetting = forgetting
        self.detect_changes = bool(detect_changes)
        self.max_step_rotation_rad = max_rot
        self.min_rows = int(min_rows)
        self.excitation_rcond = excitation_rcond
        self.eps = eps
        if max_relative_std is not None:
            max_relative_std = float(max_relative_std)
            if not (max_relative_std > 0.0 and math.isfinite(max_relative_std)):
                raise ValueError(
                    f"max_relative_std: expected a positive number or None, got {max_relative_std!r}"
                )
        self.max_relative_std = max_relative_std
        self.prior: InertialParameters | None = None
        if prior is not None:
            self.prior = InertialParameters.coerce(prior, "prior")
            if self.consistency != "none":
                self.prior.require_consistent("prior")
        self._detector = (
            ResidualChangeDetector(
                change_threshold,
                change_confirm,
                cusum_threshold=math.inf if change_cusum is None else change_cusum,
                relative_floor=change_relative_floor,
            )
            if self.detect_changes
            else None
        )
        #: confirmed parameter changes (change detection), oldest first
        self.changes: list[ChangeEvent] = []
        #: blocks held out of the fit by the change test / dropped after a change (straddling it)
        self.n_held_out = 0
        self.n_dropped = 0
        #: recall: ``(t, t_change_of_the_stored_fit)`` for every resumed earlier fit
        self.recall_fits = bool(recall_fits)
        self.recalls: list[tuple[float, float]] = []
        #: recall: ``(fit, last good π, t_change, IV sums or None)`` of earlier parameter states
        self._bank: list[tuple[RecursiveQR, FloatArray | None, float, LaggedInstruments | None]] = []
        #: declared changes (declare_change) not yet applied in the stream, and all of them (for the
        #: replay of smooth="auto")
        self._declared: deque[float] = deque()
        self._declared_all: list[float] = []
        self._candidates: list[list[Any]] = []
        self._qr = RecursiveQR(10, forgetting)
        # pose smoothing: "pending" (auto, deciding), "on" (a PoseSmoother) or None (poses as given)
        self.smoothing_window: int | None = None
        self.smoothing_delay = 0
        self.smoothing_messages: list[str] = []
        self._smoother: PoseSmoother | None = None
        self._smooth_state: str | None = None
        self._delayed: deque[tuple[float, list[float], list[float] | None]] = deque(maxlen=1)
        self._auto_buffer: list[tuple[float, list[float], list[float], list[float] | None]] = []
        self._auto_com_offset = None if self.prior is None else float(np.linalg.norm(self.prior.com_B))
        if isinstance(self.smooth, int):
            self._set_smoothing(self.smooth)
        elif self.smooth == "auto" and method != "fd":
            self._smooth_state = "pending"
        self._sdp = _SdpAdapter(eps, sdp_solver)
        self._lazy: tuple[EstimateResult, EstimateResult] | None = None  # (latest, its consistent estimate)
        self._last_consistent: FloatArray | None = None
        #: the most recent rejected steps (at most :data:`MAX_REJECTED_RECORDS`; all of them are
        #: counted in :attr:`n_rejected_steps`)
        self.rejected_steps: deque[RejectedStep] = deque(maxlen=MAX_REJECTED_RECORDS)
        self.n_rejected_steps = 0
        self.keep_rows = bool(keep_rows)
        self.rows: list[tuple[float, FloatArray, FloatArray]] = []
        self._reset_stream()
        self._last_good: FloatArray | None = None
        self._excited = False
        self._fallback_pi = None if self.prior is None else self.prior.pi
        self._latest = self._make_fallback_result(None, Status.WARMING_UP, ())

    # ------------------------------------------------------------------ state
    def _reset_stream(self) -> None:
        """Empty the sample history (the QR is not touched)."""
        self._n = 0  # samples in the stencils (after smoothing: lags the input by the delay)
        self._n_raw = 0  # samples received
        self._t0 = 0.0  # time of sample 0 of this stream
        self._drop_until_node = -1  # change detection: blocks of nodes <= this are dropped
        self._signal_sum = 0.0  # change detection: Σ λ^j ‖T̄‖² of the blocks seen (model-error floor)
        self._signal_rows = 0.0
        self._run_start_node = -1  # node of the first block of the current run of failures
        self._recent: deque[tuple[int, FloatArray, FloatArray]] = deque(maxlen=_RECENT_BLOCKS)
        self._pre_excursion: tuple[Any, int] | None = None
        if self._detector is not None:
            self._detector.clear()
        if getattr(self, "_smoother", None) is not None:
            self._smoother.reset()
        self._delayed = deque(maxlen=self.smoothing_delay + 1)
        self._auto_buffer = []
        self._t_prev: float | None = None
        # rings indexed by sample number modulo their length (plain lists: the hot path)
        self._poses: list[list[float] | None] = [None] * 3  # pose of sample j (for the scalar kernel)
        self._twists: list[list[float] | None] = [None] * 2
        self._step_ok = [False] * 4  # validity of step k → k+1, stored at k
        self._w_pending: list[float] | None = None  # the newest wrench, not yet in any stencil
        self._in_rejected_run = False
        # The shift register of _REGISTER as a ring: sample j writes its slot at row j mod n (no
        # shifting); the block matrix rotated to match (_rotated_block_matrices) reads it in place.
        n_slots, width = _REGISTER[self.method]
        self._n_slots = n_slots
        self._register = np.zeros((n_slots, width))
        self._gather = _GATHER[self.method]
        self._u = np.empty(int(self._gather[0][-1]) + 2)  # u = [z…, W (6), 1.0] of _slot_gather
        self._block = np.empty((6, 11))
        self._make_views()

    def _make_views(self) -> None:
        """The hot path's views into ``_register`` and ``_block`` and the shared block matrices
        (rebuilt after unpickling)."""
        self._register_flat = self._register.reshape(-1)
        self._M_rot = _rotated_block_matrices(self.method, self.h)
        self._block_flat = self._block.reshape(66)
        self._block_H = self._block[:, :10]
        self._block_T = self._block[:, 10]

    _VIEWS = ("_register_flat", "_block_flat", "_block_H", "_block_T", "_M_rot")

    def __getstate__(self) -> dict[str, Any]:
        # Views would be pickled as independent copies (the hot path would then write into dead
        # arrays): drop them and rebuild them from their bases in __setstate__.
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._make_views()

    def reset(self, keep_estimate: bool = True) -> None:
        """Forget every row and the sample history (the next sample starts a new stream).

        With ``keep_estimate`` the last good estimate (else the prior) is returned until the new
        data determine π again; otherwise only the prior is.  Rejected-step records are kept.
        """
        if not keep_estimate:
            self._last_good = None
            self._last_consistent = None
        self._qr.reset()
        if self._iv is not None:
            self._iv.reset()
        self._excited = False
        self._bank = []
        self._candidates = []
        self._declared, self._declared_all = deque(), []
        self._reset_stream()  # also clears the change detector's run
        self._latest = self._make_fallback_result(self._latest.t, Status.WARMING_UP, ())

    @property
    def n_samples(self) -> int:
        return self._n_raw

    @property
    def n_rows(self) -> int:
        return self._qr.n_rows

    @property
    def estimate(self) -> EstimateResult:
        """The latest :class:`EstimateResult` (also returned by :meth:`update`)."""
        return self._latest

    # ------------------------------------------------------------------ information and consistency
    def _scaled_R(self, scale: ArrayLike | None) -> FloatArray:
        R = self._qr.R
        if scale is None:
            return R
        s = np.asarray(scale, dtype=float)
        if s.shape != (10,) or not np.all(np.isfinite(s)):
            raise ValueError(f"scale: expected 10 finite column scales (one per entry of pi), got {s.shape}")
        return R * s

    def fit_factors(self) -> tuple[FloatArray, FloatArray]:
        """Copies of the least-squares fit's ``(R, z)`` (R 10×10 upper triangular, z (10,)): the
        fit's cost is ``‖Rπ − z‖² + rss`` (docs/estimation.md#recursive-qr)."""
        return self._qr.R, self._qr.z

    def information_matrix(self, scale: ArrayLike | None = None) -> FloatArray:
        """``S RᵀR S`` (10×10): the forgetting-weighted Gram matrix ``Σ λ^j H̄ᵀH̄`` of the rows in the
        fit (wrench units), with ``S = diag(scale)`` if given (e.g. typical sizes of π's entries);
        zeros before any row (docs/information.md#fisher-information)."""
        R = self._scaled_R(scale)
        return R.T @ R

    def information_singular_values(self, scale: ArrayLike | None = None) -> FloatArray:
        """Singular values (10,, descending) of ``R S``: their squares are the eigenvalues of
        :meth:`information_matrix` with the same ``scale``."""
        return np.linalg.svd(self._scaled_R(scale), compute_uv=False)

    def consistent_estimate(self, prior: ArrayLike | None = None) -> EstimateResult:
        """A physically consistent estimate of the current fit, computed when read and cached until
        the next :meth:`update` (the point of ``consistency="lazy"``; works in every mode).

        The latest result when it passes the Cholesky test of ``P(π) − εI``; else the SDP
        ``min ‖Rπ − z‖ s.t. P(π) ⪰ εI`` on the fit's (R, z) (docs/consistency.md#the-sdp), with
        ``prior`` as the pull in unexcited directions and the fallback (default: the last consistent
        estimate, else the estimator's prior).  If the latest result is not a fit from data, or the
        solve fails (status SOLVER_FAILURE), the fallback is returned with ``from_data`` False.
        """
        latest = self._latest
        cached = self._lazy
        if cached is not None and cached[0] is latest:
            return cached[1]
        if prior is not None:
            fallback: FloatArray | None = InertialParameters.coerce(prior, "prior").pi
        elif self._last_consistent is not None:
            fallback = self._last_consistent
        else:
            fallback = self._fallback_pi
        out = self._consistent_of(latest, fallback)
        if out.from_data:
            self._last_consistent = out.pi
        self._lazy = (latest, out)
        return out

    def _consistent_of(self, latest: EstimateResult, fallback: FloatArray | None) -> EstimateResult:
        if self.consistency == "always":  # every result is consistent already
            return latest
        if not latest.from_data or latest.pi is None:
            return dataclasses.replace(latest, pi=fallback, from_data=False, R=None)
        ok = latest.ls_consistent
        if ok is None:
            ok = _is_pd_pseudo_inertia(latest.pi.tolist(), self.eps)
        if ok:
            return latest
        iv = None if self._iv is None else self._iv.factors()
        pi = self._sdp.solve_lazy(self._qr, iv, latest.pi, fallback)
        if pi is None:
            return dataclasses.replace(
                latest,
                pi=fallback,
                status=Status.SOLVER_FAILURE,
                from_data=False,
                R=None,
                warnings=(*latest.warnings, f"SDP solver failure at t = {latest.t:.6g} s"),
            )
        return dataclasses.replace(latest, pi=pi, constraint_active=True)

    @property
    def solver_stats(self) -> SolverStats:
        """Counts and total time of the SDP solves so far (:class:`SolverStats`)."""
        return self._sdp.stats()

    @property
    def detector_statistics(self) -> DetectorStatistics | None:
        """The change detector's statistics (:class:`DetectorStatistics`), None without
        ``detect_changes``."""
        det = self._detector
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

    @property
    def n_banked_fits(self) -> int:
        """Fits of earlier parameter states kept for recall (at most 4)."""
        return len(self._bank)

    @property
    def n_recall_candidates(self) -> int:
        """Stored fits currently being tested against the new data after a change."""
        return len(self._candidates)

    @property
    def n_pending_declared(self) -> int:
        """Declared changes not yet applied in the (possibly delayed) sample stream."""
        return len(self._declared)

    @property
    def n_buffered_samples(self) -> int:
        """Samples held by the smoothing front end (the delay line and the ``smooth="auto"`` buffer)."""
        return len(self._delayed) + len(self._auto_buffer)

    @property
    def _fallback(self) -> FloatArray | None:
        return self._last_good if self._last_good is not None else self._fallback_pi

    # ------------------------------------------------------------------ update
    def update(
        self, t: float, pose: ArrayLike, wrench_B: ArrayLike, twist_B: ArrayLike | None = None
    ) -> EstimateResult:
        """Add the sample at time ``t`` [s]: ``pose = [p_I, q_IB]`` (7,), the commanded body wrench
        ``[τ_B; F_B]`` (6,) held over ``[t, t + h)`` and optionally the body twist ``[ω_B; v_B]`` (6,).

        Returns the new :class:`EstimateResult`.  Raises ValueError (state unchanged) for a bad
        shape, a non-finite value, a quaternion norm off by more than 1e-3, a missing twist for
        ``method="fd"``, or a time that does not follow the previous one by ``h``.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t: expected a finite time in seconds, got {t!r}")
        if self._t_prev is not None and not abs(t - self._t_prev - self.h) <= TIME_STEP_RTOL * self.h:
            raise ValueError(
                f"t: expected {self._t_prev + self.h!r} (previous t + h = {self.h!r} s, relative "
                f"tolerance {TIME_STEP_RTOL:g}), got {t!r}: samples must be uniform in time"
            )
        p = _sample_list(pose, 7, "pose")
        qn = math.sqrt(p[3] * p[3] + p[4] * p[4] + p[5] * p[5] + p[6] * p[6])
        if abs(qn - 1.0) > QUAT_NORM_TOL:
            raise ValueError(
                f"pose: quaternion q_IB = pose[3:7] has norm {qn:.6g}, expected a unit quaternion "
                f"[w, x, y, z] (tolerance {QUAT_NORM_TOL:g})"
            )
        if qn != 1.0:
            p[3:] = [p[3] / qn, p[4] / qn, p[5] / qn, p[6] / qn]
        wrench = _sample_list(wrench_B, 6, "wrench_B")  # a list: a copy of the caller's values
        twist = None if twist_B is None else _sample_list(twist_B, 6, "twist_B")
        if twist is None and self.method == "fd":
            raise ValueError("twist_B: method 'fd' needs the body twist [omega_B; v_B] (6,) at every sample")
        # ---- accepted
        self._t_prev = t
        self._n_raw += 1
        if self._smooth_state is None:
            return self._ingest(t, p, wrench, twist)
        result = self._smooth_stage(t, p, wrench, twist)
        result.t = t
        return result

    def _ingest(
        self, t: float, p: list[float], wrench: list[float], twist: list[float] | None
    ) -> EstimateResult:
        """Add a validated sample (after smoothing, if any) to the regressor stencils and the fit."""
        j = self._n
        self._n = j + 1
        poses, twists, step_ok = self._poses, self._twists, self._step_ok
        poses[j % 3] = p
        twists[j % 2] = twist
        w_prev, self._w_pending = self._w_pending, wrench
        if j == 0:
            self._t0 = t
            self._latest = self._make_fallback_result(t, Status.WARMING_UP, ())
            return self._latest
        messages: list[str] = []
        z_f, angle = _relative_pose_z(poses[(j - 1) % 3], p)
        twist_prev = twists[(j - 1) % 2]
        if angle <= self.max_step_rotation_rad and (twist is None or twist_prev is None):
            ok = True  # fast path of _check_step
            self._in_rejected_run = False
        else:
            ok = self._check_step(t - self.h, t, angle, twist_prev, twist, messages)
        step_ok[(j - 1) % 4] = ok
        method = self.method
        if method == "fd":
            inv_h = 1.0 / self.h
            u = [1.0, *twist_prev, *[(b - a) * inv_h for a, b in zip(twist_prev, twist, strict=True)]]
            complete = ok
        elif method == "dqvi":
            u = z_f
            # node k = j − 1: steps k−1, k
            complete = j >= 2 and ok and step_ok[(j - 2) % 4]
        else:
            z_g = _relative_pose_z(poses[(j - 2) % 3], p)[0] if j >= 2 else _ZERO8
            u = z_f + z_g
            # node k = j − 2: steps k−2 … k+1 (step_ok[j % 4] holds step j − 4)
            complete = j >= 4 and ok and step_ok[(j - 2) % 4] and step_ok[(j - 3) % 4] and step_ok[j % 4]
        # this sample's slot of the register (module doc: the products p(z) and the wrench W_{j−1})
        slot = j % self._n_slots
        u_arr = self._u
        u_arr[:] = u + w_prev + _ONE  # (a preallocated buffer: faster than np.array of the list)
        np.multiply(u_arr[self._gather[0]], u_arr[self._gather[1]], out=self._register[slot])
        if complete:
            self._M_rot[slot].dot(self._register_flat, out=self._block_flat)
            declared = None
            if self._declared:
                declared = self._apply_declared(t, j - _NODE_LAG[method], messages)
                if declared is not None:  # this block sees the new body through its stencil: not fitted
                    self.n_dropped += 1
                    self._latest = self._make_fallback_result(t, Status.WARMING_UP, messages)
                    self._latest.change = declared
                    return self._latest
            if self._detector is not None:
                self._latest = self._fit_block_detecting(t, j - _NODE_LAG[method], messages)
                return self._latest
            if j - _NODE_LAG[method] <= self._drop_until_node:  # may straddle a declared change
                self.n_dropped += 1
                self._latest = self._replace_status(t, None, messages)
                return self._latest
            if not self._add_block(self._qr, t, messages):
                self._latest = self._replace_status(t, None, messages)
                return self._latest
            if self._iv is not None:
                self._iv.add(self._block_H, self._block_T, self._iv_lag())
            if self.keep_rows:
                node_t = t - _NODE_LAG[method] * self.h
                self.rows.append((node_t, self._block_H.copy(), self._block_T.copy()))
            self._latest = self._solve(t, messages)
        elif not ok or j >= _FIRST_ROW_SAMPLE[method]:
            self._latest = self._replace_status(t, Status.REJECTED_STEP, messages)
        else:
            self._latest = self._replace_status(t, None, messages)
        return self._latest

    def _add_block(self, qr: RecursiveQR, t: float, messages: list[str]) -> bool:
        """Add the block in ``self._block`` to ``qr``; False (and a message) if it is not fitted.

        A block whose squared entries sum to a finite value goes through the unchecked update
        (its QR cannot overflow then); anything else (non-finite or overflowing rows from absurd
        inputs) through the checked :meth:`RecursiveQR.update`, which rolls back and raises.
        """
        flat = self._block_flat
        if math.isfinite(flat.dot(flat)):  # (ndarray.dot: ≈ 2 µs cheaper than ``@`` here)
            try:
                qr.update_unchecked(self._block)
            except ValueError as exc:  # not expected for such a block; the factor is invalid now
                qr.reset()
                self._excited = False
                messages.append(f"t = {t:.6g} s: regressor block not fitted ({exc}); the fit was reset")
                return False
            return True
        try:
            qr.update(self._block_H, self._block_T)
        except ValueError as exc:  # non-finite row (overflow of absurd inputs): not fitted
            messages.append(f"t = {t:.6g} s: regressor block not fitted ({exc})")
            return False
        return True

    def _begin_new_fit(self, event: ChangeEvent, drop_until_node: int) -> None:
        """A change (detected or declared): record it, bank the current fit for recall, and start a
        new fit; blocks of nodes up to ``drop_until_node`` (which may straddle it) are dropped."""
        self.changes.append(event)
        self._drop_until_node = max(self._drop_until_node, drop_until_node)
        if self._detector is not None:
            self._detector.clear()
        if self.recall_fits and self._excited:
            iv_copy = None if self._iv is None else self._iv.copy()
            self._bank.insert(0, (self._qr.copy(), self._last_good, event.t_change, iv_copy))
            del self._bank[_BANK_SIZE:]
            # the fits before the previous ones, as candidates for the new data (not this one)
            self._candidates = self._bank_candidates()
        else:
            self._candidates = []
        self._qr.reset()
        if self._iv is not None:
            self._iv.reset()
        self._excited = False
        self._recent.clear()
        self._pre_excursion = None

    def declare_change(self, t_change: float | None = None) -> None:
        """Tell the estimator that the body changed at ``t_change`` [s] (default: the time of the
        latest sample), e.g. from a gripper's contact switch at a commanded grasp or release.

        The change is applied in the sample stream (after any smoothing delay): blocks whose
        stencils end by ``t_change`` stay in the current fit, blocks that straddle it are dropped,
        and the first block that sees the new body starts a new fit, exactly as for a detected
        change (the last good estimate is kept until the new data determine π; the old fit is kept
        for recall; the change is in :attr:`changes` with ``test="declared"``).  Declare promptly:
        blocks fitted before the declaration are not taken back.  Works with or without
        ``detect_changes`` (the detector then restarts from the new fit).
        """
        if self._t_prev is None:
            raise ValueError("declare_change: no sample yet (declare a change after the first update)")
        t_c = self._t_prev if t_change is None else float(t_change)
        if not math.isfinite(t_c):
            raise ValueError(f"t_change: expected a finite time in seconds, got {t_change!r}")
        self._declared.append(t_c)
        self._declared = deque(sorted(self._declared))
        self._declared_all.append(t_c)

    def _apply_declared(self, t: float, node: int, messages: list[str]) -> ChangeEvent | None:
        """Start the new fit of the first pending declared change that the block of ``node`` sees
        (its stencil's last pose sample is after the change); None if there is none."""
        a, b = _STENCIL_SPAN[self.method]
        d = self.smoothing_delay
        h = self.h
        t_c = self._declared[0]
        if not self._t0 + (node + b + 1 + d) * h > t_c + 1e-9 * h:
            return None
        self._declared.popleft()
        # the first node whose stencil (poses from node − a − d on) starts at or after t_c
        first_clean = math.ceil((t_c - self._t0) / h - 1e-9) + a + d
        event = ChangeEvent(
            t_detected=t + d * h,
            t_change=t_c,
            t_first_failure=t_c,
            statistics=(),
            n_held_out=0,
            test="declared",
        )
        self._begin_new_fit(event, first_clean - 1)
        messages.append(
            f"parameter change declared at t = {t_c:.6g} s: the fit restarts and the last good estimate "
            "is kept until the new data determine the parameters"
        )
        return event

    def _iv_lag(self) -> int:
        """The instrument's lag [blocks]: ``instruments`` plus twice the smoothing delay (a smoothed
        pose mixes the raw poses within ± the delay)."""
        assert self.instruments is not None
        return self.instruments + 2 * self.smoothing_delay

    def _bank_candidates(self) -> list[list[Any]]:
        """Recall candidates ``[fit copy, Σ statistic, n blocks, bank index, IV copy or None]``: the
        stored fits before the newest one (the newest is the fit just left)."""
        return [
            [entry[0].copy(), 0.0, 0, i, None if entry[3] is None else entry[3].copy()]
            for i, entry in enumerate(self._bank)
            if i > 0
        ]

    # ------------------------------------------------------------------ pose smoothing
    def _smooth_stage(
        self, t: float, p: list[float], wrench: list[float], twist: list[float] | None
    ) -> EstimateResult:
        """Smoothing path of :meth:`update`: the ``smooth="auto"`` decision, then the streaming
        smoother, whose output (sample ``k − delay``) is paired with that sample's wrench/twist."""
        if self._smooth_state == "pending":
            buf = self._auto_buffer
            buf.append((t, p, wrench, twist))
            core = self._ingest(t, p, wrench, twist)  # provisional: the poses as given
            n = len(buf)
            n_final = auto_smooth_samples(self.h)
            if n == AUTO_EARLY_SAMPLES or n >= n_final:
                window, reason = self._auto_window(n >= n_final)
                if window != "pending":
                    message = f"smooth='auto' at t = {t:.6g} s: {reason}"
                    self.smoothing_messages.append(message)
                    self._auto_buffer = []
                    if window is None:  # the fit already holds every sample, as given
                        self._set_smoothing(None)
                        core.warnings = (*core.warnings, message)
                        return core
                    self._restart_core()
                    self._set_smoothing(window)
                    result = core
                    for sample in buf:  # replay through the smoother (once, at the decision)
                        result = self._push_smoothed(*sample)
                    result.warnings = (*result.warnings, message)
                    return result
            # undecided: the provisional fit is not returned (it may rest on noisy poses)
            return EstimateResult(
                t,
                self._fallback_pi,
                Status.WARMING_UP,
                self._n_raw,
                core.n_rows,
                core.rss,
                core.excitation_rcond,
                False,
                False,
                core.warnings,
            )
        return self._push_smoothed(t, p, wrench, twist)

    def _restart_core(self) -> None:
        """Forget everything the provisional (unsmoothed) fit of the auto decision produced."""
        t_prev, n_raw = self._t_prev, self._n_raw
        self._qr.reset()
        if self._iv is not None:
            self._iv.reset()
        self._excited = False
        self._last_good = self._last_consistent = None
        self._bank, self._candidates = [], []
        self.changes, self.recalls, self.rows = [], [], []
        self.rejected_steps.clear()
        self.n_rejected_steps = 0
        self.n_held_out = self.n_dropped = 0
        if self._detector is not None:
            det = self._detector
            self._detector = ResidualChangeDetector(
                det.threshold,
                det.confirm,
                det.min_dof,
                det.cusum_drift,
                det.cusum_threshold,
                det.relative_floor,
            )
        self._reset_stream()
        self._declared = deque(sorted(self._declared_all))  # re-applied in the replay
        self._t_prev, self._n_raw = t_prev, n_raw
        self._latest = self._make_fallback_result(t_prev, Status.WARMING_UP, ())

    def _push_smoothed(
        self, t: float, p: list[float], wrench: list[float], twist: list[float] | None
    ) -> EstimateResult:
        smoother = self._smoother
        assert smoother is not None
        self._delayed.append((t, wrench, twist))  # maxlen delay + 1: samples k − delay … k
        out = smoother.push(p)
        if out is None:
            return self._replace_status(t, None, [])
        t_s, w_s, tw_s = self._delayed.popleft()
        return self._ingest(t_s, out.tolist(), w_s, tw_s)

    def _motion_segment(self, poses: FloatArray, jump_times: list[float]) -> FloatArray:
        """The buffered poses for the motion spectrum of the auto rule: with declared changes or
        detected twist jumps (``jump_times``, :func:`adaptive.smoothing.detect_velocity_jumps`) in
        the buffer, the longest stretch between them (3 samples away from each): the twist jump of a
        grasp would otherwise look like broadband acceleration and shrink the chosen window."""
        times = np.array([b[0] for b in self._auto_buffer])
        cuts = sorted(t_c for t_c in (*self._declared_all, *jump_times) if times[0] < t_c < times[-1])
        if not cuts:
            return poses
        edges = [0, *[int(np.searchsorted(times, t_c)) for t_c in cuts], len(times)]
        margin = 3
        pieces = [
            (lo + (margin if i else 0), hi - (margin if i < len(edges) - 2 else 0))
            for i, (lo, hi) in enumerate(itertools.pairwise(edges))
        ]
        lo, hi = max(pieces, key=lambda p: p[1] - p[0])
        return poses[lo:hi] if hi - lo >= 16 else poses

    def _auto_window(self, final: bool) -> tuple[int | str | None, str]:
        """``smooth="auto"``: no smoothing when the poses are exact, or when the model of
        :func:`adaptive.smoothing.choose_smoothing` predicts that pose noise costs less than
        :data:`AUTO_MIN_ERROR` without smoothing; else the window that model picks (decided on the
        first :data:`AUTO_SMOOTH_SECONDS` of samples; exact-looking data already after
        :data:`AUTO_EARLY_SAMPLES`).  Returns ``(window or None, reason)`` or ``("pending", "")``."""
        poses = np.array([b[1] for b in self._auto_buffer])
        noise = estimate_pose_noise(poses, self.h)
        sp, sa = noise.sigma_position_m, noise.sigma_attitude_rad
        text = f"pose noise {sp:.3g} m, {sa:.3g} rad"
        if sp < EXACT_POSE_THRESHOLD and sa < EXACT_POSE_THRESHOLD:
            return None, f"{text}: exact poses, no smoothing"
        accel_noise = 3.0 * max(sp, sa) / (self.h * self.h)
        if accel_noise < AUTO_EXACT_ACCEL:
            return None, f"{text}: acceleration noise {accel_noise:.2g} < {AUTO_EXACT_ACCEL:g}, no smoothing"
        if not final:
            return "pending", ""

        # undeclared changes (a grasp the gripper did not report) show as twist jumps: the motion
        # spectrum and the first fit below must not straddle them either
        jump_times = [self._auto_buffer[int(c)][0] for c in detect_velocity_jumps(poses, self.h, sp, sa)]
        segment = self._motion_segment(poses, jump_times)
        motion = estimate_motion_scale(segment, self.h, sp, sa, split_at_jumps=False)
        kappa = com_bias_weight(motion, self._auto_com_offset)
        stencil = "dqvi4" if self.method == "dqvi4" else "dqvi"
        args = (sp, sa, self.h, motion, 3, 1, len(poses), stencil, kappa)
        e_none = smoothing_error_model(None, *args).total
        limit = AUTO_MIN_ERROR
        if e_none < limit:
            return None, f"{text}: predicted error without smoothing {e_none:.2g} < {limit:g}, no smoothing"

        def choose(bias_weight: float) -> int | None:
            return choose_smoothing(
                sp,
                sa,
                self.h,
                motion,
                3,
                1,
                n_samples=len(poses),
                max_window=auto_max_window(self.h),
                stencil=stencil,
                bias_weight=bias_weight,
            )

        window = choose(kappa)
        com_source = "prior"
        if window is not None and self._auto_com_offset is None:
            # no prior: |r| from a first fit of the buffered samples smoothed with that window
            # (with the changes declared in the buffer, so that a fit across a grasp does not invent
            # a large |r|)
            trial = OnlineEstimator(
                self.method, self.h, smooth=window, max_step_rotation_rad=self.max_step_rotation_rad
            )
            pending = sorted({*self._declared_all, *jump_times})
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RejectedStepWarning)
                for sample in self._auto_buffer:
                    trial.update(sample[0], sample[1], sample[2], sample[3])
                    while pending and pending[0] <= sample[0] + 1e-9 * self.h:
                        trial.declare_change(pending.pop(0))
            first = trial.estimate
            params = first.params
            rel = first.relative_std
            if params is not None and rel is not None:
                r = float(np.linalg.norm(params.com_B))
                se = rel["com_m"]
                if r > AUTO_COM_SIGNIFICANCE * se:
                    window = choose(com_bias_weight(motion, r))
                    com_source = f"a first fit, |r| = {r:.3g} m (standard error {se:.2g} m)"
                else:  # r is indistinguishable from 0: no CoM bias weight (κ = 1, the window above)
                    com_source = (
                        f"a first fit, |r| = {r:.3g} m, not distinguishable from 0 (standard error "
                        f"{se:.2g} m): CoM bias weight 1"
                    )
            else:
                com_source = "none"
        text += f", CoM offset from {com_source}"
        if window is None:
            return None, f"{text}: no smoothing (the error model prefers none)"
        return window, f"{text}: smoothing window {window} (rows delayed by {window // 2} samples)"

    def _set_smoothing(self, window: int | None) -> None:
        self.smoothing_window = window
        if window is None:
            self._smooth_state = None
            self._smoother = None
            self.smoothing_delay = 0
        else:
            self._smooth_state = "on"
            self._smoother = PoseSmoother(window)
            self.smoothing_delay = self._smoother.delay
            self._delayed = deque(maxlen=self.smoothing_delay + 1)

    def _fit_block_detecting(self, t: float, node: int, messages: list[str]) -> EstimateResult:
        """Change detection path of :meth:`update`: test the new block (in ``self._block``) against
        the fit, then add it, hold it out, or restart the fit (:mod:`adaptive.changes`)."""
        det = self._detector
        assert det is not None
        node_t = self._t0 + node * self.h
        # the rows' signal power P_T (mean square of T̄ per row, with forgetting): the detector's
        # model-error floor (adaptive.changes, relative_floor)
        T = self._block_T
        lam = self.forgetting
        self._signal_sum = lam * self._signal_sum + float(T.dot(T))
        self._signal_rows = lam * self._signal_rows + 6.0
        if node <= self._drop_until_node:  # may straddle the change just detected
            self.n_dropped += 1
            return self._replace_status(t, None, messages)
        if self._candidates:
            recalled = self._test_candidates(t, messages)
            if recalled is not None:
                return recalled
        qr = self._qr
        rows_before = qr.effective_rows
        rss_before = qr.rss
        state = qr.snapshot() if self._excited else None
        if not self._add_block(qr, t, messages):
            return self._replace_status(t, None, messages)
        verdict = Verdict.UNTESTED
        if state is not None:
            delta = qr.rss - self.forgetting * rss_before
            verdict = det.test(
                delta,
                self.forgetting * rss_before,
                self.forgetting * rows_before - 10.0,
                6,
                node_t,
                self._signal_sum / self._signal_rows,
            )
        else:
            det.clear()
        if det.excursion_started:
            self._pre_excursion = (state, node)  # the fit before the CUSUM's excursion began
        if verdict is Verdict.UNTESTED or verdict is Verdict.PASS:
            if self.keep_rows:
                self.rows.append((node_t, self._block_H.copy(), self._block_T.copy()))
            self._recent.append((node, self._block_H.copy(), self._block_T.copy()))
            if self._iv is not None:
                self._iv.add(self._block_H, self._block_T, self._iv_lag())
            return self._solve(t, messages)
        assert state is not None
        if verdict is Verdict.DRIFT:
            return self._restart_after_drift(t, node, state, messages)
        qr.restore(state)  # held out (and stays out)
        self.n_held_out += 1
        if len(det.run) == 1:
            self._run_start_node = node
        if verdict is Verdict.FAIL:
            return self._replace_status(t, None, messages)
        # confirmed: restart the fit after the stencil of the first failing block
        a, b = _STENCIL_SPAN[self.method]
        k_f = self._run_start_node
        d = self.smoothing_delay  # a smoothed pose mixes the raw poses within ±d samples
        event = ChangeEvent(
            t_detected=t + d * self.h,  # t is the (delayed) time of the smoothed stream
            t_change=self._t0 + (k_f + b + d) * self.h,
            t_first_failure=self._t0 + k_f * self.h,
            statistics=tuple(det.run),
            n_held_out=len(det.run),
        )
        self._begin_new_fit(event, k_f + a + b + 2 * d)
        messages.append(
            f"parameter change detected at t = {event.t_detected:.6g} s (near t = {event.t_change:.6g} s); "
            "the fit restarts "
            "and the last good estimate is kept until the new data determine the parameters"
        )
        result = self._make_fallback_result(t, Status.WARMING_UP, messages)
        result.change = event
        return result

    def _restart_after_drift(self, t: float, node: int, state: Any, messages: list[str]) -> EstimateResult:
        """CUSUM alarm: the change began with the excursion's first block k_f; restart the fit with
        the recent blocks whose stencils lie after k_f's (they were fitted into the old fit)."""
        det = self._detector
        assert det is not None
        qr = self._qr
        pre_state, k_f = self._pre_excursion if self._pre_excursion is not None else (state, node)
        a, b = _STENCIL_SPAN[self.method]
        d = self.smoothing_delay
        event = ChangeEvent(
            t_detected=t + d * self.h,
            t_change=self._t0 + (k_f + b + d) * self.h,
            t_first_failure=self._t0 + k_f * self.h,
            statistics=tuple(det.excursion),
            n_held_out=0,
            test="cusum",
        )
        self.changes.append(event)
        drop_until = k_f + a + b + 2 * d
        self._drop_until_node = drop_until  # later blocks may straddle the change too
        det.clear()
        if self.recall_fits and self._excited and pre_state is not None:
            old = qr.copy()
            old.restore(pre_state)
            # (no IV sums before the excursion are kept: a recalled IV fit restarts its sums)
            self._bank.insert(0, (old, self._last_good, event.t_change, None))
            del self._bank[_BANK_SIZE:]
            self._candidates = self._bank_candidates()
        else:
            self._candidates = []
        qr.reset()
        self._excited = False
        self._pre_excursion = None
        reuse = [blk for blk in self._recent if blk[0] > drop_until]
        n_recent = len(self._recent) + 1
        if node > drop_until:
            reuse.append((node, self._block_H.copy(), self._block_T.copy()))
        self._recent.clear()
        if self._iv is not None:
            self._iv.reset()
        for blk in reuse:
            qr.update(blk[1], blk[2])
            self._recent.append(blk)
            if self._iv is not None:
                self._iv.add(blk[1], blk[2], self._iv_lag())
        self.n_dropped += n_recent - len(reuse)
        messages.append(
            f"parameter change detected at t = {event.t_detected:.6g} s by the CUSUM (began near t = "
            f"{event.t_change:.6g} s); the fit restarts from {len(reuse)} recent block(s) after it"
        )
        result = (
            self._solve(t, messages) if reuse else self._make_fallback_result(t, Status.WARMING_UP, messages)
        )
        result.change = event
        return result

    def _test_candidates(self, t: float, messages: list[str]) -> EstimateResult | None:
        """Recall (after a change): test the new block against the stored fits of earlier
        parameter states; once one has explained ``_RECALL_BLOCKS`` new blocks with a mean
        normalised innovation below ``_RECALL_MEAN`` (and none above the threshold) it becomes the
        fit again, with the new blocks added.  Returns the new result then, else None."""
        det = self._detector
        assert det is not None
        lam = self.forgetting
        keep = []
        for cand in self._candidates:
            cqr = cand[0]
            rows_before, rss_before = cqr.effective_rows, cqr.rss
            try:
                cqr.update(self._block_H, self._block_T)
            except ValueError:
                continue
            if cand[4] is not None:
                cand[4].add(self._block_H, self._block_T, self._iv_lag())
            s = det.statistic(
                cqr.rss - lam * rss_before,
                lam * rss_before,
                lam * rows_before - 10.0,
                6,
                self._signal_sum / self._signal_rows,
            )
            if not s <= det.threshold:
                continue
            cand[1] += s
            cand[2] += 1
            keep.append(cand)
        self._candidates = keep
        done = [c for c in keep if c[2] >= _RECALL_BLOCKS]
        if not done:
            return None
        self._candidates = []
        best = min(done, key=lambda c: c[1])
        if best[1] / best[2] >= _RECALL_MEAN:
            return None
        cqr, _, _, index, civ = best
        _, _pi_old, t_old, _ = self._bank.pop(index)
        # the current (young) fit's rows are a subset of the new blocks the candidate absorbed
        self._qr = cqr
        if self._iv is not None:
            if civ is not None:
                self._iv = civ
            else:
                self._iv.reset()
        self._excited = False
        self.recalls.append((t, t_old))
        messages.append(
            f"t = {t:.6g} s: the new data match the parameters fitted before t = {t_old:.6g} s; that fit "
            f"is resumed ({_RECALL_BLOCKS} new blocks, mean normalised innovation {best[1] / best[2]:.3g})"
        )
        if self.keep_rows:
            self.rows.append(
                (t - _NODE_LAG[self.method] * self.h, self._block_H.copy(), self._block_T.copy())
            )
        return self._solve(t, messages)

    def _check_step(
        self,
        t_a: float,
        t_b: float,
        angle: float,
        twist_a: list[float] | None,
        twist_b: list[float] | None,
        messages: list[str],
    ) -> bool:
        omega_h = None
        if twist_a is not None and twist_b is not None:
            ax, ay, az = twist_a[:3]
            bx, by, bz = twist_b[:3]
            omega_h = self.h * math.sqrt(max(ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz))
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
            return True
        self.rejected_steps.append(RejectedStep(t_a, t_b, angle, omega_h, reason))
        self.n_rejected_steps += 1
        msg = f"rejected step t = {t_a:.6g} .. {t_b:.6g} s ({reason}); rows touching it not formed"
        messages.append(msg)
        if not self._in_rejected_run:
            warnings.warn(msg, RejectedStepWarning, stacklevel=3)
        self._in_rejected_run = True
        return False

    # ------------------------------------------------------------------ solving
    def _solve(self, t: float, messages: list[str]) -> EstimateResult:
        qr = self._qr
        n_rows = qr.n_rows
        if n_rows < self.min_rows:
            return self._make_fallback_result(t, Status.WARMING_UP, messages)
        R_view, z = qr.factors_view()  # z: read-only, valid until the next update
        R = R_view.copy(order="C")  # kept by the result; C order, so R.T is LAPACK's lower factor
        sticky = self._excited and self.forgetting == 1.0
        if sticky and self._n % _RCOND_REPORT_EVERY != 0:
            # Without forgetting the information matrix RᵀR only grows (in the PSD order) as rows are
            # added, so once the data determine π they keep doing so: skip the test (hot path).
            rcond = self._latest.excitation_rcond
            pi, info = _dtrtrs(R.T, z, 1, 1)  # lower, trans (positional: cheaper in f2py)
        else:
            # Column-equilibrated R (units-independent conditioning); π = D⁻¹ (R D⁻¹)⁻¹ z.
            d = np.sqrt(np.einsum("ij,ij->j", R, R))
            dl = d.tolist()
            if not min(dl) > 1e-150 * max(dl):
                return self._make_fallback_result(t, Status.INSUFFICIENT_EXCITATION, messages, 0.0)
            Rs = R / d
            # Rs is C-ordered, so Rs.T is the Fortran-ordered lower factor: no copies in LAPACK.
            rcond, info = _dtrcon(Rs.T, "I", "L", "N")
            rcond = float(rcond) if info == 0 else 0.0
            if not sticky and (rcond < self.excitation_rcond or rcond == 0.0):
                self._excited = False
                return self._make_fallback_result(t, Status.INSUFFICIENT_EXCITATION, messages, rcond)
            y, info = _dtrtrs(Rs.T, z, 1, 1)
            pi = y / d
        pi_list = pi.tolist()
        if info != 0 or not math.isfinite(sum(pi_list)):  # NaN or ±inf (a sum of them is not finite)
            return self._make_fallback_result(t, Status.INSUFFICIENT_EXCITATION, messages, rcond)
        self._excited = True
        rss = qr.rss
        if self._iv is not None:  # instrumental variables: the same tests, the IV factors from here on
            iv = self._iv.factors()
            if iv is None:
                return self._make_fallback_result(t, Status.WARMING_UP, messages, rcond)
            R_ls, z_ls = R, z
            R, z = iv
            pi, info = _dtrtrs(R, z, 0, 0)
            pi_list = pi.tolist()
            if info != 0 or not math.isfinite(sum(pi_list)):
                return self._make_fallback_result(t, Status.INSUFFICIENT_EXCITATION, messages, rcond)
            r_ls = R_ls.dot(pi) - z_ls
            rss += float(r_ls.dot(r_ls))  # the residual of all rows at the IV estimate
        if self.max_relative_std is not None:
            trial = EstimateResult(
                t,
                pi,
                Status.CONVERGED,
                self._n_raw,
                n_rows,
                rss,
                rcond,
                False,
                True,
                (),
                R,
                noise_inflation=self._noise_inflation,
            )
            rel = trial.relative_std
            if rel is None or max(rel["inertia"], rel["mass"]) > self.max_relative_std:
                return self._make_fallback_result(t, Status.WARMING_UP, messages, rcond)
        active = False
        ls_ok = None
        mode = self.consistency
        if mode == "always":
            if not _is_pd_pseudo_inertia(pi_list, self.eps):
                active, ls_ok = True, False
                pi_sdp, status = self._sdp.solve(R, z.copy(), pi)  # z: a view of the live factor
                # the SDP's answer must itself pass a strict Cholesky test of P(π)
                if pi_sdp is None or not _is_pd_pseudo_inertia(pi_sdp.tolist(), 0.0):
                    messages.append(f"SDP solver failure at t = {t:.6g} s ({status})")
                    return self._make_fallback_result(t, Status.SOLVER_FAILURE, messages, rcond)
                pi = pi_sdp
            else:
                ls_ok = True
            self._last_good = pi
        else:
            if mode == "lazy":
                ls_ok = _is_pd_pseudo_inertia(pi_list, self.eps)
            if pi[9] != 0.0:
                self._last_good = pi
        return EstimateResult(  # positional: cheaper (hot path)
            t,
            pi,
            Status.CONVERGED,
            self._n_raw,
            n_rows,
            rss,
            rcond,
            active,
            True,
            tuple(messages) if messages else (),
            R,
            None,
            self._noise_inflation,
            ls_ok,
        )

    def _make_fallback_result(
        self, t: float | None, status: Status, messages: Any, rcond: float = 0.0
    ) -> EstimateResult:
        return EstimateResult(
            t,
            self._fallback,
            status,
            self._n_raw,
            self._qr.n_rows,
            self._qr.rss,
            rcond,
            False,
            False,
            tuple(messages),
        )

    def _replace_status(self, t: float, status: Status | None, messages: list[str]) -> EstimateResult:
        """The previous result re-stamped with time t (no new rows this sample)."""
        prev = self._latest
        return EstimateResult(
            t,
            prev.pi,
            prev.status if status is None else status,
            self._n_raw,
            prev.n_rows,
            prev.rss,
            prev.excitation_rcond,
            prev.constraint_active,
            prev.from_data,
            tuple(messages),
            prev.R,
            None,
            prev.noise_inflation,
            prev.ls_consistent,
        )


def _is_pd_pseudo_inertia(pi: list[float], eps: float) -> bool:
    """True iff ``P(π) − eps I`` is positive definite (4×4 Cholesky in scalar arithmetic); π as a
    list of 10 floats."""
    jxx, jyy, jzz, jxy, jxz, jyz, hx, hy, hz, m = pi
    half = 0.5 * (jxx + jyy + jzz)
    a00, a11, a22, a33 = half - jxx - eps, half - jyy - eps, half - jzz - eps, m - eps
    a10, a20, a21, a30, a31, a32 = -jxy, -jxz, -jyz, hx, hy, hz
    if not a00 > 0.0:
        return False
    l00 = math.sqrt(a00)
    l10, l20, l30 = a10 / l00, a20 / l00, a30 / l00
    d1 = a11 - l10 * l10
    if not d1 > 0.0:
        return False
    l11 = math.sqrt(d1)
    l21, l31 = (a21 - l20 * l10) / l11, (a31 - l30 * l10) / l11
    d2 = a22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return False
    l22 = math.sqrt(d2)
    l32 = (a32 - l30 * l20 - l31 * l21) / l22
    d3 = a33 - l30 * l30 - l31 * l31 - l32 * l32
    return d3 > 0.0


def _pseudo_inertia(pi: FloatArray) -> FloatArray:
    """``P(π)`` without validation (hot path); equals :func:`adaptive.inertia.pseudo_inertia`."""
    jxx, jyy, jzz, jxy, jxz, jyz, hx, hy, hz, m = pi.tolist()
    half = 0.5 * (jxx + jyy + jzz)
    return np.array(
        [
            [half - jxx, -jxy, -jxz, hx],
            [-jxy, half - jyy, -jyz, hy],
            [-jxz, -jyz, half - jzz, hz],
            [hx, hy, hz, m],
        ]
    )


def _validate_smooth(smooth: Any) -> str | int:
    if isinstance(smooth, str):
        text = smooth.strip().lower()
        if text in ("auto", "none"):
            return text
        try:
            smooth = int(text)
        except ValueError:
            raise ValueError(
                f"smooth: expected 'auto', 'none' or an odd window length >= 5, got {smooth!r}"
            ) from None
    if isinstance(smooth, (bool, np.bool_)) or not isinstance(smooth, (int, np.integer)):
        raise ValueError(f"smooth: expected 'auto', 'none' or an odd window length >= 5, got {smooth!r}")
    if smooth < 5 or smooth % 2 == 0:
        raise ValueError(f"smooth: expected an odd window length >= 5, got {smooth!r}")
    return int(smooth)


# ============================================================================ batch convenience
@dataclass(frozen=True, eq=False)
class EstimationRun:
    """Result of :func:`estimate_from_log`: the final result, one result per sample (``trace``),
    the rejected steps, a de-duplicated list of warnings (runs of rejected steps summarised), the
    detected parameter changes and the resumed earlier fits (``(t, t_change)``, change detection)."""

    final: EstimateResult
    trace: list[EstimateResult]
    rejected_steps: list[RejectedStep]
    warnings: list[str]
    method: str
    h: float
    changes: list[ChangeEvent] = field(default_factory=list)
    recalls: list[tuple[float, float]] = field(default_factory=list)
    smoothing_window: int | None = None


def _summarise_rejections(steps: list[RejectedStep], h: float) -> list[str]:
    out: list[str] = []
    run: list[RejectedStep] = []

    def flush() -> None:
        if run:
            worst = max(s.angle_rad for s in run)
            out.append(
                f"rejected {len(run)} step(s) between t = {run[0].t_start:.6g} and {run[-1].t_end:.6g} s "
                f"(first: {run[0].reason}; largest pose rotation {worst:.3g} rad per sample); "
                "rows touching them were not formed"
            )

    for s in steps:
        if run and abs(s.t_start - run[-1].t_end) > 0.5 * h:
            flush()
            run = []
        run.append(s)
    flush()
    return out


def estimate_from_log(log: Any, method: str = "dqvi4", **kwargs: Any) -> EstimationRun:
    """Stream a :class:`~adaptive.logs.RobotLog` (or anything with ``t``, ``poses``, ``wrenches``,
    ``twists``, ``h``) through an :class:`OnlineEstimator` built with ``method`` and ``kwargs``.

    Twists are passed when the log has them (FD needs them; DQVI uses them for the aliasing test).
    Python warnings of rejected steps are suppressed here and summarised in ``warnings``.
    """
    est = OnlineEstimator(method, log.h, **kwargs)
    twists = log.twists
    if method == "fd" and twists is None:
        raise ValueError("twists: method 'fd' needs the twist columns wx,wy,wz,vx,vy,vz in the log")
    trace: list[EstimateResult] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RejectedStepWarning)
        for k in range(len(log.t)):
            trace.append(
                est.update(log.t[k], log.poses[k], log.wrenches[k], None if twists is None else twists[k])
            )
    messages = _summarise_rejections(est.rejected_steps, log.h)
    if trace and trace[-1].status == Status.SOLVER_FAILURE:
        messages.append("the SDP failed at the last sample; the last good estimate was kept")
    return EstimationRun(
        trace[-1] if trace else est.estimate,
        trace,
        list(est.rejected_steps),
        messages,
        method,
        log.h,
        list(est.changes),
        list(est.recalls),
        est.smoothing_window,
    )
