"""Variable-step DQVI rows on irregular and asynchronous time grids (docs/irregular.md#checks).

Logs are simulated with :func:`freeflyer_env.dynamics.integrate_interval` over the merged time
axis of the pose samples and the command stamps (each command held from its stamp until the next;
zero wrench before the first), main parameter set and excitation of
docs/experiments.md#excitation, 30 s, exact poses.  Jitter: Gaussian with the stated std in units
of h, clipped at ±0.3 h, independently for the command and pose streams.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scipy.integrate import quad

from adaptive.dualquat import dq_conjugate, dq_multiply, pose_to_dq, quat_from_rotation_vector, quat_multiply
from adaptive.inertia import InertialParameters, group_errors
from adaptive.irregular import (
    DQVI4_STENCILS,
    dqvi4_regressor_irregular,
    dqvi_regressor_irregular,
    interval_wrench_moments,
    step_ratio_weights,
    valid_intervals,
    variable_step_rows,
)
from adaptive.regressors import dqvi4_regressor, dqvi_regressor
from adaptive.robots import PAPER_MAIN
from adaptive.signals import PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD, sinusoid_wrenches
from freeflyer_env.dynamics import initial_state
from freeflyer_env.state import pose_from_state
from freeflyer_env.timed import simulate_at

PI_MAIN = PAPER_MAIN.pi


# -------------------------------------------------------------------------------- helpers
def excitation(t: np.ndarray) -> np.ndarray:
    """The main set's multisine sampled at the command stamps ``t`` (docs/experiments.md#excitation)."""
    return sinusoid_wrenches(t, PAPER_AMPLITUDES, PAPER_FREQUENCIES_HZ, PAPER_PHASES_RAD)


