"""The DQVI / DQVI4 / FD regressors against physics, independent computations and the reference
numbers of the checks T1, T2, T3, T6, T7 (docs/dqvi.md#checks), of the Richardson rows
(docs/richardson.md#checks) and of the FD baselines (docs/fd.md#checks).  Tolerances: T1/T2 bounds
as stated there, observed orders within ±0.1, values within 10 % for the same excitation and
sampling."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pytest
from scipy.integrate import quad

from adaptive.dualquat import (
    dq_conjugate,
    dq_multiply,
    pose_to_dq,
    quat_from_rotation_vector,
    quat_multiply,
    quat_to_rotation_matrix,
    skew,
)
from adaptive.inertia import InertialParameters, group_errors
from adaptive.regressors import (
    DEFAULT_MAX_STEP_ANGLE,
    FD_SCHEMES,
    STENCIL_INTERVALS,
    check_steps,
    dqvi4_regressor,
    dqvi_half_blocks,
    dqvi_regressor,
    fd_regressor,
    node_wrench_weights,
    relative_pose_parameters,
    rows_touching_invalid,
    step_rotation_angles,
    twist_step_angles,
)
from adaptive.rigid_body import G_matrix, newton_euler_regressor, newton_euler_wrench
from adaptive.robots import PAPER_MAIN, PAPER_SET_III

if TYPE_CHECKING:  # the fixtures' type, from this directory's conftest.py
    from conftest import Run

PI_MAIN = PAPER_MAIN.pi


def within(value: float, expected: float, rel: float = 0.10) -> bool:
    return abs(value - expected) <= rel * abs(expected)


def orders(errors: list[float]) -> np.ndarray:
    """Observed orders ``log2(e(h)/e(h/2))`` of a sequence at halving step sizes."""
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


def residual(rows: tuple, pi: np.ndarray = PI_MAIN) -> np.ndarray:
    H, T = rows[0], rows[1]
    return np.einsum("kij,j->ki", H, pi) - T


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def ls_group_errors(rows: tuple, truth: InertialParameters = PAPER_MAIN) -> np.ndarray:
    H, T = rows[0], rows[1]
    pi_hat = np.linalg.lstsq(H.reshape(-1, 10), T.reshape(-1), rcond=None)[0]
    e = group_errors(InertialParameters.from_pi(pi_hat), truth)
    return np.array([e["inertia"], e["com"], e["mass"]])


def random_large_step_poses(n: int, rng: np.random.Generator, max_angle: float = 2.5) -> np.ndarray:
    """(n, 7) poses whose consecutive rotations are 0.3 … max_angle rad and translations ~0.5 m."""
    q0 = rng.normal(size=4)
    q = [q0 / np.linalg.norm(q0, axis=-1, keepdims=True)]
    l = [rng.normal(size=3)]
    for _ in range(n - 1):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        step = quat_from_rotation_vector(rng.uniform(0.3, max_angle) * axis)
        q.append(quat_multiply(q[-1], step))
        l.append(l[-1] + 0.5 * rng.normal(size=3))
    return np.concatenate([np.array(l), np.array(q)], axis=1)


def dq_relative(poses: np.ndarray) -> np.ndarray:
    """f_k = p_k* ⊗ p_{k+1} by dual-quaternion algebra (independent of the regressor module),
    sign chosen so that f_a,0 ≥ 0; (N−1, 8)."""
    p = pose_to_dq(poses[:, :3], poses[:, 3:])
    f = dq_multiply(dq_conjugate(p[:-1]), p[1:])
    return np.where(f[:, :1] < 0.0, -f, f)


def matrix_rows(poses: np.ndarray, h: float, printed_b: bool = False) -> np.ndarray:
    """H̄_k (docs/dqvi.md#regressor-rows) with the 3×3 matrices X, Y, P, Q written out (and,
    optionally, the paper's printed B_k, docs/dqvi.md#differences-from-the-paper); (N−2, 6, 10)."""
    f = dq_relative(poses)
    phi, psi, c, s = f[:, 1:4], f[:, 5:8], f[:, 0], f[:, 4]
    eye = np.eye(3)
    S_phi, S_psi = skew(phi), skew(psi)
    X = c[:, None, None] * eye - S_phi
    Y = c[:, None, None] * eye + S_phi
    P = s[:, None, None] * eye - S_psi
    Q = s[:, None, None] * eye + S_psi
    G = G_matrix(phi)
    cur, prv = slice(1, None), slice(None, -1)
    H = np.zeros((len(f) - 1, 6, 10))
    H[:, :3, :6] = Y[cur] @ G[cur] - X[prv] @ G[prv]
    if printed_b:
        B = (Q[cur] - Y[cur]) @ S_phi[cur] + (X[prv] - P[prv]) @ S_phi[prv]
    else:
        B = Q[cur] @ S_phi[cur] - Y[cur] @ S_psi[cur] - P[prv] @ S_phi[prv] + X[prv] @ S_psi[prv]
    H[:, :3, 6:9] = B
    H[:, :3, 9] = s[cur, None] * psi[cur] - s[prv, None] * psi[prv]
    H[:, 3:, 6:9] = Y[cur] @ S_phi[cur] - X[prv] @ S_phi[prv]
    H[:, 3:, 9] = np.einsum("kij,kj->ki", Y[cur], psi[cur]) - np.einsum("kij,kj->ki", X[prv], psi[prv])
    return (2.0 / h**2) * H


def discrete_action(poses_dq: np.ndarray, M: np.ndarray, h: float) -> float:
    """Σ_k ℓ(f_k), ℓ(f) = (2/h) xᵀ M x, x = [vec f_a; vec f_b] (docs/dqvi.md#discrete-lagrangian);
    poses as (N, 8) DQs."""
    f = dq_multiply(dq_conjugate(poses_dq[:-1]), poses_dq[1:])
    x = np.concatenate([f[:, 1:4], f[:, 5:8]], axis=1)
    return float((2.0 / h) * np.einsum("ki,ij,kj->", x, M, x))


# ------------------------------------------------------------ T1, docs/dqvi.md#relative-pose
def test_t1_unit_condition_on_sampled_data(main_runs: dict[float, Run]) -> None:
    # f by dual-quaternion algebra (10 s, |l| ≤ 7 m: its rounding grows with |l|, 1.1e-15 at 19 m)
    f = dq_relative(main_runs[0.05].first(10.0).poses)
    phi, psi, c = f[:, 1:4], f[:, 5:8], f[:, 0]
    assert np.max(np.abs(f[:, 4] + np.sum(phi * psi, axis=1) / c)) <= 1e-15
    # the regressor's relative-pose parameters are those of the DQ algebra, and satisfy T1 (30 s)
    run = main_runs[0.05]
    f = dq_relative(run.poses)
    rp = relative_pose_parameters(run.poses)
    np.testing.assert_allclose(rp.phi, f[:, 1:4], atol=1e-15)
    np.testing.assert_allclose(rp.c, f[:, 0], atol=1e-15)
    np.testing.assert_allclose(rp.psi, f[:, 5:8], atol=1e-14)
    np.testing.assert_allclose(rp.s, f[:, 4], atol=1e-14)
    assert np.all(rp.c > 0.0)
    assert np.max(np.abs(rp.s + np.sum(rp.phi * rp.psi, axis=1) / rp.c)) <= 1e-15


def test_relative_pose_sign_branch_and_angle() -> None:
    """Steps beyond π/2 of q-sign ambiguity: c ≥ 0 always, angle = the step's rotation angle."""
    rng = np.random.default_rng(3)
    poses = random_large_step_poses(40, rng, max_angle=3.0)
    poses[5:, 3:] *= -1.0  # the same attitudes with the other quaternion sign
    rp = relative_pose_parameters(poses)
    assert np.all(rp.c >= 0.0)
    R = quat_to_rotation_matrix(poses[:, 3:])
    cos_angle = (np.trace(np.transpose(R[:-1], (0, 2, 1)) @ R[1:], axis1=1, axis2=2) - 1.0) / 2.0
    np.testing.assert_allclose(rp.angle, np.arccos(np.clip(cos_angle, -1, 1)), atol=1e-7)
    # Ψ = ½ (c I − S(Φ)) t with t = R_kᵀ (l_{k+1} − l_k)
    t = np.einsum("kji,kj->ki", R[:-1], poses[1:, :3] - poses[:-1, :3])
    expected_psi = 0.5 * (rp.c[:, None] * t - np.cross(rp.phi, t))
    np.testing.assert_allclose(rp.psi, expected_psi, atol=1e-14)


# ---------------------------------------------------- docs/dqvi.md#regressor-rows formula and T2
def test_rows_equal_the_spec_matrix_formulas() -> None:
    rng = np.random.default_rng(11)
    for poses, h in ((random_large_step_poses(30, rng), 0.05), (random_large_step_poses(30, rng, 0.4), 0.1)):
        H, _, nodes = dqvi_regressor(poses, np.zeros((len(poses) - 1, 6)), h)
        H_ref = matrix_rows(poses, h)
        np.testing.assert_array_equal(nodes, np.arange(1, len(poses) - 1))
        assert np.max(np.abs(H - H_ref)) <= 1e-12 * np.max(np.abs(H_ref))


def _action_gradient_mismatch(poses: np.ndarray, pi: np.ndarray, h: float, printed_b: bool) -> float:
    """max over nodes of ‖H_k π + (h/2) ∂Σℓ/∂ξ_k‖ / ‖(h/2) ∂Σℓ/∂ξ_k‖ (T2, central differences)."""
    M = InertialParameters.from_pi(pi).spatial_inertia()
    dq = pose_to_dq(poses[:, :3], poses[:, 3:])
    H_bar = (
        matrix_rows(poses, h, printed_b=True)
        if printed_b
        else dqvi_regressor(poses, np.zeros((len(poses) - 1, 6)), h).H
    )
    H = (h**2 / 2.0) * H_bar  # unscaled rows (docs/dqvi.md#regressor-rows)
    eps = 1e-6
    worst = 0.0
    for k in range(1, len(poses) - 1):
        grad = np.empty(6)
        for i in range(6):
            xi_hat = np.zeros(8)
            xi_hat[1 + i if i < 3 else 5 + i - 3] = 1.0  # [0, δθ] + ε [0, δu]
            vals = []
            for sgn in (1.0, -1.0):
                pert = dq.copy()
                pert[k] = dq_multiply(dq[k], np.eye(8)[0] + sgn * eps * 0.5 * xi_hat)
                vals.append(discrete_action(pert, M, h))
            grad[i] = (vals[0] - vals[1]) / (2.0 * eps)
        target = -(h / 2.0) * grad
        worst = max(worst, float(np.linalg.norm(H[k - 1] @ pi - target) / np.linalg.norm(target)))
    return worst


def test_t2_rows_are_the_discrete_action_derivative_and_the_printed_b_is_not() -> None:
    rng = np.random.default_rng(2020)
    poses = random_large_step_poses(8, rng)
    pi = PAPER_MAIN.pi
    assert _action_gradient_mismatch(poses, pi, 0.05, printed_b=False) <= 1e-8
    # the paper's printed B_k fails (docs/dqvi.md#differences-from-the-paper)
    assert _action_gradient_mismatch(poses, pi, 0.05, printed_b=True) > 0.1


def test_section5_effects_of_the_printed_equations(main_runs: dict[float, Run]) -> None:
    """docs/dqvi.md#differences-from-the-paper: the printed B_k gives a residual of 65 % of the
    signal at every h and LS errors 10 % / 33 % / 14 %; one wrench per node gives a residual 14×
    larger at h = 0.05 and a CoM error 6× larger."""
    for h in (0.1, 0.05, 0.025):
        run = main_runs[h]
        T = 0.5 * (run.wrenches[:-1] + run.wrenches[1:])
        H_printed = matrix_rows(run.poses, h, printed_b=True)
        assert within(rms(residual((H_printed, T))) / rms(T), 0.65), h
        if h == 0.05:
            for got, want in zip(ls_group_errors((H_printed, T)), (0.10, 0.33, 0.14), strict=True):
                assert within(got, want)
            rows = dqvi_regressor(run.poses, run.wrenches, h)
            one_sided = (rows.H, run.wrenches[rows.nodes])
            assert within(rms(residual(one_sided)) / rms(residual(rows)), 14.0)
            assert within(ls_group_errors(one_sided)[1] / ls_group_errors(rows)[1], 6.0)


def test_translational_rows_sanity_limit(main_runs: dict[float, Run]) -> None:
    """With r = 0 the force rows are ``(m/h²) R_kᵀ (l_{k+1} − 2 l_k + l_{k−1}) + O(h²)``
    (docs/dqvi.md#regressor-rows)."""
    pi0 = PI_MAIN.copy()
    pi0[6:9] = 0.0
    gaps = []
    for h in (0.1, 0.05, 0.025, 0.0125):
        run = main_runs[h]
        H, _, k = dqvi_regressor(run.poses, run.wrenches, h)
        l, R = run.poses[:, :3], quat_to_rotation_matrix(run.poses[:, 3:])
        second_difference_B = np.einsum("kji,kj->ki", R[k], l[k + 1] - 2 * l[k] + l[k - 1]) / h**2
        gaps.append(np.max(np.abs(H[:, 3:] @ pi0 - pi0[9] * second_difference_B)))
    assert np.all(np.abs(orders(gaps) - 2.0) <= 0.1), (gaps, orders(gaps))


# ----------------------------------------------------------------------------------- T3
def test_t3_residual_sign_and_node_wrench(main_runs: dict[float, Run]) -> None:
    plus, minus, one_sided = [], [], []
    for h in (0.1, 0.05, 0.025):
        run = main_runs[h].first(10.0)
        H, T, nodes = dqvi_regressor(run.poses, run.wrenches, h)
        Hpi = np.einsum("kij,j->ki", H, PI_MAIN)
        plus.append(np.max(np.abs(Hpi - T)))
        minus.append(np.max(np.abs(Hpi + T)))  # the printed sign T_k = −(h²/2) τ_k
        one_sided.append(np.max(np.abs(Hpi - run.wrenches[nodes])))  # the printed one wrench per node
    for got, want in zip(plus, (2.3e-2, 5.9e-3, 1.5e-3), strict=True):
        assert within(got, want), (plus, "T3 + sign")
    assert np.all(np.abs(orders(plus) - 2.0) <= 0.1), orders(plus)
    for got in minus:
        assert within(got, 3.0), (minus, "T3 − sign, O(1)")
    for got, want in zip(one_sided, (9.8e-2, 4.6e-2, 2.3e-2), strict=True):
        assert within(got, want), (one_sided, "T3 one-sided W_k")
    assert np.all(np.abs(orders(one_sided) - 1.0) <= 0.1), orders(one_sided)


# ----------------------------------------------------------------------------------- T6
def test_t6_residual_rms_orders(main_runs: dict[float, Run]) -> None:
    dqvi, fd = [], []
    for h in (0.1, 0.05, 0.025, 0.0125):
        run = main_runs[h]
        dqvi.append(rms(residual(dqvi_regressor(run.poses, run.wrenches, h))))
        fd.append(rms(residual(fd_regressor(run.twists, run.wrenches, h, "forward"))))
        if h == 0.05:
            T_rms = rms(dqvi_regressor(run.poses, run.wrenches, h).T)
            assert within(dqvi[-1] / T_rms, 2.1e-3)
    for got, want in zip(dqvi, (7.06e-3, 1.73e-3, 4.29e-4, 1.07e-4), strict=True):
        assert within(got, want), dqvi
    for got, want in zip(fd, (1.54e-1, 7.64e-2, 3.81e-2, 1.91e-2), strict=True):
        assert within(got, want), fd
    assert np.all(np.abs(orders(dqvi) - 2.0) <= 0.1), orders(dqvi)
    assert np.all(np.abs(orders(fd) - 1.0) <= 0.1), orders(fd)
    for got, want in zip(np.array(fd) / np.array(dqvi), (22, 44, 89, 179), strict=True):
        assert within(got, want)


# --------------------------------------------------------------- T7 and docs/richardson.md#checks
#: Reference errors of docs/richardson.md#checks (main set, docs/experiments.md#excitation,
#: noise-free batch LS; inertia / CoM / mass).
DQVI_TABLE = {0.1: (3.7e-3, 5.8e-3, 1.3e-3), 0.05: (9.2e-4, 1.4e-3, 3.7e-4), 0.025: (2.3e-4, 3.4e-4, 1.0e-4)}
DQVI4_TABLE = {0.1: (4.5e-5, 9.5e-5, 1.9e-5), 0.05: (2.9e-6, 5.8e-6, 1.3e-6), 0.025: (1.8e-7, 3.5e-7, 8.6e-8)}


@pytest.fixture(scope="module")
def ls_errors(main_runs: dict[float, Run]) -> dict[str, dict[float, np.ndarray]]:
    out: dict[str, dict[float, np.ndarray]] = {"dqvi": {}, "dqvi4": {}, "fd_forward": {}}
    for h, run in main_runs.items():
        out["dqvi"][h] = ls_group_errors(dqvi_regressor(run.poses, run.wrenches, h))
        out["dqvi4"][h] = ls_group_errors(dqvi4_regressor(run.poses, run.wrenches, h))
        out["fd_forward"][h] = ls_group_errors(fd_regressor(run.twists, run.wrenches, h, "forward"))
    return out


def test_t7_batch_ls_errors_dqvi(ls_errors: dict) -> None:
    e = ls_errors["dqvi"]
    for h, want in DQVI_TABLE.items():
        for got, w in zip(e[h], want, strict=True):
            assert within(got, w), (h, e[h], want)
    # order 2 in the asymptotic range.  The mass converges to it late: its observed order grows
    # with every halving of h and reaches 2 at the finest step (docs/dqvi.md#checks).
    for group in range(2):
        o = orders([e[h][group] for h in (0.05, 0.025, 0.0125)])
        assert np.all(np.abs(o - 2.0) <= 0.1), (group, o)
    o_mass = orders([e[h][2] for h in (0.1, 0.05, 0.025, 0.0125)])
    assert np.all(np.diff(o_mass) > 0) and abs(o_mass[-1] - 2.0) <= 0.1, o_mass


def test_t7_batch_ls_errors_fd_forward(ls_errors: dict) -> None:
    e = ls_errors["fd_forward"]
    for got, w in zip(e[0.05], (1.8e-3, 3.2e-2, 2.4e-3), strict=True):
        assert within(got, w), e[0.05]
    for group in range(2):  # the mass error is irregular (docs/fd.md#checks)
        o = orders([e[h][group] for h in (0.05, 0.025, 0.0125)])
        assert np.all(np.abs(o - 1.0) <= 0.1), (group, o)


def test_section11_dqvi4_errors_order_four(ls_errors: dict) -> None:
    e = ls_errors["dqvi4"]
    for h, want in DQVI4_TABLE.items():
        for got, w in zip(e[h], want, strict=True):
            assert within(got, w), (h, e[h], want)
    for group in range(3):
        o = orders([e[h][group] for h in (0.05, 0.025, 0.0125)])
        assert np.all(np.abs(o - 4.0) <= 0.1), (group, o)
    # issue 3 target: noise-free 30 s main set, every group error ≤ 1e-5 at h = 0.05
    assert np.all(e[0.05] <= 1e-5), e[0.05]


def test_section11_dqvi4_residual(main_runs: dict[float, Run]) -> None:
    res = []
    for h in (0.1, 0.05, 0.025, 0.0125):
        run = main_runs[h]
        rows = dqvi4_regressor(run.poses, run.wrenches, h)
        np.testing.assert_array_equal(rows.nodes, np.arange(2, len(run.poses) - 2))  # every node
        res.append(rms(residual(rows)))
    assert within(res[1], 7.0e-6), res
    assert np.all(np.abs(orders(res) - 4.0) <= 0.1), orders(res)


def test_dqvi4_is_the_richardson_combination_of_h_and_2h_rows(main_runs: dict[float, Run]) -> None:
    run = main_runs[0.05]
    P, W, h = run.poses, run.wrenches, run.h
    rows4 = dqvi4_regressor(P, W, h)
    rows_h = dqvi_regressor(P, W, h)
    k = rows4.nodes
    # 2h rows at node k from p_{k−2}, p_k, p_{k+2}: the DQVI rows of the subsequence through k
    for parity in (0, 1):
        sub = P[parity::2]
        rows_2h = dqvi_regressor(sub, np.zeros((len(sub) - 1, 6)), 2 * h)
        sel = k[(k % 2) == parity]
        H2 = rows_2h.H[(sel - parity) // 2 - 1]
        w = node_wrench_weights(2)
        T2 = w[0] * (W[sel - 1] + W[sel]) + w[1] * (W[sel - 2] + W[sel + 1])
        H_expected = (4.0 * rows_h.H[sel - 1] - H2) / 3.0
        T_expected = (4.0 * rows_h.T[sel - 1] - T2) / 3.0
        mask = (k % 2) == parity
        np.testing.assert_allclose(rows4.H[mask], H_expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rows4.T[mask], T_expected, rtol=0, atol=1e-15)


def test_node_wrench_weights_are_the_hat_integral() -> None:
    """(1/h')∫ hat W dt over held samples, by quadrature of the hat on each held interval."""
    for n in (1, 2, 3, 5):
        w = node_wrench_weights(n)
        # time in units of h' = n h: the i-th held sample after the node covers [i/n, (i+1)/n]
        numeric = [quad(lambda x: 1.0 - x, i / n, (i + 1) / n)[0] for i in range(n)]
        np.testing.assert_allclose(w, numeric, atol=1e-14)
        assert 2 * w.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(node_wrench_weights(2), [3 / 8, 1 / 8], atol=0)


# --------------------------------------------------------------------- FD vs Newton–Euler
def test_fd_rows_are_newton_euler_with_differenced_twists(main_runs: dict[float, Run]) -> None:
    run = main_runs[0.05]
    V, W, h = run.twists, run.wrenches, run.h
    H, T, k = fd_regressor(V, W, h, "central")
    acc = (V[k + 1] - V[k - 1]) / (2 * h)
    np.testing.assert_array_equal(H, newton_euler_regressor(V[k, :3], V[k, 3:], acc[:, :3], acc[:, 3:]))
    np.testing.assert_allclose(T, 0.5 * (W[k - 1] + W[k]), atol=0)
    i = 123
    np.testing.assert_allclose(H[i] @ PI_MAIN, newton_euler_wrench(PAPER_MAIN, V[k[i]], acc[i]), atol=1e-12)
    H, _, k = fd_regressor(V, W, h, "midpoint")
    mid = 0.5 * (V[k] + V[k + 1])
    acc = (V[k + 1] - V[k]) / h
    np.testing.assert_allclose(H[i] @ PI_MAIN, newton_euler_wrench(PAPER_MAIN, mid[i], acc[i]), atol=1e-12)


def test_fd_residual_orders_on_exact_states(main_runs: dict[float, Run]) -> None:
    expected_order = {"forward": 1.0, "backward": 1.0, "midpoint": 2.0, "central": 2.0}
    res: dict[str, list[float]] = {s: [] for s in FD_SCHEMES}
    for h in (0.05, 0.025, 0.0125):
        run = main_runs[h]
        for scheme in FD_SCHEMES:
            res[scheme].append(rms(residual(fd_regressor(run.twists, run.wrenches, h, scheme))))
    for scheme, order in expected_order.items():
        o = orders(res[scheme])
        assert np.all(np.abs(o - order) <= 0.1), (scheme, o)
    # FD midpoint's O(h²) constant is smaller than DQVI's (docs/table1.md)
    run = main_runs[0.05]
    assert res["midpoint"][0] < rms(residual(dqvi_regressor(run.poses, run.wrenches, 0.05)))


def test_fd_row_counts_and_nodes() -> None:
    V = np.random.default_rng(0).normal(size=(10, 6))
    for n_w in (9, 10):
        W = np.ones((n_w, 6))
        assert list(fd_regressor(V, W, 0.1, "forward").nodes) == list(range(0, 9))
        assert list(fd_regressor(V, W, 0.1, "midpoint").nodes) == list(range(0, 9))
        assert list(fd_regressor(V, W, 0.1, "central").nodes) == list(range(1, 9))
        assert list(fd_regressor(V, W, 0.1, "backward").nodes) == list(range(1, n_w))


# ------------------------------------------------------- streaming (one interval at a time) vs batch
def _interval_blocks(P: np.ndarray, j: int, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``U``, ``V`` (6, 10) of the single interval ``p_j → p_{j+stride}``, from its own parameters
    (the way an online estimator forms them, one relative pose at a time)."""
    rp = relative_pose_parameters(P[j : j + stride + 1 : stride])
    return dqvi_half_blocks(rp.phi[0], rp.psi[0], rp.c[0], rp.s[0])


def _streamed_dqvi_row(P: np.ndarray, W: np.ndarray, h: float, k: int) -> tuple[np.ndarray, np.ndarray]:
    """DQVI row of node k from the intervals after and before it: ``(2/h²)(U(f_k) − V(f_{k−1}))``."""
    U, _ = _interval_blocks(P, k)
    _, V = _interval_blocks(P, k - 1)
    return 2.0 / h**2 * (U - V), 0.5 * (W[k - 1] + W[k])


def _streamed_dqvi4_row(P: np.ndarray, W: np.ndarray, h: float, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Richardson row of node k from its pieces: the h row, the 2h row of the 2h intervals around
    the node and the n = 2 node wrench."""
    H_h, T_h = _streamed_dqvi_row(P, W, h, k)
    U2, _ = _interval_blocks(P, k, 2)
    _, V2 = _interval_blocks(P, k - 2, 2)
    H_2h = 2.0 / (2.0 * h) ** 2 * (U2 - V2)
    w2 = node_wrench_weights(2)
    T_2h = w2[0] * (W[k - 1] + W[k]) + w2[1] * (W[k - 2] + W[k + 1])
    return (4.0 * H_h - H_2h) / 3.0, (4.0 * T_h - T_2h) / 3.0


def _stream_rows(P: np.ndarray, W: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    """DQVI and DQVI4 rows node by node, from single-interval half blocks."""
    rows1 = [_streamed_dqvi_row(P, W, h, k) for k in range(1, len(P) - 1)]
    rows4 = [_streamed_dqvi4_row(P, W, h, k) for k in range(2, len(P) - 2)]
    H1, T1 = (np.array(x) for x in zip(*rows1, strict=True))
    H4, T4 = (np.array(x) for x in zip(*rows4, strict=True))
    return H1, T1, H4, T4


def test_streaming_rows_equal_batch_rows(main_runs: dict[float, Run]) -> None:
    rng = np.random.default_rng(7)
    large = random_large_step_poses(60, rng, max_angle=3.0)
    large[::3, 3:] *= -1.0
    cases = [(main_runs[0.05].poses, main_runs[0.05].wrenches, 0.05), (large, rng.normal(size=(59, 6)), 0.1)]
    for P, W, h in cases:
        H1, T1, H4, T4 = _stream_rows(P, W, h)
        b1, b4 = dqvi_regressor(P, W, h), dqvi4_regressor(P, W, h)
        for got, want in ((H1, b1.H), (T1, b1.T), (H4, b4.H), (T4, b4.T)):
            assert got.shape == want.shape
            assert np.max(np.abs(got - want)) <= 1e-14 * max(1.0, np.max(np.abs(want)))


def test_streaming_pieces_compose_to_the_dqvi4_row(main_runs: dict[float, Run]) -> None:
    run = main_runs[0.05]
    P, W, h, k = run.poses, run.wrenches, run.h, 250
    H, T = _streamed_dqvi4_row(P, W, h, k)
    rows4 = dqvi4_regressor(P, W, h)
    i = int(np.flatnonzero(rows4.nodes == k)[0])
    H4, T4 = rows4.H[i], rows4.T[i]
    np.testing.assert_allclose(H, H4, rtol=0, atol=1e-14 * np.abs(H4).max())
    np.testing.assert_allclose(T, T4, rtol=0, atol=1e-15)
    # the parameters of one interval do not depend on the batch they are computed in
    for stride in (1, 2):
        one = relative_pose_parameters(P[k : k + stride + 1 : stride])
        for got, want in zip(one, relative_pose_parameters(P, stride), strict=True):
            np.testing.assert_array_equal(got[0], want[k])


def test_wrench_array_may_have_one_row_per_sample(main_runs: dict[float, Run]) -> None:
    run = main_runs[0.1]
    W_extra = np.vstack([run.wrenches, np.full((1, 6), 1e6)])  # last row unused by DQVI
    for fn in (dqvi_regressor, dqvi4_regressor):
        a, b = fn(run.poses, run.wrenches, 0.1), fn(run.poses, W_extra, 0.1)
        np.testing.assert_array_equal(a.H, b.H)
        np.testing.assert_array_equal(a.T, b.T)


# ------------------------------------------------------------------------- step validity
def test_step_angles_and_aliasing_synthetic() -> None:
    """A spin of θ per sample about z: the poses show min(θ, 2π − θ); |ω| h shows θ."""
    h = 0.05
    thetas = np.array([0.1, 0.3, 1.0, 2.0, 3.0, 2 * np.pi - 0.1, 0.2])
    angles = np.concatenate([[0.0], np.cumsum(thetas)])
    q = quat_from_rotation_vector(angles[:, None] * np.array([0.0, 0.0, 1.0]))
    P = np.concatenate([np.zeros((len(q), 3)), q], axis=1)
    np.testing.assert_allclose(step_rotation_angles(P), np.minimum(thetas, 2 * np.pi - thetas), atol=1e-12)
    omega = np.concatenate([thetas, [0.2]]) / h  # twist logged at each sample = the following step's rate
    V = np.zeros((len(P), 6))
    V[:, 2] = omega
    np.testing.assert_allclose(twist_step_angles(V, h), np.abs(omega) * h, atol=1e-15)
    pose_only = check_steps(P, max_step_angle=0.5)
    np.testing.assert_array_equal(pose_only.invalid, [False, False, True, True, True, False, False])
    assert not pose_only.aliased.any() and np.all(np.isnan(pose_only.twist_angle))
    both = check_steps(P, V, h, max_step_angle=0.5)
    # either end counts: interval j has ω_j = θ_j/h and ω_{j+1} = θ_{j+1}/h at its ends
    np.testing.assert_array_equal(both.invalid, [False, True, True, True, True, True, False])
    np.testing.assert_array_equal(both.aliased, [False, False, False, False, True, True, False])
    np.testing.assert_allclose(both.twist_angle, np.maximum(omega[:-1], omega[1:]) * h, atol=1e-15)


def test_step_validity_on_a_fast_spinning_body(run_factory: Callable[..., Run]) -> None:
    """Set (iii) under the unscaled excitation spins past |ω| h = π (docs/dqvi.md#step-rejection)."""
    run = run_factory(PAPER_SET_III, 0.05, 30.0, body_scaled=False)
    assert np.max(np.linalg.norm(run.twists[:, :3], axis=1)) > 60.0
    chk = check_steps(run.poses, run.twists, run.h)
    assert chk.aliased.sum() > 10
    assert np.all(chk.invalid[chk.aliased])
    # |Φ| near 1 does not catch aliasing (docs/dqvi.md#step-rejection)
    phi_norm = np.linalg.norm(relative_pose_parameters(run.poses).phi, axis=1)
    assert np.sum(phi_norm[chk.aliased] >= 0.999) < 0.5 * chk.aliased.sum()
    # the main set stays far below the limit: nothing flagged
    main = run_factory(PAPER_MAIN, 0.05, 30.0)
    assert not check_steps(main.poses, main.twists, 0.05).invalid.any()


def test_default_step_limit_keeps_quarter_radian_steps_and_flags_half_radian_ones() -> None:
    """The default limit lies in the 0.25–0.5 rad band of docs/dqvi.md#step-rejection."""
    angles = np.concatenate([[0.0], np.cumsum([0.25, 0.5, 0.1])])
    q = quat_from_rotation_vector(angles[:, None] * np.array([0.0, 0.6, 0.8]))
    P = np.concatenate([np.zeros((len(q), 3)), q], axis=1)
    np.testing.assert_array_equal(check_steps(P).invalid, [False, True, False])
    np.testing.assert_array_equal(
        check_steps(P).invalid, check_steps(P, max_step_angle=DEFAULT_MAX_STEP_ANGLE).invalid
    )


def test_rows_touching_invalid_follow_the_stencils() -> None:
    N = 12
    P = np.tile([0.0, 0, 0, 1, 0, 0, 0], (N, 1))
    bad = np.zeros(N - 1, dtype=bool)
    bad[5] = True  # interval [t_5, t_6]
    expected = {
        "dqvi": {5, 6},
        "dqvi4": {4, 5, 6, 7},
        "fd_forward": {5},
        "fd_backward": {6},
        "fd_midpoint": {5},
        "fd_central": {5, 6},
    }
    W = np.zeros((N - 1, 6))
    V = np.zeros((N, 6))
    nodes = {
        "dqvi": dqvi_regressor(P, W, 0.1).nodes,
        "dqvi4": dqvi4_regressor(P, W, 0.1).nodes,
        **{f"fd_{s}": fd_regressor(V, np.zeros((N, 6)), 0.1, s).nodes for s in FD_SCHEMES},
    }
    assert set(nodes) == set(STENCIL_INTERVALS)
    for method, k in nodes.items():
        mask = rows_touching_invalid(k, bad, method)
        assert set(k[mask].tolist()) == expected[method], method


# ---------------------------------------------------------------------------- validators
def test_bad_inputs_raise_value_errors_naming_the_field() -> None:
    P = np.tile([0.0, 0, 0, 1, 0, 0, 0], (6, 1))
    W = np.zeros((5, 6))
    with pytest.raises(ValueError, match=r"poses: expected shape \(N, 7\)"):
        dqvi_regressor(P[:, :6], W, 0.1)
    with pytest.raises(ValueError, match="poses: expected at least 5"):
        dqvi4_regressor(P[:4], W[:3], 0.1)
    bad = P.copy()
    bad[2, 4] = np.nan
    with pytest.raises(ValueError, match="poses: non-finite value in row 2"):
        dqvi_regressor(bad, W, 0.1)
    bad = P.copy()
    bad[3, 3] = 1.01
    with pytest.raises(ValueError, match=r"poses: quaternion norm .* row 3"):
        dqvi_regressor(bad, W, 0.1)
    with pytest.raises(ValueError, match="wrenches: expected 5 or 6 rows"):
        dqvi_regressor(P, W[:4], 0.1)
    with pytest.raises(ValueError, match="wrenches: expected shape"):
        dqvi_regressor(P, W[:, :3], 0.1)
    with pytest.raises(ValueError, match="h: expected a positive"):
        dqvi_regressor(P, W, 0.0)
    with pytest.raises(ValueError, match="h: expected a positive"):
        dqvi_regressor(P, W, float("nan"))
    with pytest.raises(ValueError, match="scheme"):
        fd_regressor(np.zeros((6, 6)), W, 0.1, "trapezoid")
    with pytest.raises(ValueError, match="twists: non-finite"):
        fd_regressor(np.full((6, 6), np.inf), W, 0.1)
    with pytest.raises(ValueError, match="method"):
        rows_touching_invalid([1], [False], "dqvi8")
    with pytest.raises(ValueError, match="poses, twists"):
        check_steps()
    with pytest.raises(ValueError, match="h: the sample period"):
        check_steps(twists=np.zeros((3, 6)))
    with pytest.raises(ValueError, match="max_step_angle"):
        check_steps(P, max_step_angle=-1.0)
    with pytest.raises(ValueError, match=r"phi, psi: expected vectors of one shape \(\.\.\., 3\)"):
        dqvi_half_blocks(np.zeros(4), np.zeros(4), 1.0, 0.0)
    with pytest.raises(ValueError, match="c, s: expected scalars of shape"):
        dqvi_half_blocks(np.zeros((2, 3)), np.zeros((2, 3)), 1.0, np.zeros(2))
    # slightly denormalised quaternions (within the log tolerance) are renormalised, not rejected
    near = P.copy()
    near[:, 3] = 1.0005
    np.testing.assert_allclose(dqvi_regressor(near, W, 0.1).H, dqvi_regressor(P, W, 0.1).H, atol=1e-12)
