"""RecursiveQR against batch least squares (docs/estimation.md#checks) and its bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive.recursive import RecursiveQR
from adaptive.rigid_body import newton_euler_regressor
from adaptive.robots import PAPER_MAIN

H_STEP = 0.05


def multisine_rows(
    rng: np.random.Generator, n_steps: int, pi_true: np.ndarray, noise_std: float, rotate: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Newton–Euler rows (n_steps, 6, 10) and noisy wrenches (n_steps, 6) on a smooth multisine
    twist (|ω| ~ 1 rad/s, |v| ~ 1 m/s, like the paper excitation, docs/experiments.md#excitation);
    no rotation if ``rotate`` is False."""
    t = np.arange(n_steps)[:, None] * H_STEP
    amp = rng.uniform(0.3, 1.0, 6)
    freq = rng.uniform(0.05, 0.4, 6)
    phase = rng.uniform(0.0, 2.0 * np.pi, 6)
    arg = 2.0 * np.pi * freq * t + phase
    twist = amp * np.sin(arg)
    twist_dot = amp * 2.0 * np.pi * freq * np.cos(arg)
    if not rotate:
        twist[:, :3] = 0.0
        twist_dot[:, :3] = 0.0
    Y = newton_euler_regressor(twist[:, :3], twist[:, 3:], twist_dot[:, :3], twist_dot[:, 3:])
    W = Y @ pi_true + noise_std * rng.standard_normal((n_steps, 6))
    return Y, W


def test_t8_recursive_qr_equals_batch_lstsq_600_noisy_steps():
    rng = np.random.default_rng(8)
    Y, W = multisine_rows(rng, 600, PAPER_MAIN.pi, noise_std=4.47e-3)
    qr = RecursiveQR()
    for k in range(600):
        qr.update(Y[k], W[k])
    H, T = Y.reshape(-1, 10), W.reshape(-1)
    pi_batch, res, rank, _ = np.linalg.lstsq(H, T, rcond=None)
    assert rank == 10
    sol = qr.solve()
    assert sol.rank_ok
    assert np.max(np.abs(sol.pi - pi_batch)) <= 1e-12
    rss_batch = float(np.sum((H @ pi_batch - T) ** 2))
    assert qr.rss == pytest.approx(rss_batch, rel=1e-9)
    assert qr.rss == pytest.approx(float(res[0]), rel=1e-9)
    assert qr.n_rows == 3600
    Rf, zf = qr.factors()
    assert Rf.flags.f_contiguous and np.array_equal(Rf, qr.R) and np.array_equal(zf, qr.z)
    assert not np.any(np.tril(Rf, -1))
    # ‖Hπ − T‖² = ‖Rπ − z‖² + rss for any π
    pi_any = PAPER_MAIN.pi + rng.standard_normal(10)
    lhs = float(np.sum((H @ pi_any - T) ** 2))
    assert lhs == pytest.approx(float(np.sum((qr.R @ pi_any - qr.z) ** 2)) + qr.rss, rel=1e-11)
    # the noise-free truth is close, the noisy solution is not exact: the data are not trivial
    assert 1e-6 < np.max(np.abs(sol.pi - PAPER_MAIN.pi)) < 1e-2


@pytest.mark.parametrize("lam", [0.99, 0.95])
def test_t8_forgetting_equals_weighted_batch_lstsq(lam):
    rng = np.random.default_rng(9)
    n = 600
    Y, W = multisine_rows(rng, n, PAPER_MAIN.pi, noise_std=4.47e-3)
    qr = RecursiveQR(forgetting=lam)
    mixed_blocks = []
    for k in range(n):
        if k % 50 == 7:  # a 12-row block now and then (two samples at once)
            Hk, Tk = np.vstack([Y[k], Y[k]]), np.concatenate([W[k], W[k] + 1e-3])
        else:
            Hk, Tk = Y[k], W[k]
        qr.update(Hk, Tk)
        mixed_blocks.append((Hk, Tk))
    # block added at step k has weight lam^(n-1-k) on its squared residual
    sw = [np.sqrt(lam ** (n - 1 - k)) for k in range(n)]
    H = np.vstack([s * Hk for s, (Hk, _) in zip(sw, mixed_blocks, strict=True)])
    T = np.concatenate([s * Tk for s, (_, Tk) in zip(sw, mixed_blocks, strict=True)])
    pi_batch, *_ = np.linalg.lstsq(H, T, rcond=None)
    sol = qr.solve()
    assert np.max(np.abs(sol.pi - pi_batch)) <= 1e-12
    assert qr.rss == pytest.approx(float(np.sum((H @ pi_batch - T) ** 2)), rel=1e-9)
    expected_eff = sum(Hk.shape[0] * w**2 for w, (Hk, _) in zip(sw, mixed_blocks, strict=True))
    assert qr.effective_rows == pytest.approx(expected_eff, rel=1e-12)