def simulate_log(pose_t: np.ndarray, command_t: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """Poses (N, 7) ``[p_I, q_IB]`` at ``pose_t`` of the main-set body starting at rest at the
    origin at the earliest stamp, under commands held from their stamps (zero before the first)."""
    return pose_from_state(simulate_at(PAPER_MAIN, initial_state(), command_t, commands, pose_t))



def jittered(n: int, h: float, rel: float, rng: np.random.Generator, offset: float = 0.0) -> np.ndarray:
    """``(k + offset + j_k) h``, ``j_k`` Gaussian of std ``rel`` clipped at ±0.3."""
    j = np.clip(rng.normal(0.0, rel, n), -0.3, 0.3) if rel else np.zeros(n)
    return (np.arange(n) + offset + j) * h


@cache
def log(h: float, rel: float, offset: float | None, seed: int, command_rel: float | None = None) -> tuple:
    """``(pose_t, poses, command_t, commands)`` of a 30 s log.  ``offset`` None: synchronous (pose
    stamps = command stamps); otherwise poses at ``(k + offset) h`` with their own jitter.
    ``command_rel``: the commands' jitter if it differs from the poses' ``rel``."""
    rng = np.random.default_rng(seed)
    n = round(30.0 / h) + 1
    command_t = jittered(n, h, rel if command_rel is None else command_rel, rng)
    pose_t = command_t if offset is None else jittered(n, h, rel, rng, offset)
    commands = excitation(command_t)
    return pose_t, simulate_log(pose_t, command_t, commands), command_t, commands


def residual(rows: tuple) -> np.ndarray:
    return np.einsum("kij,j->ki", rows[0], PI_MAIN) - rows[1]


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def ls_group_errors(rows: tuple) -> np.ndarray:
    """Batch-LS inertia / CoM / mass errors (docs/experiments.md#error-metrics)."""
    pi_hat = np.linalg.lstsq(rows[0].reshape(-1, 10), rows[1].reshape(-1), rcond=None)[0]
    e = group_errors(InertialParameters.from_pi(pi_hat), PAPER_MAIN)
    return np.array([e["inertia"], e["com"], e["mass"]])


def orders(errors: list) -> np.ndarray:
    """Observed orders ``log2(e(h)/e(h/2))`` along the first axis."""
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


def random_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 7) poses with steps of 0.3 … 2.5 rad and ~0.5 m."""
    q = [quat_from_rotation_vector(rng.normal(size=3))]
    p = [rng.normal(size=3)]
    for _ in range(n - 1):
        axis = rng.normal(size=3)
        step = quat_from_rotation_vector(rng.uniform(0.3, 2.5) * axis / np.linalg.norm(axis))
        q.append(quat_multiply(q[-1], step))
        p.append(p[-1] + 0.5 * rng.normal(size=3))
    return np.concatenate([np.array(p), np.array(q)], axis=1)


# ------------------------------------------------------ docs/irregular.md#variable-step-rows
def test_equal_steps_give_the_dqvi_rows_bit_for_bit() -> None:
    """At equal steps (dyadic h: exactly equal differences) the rows are dqvi_regressor's, and the
    node impulse is exactly ½ (W_{k−1} + W_k)."""
    h = 0.0625
    t = np.arange(120) * h
    W = excitation(t)
    P = simulate_log(t, t, W)
    for wrenches in (W, W[:-1]):
        ref = dqvi_regressor(P, wrenches, h)
        rows = dqvi_regressor_irregular(t, P, None, wrenches)
        np.testing.assert_array_equal(rows.nodes, ref.nodes)
        np.testing.assert_array_equal(rows.H, ref.H)
        np.testing.assert_array_equal(rows.T, 0.5 * (W[:-2] + W[1:-1]))
    np.testing.assert_array_equal(dqvi_regressor_irregular(t, P, t, W).H, ref.H)


def test_uniform_float_times_match_dqvi_and_dqvi4_rows() -> None:
    """``t = k h`` in floating point (steps equal to rounding) gives the uniform rows to 1e-12;
    the four-stencil fourth-order rows are then the Richardson rows (docs/richardson.md)."""
    h = 0.05
    t = np.arange(600) * h
    W = excitation(t)
    P = simulate_log(t, t, W)
    for ref, rows in (
        (dqvi_regressor(P, W, h), dqvi_regressor_irregular(t, P, None, W)),
        (dqvi4_regressor(P, W, h), dqvi4_regressor_irregular(t, P, None, W)),
    ):
        np.testing.assert_array_equal(rows.nodes, ref.nodes)
        assert np.max(np.abs(rows.H - ref.H)) <= 1e-12 * np.max(np.abs(ref.H))
        assert np.max(np.abs(rows.T - ref.T)) <= 1e-12 * np.max(np.abs(ref.T))


# ------------------------------------------------------------ docs/irregular.md#node-impulse
def test_node_impulse_is_exact_for_commands_switching_inside_intervals() -> None:
    """F = T̄ (h_b + h_a)/2 equals ∫ hat W dt by adaptive quadrature on each constant piece, for
    every stencil shape, with switches inside pose intervals and on pose stamps."""
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.02, 0.08, 40))
    command_t = np.sort(np.concatenate([rng.uniform(t[0] - 0.05, t[-1], 60), t[::3]]))
    commands = rng.normal(size=(len(command_t), 6))
    P = np.tile([0.0, 0, 0, 1, 0, 0, 0], (len(t), 1))
    moments = interval_wrench_moments(t, command_t, commands)
    assert moments.known.all()
    k = np.arange(2, len(t) - 2)

    def wrench(x: float, axis: int) -> float:
        return commands[np.searchsorted(command_t, x, side="right") - 1, axis]

    def hat_impulse(tb: float, tn: float, ta: float, axis: int) -> float:
        kinks = command_t[(command_t > tb) & (command_t < ta)]
        rise = quad(lambda x: (x - tb) / (tn - tb) * wrench(x, axis), tb, tn, points=kinks, limit=200)[0]
        fall = quad(lambda x: (ta - x) / (ta - tn) * wrench(x, axis), tn, ta, points=kinks, limit=200)[0]
        return rise + fall

    for ob, oa in DQVI4_STENCILS:
        _, T = variable_step_rows(t, P, moments, k + ob, k, k + oa)
        for row in range(0, len(k), 4):
            kk = k[row]
            for axis in (0, 4):
                impulse = hat_impulse(t[kk + ob], t[kk], t[kk + oa], axis)
                got = T[row, axis] * (t[kk + oa] - t[kk + ob]) / 2.0
                assert abs(got - impulse) <= 1e-12 * max(1.0, abs(impulse)), (ob, oa, kk, axis)


def test_wide_stencil_at_equal_steps_uses_the_subsampling_weights() -> None:
    """The stencil (k−2, k, k+2) at equal steps: ⅜ (W_{k−1} + W_k) + ⅛ (W_{k−2} + W_{k+1})
    (docs/dqvi.md#step-rejection)."""
    t = np.arange(12) * 0.125
    W = np.random.default_rng(1).normal(size=(12, 6))
    moments = interval_wrench_moments(t, t, W)
    k = np.arange(2, 10)
    _, T = variable_step_rows(t, np.tile([0.0, 0, 0, 1, 0, 0, 0], (12, 1)), moments, k - 2, k, k + 2)
    expected = 0.375 * (W[k - 1] + W[k]) + 0.125 * (W[k - 2] + W[k + 1])
    np.testing.assert_allclose(T, expected, rtol=0, atol=1e-15)


# ------------------------------------------------ the rows are the discrete action's derivative
def _action(dq: np.ndarray, t: np.ndarray, M: np.ndarray) -> float:
    """Σ_j (2/h_j) x_jᵀ M x_j (docs/irregular.md#variable-step-rows) for poses as (N, 8) DQs."""
    f = dq_multiply(dq_conjugate(dq[:-1]), dq[1:])
    x = np.concatenate([f[:, 1:4], f[:, 5:8]], axis=1)
    return float(np.sum((2.0 / np.diff(t)) * np.einsum("ki,ij,kj->k", x, M, x)))


def _del_mismatch(t: np.ndarray, poses: np.ndarray, H: np.ndarray) -> float:
    """max over nodes of ‖H̄_k π s̄_k + ∂Σℓ/∂ξ_k‖ / ‖∂Σℓ/∂ξ_k‖ (central differences, step 1e-6)."""
    M = PAPER_MAIN.spatial_inertia()
    dq = pose_to_dq(poses[:, :3], poses[:, 3:])
    eps = 1e-6
    worst = 0.0
    for k in range(1, len(t) - 1):
        grad = np.empty(6)
        for i in range(6):
            xi = np.zeros(8)
            xi[1 + i if i < 3 else 5 + i - 3] = 1.0
            vals = []
            for sgn in (1.0, -1.0):
                pert = dq.copy()
                pert[k] = dq_multiply(dq[k], np.eye(8)[0] + sgn * eps * 0.5 * xi)
                vals.append(_action(pert, t, M))
            grad[i] = (vals[0] - vals[1]) / (2.0 * eps)
        s_bar = 0.5 * (t[k + 1] - t[k - 1])
        worst = max(worst, float(np.linalg.norm(H[k - 1] @ PI_MAIN * s_bar + grad) / np.linalg.norm(grad)))
    return worst


def test_rows_are_the_derivative_of_the_variable_step_action() -> None:
    rng = np.random.default_rng(2026)
    t = np.cumsum(rng.uniform(0.02, 0.1, 9))
    poses = random_poses(9, rng)
    rows = dqvi_regressor_irregular(t, poses, None, np.zeros((9, 6)))
    assert _del_mismatch(t, poses, rows.H) <= 1e-8
    # the uniform rows at the mean step do not satisfy the variable-step equations
    uniform = dqvi_regressor(poses, np.zeros((9, 6)), float(np.mean(np.diff(t))))
    assert _del_mismatch(t, poses, uniform.H) > 0.05


# ------------------------------------------------------- orders on jittered and async logs
STEPS = (0.1, 0.05, 0.025)


@pytest.mark.parametrize(
    ("rel", "offset", "residual_order"),
    [(0.1, None, 1.0), (0.1, 0.5, 1.0), (0.0, 0.5, 2.0)],  # one jitter draw per h: ±0.2 on its order
    ids=["10 % jitter, synchronous", "10 % jitter, poses offset h/2", "uniform, poses offset h/2"],
)
def test_dqvi_orders_on_jittered_and_offset_grids(
    rel: float, offset: float | None, residual_order: float
) -> None:
    """With jitter the rows' residual is first order (the (h_a − h_b) term of
    docs/irregular.md#fourth-order-on-irregular-grids) and the batch-LS errors second order (that
    term telescopes along the log; the mass converges faster than order 2 here); without jitter,
    poses offset from the commands, both are second order."""
    res, err = [], []
    for h in STEPS:
        rows = dqvi_regressor_irregular(*log(h, rel, offset, 0))
        res.append(rms(residual(rows)))
        err.append(ls_group_errors(rows))
    assert np.all(np.abs(orders(res) - residual_order) <= (0.2 if rel else 0.1)), orders(res)
    assert np.all(np.abs(orders(err)[:, :2] - 2.0) <= 0.15), orders(err)
    assert np.mean(orders(err)[:, 2]) >= 1.7, orders(err)  # the mass's order is irregular with jitter


SEEDS = range(5)
CASES = {
    "10 % jitter, synchronous": (0.1, None),
    "uniform commands, poses offset h/2": (0.0, 0.5),
    "10 % jitter, poses offset h/2": (0.1, 0.5),
}


@pytest.mark.parametrize("case", list(CASES))
def test_jittered_and_asynchronous_logs_keep_the_uniform_accuracy(case: str) -> None:
    """Variable-step DQVI within 1.5× of the uniform DQVI error per group (median over 5 seeds,
    h = 0.05 s); the fourth-order rows at least 20× better than DQVI on the same log."""
    rel, offset = CASES[case]
    uniform = ls_group_errors(dqvi_regressor_irregular(*log(0.05, 0.0, None, 0)))
    dqvi, dqvi4 = [], []
    for seed in SEEDS:
        data = log(0.05, rel, offset, seed)
        dqvi.append(ls_group_errors(dqvi_regressor_irregular(*data)))
        dqvi4.append(ls_group_errors(dqvi4_regressor_irregular(*data)))
    dqvi_med, dqvi4_med = np.median(dqvi, axis=0), np.median(dqvi4, axis=0)
    assert np.all(dqvi_med <= 1.5 * uniform), (dqvi_med, uniform)
    assert np.all(dqvi4_med <= dqvi_med / 20.0), (dqvi4_med, dqvi_med)


def test_fourth_order_rows_on_jittered_poses() -> None:
    """Poses with 10 % jitter, commands uniform: the step-ratio rows reach order 4 in the LS errors
    (residual order 3: the O(ε h³) term left), while fixed Richardson weights stay at order 2."""
    res, err, fixed = [], [], []
    for h in STEPS:
        data = log(h, 0.1, 0.25, 0, command_rel=0.0)
        rows = dqvi4_regressor_irregular(*data)
        res.append(rms(residual(rows)))
        err.append(ls_group_errors(rows))
        t, P, ct, cw = data
        moments = interval_wrench_moments(t, ct, cw)
        k = np.arange(2, len(t) - 2)
        H1, T1 = variable_step_rows(t, P, moments, k - 1, k, k + 1)
        H2, T2 = variable_step_rows(t, P, moments, k - 2, k, k + 2)
        fixed.append(ls_group_errors(((4.0 * H1 - H2) / 3.0, (4.0 * T1 - T2) / 3.0)))
    assert np.all(orders(err) >= 3.5), orders(err)
    assert np.all(np.abs(orders(res) - 3.0) <= 0.3), orders(res)
    assert np.all(orders(fixed)[-1] <= 2.3), orders(fixed)
    assert np.all(np.asarray(fixed)[-1] >= 20.0 * np.asarray(err)[-1]), (fixed, err)


def _conditions(a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    return [np.ones_like(a), b - a, a * a - a * b + b * b, (b - a) * (a * a + b * b)]


def test_step_ratio_weights_satisfy_their_conditions() -> None:
    rng = np.random.default_rng(9)
    a = rng.uniform(0.7, 1.3, (50, 4)) * np.array([1, 2, 1, 2]) * 0.05
    b = rng.uniform(0.7, 1.3, (50, 4)) * np.array([1, 2, 2, 1]) * 0.05
    for n in (2, 3, 4):
        w = step_ratio_weights(a, b, n)
        c = _conditions(a, b)
        np.testing.assert_allclose(np.einsum("kr,kr->k", w, c[0]), 1.0, atol=1e-9)
        for ci in c[1:n]:
            assert np.max(np.abs(np.einsum("kr,kr->k", w, ci))) <= 1e-9 * 0.05 ** 3
    # equal steps: the conditions are dependent, the weights stay finite
    w = step_ratio_weights(np.tile([1.0, 2, 1, 2], (3, 1)), np.tile([1.0, 2, 2, 1], (3, 1)), 4)
    assert np.all(np.isfinite(w)) and np.allclose(w.sum(axis=1), 1.0)


def test_the_four_stencils_cannot_cancel_the_third_order_term() -> None:
    """On the product grid {h₀, H₀} × {h₁, H₁} of DQVI4_STENCILS the fourth condition depends on the
    first three (docs/irregular.md#fourth-order-on-irregular-grids): its matrix is singular."""
    rng = np.random.default_rng(4)
    steps = rng.uniform(0.035, 0.065, (200, 4))  # h_{k−2}, h_{k−1}, h_k, h_{k+1}
    h0, h1 = steps[:, 1], steps[:, 2]
    H0, H1 = steps[:, 0] + h0, h1 + steps[:, 3]
    before = np.stack([h0, H0, h0, H0], axis=1)
    after = np.stack([h1, H1, H1, h1], axis=1)
    assert [(-1, 1), (-2, 2), (-1, 2), (-2, 1)] == list(DQVI4_STENCILS)
    scale = np.mean(before + after, axis=1, keepdims=True)
    A = np.stack(_conditions(before / scale, after / scale), axis=1)
    sv = np.linalg.svd(A, compute_uv=False)
    assert np.all(sv[:, 3] <= 1e-12 * sv[:, 0]) and np.all(sv[:, 2] >= 1e-3 * sv[:, 0])
    w = step_ratio_weights(before, after, 3)  # the default of dqvi4_regressor_irregular
    c = _conditions(before, after)
    assert np.max(np.abs(np.einsum("kr,kr->k", w, c[1]))) <= 1e-15
    assert np.max(np.abs(np.einsum("kr,kr->k", w, c[2]))) <= 1e-16


# ------------------------------------------------------------------ gaps and unknown wrench
def test_gaps_and_unknown_wrench_form_no_rows() -> None:
    t = np.array([0.0, 0.05, 0.1, 0.15, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55])
    P = np.tile([0.0, 0, 0, 1, 0, 0, 0], (len(t), 1))
    W = np.ones((len(t), 6))
    rows = dqvi_regressor_irregular(t, P, None, W, max_step=0.075)
    np.testing.assert_array_equal(rows.nodes, [1, 2, 5, 6, 7, 8])  # nodes 3 and 4 touch [0.15, 0.3]
    assert len(rows.H) == len(rows.T) == 6
    np.testing.assert_array_equal(dqvi_regressor_irregular(t, P, None, W).nodes, np.arange(1, 9))
    # commands start at 0.12: no row before [t_1, t_3] is fully known; and end at 0.42
    ct = np.array([0.12, 0.2, 0.33])
    rows = dqvi_regressor_irregular(t, P, ct, np.ones((3, 6)), command_end=0.42)
    np.testing.assert_array_equal(rows.nodes, [4, 5])
    m = interval_wrench_moments(t, ct, np.ones((3, 6)), command_end=0.42)
    np.testing.assert_array_equal(m.known, [False, False, False, True, True, True, False, False, False])
    expected = [False, False, False, False, True, True, False, False, False]  # [0.15, 0.3] is a gap
    np.testing.assert_array_equal(valid_intervals(t, m, 0.1), expected)
    rows4 = dqvi4_regressor_irregular(t, P, None, W, max_step=0.075)
    np.testing.assert_array_equal(rows4.nodes, [6, 7])


def test_bad_inputs_raise_value_errors_naming_the_argument() -> None:
    t = np.arange(6) * 0.1
    P = np.tile([0.0, 0, 0, 1, 0, 0, 0], (6, 1))
    W = np.zeros((6, 6))
    with pytest.raises(ValueError, match="t: expected strictly increasing times"):
        dqvi_regressor_irregular(t[::-1], P, None, W)
    with pytest.raises(ValueError, match="t: expected strictly increasing times"):
        dqvi_regressor_irregular(np.r_[t[:3], t[2:5]], P, None, W)
    with pytest.raises(ValueError, match="t: non-finite time at index 2"):
        dqvi_regressor_irregular(np.r_[t[:2], np.nan, t[3:]], P, None, W)
    with pytest.raises(ValueError, match="t: expected a 1-D array"):
        dqvi_regressor_irregular(t[:, None], P, None, W)
    with pytest.raises(ValueError, match="poses: expected 6 rows to match t"):
        dqvi_regressor_irregular(t, P[:5], None, W)
    with pytest.raises(ValueError, match="poses: non-finite value in row 1"):
        dqvi_regressor_irregular(t, np.r_[P[:1], np.full((1, 7), np.nan), P[2:]], None, W)
    with pytest.raises(ValueError, match="command_wrenches: expected 5 or 6 rows"):
        dqvi_regressor_irregular(t, P, None, W[:3])
    with pytest.raises(ValueError, match="command_wrenches: expected 4 rows"):
        dqvi_regressor_irregular(t, P, t[:4], W)
    with pytest.raises(ValueError, match="command_wrenches: expected shape"):
        dqvi_regressor_irregular(t, P, None, W[:, :3])
    with pytest.raises(ValueError, match="command_wrenches: non-finite value in row 0"):
        dqvi_regressor_irregular(t, P, None, np.full((6, 6), np.inf))
    with pytest.raises(ValueError, match="command_t: expected strictly increasing"):
        dqvi_regressor_irregular(t, P, t[::-1], W)
    with pytest.raises(ValueError, match="max_step: expected a positive step"):
        dqvi_regressor_irregular(t, P, None, W, max_step=-1.0)
    with pytest.raises(ValueError, match="command_end: expected a time"):
        dqvi_regressor_irregular(t, P, None, W, command_end="soon")
    with pytest.raises(ValueError, match="t: expected at least 5 times"):
        dqvi4_regressor_irregular(t[:4], P[:4], None, W[:4])
    with pytest.raises(ValueError, match="n_conditions: expected 2, 3 or 4"):
        step_ratio_weights(np.ones((1, 4)), np.ones((1, 4)), 5)
    with pytest.raises(ValueError, match="before, node, after: expected 0 <= before < node < after"):
        variable_step_rows(t, P, interval_wrench_moments(t, None, W), [1], [1], [2])
    with pytest.raises(ValueError, match="before, after: expected positive finite steps"):
        step_ratio_weights(np.zeros((1, 4)), np.ones((1, 4)))
