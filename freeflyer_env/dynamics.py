"""Rigid-body dynamics of a free-flyer in micro-gravity (the simulator's ground truth).

State (13,): ``[q_IB (w, x, y, z), p_I (3), omega_B (3), v_B (3)]`` — attitude body→inertial
(scalar first), position of the reference point B in inertial coordinates [m], body angular
velocity [rad/s] and body velocity of B [m/s]; the layout and its conversions to the pose
``[p_I, q_IB]`` and twist used everywhere else are in :mod:`freeflyer_env.state`.  The body
wrench ``[τ_B; F_B]`` (torque about B) is held constant over each control interval (zero-order
hold).  Continuous Newton–Euler about B with a CoM offset (docs/dynamics.md#newton-euler-about-b):

    M V̇ = W − [ω×L + v×p ; ω×p] + M d,    q̇ = ½ q∘[0, ω],    ṗ_I = R(q) v_B,

with ``d`` an optional unmeasured disturbance acceleration (body twist rate, held per interval).

This module integrates those equations directly; it never uses the DQVI (which would test the
estimator against its own model).

* :func:`state_derivative`, :func:`integrate_interval_reference`, :func:`simulate_reference`: plain
  numpy + scipy ``solve_ivp`` (DOP853, rtol = atol = 1e-12), the accuracy reference (slow).
* :class:`RigidBodyModel` + :func:`integrate_interval` (and :func:`simulate`): the simulator's hot
  path, fixed-step 8th-order Dormand–Prince with :func:`substep_count` substeps, written in scalar
  Python arithmetic (fast; its speed and its error against the reference are printed by
  ``benchmarks/bench_simulator.py``).
* :class:`BatchRigidBodyModel` + :func:`integrate_interval_batch`: the same arithmetic on (n,)
  arrays, for many bodies at once.
* :func:`kinetic_energy`, :func:`spatial_momentum_I`: the invariants of torque-free motion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from adaptive.dualquat import QUAT_NORM_TOL, quat_from_scipy, quat_to_rotation_matrix
from adaptive.inertia import InertialParameters, inertia_to_vector6
from freeflyer_env.state import IDX_OMEGA, IDX_P, IDX_Q, IDX_TWIST, IDX_V, STATE_DIM

FloatArray = NDArray[np.float64]

_NORM2_TOL = 2.0 * QUAT_NORM_TOL  # |q|² within 1 ± 2 tol ⇔ |q| within 1 ± tol (to first order)

__all__ = [
    "DOP853_TABLEAU",
    "INTEGRATOR_ORDER",
    "MAX_SUBSTEPS",
    "MAX_SUBSTEP_ANGLE",
    "STATE_DIM",
    "BatchRigidBodyModel",
    "ButcherTableau",
    "RigidBodyModel",
    "initial_state",
    "integrate_interval",
    "integrate_interval_batch",
    "integrate_interval_reference",
    "kinetic_energy",
    "simulate",
    "simulate_reference",
    "spatial_momentum_I",
    "state_derivative",
    "substep_count",
]


def initial_state(
    q_IB: ArrayLike = (1.0, 0.0, 0.0, 0.0),
    p_I: ArrayLike = (0.0, 0.0, 0.0),
    omega_B: ArrayLike = (0.0, 0.0, 0.0),
    v_B: ArrayLike = (0.0, 0.0, 0.0),
) -> FloatArray:
    """Pack a 13-vector state (the quaternion is normalised)."""
    q = np.asarray(q_IB, dtype=float)
    return np.concatenate([q / np.linalg.norm(q), p_I, omega_B, v_B]).astype(float)


def state_derivative(
    state: ArrayLike,
    params: InertialParameters,
    wrench_B: ArrayLike,
    accel_disturbance_B: ArrayLike | None = None,
) -> FloatArray:
    """Time derivative of the 13-vector state (reference implementation, plain numpy)."""
    x = np.asarray(state, dtype=float)
    q, omega, v = x[IDX_Q], x[IDX_OMEGA], x[IDX_V]
    M = params.spatial_inertia()
    V = x[IDX_TWIST]
    L, p = (M @ V)[:3], (M @ V)[3:]
    bias = np.concatenate([np.cross(omega, L) + np.cross(v, p), np.cross(omega, p)])
    V_dot = np.linalg.solve(M, np.asarray(wrench_B, dtype=float) - bias)
    if accel_disturbance_B is not None:
        V_dot = V_dot + np.asarray(accel_disturbance_B, dtype=float)
    w, qx, qy, qz = q
    ox, oy, oz = omega
    q_dot = 0.5 * np.array(
        [
            -qx * ox - qy * oy - qz * oz,
            w * ox + qy * oz - qz * oy,
            w * oy - qx * oz + qz * ox,
            w * oz + qx * oy - qy * ox,
        ]
    )
    p_dot = quat_to_rotation_matrix(q) @ v
    return np.concatenate([q_dot, p_dot, V_dot])


def integrate_interval_reference(
    state: ArrayLike,
    params: InertialParameters,
    wrench_B: ArrayLike,
    dt: float,
    accel_disturbance_B: ArrayLike | None = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> FloatArray:
    """One held-wrench interval with scipy ``solve_ivp`` (DOP853); renormalises q at the end.

    This is the accuracy reference, not the simulator's hot path.
    """
    sol = solve_ivp(
        lambda _t, x: state_derivative(x, params, wrench_B, accel_disturbance_B),
        (0.0, dt),
        np.asarray(state, dtype=float),
        method="DOP853",
        rtol=rtol,
        atol=atol,
    )
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    out = sol.y[:, -1].copy()
    out[IDX_Q] /= np.linalg.norm(out[IDX_Q])
    return out


def simulate_reference(
    state0: ArrayLike,
    params: InertialParameters,
    wrenches_B: ArrayLike,
    dt: float,
    accel_disturbances_B: ArrayLike | None = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> FloatArray:
    """States (N+1, 13) at ``t_k = k dt`` under held wrenches (N, 6), by :func:`solve_ivp`."""
    W = np.asarray(wrenches_B, dtype=float)
    D = None if accel_disturbances_B is None else np.asarray(accel_disturbances_B, dtype=float)
    out = np.empty((len(W) + 1, STATE_DIM))
    out[0] = state0
    for k in range(len(W)):
        out[k + 1] = integrate_interval_reference(
            out[k], params, W[k], dt, None if D is None else D[k], rtol, atol
        )
    return out


# ====================================================================================== fast integrator
#
# Formulation.  Over one interval the wrench is constant in body axes, so the motion splits into
#   * the attitude problem about the CoM, integrated in the principal axes P of J_C (Euler's
#     equations:  J1 ω̇1 = τ1 + (J2 − J3) ω2 ω3, ...;  q̇_IP = ½ q_IP∘[0, ω_P]), and
#   * the CoM in inertial coordinates, c̈_I = R(q_IP) f_P with f = F/m: a quadrature of the attitude
#     solution (u = ċ_I, c_I carry no feedback, so the Runge–Kutta stages only need R(q) f).
# The free drift c0 + u0 t is exact; B is recovered at the end from p_I = c_I − R r and
# v_B = Rᵀ u − ω×r.  A disturbance acceleration d (held) is the extra body wrench M d.
# This is the same ODE as state_derivative (tests check it against integrate_interval_reference).
#
# Scheme.  The 12-stage, 8th-order explicit Runge–Kutta method of Dormand & Prince (the
# "DOP853" propagator; Hairer, Nørsett & Wanner, Solving ODEs I, Sec. II.10), applied with a fixed
# number of equal substeps.  For the (c, u) quadrature the RK result is c1 = c0 + h u0 + h² Σ b̄_j g_j,
# u1 = u0 + h Σ b_j g_j with b̄_j = Σ_i b_i a_ij = b_j (1 − c_j) (the method's simplifying assumption
# D(1)), so no stage values of c and u are ever formed.

#: Nodes c, lower-triangular coefficients a_ij (non-zero entries as (j, a_ij)) and weights b of the
#: 8th-order DOP853 tableau, as published by Hairer (and identical to scipy's ``dop853_coefficients``).
_DOP853_C = (
    0.0,
    0.05260015195876773,
    0.0789002279381516,
    0.1183503419072274,
    0.2816496580927726,
    0.3333333333333333,
    0.25,
    0.3076923076923077,
    0.6512820512820513,
    0.6,
    0.8571428571428571,
    1.0,
)
_DOP853_A = (
    (),
    ((0, 0.05260015195876773),),
    ((0, 0.0197250569845379), (1, 0.0591751709536137)),
    ((0, 0.02958758547680685), (2, 0.08876275643042054)),
    ((0, 0.2413651341592667), (2, -0.8845494793282861), (3, 0.924834003261792)),
    ((0, 0.037037037037037035), (3, 0.17082860872947386), (4, 0.12546768756682242)),
    ((0, 0.037109375), (3, 0.17025221101954405), (4, 0.06021653898045596), (5, -0.017578125)),
    (
        (0, 0.03709200011850479),
        (3, 0.17038392571223998),
        (4, 0.10726203044637328),
        (5, -0.015319437748624402),
        (6, 0.008273789163814023),
    ),
    (
        (0, 0.6241109587160757),
        (3, -3.3608926294469414),
        (4, -0.868219346841726),
        (5, 27.59209969944671),
        (6, 20.154067550477894),
        (7, -43.48988418106996),
    ),
    (
        (0, 0.47766253643826434),
        (3, -2.4881146199716677),
        (4, -0.590290826836843),
        (5, 21.230051448181193),
        (6, 15.279233632882423),
        (7, -33.28821096898486),
        (8, -0.020331201708508627),
    ),
    (
        (0, -0.9371424300859873),
        (3, 5.186372428844064),
        (4, 1.0914373489967295),
        (5, -8.149787010746927),
        (6, -18.52006565999696),
        (7, 22.739487099350505),
        (8, 2.4936055526796523),
        (9, -3.0467644718982196),
    ),
    (
        (0, 2.273310147516538),
        (3, -10.53449546673725),
        (4, -2.0008720582248625),
        (5, -17.9589318631188),
        (6, 27.94888452941996),
        (7, -2.8589982771350235),
        (8, -8.87285693353063),
        (9, 12.360567175794303),
        (10, 0.6433927460157636),
    ),
)
_DOP853_B = (
    (0, 0.054293734116568765),
    (5, 4.450312892752409),
    (6, 1.8915178993145003),
    (7, -5.801203960010585),
    (8, 0.3111643669578199),
    (9, -0.1521609496625161),
    (10, 0.20136540080403034),
    (11, 0.04471061572777259),
)


class ButcherTableau(NamedTuple):
    """An explicit Runge-Kutta tableau in sparse form: nodes ``c`` (s,), the rows of the strictly
    lower-triangular ``a`` as ``((j, a_ij), ...)`` of the non-zero entries, and the non-zero
    weights ``b`` as ``((j, b_j), ...)``."""

    c: tuple[float, ...]
    a: tuple[tuple[tuple[int, float], ...], ...]
    b: tuple[tuple[int, float], ...]


#: The simulator's DOP853 tableau (the public name of ``_DOP853_C/_A/_B``; the stacked integrator
#: of the native vector env builds its dense tables from it).
DOP853_TABLEAU = ButcherTableau(_DOP853_C, _DOP853_A, _DOP853_B)
#: Order of the scheme (the convergence test checks it).
INTEGRATOR_ORDER = 8

#: Substep rule: the interval is split into ``n = ceil(Ω dt / MAX_SUBSTEP_ANGLE)`` equal substeps,
#: ``Ω = |ω0| + |ω̇0| dt`` a bound on the body's peak angular rate over the interval, so that the
#: body turns by at most MAX_SUBSTEP_ANGLE [rad] per substep (see :func:`substep_count`).
#: Chosen on the paper's run with amplitudes ×3 (``benchmarks/bench_simulator.py`` prints the
#: resulting accuracy); at the default settings (PAPER_MAIN, dt = 0.05 s) it gives one substep per
#: interval (docs/dynamics.md#simulator).
MAX_SUBSTEP_ANGLE = 0.1
#: More substeps than this means the state or wrench is unphysical for this dt (ValueError).
MAX_SUBSTEPS = 100_000


def _build_principal_axes_kernel() -> tuple[str, object]:
    """Straight-line Python source of ``n`` DOP853 substeps of the principal-axes problem.

    Generated from the tableau above (unrolled: ~1.5× faster than looping over the tableau in
    CPython).  Arguments and results are scalars, or numpy arrays of equal shape (batched):

        kernel(wx, wy, wz, qw, qx, qy, qz, ax, ay, az, c1, c2, c3, fx, fy, fz, h, n)
        -> (wx, wy, wz, qw, qx, qy, qz, dux, duy, duz, dcx, dcy, dcz)

    with ω̇1 = a1 + c1 ω2 ω3 (a = τ_P / J, c1 = (J2 − J3)/J1, cyclic), q = q_IP (not renormalised),
    f = F_P / m, and the increments Δu = u(n h) − u0, Δc = c(n h) − c0 − n h u0.
    """
    w, q = ("wx", "wy", "wz"), ("qw", "qx", "qy", "qz")
    weights = dict(_DOP853_B)
    lines = [
        "def kernel(wx, wy, wz, qw, qx, qy, qz, ax, ay, az, c1, c2, c3, fx, fy, fz, h, n):",
        "    hax = h * ax; hay = h * ay; haz = h * az; hc1 = h * c1; hc2 = h * c2; hc3 = h * c3",
        "    hh = 0.5 * h; h2 = h * h; f2x = 2.0 * fx; f2y = 2.0 * fy; f2z = 2.0 * fz",
        "    dux = duy = duz = dcx = dcy = dcz = 0.0",
        "    for _ in range(n):",
    ]
    add = lines.append
    for i, row in enumerate(_DOP853_A):
        for comp in (*w, *q):
            add(f"        s_{comp} = {comp}" + "".join(f" + {a!r} * k{j}_{comp}" for j, a in row))
        add(f"        k{i}_wx = hax + hc1 * s_wy * s_wz")
        add(f"        k{i}_wy = hay + hc2 * s_wz * s_wx")
        add(f"        k{i}_wz = haz + hc3 * s_wx * s_wy")
        add("        ox = hh * s_wx; oy = hh * s_wy; oz = hh * s_wz")
        add(f"        k{i}_qw = -s_qx * ox - s_qy * oy - s_qz * oz")
        add(f"        k{i}_qx = s_qw * ox + s_qy * oz - s_qz * oy")
        add(f"        k{i}_qy = s_qw * oy - s_qx * oz + s_qz * ox")
        add(f"        k{i}_qz = s_qw * oz + s_qx * oy - s_qy * ox")
        if i in weights:  # g = R(q) f = f + w t + qv × t,  t = 2 qv × f
            add("        tx = s_qy * f2z - s_qz * f2y")
            add("        ty = s_qz * f2x - s_qx * f2z")
            add("        tz = s_qx * f2y - s_qy * f2x")
            add(f"        g{i}_x = fx + s_qw * tx + s_qy * tz - s_qz * ty")
            add(f"        g{i}_y = fy + s_qw * ty + s_qz * tx - s_qx * tz")
            add(f"        g{i}_z = fz + s_qw * tz + s_qx * ty - s_qy * tx")
    for comp in (*w, *q):
        add(f"        {comp} = {comp} + " + " + ".join(f"{b!r} * k{j}_{comp}" for j, b in _DOP853_B))
    for x in "xyz":
        bbar = " + ".join(
            f"{b * (1.0 - _DOP853_C[j])!r} * g{j}_{x}" for j, b in _DOP853_B if _DOP853_C[j] != 1.0
        )
        add(f"        dc{x} = dc{x} + h * du{x} + h2 * ({bbar})")
        add(f"        du{x} = du{x} + h * (" + " + ".join(f"{b!r} * g{j}_{x}" for j, b in _DOP853_B) + ")")
    add("    return wx, wy, wz, qw, qx, qy, qz, dux, duy, duz, dcx, dcy, dcz")
    source = "\n".join(lines) + "\n"
    namespace: dict[str, object] = {}
    exec(compile(source, "<freeflyer_env.dynamics DOP853 kernel>", "exec"), namespace)
    return source, namespace["kernel"]


#: The generated kernel's source (for reading and debugging) and the kernel itself.
_KERNEL_SOURCE, _kernel = _build_principal_axes_kernel()


def substep_count(omega_norm: float, omega_dot_norm: float, dt: float) -> int:
    """Number of equal substeps for an interval of ``dt`` [s] (the documented substep rule).

    ``n = max(1, ceil(Ω dt / MAX_SUBSTEP_ANGLE))`` with ``Ω = |ω0| + |ω̇0| dt`` [rad/s], a bound on the
    peak angular rate over the interval (ω̇ is nearly constant over a short interval).  The
    attitude ODE is quadratic in ω with coefficients |J_i − J_j|/J_k, which are ≤ 1 for a physically
    consistent body, so its solution's Taylor coefficients scale like Ω^k and the local error of an
    8th-order substep like (Ω h)^9: bounding the turn per substep bounds the relative error whatever
    the body's speed.  (For an inconsistent J_C with a ratio κ > 1 the caller passes κ|ω0|.)
    The CoM's free drift is integrated exactly, so the linear velocity does not enter; the thrust
    enters only through the attitude (g = R(q) F/m), so the position error scales with |F|/m dt²
    times the attitude error of a substep.  With the angle bound 0.1 rad the 30 s error on the
    paper's run is at the reference's own noise level (~1e-12 m, rad); see MAX_SUBSTEP_ANGLE and
    the benchmark.
    """
    turn = (omega_norm + omega_dot_norm * dt) * dt
    n = math.ceil(turn / MAX_SUBSTEP_ANGLE)
    if n > MAX_SUBSTEPS:
        raise ValueError(
            f"state/wrench_B: the body would turn by {turn:.3g} rad in dt = {dt:g} s "
            f"(|omega| = {omega_norm:.3g} rad/s, |omega_dot| = {omega_dot_norm:.3g} rad/s^2); "
            "that needs more than MAX_SUBSTEPS substeps: check the units of the state and wrench"
        )
    return n if n > 1 else 1


def _principal_axes(params: InertialParameters) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Principal moments (J1, J2, J3) about the CoM, the rotation Q_BP (columns: principal axes in
    body coordinates, det +1) and its quaternion q_BP."""
    if not params.mass > 0.0:
        raise ValueError(f"params.mass: expected a positive mass, got {params.mass!r}")
    moments, axes = np.linalg.eigh(params.inertia_C)
    if not moments[0] > 0.0:
        raise ValueError(
            f"params: inertia about the CoM must be positive definite, principal moments {moments}"
        )
    if np.linalg.det(axes) < 0.0:
        axes[:, 2] = -axes[:, 2]
    q_BP = quat_from_scipy(Rotation.from_matrix(axes).as_quat())
    # Rebuild Q_BP from the quaternion so that both describe exactly the same rotation.
    return moments, quat_to_rotation_matrix(q_BP), q_BP