def test_solve_reports_rank_deficiency():
    qr = RecursiveQR()
    sol = qr.solve()
    assert sol.pi is None and not sol.rank_ok  # no rows
    # at rest: zero regressor rows
    qr.update(np.zeros((6, 10)), np.zeros(6))
    assert qr.solve().pi is None and not qr.rank_ok()
    # translating without rotating: the six inertia columns are exactly zero
    rng = np.random.default_rng(1)
    Y, W = multisine_rows(rng, 200, PAPER_MAIN.pi, 1e-3, rotate=False)
    qr = RecursiveQR()
    for k in range(200):
        qr.update(Y[k], W[k])
    sol = qr.solve()
    assert sol.pi is None and not sol.rank_ok and sol.rcond < 1e-10
    # fewer than 10 rows cannot determine 10 parameters
    qr = RecursiveQR()
    qr.update(rng.standard_normal((6, 10)), rng.standard_normal(6))
    assert qr.solve().pi is None
    qr.update(rng.standard_normal((6, 10)), rng.standard_normal(6))
    assert qr.solve().pi is not None


def test_rank_threshold_is_respected():
    rng = np.random.default_rng(2)
    H = rng.standard_normal((40, 10))
    H[:, 9] = H[:, 8] + 1e-9 * rng.standard_normal(40)  # nearly collinear columns
    T = rng.standard_normal(40)
    loose, strict = RecursiveQR(rcond_tol=1e-14), RecursiveQR(rcond_tol=1e-6)
    loose.update(H, T)
    strict.update(H, T)
    assert loose.solve().rank_ok and not strict.solve().rank_ok
    assert 1e-14 < loose.rcond() < 1e-6


def test_snapshot_restore_and_copy_roll_back_exactly():
    rng = np.random.default_rng(3)
    Y, W = multisine_rows(rng, 40, PAPER_MAIN.pi, 1e-3)
    qr = RecursiveQR(forgetting=0.98)
    for k in range(30):
        qr.update(Y[k], W[k])
    state = qr.snapshot()
    twin = qr.copy()
    R0, z0, rss0, n0, e0 = qr.R, qr.z, qr.rss, qr.n_rows, qr.effective_rows
    for k in range(30, 40):
        qr.update(Y[k], W[k])
    assert qr.n_rows == n0 + 60 and not np.array_equal(qr.R, R0)
    qr.restore(state)
    assert np.array_equal(qr.R, R0) and np.array_equal(qr.z, z0)
    assert qr.rss == rss0 and qr.n_rows == n0 and qr.effective_rows == e0
    # the copy is independent and continues identically
    for k in range(30, 40):
        qr.update(Y[k], W[k])
        twin.update(Y[k], W[k])
    assert np.array_equal(qr.R, twin.R) and qr.rss == twin.rss
    with pytest.raises(ValueError, match="state"):
        RecursiveQR(n_params=4).restore(state)
    qr.reset()
    assert qr.n_rows == 0 and qr.rss == 0.0 and not np.any(qr.R)


