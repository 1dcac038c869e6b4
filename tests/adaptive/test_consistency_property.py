"""Property: every π that ConsistentLeastSquares reports as usable is physically consistent.

For random (R, z), including data generated from inconsistent "truths", heavy noise,
rank-deficient R (zero or nearly collinear columns, R = 0) and badly scaled R, the result is
either ``ok`` with ``λ_min(P(π)) ≥ ε − lambda_tol`` (checked here with numpy's eigenvalues of
:func:`adaptive.inertia.pseudo_inertia`, independent of the solver's own λ_min and Cholesky test),
or ``failed`` with ``pi`` None.  Both solver paths.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from adaptive.inertia import InertialParameters, pseudo_inertia
from adaptive.recursive import RecursiveQR
from adaptive.rigid_body import newton_euler_regressor
from adaptive.sdp import ConsistentLeastSquares, ConsistentLSStatus

SOLVERS = {
    "auto": ConsistentLeastSquares(),
    "clarabel": ConsistentLeastSquares(active_set=False),
    "raw": ConsistentLeastSquares(active_set=False, polish=False),
}


def check(result, solver: ConsistentLeastSquares) -> None:
    if result.ok:
        assert result.status in (ConsistentLSStatus.SOLVED, ConsistentLSStatus.ALMOST_SOLVED)
        pi = result.pi
        assert pi is not None and pi.shape == (10,) and np.all(np.isfinite(pi))
        lam = float(np.linalg.eigvalsh(pseudo_inertia(pi))[0])
        assert lam >= solver.eps - solver.lambda_tol
        assert pi[9] > 0.0 and InertialParameters.from_pi(pi).is_physically_consistent()
    else:
        assert result.status is ConsistentLSStatus.FAILED and result.pi is None


def data_from_truth(seed: int, n_samples: int, noise: float, truth_kind: int, zero_cols: int):
    """R, z of Newton–Euler rows for a random (possibly inconsistent) truth, via RecursiveQR."""
    rng = np.random.default_rng(seed)
    truth = np.concatenate([rng.uniform(0.01, 5.0, 3), rng.normal(0, 0.5, 3), rng.normal(0, 0.5, 3), [5.0]])
    if truth_kind == 1:
        truth[9] = -rng.uniform(0.1, 5.0)  # negative mass
    elif truth_kind == 2:
        truth[2] = truth[0] + truth[1] + rng.uniform(0.1, 3.0)  # triangle inequality violated
    elif truth_kind == 3:
        truth = rng.normal(0.0, 3.0, 10)  # anything
    w, v, wd, vd = (rng.normal(0.0, 1.0, (n_samples, 3)) for _ in range(4))
    if zero_cols == 1:
        w[:] = 0.0
        wd[:] = 0.0  # no rotation: inertia unobservable
    elif zero_cols == 2:
        w[:] = w[:, :1]
        wd[:] = wd[:, :1]  # rotation about one fixed direction only
    Y = newton_euler_regressor(w, v, wd, vd)
    W = Y @ truth + noise * rng.standard_normal((n_samples, 6))
    qr = RecursiveQR()
    for k in range(n_samples):
        qr.update(Y[k], W[k])
    return qr.R, qr.z


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31),
    n_samples=st.integers(1, 40),
    noise=st.sampled_from([0.0, 1e-3, 0.1, 3.0, 30.0]),
    truth_kind=st.integers(0, 3),
    zero_cols=st.sampled_from([0, 0, 1, 2]),
    path=st.sampled_from(sorted(SOLVERS)),
)
def test_data_from_random_truths_give_consistent_answers(seed, n_samples, noise, truth_kind, zero_cols, path):
    R, z = data_from_truth(seed, n_samples, noise, truth_kind, zero_cols)
    solver = SOLVERS[path]
    check(solver.solve(R, z), solver)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31),
    log_scale=st.floats(-3.0, 3.0),
    n_zero_diag=st.integers(0, 10),
    path=st.sampled_from(sorted(SOLVERS)),
)
def test_random_triangular_r_gives_consistent_answers(seed, log_scale, n_zero_diag, path):
    rng = np.random.default_rng(seed)
    R = np.triu(rng.standard_normal((10, 10))) * 10.0**log_scale
    R[rng.permutation(10)[:n_zero_diag], :] = 0.0  # rank deficient rows of R
    z = rng.standard_normal(10) * 10.0 ** rng.uniform(-3.0, 3.0)
    solver = SOLVERS[path]
    check(solver.solve(R, z), solver)
