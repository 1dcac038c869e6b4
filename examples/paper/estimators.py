"""The online estimate of every method after every sample of a log, and its errors.

Every estimate is the *online* one, after every sample:
:func:`adaptive.estimator.estimate_from_log` (recursive QR + SDP) for ``dqvi``, ``dqvi4`` and
``fd_forward``.  The second-order FD baselines (``fd_central``, ``fd_midpoint``;
docs/fd.md#fd-schemes), which :class:`~adaptive.estimator.OnlineEstimator` does not offer, stream
the rows of :func:`adaptive.regressors.fd_regressor` (the library's one implementation of the FD
rows) through :class:`~adaptive.recursive.RecursiveQR` and
:class:`~adaptive.sdp.ConsistentLeastSquares`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adaptive.estimator import estimate_from_log
from adaptive.inertia import InertialParameters, group_errors
from adaptive.recursive import RecursiveQR
from adaptive.regressors import fd_regressor
from adaptive.sdp import ConsistentLeastSquares

from .experiment import ALL_METHODS, GROUPS, MIN_ROWS, SimulatedLog

FloatArray = NDArray[np.float64]

__all__ = [
    "FD_TRACE_SCHEMES",
    "OnlineTrace",
    "fd_scheme_trace",
    "final_group_errors",
    "group_error_vector",
    "online_trace",
    "parameter_errors",
]

#: FD schemes whose row at node k is complete at sample k + 1 (the backward row is complete at k).
FD_TRACE_SCHEMES = ("forward", "midpoint", "central")


@dataclass(frozen=True, eq=False)
class OnlineTrace:
    """Per-sample online estimates: ``t`` (n,), ``pi`` (n, 10) (rows without an estimate are 0),
    ``has_estimate`` (n,) bool, and the number of steps the estimator rejected."""

    t: FloatArray
    pi: FloatArray
    has_estimate: NDArray[np.bool_]
    rejected_steps: int = 0

    @property
    def final_pi(self) -> FloatArray:
        """The estimate π (10,) at the last sample; ValueError if there is none."""
        if not self.has_estimate[-1]:
            raise ValueError("trace: no estimate at the final sample")
        return self.pi[-1]


def online_trace(log: SimulatedLog, method: str, **estimator_kwargs: Any) -> OnlineTrace:
    """The online estimate after every sample of ``log`` for ``method`` (see the module doc);
    ``estimator_kwargs`` go to :class:`~adaptive.estimator.OnlineEstimator` (dqvi, dqvi4, fd_forward;
    the composed FD-central/midpoint estimator forms every row)."""
    if method in ("dqvi", "dqvi4", "fd_forward"):
        return _library_trace(log, method, estimator_kwargs)
    if method not in ("fd_central", "fd_midpoint"):
        raise ValueError(f"method: expected one of {list(ALL_METHODS)}, got {method!r}")
    return fd_scheme_trace(log, method.removeprefix("fd_"))


def _library_trace(log: SimulatedLog, method: str, estimator_kwargs: dict[str, Any]) -> OnlineTrace:
    n = len(log.t)
    pi = np.zeros((n, 10))
    has = np.zeros(n, dtype=bool)
    # the experiment feeds the exact poses as given: no pose smoothing, whatever the default
    kwargs = {"smooth": "none", **estimator_kwargs}
    run = estimate_from_log(log, "fd" if method == "fd_forward" else method, **kwargs)
    for k, res in enumerate(run.trace):
        if res.pi is not None:
            pi[k], has[k] = res.pi, True
    return OnlineTrace(log.t, pi, has, len(run.rejected_steps))


def fd_scheme_trace(log: SimulatedLog, scheme: str) -> OnlineTrace:
    """Recursive QR + SDP over the rows of :func:`adaptive.regressors.fd_regressor` for ``scheme``
    (one of :data:`FD_TRACE_SCHEMES`), an estimate at every sample once
    :data:`~paper.experiment.MIN_ROWS` rows are in.  With ``scheme="forward"`` it gives the
    estimates of ``OnlineEstimator("fd")`` at every sample (tests/examples/test_reproduce_paper.py):
    the second-order schemes are the same estimator with other rows."""
    if scheme not in FD_TRACE_SCHEMES:
        raise ValueError(f"scheme: expected one of {FD_TRACE_SCHEMES}, got {scheme!r}")
    n = len(log.t)
    pi = np.zeros((n, 10))
    has = np.zeros(n, dtype=bool)
    rows = fd_regressor(log.twists, log.wrenches[:-1], log.h, scheme)
    qr = RecursiveQR(10)
    solver = ConsistentLeastSquares()
    for node, H, T in zip(rows.nodes, rows.H, rows.T, strict=True):
        qr.update(H, T)
        if qr.n_rows < MIN_ROWS:
            continue
        res = solver.solve_recursive(qr)
        if res.ok and not res.rank_deficient:
            k = node + 1  # the row at node k needs V_{k+1}: known at t_{k+1}
            pi[k], has[k] = res.pi, True
    # a sample completing no row keeps the previous estimate (as the online estimator does)
    for k in range(1, n):
        if not has[k] and has[k - 1]:
            pi[k], has[k] = pi[k - 1], True
    return OnlineTrace(log.t, pi, has, 0)


def parameter_errors(pi: FloatArray, truth: InertialParameters) -> FloatArray:
    """Per-parameter errors (…, 10) of estimates ``pi`` (…, 10) in
    :data:`~paper.experiment.PARAMETER_NAMES` order: ``|θ̂ − θ|/|θ|`` for θ = (J entries, r, m)
    with ``r̂ = (m r)^/m̂`` (docs/experiments.md#error-metrics); absolute where θ = 0."""
    pi = np.asarray(pi, dtype=float)
    theta_hat = np.concatenate([pi[..., :6], pi[..., 6:9] / pi[..., 9:10], pi[..., 9:10]], axis=-1)
    theta = np.concatenate([truth.pi[:6], truth.com_B, [truth.mass]])
    scale = np.where(theta != 0.0, np.abs(theta), 1.0)
    return np.abs(theta_hat - theta) / scale


def group_error_vector(pi_hat: FloatArray | None, truth: InertialParameters) -> FloatArray:
    """Group errors (inertia, CoM, mass) of ``pi_hat`` (docs/experiments.md#error-metrics);
    infinite when there is no estimate."""
    if pi_hat is None:
        return np.full(3, np.inf)
    e = group_errors(InertialParameters.from_pi(pi_hat), truth)
    return np.array([e[g] for g in GROUPS])


def final_group_errors(trace: OnlineTrace, truth: InertialParameters) -> FloatArray:
    """Group errors (inertia, CoM, mass) of the estimate at the last sample."""
    return group_error_vector(trace.final_pi, truth)