def test_innovation_rss_increase_and_information():
    rng = np.random.default_rng(4)
    Y, W = multisine_rows(rng, 101, PAPER_MAIN.pi, 1e-2)
    qr = RecursiveQR()
    for k in range(100):
        qr.update(Y[k], W[k])
    H, T = Y[:100].reshape(-1, 10), W[:100].reshape(-1)
    pi_batch, *_ = np.linalg.lstsq(H, T, rcond=None)
    e = qr.innovation(Y[100], W[100])
    np.testing.assert_allclose(e, W[100] - Y[100] @ pi_batch, rtol=0, atol=1e-12)
    # rss increase: eᵀ(I + H (HᵀH)⁻¹ Hᵀ)⁻¹ e, and equal to the batch rss difference
    info = H.T @ H
    S = np.eye(6) + Y[100] @ np.linalg.solve(info, Y[100].T)
    expected = float(e @ np.linalg.solve(S, e))
    rss_before = qr.rss
    inc = qr.rss_increase(Y[100], W[100])
    assert inc == pytest.approx(expected, rel=1e-9)
    assert qr.rss == rss_before and qr.n_rows == 600  # state unchanged
    H2, T2 = Y.reshape(-1, 10), W.reshape(-1)
    pi2, *_ = np.linalg.lstsq(H2, T2, rcond=None)
    assert inc == pytest.approx(float(np.sum((H2 @ pi2 - T2) ** 2)) - rss_before, rel=1e-8)
    np.testing.assert_allclose(qr.information_eigenvalues(), np.linalg.eigvalsh(info), rtol=1e-10)
    with pytest.raises(ValueError, match="pi"):
        RecursiveQR().innovation(Y[0], W[0])
    np.testing.assert_allclose(
        RecursiveQR().innovation(Y[0], W[0], pi=np.ones(10)), W[0] - Y[0] @ np.ones(10)
    )


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_rows_raise_and_leave_state_unchanged(bad):
    rng = np.random.default_rng(5)
    qr = RecursiveQR(forgetting=0.97)
    for _ in range(5):
        qr.update(rng.standard_normal((6, 10)), rng.standard_normal(6))
    state = qr.snapshot()
    H0, T0 = rng.standard_normal((6, 10)), rng.standard_normal(6)
    for i in range(6):
        for j in range(11):  # every position, including the target column
            H, T = H0.copy(), T0.copy()
            if j < 10:
                H[i, j] = bad
            else:
                T[i] = bad
            with pytest.raises(ValueError, match="non-finite"):
                qr.update(H, T)
            assert np.array_equal(qr.R, state.r_aug[:10, :10]) and qr.rss == state.r_aug[10, 10] ** 2
            assert qr.n_rows == state.n_rows


def test_bad_arguments_raise_value_error_naming_the_field():
    qr = RecursiveQR()
    with pytest.raises(ValueError, match="H"):
        qr.update(np.zeros((6, 9)), np.zeros(6))
    with pytest.raises(ValueError, match="H"):
        qr.update(np.zeros((0, 10)), np.zeros(0))
    with pytest.raises(ValueError, match="T"):
        qr.update(np.zeros((6, 10)), np.zeros(5))
    with pytest.raises(ValueError, match="forgetting"):
        RecursiveQR(forgetting=0.0)
    with pytest.raises(ValueError, match="forgetting"):
        RecursiveQR(forgetting=1.5)
    with pytest.raises(ValueError, match="n_params"):
        RecursiveQR(n_params=0)
    with pytest.raises(ValueError, match="rcond_tol"):
        RecursiveQR(rcond_tol=-1.0)
    # lists are accepted
    qr.update([[1.0] * 10], [2.0])
    assert qr.n_rows == 1


# ---------------------------------------------------------------------- unchecked hot path and views
def _upper_bits(a: np.ndarray) -> bytes:
    """Bytes of the upper triangle (incl. diagonal), for bit-for-bit comparisons."""
    return np.ascontiguousarray(np.triu(a)).tobytes()


@pytest.mark.parametrize("lam", [1.0, 0.97])
def test_update_unchecked_equals_checked_update_bit_for_bit(lam):
    rng = np.random.default_rng(10)
    n = 300
    Y, W = multisine_rows(rng, n, PAPER_MAIN.pi, noise_std=4.47e-3)
    checked, unchecked = RecursiveQR(forgetting=lam), RecursiveQR(forgetting=lam)
    blocks = []
    for k in range(n):
        Hk, Tk = Y[k], W[k]
        if k % 40 == 11:  # a 12-row block now and then (switches the work stack), and a 1-row block
            Hk, Tk = np.vstack([Y[k], Y[k - 1]]), np.concatenate([W[k], W[k - 1]])
        elif k % 40 == 23:
            Hk, Tk = Y[k][:1], W[k][:1]
        block = np.column_stack([Hk, Tk])
        if k % 2:
            block = np.asfortranarray(block)
        checked.update(Hk, Tk)
        unchecked.update_unchecked(block)
        blocks.append((Hk, Tk))
        R_view, z_view = unchecked.factors_view()
        assert _upper_bits(R_view) == _upper_bits(checked.R)
        assert z_view.tobytes() == checked.z.tobytes()
        assert unchecked.rss == checked.rss
        # the lower triangle is never re-zeroed on this path: it must stay exactly 0 by itself
        assert not np.any(np.tril(R_view, -1))
    assert unchecked.n_rows == checked.n_rows
    assert unchecked.effective_rows == checked.effective_rows
    # and against an independent computation: weighted batch least squares
    sw = [np.sqrt(lam ** (n - 1 - k)) for k in range(n)]
    H = np.vstack([s * Hk for s, (Hk, _) in zip(sw, blocks, strict=True)])
    T = np.concatenate([s * Tk for s, (_, Tk) in zip(sw, blocks, strict=True)])
    pi_batch, *_ = np.linalg.lstsq(H, T, rcond=None)
    assert np.max(np.abs(unchecked.solve().pi - pi_batch)) <= 1e-12
    assert unchecked.rss == pytest.approx(float(np.sum((H @ pi_batch - T) ** 2)), rel=1e-9)


