"""ConsistentLeastSquares: clarabel SDP vs cvxpy/SCS (docs/consistency.md#checks), the LS shortcut,
the active-set Newton path, status handling and rank deficiency."""

from __future__ import annotations

import math
import pickle
from types import SimpleNamespace

import numpy as np
import pytest

from adaptive.inertia import InertialParameters, pseudo_inertia
from adaptive.recursive import RecursiveQR
from adaptive.rigid_body import newton_euler_regressor
from adaptive.robots import PAPER_MAIN, PAPER_SET_I
from adaptive.sdp import (
    SVEC_I4,
    ConsistentLeastSquares,
    ConsistentLSStatus,
    default_clarabel_settings,
    pseudo_inertia_svec_matrix,
)
from adaptive.sdp_clarabel import ClarabelProblem
from adaptive.sdp_newton import ActiveSetNewton
from adaptive.signals import paper_noise

EPS = 1e-6
H_STEP = 0.05
NOISE = paper_noise(H_STEP).wrench


def multisine_rows(rng: np.random.Generator, n_steps: int, pi_true: np.ndarray, noise_std: float):
    """Stacked Newton–Euler rows H (6 n, 10) and noisy wrenches T on a smooth multisine twist."""
    t = np.arange(n_steps)[:, None] * H_STEP
    amp = rng.uniform(0.3, 1.0, 6)
    freq = rng.uniform(0.05, 0.4, 6)
    arg = 2.0 * np.pi * freq * t + rng.uniform(0.0, 2.0 * np.pi, 6)
    twist, twist_dot = amp * np.sin(arg), amp * 2.0 * np.pi * freq * np.cos(arg)
    Y = newton_euler_regressor(twist[:, :3], twist[:, 3:], twist_dot[:, :3], twist_dot[:, 3:])
    W = Y @ pi_true + noise_std * rng.standard_normal((n_steps, 6))
    return Y.reshape(-1, 10), W.reshape(-1)