class RigidBodyModel:
    """Constants of one parameter set, precomputed for :func:`integrate_interval`.

    Built once per parameter set (and rebuilt only when the parameters change, e.g. at a grasp):
    the principal moments ``J1, J2, J3`` of ``J_C``, the gyroscopic ratios ``(J2 − J3)/J1`` (cyclic)
    and ``κ = max(1, |ratios|)`` (the substep rule's rate factor, 1 unless J_C breaks the triangle
    inequality),
    the principal-axes rotation ``Q_BP`` / ``q_BP``, the mass, the CoM offset and ``J_B``, all as
    Python floats for the scalar hot path.  ``params`` is kept.  Raises ValueError for a
    non-positive mass or a non-positive-definite ``J_C``.
    """

    __slots__ = ("_consts", "params", "principal_moments_C")

    def __init__(self, params: InertialParameters) -> None:
        params = InertialParameters.coerce(params, "params")
        moments, Q, q_BP = _principal_axes(params)
        J1, J2, J3 = (float(x) for x in moments)
        self.params = params
        self.principal_moments_C = (J1, J2, J3)
        self._consts = (
            params.mass,
            *params.com_B.tolist(),
            *inertia_to_vector6(params.inertia_B).tolist(),
            *Q.ravel().tolist(),
            *q_BP.tolist(),
            1.0 / J1,
            1.0 / J2,
            1.0 / J3,
            (J2 - J3) / J1,
            (J3 - J1) / J2,
            (J1 - J2) / J3,
            max(1.0, abs(J2 - J3) / J1, abs(J3 - J1) / J2, abs(J1 - J2) / J3),
        )

    @classmethod
    def from_params(cls, params: InertialParameters) -> RigidBodyModel:
        """The model of ``params`` (an InertialParameters, or anything ``InertialParameters.coerce``
        accepts)."""
        return cls(params)

    @property
    def constants(self) -> tuple[float, ...]:
        """The 30 precomputed constants, in this order: mass (1), CoM offset r_B (3), ``J_B`` as
        ``[xx, yy, zz, xy, xz, yz]`` (6), ``Q_BP`` row-major (9), ``q_BP`` (4), ``1/J1, 1/J2,
        1/J3`` (3), the gyroscopic ratios ``(J2 − J3)/J1, (J3 − J1)/J2, (J1 − J2)/J3`` (3), κ (1)."""
        return self._consts

    def __repr__(self) -> str:
        return f"RigidBodyModel({self.params!r})"