def test_factors_view_is_read_only_zero_copy_and_tracks_the_state():
    rng = np.random.default_rng(11)
    Y, W = multisine_rows(rng, 30, PAPER_MAIN.pi, 1e-3)
    qr = RecursiveQR(forgetting=0.98)
    for k in range(20):
        qr.update(Y[k], W[k])
    R_view, z_view = qr.factors_view()
    assert R_view.shape == (10, 10) and z_view.shape == (10,)
    assert not R_view.flags.writeable and not z_view.flags.writeable
    with pytest.raises(ValueError):
        R_view[0, 0] = 1.0
    with pytest.raises(ValueError):
        z_view[:] = 0.0
    assert np.array_equal(R_view, qr.R) and np.array_equal(z_view, qr.z)
    R2, z2 = qr.factors_view()
    assert np.shares_memory(R_view, R2) and np.shares_memory(z_view, z2)  # no copies
    assert not np.shares_memory(R_view, qr.R)
    state = qr.snapshot()
    for k in range(20, 30):  # both update paths are reflected
        if k % 2:
            qr.update(Y[k], W[k])
        else:
            qr.update_unchecked(np.column_stack([Y[k], W[k]]))
        R_view, z_view = qr.factors_view()
        assert np.array_equal(R_view, qr.R) and np.array_equal(z_view, qr.z)
    qr.restore(state)
    R_view, z_view = qr.factors_view()
    assert np.array_equal(R_view, state.r_aug[:10, :10]) and np.array_equal(z_view, state.r_aug[:10, 10])
    qr.reset()
    assert not np.any(qr.factors_view()[0]) and not np.any(qr.factors_view()[1])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_update_unchecked_non_finite_raises_and_state_stays_invalid_until_reset_or_restore(bad):
    rng = np.random.default_rng(12)
    qr = RecursiveQR(forgetting=0.97)
    for _ in range(5):
        qr.update(rng.standard_normal((6, 10)), rng.standard_normal(6))
    state = qr.snapshot()
    twin = qr.copy()
    good = rng.standard_normal((6, 11))
    block = good.copy()
    block[2, 4] = bad
    with pytest.raises(ValueError, match="non-finite"):
        qr.update_unchecked(block)
    assert qr.n_rows == state.n_rows  # not counted
    # no silent NaN afterwards: both paths keep refusing, solve() gives no solution
    with pytest.raises(ValueError, match="non-finite"):
        qr.update_unchecked(good)
    with pytest.raises(ValueError):
        qr.update(good[:, :10], good[:, 10])
    assert qr.solve().pi is None
    qr.restore(state)
    qr.update_unchecked(good)
    twin.update(good[:, :10], good[:, 10])
    assert np.array_equal(qr.R, twin.R) and qr.rss == twin.rss
    with pytest.raises(ValueError, match="non-finite"):  # poison again, then reset
        qr.update_unchecked(block)
    with pytest.raises(ValueError, match="non-finite"):
        qr.update_unchecked(good)
    qr.reset()
    qr.update_unchecked(good)
    assert qr.n_rows == 6 and np.all(np.isfinite(qr.R))


def test_update_unchecked_rejects_a_wrong_block_shape():
    qr = RecursiveQR()
    for shape in [(6, 10), (6, 12), (11,), (0, 11), (6, 1), (1, 6, 11)]:
        with pytest.raises(ValueError, match="block"):
            qr.update_unchecked(np.ones(shape))
    assert qr.n_rows == 0 and not np.any(qr.R)
    qr.update_unchecked(np.ones((1, 11)))
    assert qr.n_rows == 1