def economy_qr(H: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Q, R = np.linalg.qr(H)
    return R, Q.T @ T


def lambda_min(pi: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(pseudo_inertia(pi))[0])


def inconsistent_problem(rng: np.random.Generator, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(R, z) whose LS solution is physically inconsistent: data from an inconsistent "truth"
    (triangle inequality violated, CoM outside the body, negative mass) or heavy noise."""
    truth = PAPER_SET_I.pi.copy() if i % 2 else PAPER_MAIN.pi.copy()
    kind = i % 4
    if kind == 0:
        truth[2] = truth[0] + truth[1] + rng.uniform(0.5, 2.0)  # Jzz > Jxx + Jyy
        noise = 0.05
    elif kind == 1:
        truth[6:9] = truth[9] * rng.uniform(0.5, 1.0, 3)  # |r| ~ 1 m with J ~ 2 kg m²
        noise = 0.05
    elif kind == 2:
        truth[9] = -rng.uniform(0.5, 3.0)  # negative mass
        noise = 0.05
    else:
        noise = rng.uniform(3.0, 10.0)  # consistent truth, heavy noise, few samples
    H, T = multisine_rows(rng, int(rng.integers(8, 40)), truth, noise)
    return economy_qr(H, T)


def cvxpy_reference(R: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, float]:
    """Independent solution of min ‖Rπ − z‖ s.t. P(π) ⪰ εI with cvxpy + SCS (eps 1e-10)."""
    cp = pytest.importorskip("cvxpy")
    pi = cp.Variable(10)
    basis = [pseudo_inertia(np.eye(10)[i]) for i in range(10)]
    P = sum(pi[i] * basis[i] for i in range(10))
    prob = cp.Problem(cp.Minimize(cp.norm(R @ pi - z)), [P >> EPS * np.eye(4)])
    prob.solve(solver=cp.SCS, eps_abs=1e-10, eps_rel=1e-10, max_iters=500_000)
    assert prob.status == "optimal"
    x = np.asarray(pi.value)
    return x, float(np.linalg.norm(R @ x - z))


def test_svec_matrix_is_clarabels_upper_triangle_column_order():
    rng = np.random.default_rng(0)
    B = pseudo_inertia_svec_matrix()
    for _ in range(5):
        pi = rng.standard_normal(10)
        P = pseudo_inertia(pi)
        svec = [P[i, j] * (1.0 if i == j else math.sqrt(2.0)) for j in range(4) for i in range(j + 1)]
        np.testing.assert_allclose(B @ pi, svec, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(SVEC_I4, [1, 0, 1, 0, 0, 1, 0, 0, 0, 1])


@pytest.fixture(scope="module")
def t9_problems():
    rng = np.random.default_rng(9)
    problems = []
    while len(problems) < 30:
        R, z = inconsistent_problem(rng, len(problems))
        pi_ls = np.linalg.solve(R, z)
        if lambda_min(pi_ls) < -1e-3:  # the constraint must be active
            problems.append((R, z, pi_ls, *cvxpy_reference(R, z)))
    return problems


@pytest.mark.parametrize(("method", "polish"), [("auto", True), ("clarabel", True), ("clarabel", False)])
def test_t9_sdp_matches_cvxpy_scs_on_inconsistent_problems(t9_problems, method, polish):
    """``clarabel`` without polish is clarabel's own answer (status Solved or AlmostSolved, both
    within T9's tolerances); with polish (the default) every answer is certified ``solved``."""
    solver = ConsistentLeastSquares(eps=EPS, polish=polish)
    lam_ls = [lambda_min(p[2]) for p in t9_problems]
    assert max(lam_ls) < 0.0 and min(lam_ls) < -4.0  # strongly inconsistent ones included
    by = set()
    for R, z, _, x_ref, obj_ref in t9_problems:
        res = solver.solve(R, z, method=method)
        if polish:
            assert res.status is ConsistentLSStatus.SOLVED, res
        else:
            assert res.ok, res
        by.add(res.solved_by)
        assert abs(res.objective - obj_ref) <= 1e-8 * obj_ref
        assert np.max(np.abs(res.pi - x_ref)) <= 1e-4 * np.max(np.abs(x_ref))
        assert abs(lambda_min(res.pi) - EPS) <= 5e-8
        assert res.lambda_min == pytest.approx(lambda_min(res.pi), abs=1e-12)
        assert res.objective == pytest.approx(float(np.linalg.norm(R @ res.pi - z)), rel=1e-12)
    if method == "clarabel":
        assert by == {"sdp"}
    else:
        assert "active_set" in by


def test_t9_consistent_data_sdp_returns_ls():
    rng = np.random.default_rng(10)
    solver = ConsistentLeastSquares(eps=EPS)
    for i in range(10):
        truth = (PAPER_MAIN if i % 2 else PAPER_SET_I).pi
        H, T = multisine_rows(rng, 200, truth, NOISE)
        R, z = economy_qr(H, T)
        pi_lstsq, *_ = np.linalg.lstsq(H, T, rcond=None)
        res = solver.solve(R, z)
        assert res.ok and res.solved_by == "ls" and res.iterations == 0
        assert np.max(np.abs(res.pi - pi_lstsq)) <= 1e-10 * np.max(np.abs(pi_lstsq))
        # the conic solve agrees (to its tolerances: the LS residual is 0 for square R, so the
        # solution's accuracy is the solver's absolute gap tolerance 1e-9 over σ_min(R))
        forced = solver.solve(R, z, method="clarabel")
        assert forced.ok and forced.solved_by == "sdp"
        assert np.max(np.abs(forced.pi - pi_lstsq)) <= 1e-6 * np.max(np.abs(pi_lstsq))


def test_active_set_newton_tracks_a_stream_like_clarabel():
    """Streaming use: consecutive (R, z) from a growing data set with an inconsistent truth; the
    warm-started Newton path must give clarabel's answer at every step."""
    rng = np.random.default_rng(11)
    truth = PAPER_MAIN.pi.copy()
    truth[2] = 4.0  # Jzz > Jxx + Jyy: the constraint stays active
    H, T = multisine_rows(rng, 120, truth, 0.01)
    fast, ref = ConsistentLeastSquares(), ConsistentLeastSquares(active_set=False)
    n_newton = 0
    for k in range(20, 120, 5):
        R, z = economy_qr(H[: 6 * k], T[: 6 * k])
        a, b = fast.solve(R, z), ref.solve(R, z)
        assert a.ok and b.ok and b.solved_by == "sdp"
        n_newton += a.solved_by == "active_set"
        assert abs(a.objective - b.objective) <= 1e-8 * b.objective
        assert np.max(np.abs(a.pi - b.pi)) <= 1e-4 * np.max(np.abs(b.pi))
        # the certificate's bound: λ_min = ε to 1e-12 relative to max(1, λ_max)
        lam_max = float(np.linalg.eigvalsh(pseudo_inertia(a.pi))[-1])
        assert abs(a.lambda_min - EPS) <= 1e-12 * max(1.0, lam_max)
    assert n_newton >= 15
    # after reset() the same answers come from a cold start
    fast.reset()
    a, b = fast.solve(R, z), ref.solve(R, z)
    assert abs(a.objective - b.objective) <= 1e-8 * b.objective


def test_stream_switching_between_rank_one_and_rank_two_faces():
    """A CoM far outside a small body: the optimal face switches between rank 1 and 2 during the
    stream; the face Newton must follow it and agree with clarabel at every checked step."""
    rng = np.random.default_rng(1)
    truth = PAPER_MAIN.pi.copy()
    truth[6:9] = [4.0, 3.0, 2.0]
    H, T = multisine_rows(rng, 300, truth, 0.01)
    qr, fast, ref = RecursiveQR(), ConsistentLeastSquares(), ConsistentLeastSquares(active_set=False)
    ranks = set()
    for k in range(300):
        qr.update(H[6 * k : 6 * k + 6], T[6 * k : 6 * k + 6])
        if k < 20:
            continue
        a = fast.solve_recursive(qr)
        assert a.status is ConsistentLSStatus.SOLVED
        lam = np.linalg.eigvalsh(pseudo_inertia(a.pi))
        if a.solved_by == "active_set":
            ranks.add(int(np.sum(lam - EPS <= 1e-9)))
        if k % 10 == 0:
            b = ref.solve(qr.R, qr.z)
            assert b.ok
            assert abs(a.objective - b.objective) <= 1e-8 * b.objective
            assert np.max(np.abs(a.pi - b.pi)) <= 1e-4 * np.max(np.abs(b.pi))
    assert ranks == {1, 2}


def test_rank_deficient_r_gives_consistent_flagged_answer():
    solver = ConsistentLeastSquares()
    res = solver.solve(np.zeros((10, 10)), np.zeros(10))
    assert res.ok and res.rank_deficient and lambda_min(res.pi) >= EPS - solver.lambda_tol
    # translation only: m and m r are determined, the inertia is not
    rng = np.random.default_rng(12)
    n = 60
    v, vd = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    zeros = np.zeros((n, 3))
    H = newton_euler_regressor(zeros, v, zeros, vd).reshape(-1, 10)
    T = H @ PAPER_MAIN.pi + 1e-3 * rng.standard_normal(6 * n)
    R, z = economy_qr(H, T)
    for prior in (None, PAPER_MAIN.pi):
        res = ConsistentLeastSquares().solve(R, z, prior=prior)
        assert res.ok and res.rank_deficient
        assert InertialParameters.from_pi(res.pi).is_physically_consistent(EPS / 2)
        np.testing.assert_allclose(res.pi[6:], PAPER_MAIN.pi[6:], rtol=1e-3)
    # with the truth as prior, the undetermined inertia stays at the prior
    np.testing.assert_allclose(res.pi[:6], PAPER_MAIN.pi[:6], atol=1e-3)


def test_solver_failure_is_reported_not_returned():
    rng = np.random.default_rng(13)
    R, z = inconsistent_problem(rng, 0)
    settings = default_clarabel_settings()
    settings.max_iter = 1
    res = ConsistentLeastSquares(settings=settings, active_set=False).solve(R, z)
    assert res.status is ConsistentLSStatus.FAILED and res.pi is None and not res.ok
    assert res.solver_status == "MaxIterations" and res.solved_by == "sdp"
    assert math.isnan(res.objective) and math.isnan(res.lambda_min)


@pytest.mark.parametrize("status", ["Solved", "AlmostSolved"])
def test_inconsistent_solver_answer_is_never_ok(monkeypatch, status):
    """A solver that claims success with an inconsistent x must be caught by the λ_min check."""
    rng = np.random.default_rng(14)
    R, z = inconsistent_problem(rng, 0)
    solver = ConsistentLeastSquares(active_set=False, polish=False)
    bad_pi = np.linalg.solve(R, z)  # the inconsistent LS solution
    fake = SimpleNamespace(status=status, x=[*bad_pi, 0.0], iterations=3)
    monkeypatch.setattr(ClarabelProblem, "solve", lambda self, *a, **k: fake)
    res = solver.solve(R, z)
    assert res.status is ConsistentLSStatus.FAILED and res.pi is None
    # and a consistent answer with AlmostSolved is accepted as such
    good = PAPER_MAIN.pi
    monkeypatch.setattr(
        ClarabelProblem,
        "solve",
        lambda self, *a, **k: SimpleNamespace(status=status, x=[*good, 0.0], iterations=3),
    )
    res = solver.solve(R, z)
    expected = ConsistentLSStatus.SOLVED if status == "Solved" else ConsistentLSStatus.ALMOST_SOLVED
    assert res.status is expected and res.ok and np.array_equal(res.pi, good)


def test_polish_certifies_only_true_optima(t9_problems):
    """The face-Newton polish turns a rough conic answer into the certified optimum (cvxpy's), and
    from a point near a wrong face it either finds the optimum or gives up."""
    newton = ActiveSetNewton(EPS)
    rng = np.random.default_rng(16)
    for R, z, pi_ls, x_ref, obj_ref in t9_problems[:10]:
        rough = x_ref + 1e-7 * rng.standard_normal(10) * np.abs(x_ref)
        out = newton.polish(R, z, rough)
        assert out is not None
        pi, _, _, lam0 = out
        assert lam0 == pytest.approx(lambda_min(pi), abs=1e-14)
        assert abs(float(np.linalg.norm(R @ pi - z)) - obj_ref) <= 1e-8 * obj_ref
        assert abs(lambda_min(pi) - EPS) <= 1e-12 * max(1.0, np.linalg.eigvalsh(pseudo_inertia(pi))[-1])
        # a wrong start (the LS solution's face) never yields a wrong "certified" answer
        out = newton.polish(R, z, pi_ls)
        if out is not None:
            assert abs(float(np.linalg.norm(R @ out[0] - z)) - obj_ref) <= 1e-8 * obj_ref


def test_bad_input_raises_value_error_naming_the_field():
    solver = ConsistentLeastSquares()
    with pytest.raises(ValueError, match="R"):
        solver.solve(np.eye(9), np.zeros(9))
    with pytest.raises(ValueError, match="z"):
        solver.solve(np.eye(10), np.zeros(9))
    R = np.eye(10)
    R[0, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        solver.solve(R, np.zeros(10))
    with pytest.raises(ValueError, match="method"):
        solver.solve(np.eye(10), np.zeros(10), method="cvxpy")
    with pytest.raises(ValueError, match="prior"):
        solver.solve(np.zeros((10, 10)), np.zeros(10), prior=np.zeros(3))
    with pytest.raises(ValueError, match="eps"):
        ConsistentLeastSquares(eps=-1.0)
    settings = default_clarabel_settings()
    settings.presolve_enable = True
    with pytest.raises(ValueError, match="settings"):
        ConsistentLeastSquares(settings=settings)


def test_entries_below_the_diagonal_are_ignored():
    rng = np.random.default_rng(15)
    R, z = inconsistent_problem(rng, 1)
    junk = R + np.tril(rng.standard_normal((10, 10)), -1)
    for method in ("auto", "clarabel"):
        a = ConsistentLeastSquares().solve(R, z, method=method)
        b = ConsistentLeastSquares().solve(junk, z, method=method)
        np.testing.assert_allclose(a.pi, b.pi, rtol=0, atol=1e-12)
        assert a.objective == pytest.approx(b.objective, rel=1e-12)


def test_solve_recursive_matches_solve_on_all_paths():
    rng = np.random.default_rng(17)
    bad = PAPER_MAIN.pi.copy()
    bad[2] = 4.0
    for truth, expected_by in ((PAPER_MAIN.pi, "ls"), (bad, "active_set")):
        H, T = multisine_rows(rng, 60, truth, NOISE)
        qr = RecursiveQR()
        for k in range(60):
            qr.update(H[6 * k : 6 * k + 6], T[6 * k : 6 * k + 6])
        a = ConsistentLeastSquares().solve_recursive(qr)
        b = ConsistentLeastSquares().solve(qr.R, qr.z)
        assert a.ok and b.ok and a.solved_by == b.solved_by == expected_by
        np.testing.assert_allclose(a.pi, b.pi, rtol=0, atol=1e-13)
        assert a.lambda_min == pytest.approx(b.lambda_min, abs=1e-14)
        assert a.objective == pytest.approx(b.objective, abs=1e-10)
    qr = RecursiveQR()
    qr.update(np.zeros((6, 10)), np.zeros(6))
    res = ConsistentLeastSquares().solve_recursive(qr, prior=PAPER_MAIN.pi)
    assert res.ok and res.rank_deficient
    np.testing.assert_allclose(res.pi, PAPER_MAIN.pi, rtol=1e-6)


def test_is_consistent_is_the_cholesky_test_of_p_minus_eps_i():
    solver = ConsistentLeastSquares(eps=EPS)
    rng = np.random.default_rng(18)
    n_true = 0
    for i in range(3000):
        pi = rng.normal(0.0, 1.0, 10) * rng.choice([1.0, 0.01, 100.0])
        if i % 2:
            pi[:3] = np.abs(pi[:3]) * 5.0
            pi[9] = abs(pi[9]) * 10.0
        try:
            np.linalg.cholesky(pseudo_inertia(pi) - EPS * np.eye(4))
            expected = True
        except np.linalg.LinAlgError:
            expected = False
        assert solver.is_consistent(pi) is expected
        n_true += expected
    assert 100 < n_true < 2900  # both outcomes exercised
    assert solver.is_consistent(PAPER_MAIN.pi)
    # ε matters: a body with λ_min(P) between 0 and ε is not accepted
    thin = InertialParameters.from_com_inertia(1.0, np.zeros(3), np.diag([1e-7, 1.0, 1.0])).pi
    assert lambda_min(thin) > 0.0 and not solver.is_consistent(thin)
    bad = PAPER_MAIN.pi.copy()
    bad[4] = np.nan
    assert not solver.is_consistent(bad)


def test_is_consistent_validates_its_input():
    solver = ConsistentLeastSquares()
    assert solver.is_consistent(list(PAPER_MAIN.pi)) and not solver.is_consistent(np.arange(10))
    for bad in (np.zeros(9), np.zeros((2, 10))):
        with pytest.raises(ValueError, match="pi"):
            solver.is_consistent(bad)


def test_method_clarabel_is_a_public_choice_on_both_entry_points():
    rng = np.random.default_rng(19)
    bad = PAPER_MAIN.pi.copy()
    bad[2] = 4.0
    H, T = multisine_rows(rng, 60, bad, NOISE)
    qr = RecursiveQR()
    for k in range(60):
        qr.update(H[6 * k : 6 * k + 6], T[6 * k : 6 * k + 6])
    a = ConsistentLeastSquares().solve_recursive(qr, method="clarabel")
    b = ConsistentLeastSquares().solve(qr.R, qr.z, method="clarabel")
    assert a.ok and a.solved_by == b.solved_by == "sdp" and a.iterations == b.iterations > 0
    np.testing.assert_array_equal(a.pi, b.pi)
    auto = ConsistentLeastSquares().solve_recursive(qr)
    assert auto.solved_by == "active_set"
    assert abs(auto.objective - a.objective) <= 1e-8 * a.objective
    with pytest.raises(ValueError, match="method"):
        ConsistentLeastSquares().solve_recursive(qr, method="newton")


def test_pickled_solver_continues_the_stream_identically():
    """Pickling keeps the options and the warm start (last answer, face, multiplier):
    the LS and Newton paths continue bit for bit.  (clarabel's instance is rebuilt at its next
    solve, which fixes its equilibration anew: its answers agree only to its tolerances.)"""
    rng = np.random.default_rng(21)
    truth = PAPER_MAIN.pi.copy()
    truth[2] = 4.0
    H, T = multisine_rows(rng, 80, truth, 0.01)
    qr, solver = RecursiveQR(), ConsistentLeastSquares(polish=False, newton_max_iter=6)
    for k in range(40):
        qr.update(H[6 * k : 6 * k + 6], T[6 * k : 6 * k + 6])
        solver.solve_recursive(qr)
    clone = pickle.loads(pickle.dumps(solver))
    assert (clone.polish, clone.newton_max_iter, clone.eps) == (False, 6, solver.eps)
    for k in range(40, 80):
        qr.update(H[6 * k : 6 * k + 6], T[6 * k : 6 * k + 6])
        a, b = solver.solve_recursive(qr), clone.solve_recursive(qr)
        assert (a.solved_by, a.iterations, a.status) == (b.solved_by, b.iterations, b.status)
        assert a.solved_by == "active_set"
        np.testing.assert_array_equal(a.pi, b.pi)