class BatchRigidBodyModel:
    """The constants of ``n`` parameter sets stacked as arrays of shape (n,), for
    :func:`integrate_interval_batch` (one body per row; the bodies may all differ)."""

    __slots__ = ("_consts", "params")

    def __init__(self, models: Sequence[RigidBodyModel | InertialParameters]) -> None:
        if len(models) == 0:
            raise ValueError("models: expected at least one model or parameter set")
        built = [m if isinstance(m, RigidBodyModel) else RigidBodyModel.from_params(m) for m in models]
        self.params = tuple(m.params for m in built)
        table = np.array([m._consts for m in built], dtype=float)
        self._consts = tuple(np.ascontiguousarray(col) for col in table.T)

    @classmethod
    def from_params(cls, params: Sequence[InertialParameters]) -> BatchRigidBodyModel:
        return cls(params)

    def __len__(self) -> int:
        return len(self.params)


def _as_components(value: ArrayLike, n: int, name: str) -> list[float]:
    """``value`` as a list of ``n`` finite floats; ValueError naming ``name`` otherwise.

    Fast path for a float64 ndarray of shape (n,); finiteness is checked with one sum
    (``s − s`` is NaN iff some entry is ±inf or NaN, or the sum overflows).
    """
    if type(value) is np.ndarray and value.shape == (n,) and value.dtype == np.float64:
        out = value.tolist()
    else:
        arr = np.asarray(value, dtype=float)
        if arr.shape != (n,):
            raise ValueError(f"{name}: expected a vector of shape ({n},), got shape {arr.shape}")
        out = arr.tolist()
    total = sum(out)
    if total - total != 0.0:
        raise ValueError(f"{name}: expected finite values (|x| < 1e300), got {out}")
    return out


def _advance(
    consts: tuple, s: Sequence, wrench: Sequence, dist: Sequence | None, dt: float, batched: bool
) -> tuple:
    """One interval in component arithmetic: every argument is a sequence of Python floats, or of
    (n,) arrays (``batched``).  Returns the 13 state components."""
    (m, rx, ry, rz, Bxx, Byy, Bzz, Bxy, Bxz, Byz, Q00, Q01, Q02, Q10, Q11, Q12, Q20, Q21, Q22,
     bw, bx, by, bz, iJ1, iJ2, iJ3, c1, c2, c3, kappa) = consts  # fmt: skip
    qw, qx, qy, qz, px, py, pz, wx, wy, wz, vx, vy, vz = s
    tx, ty, tz, Fx, Fy, Fz = wrench
    n2 = qw * qw + qx * qx + qy * qy + qz * qz
    if batched:
        bad = np.abs(n2 - 1.0) > _NORM2_TOL
        if np.any(bad):
            rows = np.flatnonzero(bad)
            raise ValueError(f"states: quaternion norm off 1 by more than {QUAT_NORM_TOL:g} in rows {rows}")
    elif abs(n2 - 1.0) > _NORM2_TOL:
        raise ValueError(f"state: q_IB must be a unit quaternion [w, x, y, z], got norm {n2**0.5:.6g}")
    inv = n2**-0.5
    qw, qx, qy, qz = qw * inv, qx * inv, qy * inv, qz * inv
    if dist is not None:  # add the wrench M d = [J_B α + m r×a ; m (a + α×r)]
        dax, day, daz, dlx, dly, dlz = dist
        tx = tx + Bxx * dax + Bxy * day + Bxz * daz + m * (ry * dlz - rz * dly)
        ty = ty + Bxy * dax + Byy * day + Byz * daz + m * (rz * dlx - rx * dlz)
        tz = tz + Bxz * dax + Byz * day + Bzz * daz + m * (rx * dly - ry * dlx)
        Fx = Fx + m * (dlx + day * rz - daz * ry)
        Fy = Fy + m * (dly + daz * rx - dax * rz)
        Fz = Fz + m * (dlz + dax * ry - day * rx)
    # R(q_IB), then the CoM position and velocity in inertial coordinates.
    R00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    R01 = 2.0 * (qx * qy - qw * qz)
    R02 = 2.0 * (qx * qz + qw * qy)
    R10 = 2.0 * (qx * qy + qw * qz)
    R11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    R12 = 2.0 * (qy * qz - qw * qx)
    R20 = 2.0 * (qx * qz - qw * qy)
    R21 = 2.0 * (qy * qz + qw * qx)
    R22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    vcx = vx + wy * rz - wz * ry
    vcy = vy + wz * rx - wx * rz
    vcz = vz + wx * ry - wy * rx
    ux = R00 * vcx + R01 * vcy + R02 * vcz
    uy = R10 * vcx + R11 * vcy + R12 * vcz
    uz = R20 * vcx + R21 * vcy + R22 * vcz
    cx = px + R00 * rx + R01 * ry + R02 * rz
    cy = py + R10 * rx + R11 * ry + R12 * rz
    cz = pz + R20 * rx + R21 * ry + R22 * rz
    # Torque about the CoM, τ_C = τ_B − r×F; everything rotational into principal axes (Q_BPᵀ).
    tcx = tx - (ry * Fz - rz * Fy)
    tcy = ty - (rz * Fx - rx * Fz)
    tcz = tz - (rx * Fy - ry * Fx)
    ax = (Q00 * tcx + Q10 * tcy + Q20 * tcz) * iJ1
    ay = (Q01 * tcx + Q11 * tcy + Q21 * tcz) * iJ2
    az = (Q02 * tcx + Q12 * tcy + Q22 * tcz) * iJ3
    im = 1.0 / m
    fx = (Q00 * Fx + Q10 * Fy + Q20 * Fz) * im
    fy = (Q01 * Fx + Q11 * Fy + Q21 * Fz) * im
    fz = (Q02 * Fx + Q12 * Fy + Q22 * Fz) * im
    ox = Q00 * wx + Q10 * wy + Q20 * wz
    oy = Q01 * wx + Q11 * wy + Q21 * wz
    oz = Q02 * wx + Q12 * wy + Q22 * wz
    # q_IP = q_IB ∘ q_BP
    pw = qw * bw - qx * bx - qy * by - qz * bz
    pxq = qw * bx + qx * bw + qy * bz - qz * by
    pyq = qw * by - qx * bz + qy * bw + qz * bx
    pzq = qw * bz + qx * by - qy * bx + qz * bw
    # Substep rule (substep_count) on the peak angular rate.
    dox = ax + c1 * oy * oz
    doy = ay + c2 * oz * ox
    doz = az + c3 * ox * oy
    omega_norm = kappa * (ox * ox + oy * oy + oz * oz) ** 0.5
    omega_dot_norm = (dox * dox + doy * doy + doz * doz) ** 0.5
    if batched:
        n = substep_count(float(np.max(omega_norm + omega_dot_norm * dt)), 0.0, dt)
    else:
        n = substep_count(omega_norm, omega_dot_norm, dt)
    ox, oy, oz, pw, pxq, pyq, pzq, dux, duy, duz, dcx, dcy, dcz = _kernel(
        ox, oy, oz, pw, pxq, pyq, pzq, ax, ay, az, c1, c2, c3, fx, fy, fz, dt / n, n
    )
    inv = (pw * pw + pxq * pxq + pyq * pyq + pzq * pzq) ** -0.5
    pw, pxq, pyq, pzq = pw * inv, pxq * inv, pyq * inv, pzq * inv
    # Back to B: q_IB = q_IP ∘ q_BP*, ω_B = Q_BP ω_P, p_I = c − R r, v_B = Rᵀ u − ω×r.
    qw = pw * bw + pxq * bx + pyq * by + pzq * bz
    qx = -pw * bx + pxq * bw - pyq * bz + pzq * by
    qy = -pw * by + pxq * bz + pyq * bw - pzq * bx
    qz = -pw * bz - pxq * by + pyq * bx + pzq * bw
    wx = Q00 * ox + Q01 * oy + Q02 * oz
    wy = Q10 * ox + Q11 * oy + Q12 * oz
    wz = Q20 * ox + Q21 * oy + Q22 * oz
    cx = cx + dt * ux + dcx
    cy = cy + dt * uy + dcy
    cz = cz + dt * uz + dcz
    ux = ux + dux
    uy = uy + duy
    uz = uz + duz
    R00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    R01 = 2.0 * (qx * qy - qw * qz)
    R02 = 2.0 * (qx * qz + qw * qy)
    R10 = 2.0 * (qx * qy + qw * qz)
    R11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    R12 = 2.0 * (qy * qz - qw * qx)
    R20 = 2.0 * (qx * qz - qw * qy)
    R21 = 2.0 * (qy * qz + qw * qx)
    R22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    return (
        qw,
        qx,
        qy,
        qz,
        cx - (R00 * rx + R01 * ry + R02 * rz),
        cy - (R10 * rx + R11 * ry + R12 * rz),
        cz - (R20 * rx + R21 * ry + R22 * rz),
        wx,
        wy,
        wz,
        R00 * ux + R10 * uy + R20 * uz - (wy * rz - wz * ry),
        R01 * ux + R11 * uy + R21 * uz - (wz * rx - wx * rz),
        R02 * ux + R12 * uy + R22 * uz - (wx * ry - wy * rx),
    )


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not 0.0 < dt < math.inf:
        raise ValueError(f"dt: expected a positive finite interval [s], got {dt!r}")
    return dt


def integrate_interval(
    state: ArrayLike,
    model: RigidBodyModel,
    wrench_B: ArrayLike,
    dt: float,
    accel_disturbance_B: ArrayLike | None = None,
) -> FloatArray:
    """Advance the state (13,) over one held-wrench interval of length ``dt`` [s].

    Fixed-step DOP853 (8th order) with ``substep_count`` equal substeps; q is renormalised at the
    end of the interval.  ``wrench_B = [τ_B; F_B]`` (torque about B) [Nm, N] and the optional
    ``accel_disturbance_B = [α; a]`` [rad/s², m/s²] (added to V̇) are held over the interval.

    Validated (ValueError naming the argument): shapes (13,), (6,), (6,); all entries finite;
    ``|q_IB|`` within QUAT_NORM_TOL of 1 (it is renormalised first); ``dt > 0`` finite; a turn that would
    need more than MAX_SUBSTEPS substeps; ``model`` not a RigidBodyModel.  Not
    validated: that ``model`` matches the intended parameters.  Its cost is printed by
    ``benchmarks/bench_simulator.py``.
    """
    s = _as_components(state, STATE_DIM, "state")
    w = _as_components(wrench_B, 6, "wrench_B")
    d = None if accel_disturbance_B is None else _as_components(accel_disturbance_B, 6, "accel_disturbance_B")
    if not 0.0 < dt < math.inf:
        dt = _check_dt(dt)
    try:
        consts = model._consts
    except AttributeError:
        raise ValueError(
            "model: expected a RigidBodyModel (RigidBodyModel.from_params(params)), "
            f"got {type(model).__name__}"
        ) from None
    out = _advance(consts, s, w, d, dt, False)
    total = sum(out)
    if total - total != 0.0:
        raise ValueError(f"state/wrench_B: integration overflowed (non-finite result {list(out)})")
    return np.array(out)


def integrate_interval_batch(
    states: ArrayLike,
    models: BatchRigidBodyModel | RigidBodyModel | Sequence[InertialParameters],
    wrenches_B: ArrayLike,
    dt: float,
    accel_disturbances_B: ArrayLike | None = None,
) -> FloatArray:
    """:func:`integrate_interval` for ``n`` independent bodies at once: states (n, 13), wrenches
    (n, 6), disturbances (n, 6) or None; ``models`` a :class:`BatchRigidBodyModel` of length n, one
    :class:`RigidBodyModel` shared by all rows, or a sequence of n parameter sets.

    The same component arithmetic as the scalar path on (n,) arrays; the substep count is the
    largest any row needs, so every row is at least as accurate as alone.  Returns (n, 13).
    Each call has a fixed numpy overhead plus a small cost per body, so it beats looping over
    :func:`integrate_interval` from some tens of bodies on (``benchmarks/bench_simulator.py``).
    """
    X = np.asarray(states, dtype=float)
    if X.ndim != 2 or X.shape[1] != STATE_DIM:
        raise ValueError(f"states: expected shape (n, {STATE_DIM}), got {X.shape}")
    n = X.shape[0]
    W = np.asarray(wrenches_B, dtype=float)
    if W.shape != (n, 6):
        raise ValueError(f"wrenches_B: expected shape ({n}, 6), got {W.shape}")
    D = None if accel_disturbances_B is None else np.asarray(accel_disturbances_B, dtype=float)
    if D is not None and D.shape != (n, 6):
        raise ValueError(f"accel_disturbances_B: expected shape ({n}, 6), got {D.shape}")
    for name, arr in (("states", X), ("wrenches_B", W), ("accel_disturbances_B", D)):
        if arr is not None and not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: non-finite values in rows {np.flatnonzero(~np.isfinite(arr).all(1))}")
    if not isinstance(models, (BatchRigidBodyModel, RigidBodyModel)):
        models = BatchRigidBodyModel(models)
    if isinstance(models, BatchRigidBodyModel) and len(models) != n:
        raise ValueError(f"models: expected {n} models (one per state row), got {len(models)}")
    dt = _check_dt(dt)
    out = _advance(models._consts, tuple(X.T), tuple(W.T), None if D is None else tuple(D.T), dt, True)
    result = np.empty((n, STATE_DIM))
    for k, col in enumerate(out):
        result[:, k] = col
    if not np.all(np.isfinite(result)):
        raise ValueError("states/wrenches_B: integration overflowed (non-finite result)")
    return result


def simulate(
    state0: ArrayLike,
    params: InertialParameters,
    wrenches_B: ArrayLike,
    dt: float,
    accel_disturbances_B: ArrayLike | None = None,
) -> FloatArray:
    """States (N+1, 13) at ``t_k = k dt`` under held wrenches (N, 6) with the fast integrator."""
    model = RigidBodyModel.from_params(params)
    W = np.asarray(wrenches_B, dtype=float)
    if W.ndim != 2 or W.shape[1] != 6:
        raise ValueError(f"wrenches_B: expected shape (N, 6), got {W.shape}")
    D = None if accel_disturbances_B is None else np.asarray(accel_disturbances_B, dtype=float)
    if D is not None and D.shape != W.shape:
        raise ValueError(f"accel_disturbances_B: expected shape {W.shape}, got {D.shape}")
    out = np.empty((len(W) + 1, STATE_DIM))
    out[0] = _as_components(state0, STATE_DIM, "state0")
    for k in range(len(W)):
        out[k + 1] = integrate_interval(out[k], model, W[k], dt, None if D is None else D[k])
    return out


# ====================================================================================== invariants
def kinetic_energy(state: ArrayLike, params: InertialParameters) -> float:
    """Kinetic energy ``½ Vᵀ M V`` [J] of the body twist ``V = [ω_B; v_B]`` in ``state`` (13,)."""
    x = _as_state(state)
    V = x[IDX_TWIST]
    return float(0.5 * V @ params.spatial_inertia() @ V)


def spatial_momentum_I(state: ArrayLike, params: InertialParameters) -> FloatArray:
    """``[H_O; P]`` (6,) in inertial coordinates: angular momentum about the inertial origin O
    [kg m²/s] and linear momentum [kg m/s].

    With the body momentum about B, ``[L_B; p_B] = M V``:  ``P = R p_B``,
    ``H_O = R L_B + p_I × P``.  Both are conserved without external wrench.
    """
    x = _as_state(state)
    R = quat_to_rotation_matrix(x[IDX_Q] / np.linalg.norm(x[IDX_Q]))
    h_B = params.spatial_inertia() @ x[IDX_TWIST]
    P_I = R @ h_B[3:]
    return np.concatenate([R @ h_B[:3] + np.cross(x[IDX_P], P_I), P_I])


def _as_state(state: ArrayLike) -> FloatArray:
    x = np.asarray(state, dtype=float)
    if x.shape != (STATE_DIM,):
        raise ValueError(f"state: expected shape ({STATE_DIM},), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("state: contains non-finite values")
    return x
