"""Cross-check of freeflyer's simulator and of the estimator against MuJoCo (docs/dynamics.md#checks).

MuJoCo is a second, independent rigid-body simulator: its own model compiler (MJCF inertia at the
CoM), its own generalized coordinates and its own RK4.  The MJCF body (no gravity, no contacts, no
damping) is built from :class:`~adaptive.inertia.InertialParameters`:

* ``<inertial pos="r" mass="m" fullinertia="Jxx Jyy Jzz Jxy Jxz Jyz"/>`` with ``J_C`` about the CoM.
  MuJoCo's ``fullinertia`` takes the **matrix entries** ``M11 M22 M33 M12 M13 M23`` (checked below:
  the compiled principal moments and axes rebuild ``J_C``), i.e. the same convention as
  ``InertialParameters`` (``Jxy = −∫xy dm``): no sign change.
* the held body wrench ``[τ_B; F_B]`` (torque about B, body axes) is applied either through
  ``data.xfrc_applied`` (force and torque in world coordinates, at the CoM, force first):
  ``F_w = R F_B``, ``τ_w = R (τ_B − r × F_B)``, re-evaluated from the current ``R`` at every RK4
  stage by a control callback; or by six actuators with a site transmission at B (MuJoCo applies a
  site actuator's gear wrench in the site frame at the site).  Both give the same trajectory to
  round-off (test below), so the runs use the actuators (no Python in MuJoCo's inner loop).
  Re-evaluating the world wrench only once per ``mj_step`` would make the coupling first order in
  the MuJoCo step.
* free joint: ``qpos = [position of B (world), q_IB (w first)]``, ``qvel = [velocity of B in world
  coordinates, ω in body coordinates]`` (checked below with a pure spin and MuJoCo's own
  ``mj_objectVelocity``), so ``qvel = [R v_B, ω_B]``.

Finding: MuJoCo's RK4 is only **second order** for a free (or ball) joint: the stages and the final
update move the quaternion by ``exp(h Σ a_ij ω_j)`` with body angular velocities of different
stages, without the ``dexp⁻¹`` correction of a Lie-group Runge–Kutta method, so the local error is
O(h³) (observed order 2 on the paper's 30 s run).  The difference is MuJoCo's own truncation error:
the Richardson extrapolation ``(4 X(dt/2) − X(dt)) / 3`` of its runs at 5e-4 and 2.5e-4 agrees with
freeflyer to round-off level (docs/dynamics.md#checks).  With the rotation written as three hinges
(Euler angles Z, X, Y about B, after three world slides) every coordinate is a vector-space
coordinate and MuJoCo's RK4 is fourth order.  The estimator gives the same estimates on MuJoCo's
data as on freeflyer's.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from adaptive.dualquat import (
    quat_from_rotation_vector,
    quat_multiply,
    quat_to_rotation_matrix,
    rotation_angle_between,
)
from adaptive.estimator import Status, estimate_from_log
from adaptive.inertia import InertialParameters, group_errors
from adaptive.logs import RobotLog, validate_log_arrays
from adaptive.robots import ASTROBEE, PAPER_MAIN
from adaptive.signals import paper_excitation
from freeflyer_env.dynamics import initial_state, simulate
from freeflyer_env.state import log_from_states

mujoco = pytest.importorskip("mujoco")

H = 0.05  # sample period of the logs and of freeflyer's simulate [s]
DURATION = 30.0  # the paper's run (docs/experiments.md#excitation) [s]
BODIES = {"main": PAPER_MAIN, "astrobee": ASTROBEE}
#: Rotation coordinates of the MuJoCo body: a free joint, or three hinges in this axis order.
FREE = "free"
EULER_ZXY = "ZXY"
_AXIS = {"X": "1 0 0", "Y": "0 1 0", "Z": "0 0 1"}


# ------------------------------------------------------------------------------------------ MuJoCo model
def _numbers(values) -> str:
    return " ".join(repr(float(x)) for x in values)


def mjcf_free_body(params: InertialParameters, timestep: float, rotation: str = FREE) -> str:
    """MJCF of one rigid body with reference point B at the body-frame origin, in zero gravity.

    ``rotation`` is ``"free"`` (a free joint) or a three-letter hinge order such as ``"ZXY"`` (three
    world slides for B, then three hinges about body axes through B, so ``R = R_Z R_X R_Y``).  Six
    site actuators at B apply the body wrench: ``ctrl = [τ_B; F_B]`` (freeflyer's order).
    """
    J = params.inertia_C
    full_inertia = (J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2])
    if rotation == FREE:
        joints = '<freejoint name="root"/>'
    else:
        joints = "".join(f'<joint name="slide_{a}" type="slide" axis="{_AXIS[a]}"/>' for a in "XYZ")
        joints += "".join(f'<joint name="hinge_{a}" type="hinge" axis="{_AXIS[a]}"/>' for a in rotation)
    gears = [np.eye(6)[i] for i in (3, 4, 5, 0, 1, 2)]  # MuJoCo's gear is [force; torque]
    actuators = "".join(f'<general site="B" gear="{_numbers(g)}"/>' for g in gears)
    return f"""<mujoco model="freeflyer_body">
  <option gravity="0 0 0" integrator="RK4" timestep="{timestep!r}"/>
  <worldbody>
    <body name="body">
      {joints}
      <inertial pos="{_numbers(params.com_B)}" mass="{params.mass!r}" fullinertia="{_numbers(full_inertia)}"/>
      <site name="B"/>
    </body>
  </worldbody>
  <actuator>{actuators}</actuator>
</mujoco>"""


def _set_free_state(model, data, state: np.ndarray) -> None:
    """freeflyer state (13,) → free-joint qpos = [p_I, q_IB], qvel = [R v_B, ω_B]."""
    q_IB, p_I, omega_B, v_B = state[0:4], state[4:7], state[7:10], state[10:13]
    data.qpos[:] = np.concatenate([p_I, q_IB])
    data.qvel[:] = np.concatenate([quat_to_rotation_matrix(q_IB) @ v_B, omega_B])
    mujoco.mj_forward(model, data)


def _free_twist_B(data) -> np.ndarray:
    """Body twist ``[ω_B; v_B]`` from free-joint qvel = [velocity of B (world), ω (body)]."""
    R = quat_to_rotation_matrix(data.qpos[3:7] / np.linalg.norm(data.qpos[3:7]))
    return np.concatenate([data.qvel[3:6], R.T @ data.qvel[0:3]])


def _frame_twist_B(model, data) -> np.ndarray:
    """Body twist ``[ω_B; v_B]`` of the body frame (origin B) by MuJoCo's own mj_objectVelocity."""
    out = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, 1, out, 1)
    return out


def run_mujoco(
    params: InertialParameters,
    wrenches_B: np.ndarray,
    substeps: int,
    rotation: str = FREE,
    drive: str = "actuators",
    state0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo run with the held body wrenches (N, 6) at ``h/substeps``; samples every ``h``.

    Returns poses (N+1, 7) ``[p_I, q_IB]`` and body twists (N+1, 6) ``[ω_B; v_B]``.  ``drive`` is
    ``"actuators"`` (site actuators at B) or ``"xfrc"`` (``data.xfrc_applied`` at the CoM in world
    coordinates, recomputed from the current attitude at every RK4 stage by ``mjcb_control``);
    ``"xfrc_no_com_shift"`` is the wrong conversion ``τ_w = R τ_B`` (for the test that can fail).
    """
    model = mujoco.MjModel.from_xml_string(mjcf_free_body(params, H / substeps, rotation))
    data = mujoco.MjData(model)
    if state0 is not None:
        _set_free_state(model, data, state0)
    n = len(wrenches_B)
    poses = np.empty((n + 1, 7))
    twists = np.empty((n + 1, 6))
    r = params.com_B
    held = {"F_B": np.zeros(3), "tau_C_B": np.zeros(3)}

    def apply_wrench_at_com(_model, d) -> None:  # called at every RK4 stage, after kinematics
        R = d.xmat[1].reshape(3, 3)
        d.xfrc_applied[1, 0:3] = R @ held["F_B"]
        d.xfrc_applied[1, 3:6] = R @ held["tau_C_B"]

    def record(k: int) -> None:
        mujoco.mj_forward(model, data)
        poses[k, 0:3] = data.xpos[1]
        poses[k, 3:7] = data.xquat[1]
        twists[k] = _free_twist_B(data) if rotation == FREE else _frame_twist_B(model, data)

    if drive != "actuators":
        mujoco.set_mjcb_control(apply_wrench_at_com)
    try:
        record(0)
        for k in range(n):
            tau_B, F_B = wrenches_B[k, 0:3], wrenches_B[k, 3:6]
            if drive == "actuators":
                data.ctrl[:] = wrenches_B[k]
            else:
                held["F_B"] = F_B.copy()
                held["tau_C_B"] = tau_B - np.cross(r, F_B) if drive == "xfrc" else tau_B.copy()
            mujoco.mj_step(model, data, nstep=substeps)
            record(k + 1)
    finally:
        mujoco.set_mjcb_control(None)
    return poses, twists


# ---------------------------------------------------------------------------------------- comparisons
def _differences(poses: np.ndarray, states: np.ndarray) -> tuple[float, float]:
    """Max position difference [m] and max attitude difference [rad] over all samples."""
    dp = float(np.max(np.abs(poses[:, 0:3] - states[:, 4:7])))
    q = poses[:, 3:7] / np.linalg.norm(poses[:, 3:7], axis=1, keepdims=True)
    return dp, float(np.max(rotation_angle_between(states[:, 0:4], q)))


def _richardson2(coarse: np.ndarray, fine: np.ndarray) -> np.ndarray:
    """``(4 X(dt/2) − X(dt)) / 3`` of two second-order pose sequences (quaternion renormalised;
    the attitudes differ by < 1e-6 rad, so the linear combination is a valid extrapolation)."""
    out = (4.0 * fine - coarse) / 3.0
    out[:, 3:7] /= np.linalg.norm(out[:, 3:7], axis=1, keepdims=True)
    return out


def _order(errors: list[float], substeps: tuple[int, ...]) -> list[float]:
    return [
        math.log(errors[i] / errors[i + 1]) / math.log(substeps[i + 1] / substeps[i])
        for i in range(len(errors) - 1)
    ]


@functools.cache
def _excitation(name: str) -> np.ndarray:
    return paper_excitation(round(DURATION / H), H, BODIES[name])


@functools.cache
def _freeflyer(name: str) -> np.ndarray:
    return simulate(initial_state(), BODIES[name], _excitation(name), H)


@functools.cache
def _mujoco(name: str, rotation: str, substeps: int) -> tuple[np.ndarray, np.ndarray]:
    return run_mujoco(BODIES[name], _excitation(name), substeps, rotation)


def _mujoco_log(name: str) -> RobotLog:
    """The free-joint MuJoCo run at dt = 2.5e-4 as a robot log (poses, twists from qvel, wrenches)."""
    poses, twists = _mujoco(name, FREE, 200)
    n = len(_excitation(name))
    return validate_log_arrays(H * np.arange(n), poses[:n], _excitation(name), twists[:n], source="mujoco")


# ------------------------------------------------------------------------------------------- conventions
def test_fullinertia_takes_matrix_entries_about_the_com():
    """The compiled body (principal moments and axes, CoM, mass) rebuilds InertialParameters' J_C
    with its off-diagonal entries as given (main set: J_C,xy = 0.125, J_C,xz = 0.2125, J_C,yz = 0.325
    after the parallel-axis shift), and the body frame stays at B (no re-alignment to the CoM)."""
    params = PAPER_MAIN
    model = mujoco.MjModel.from_xml_string(mjcf_free_body(params, 1e-3))
    R_principal = quat_to_rotation_matrix(model.body_iquat[1])
    J_C = R_principal @ np.diag(model.body_inertia[1]) @ R_principal.T
    np.testing.assert_allclose(J_C, params.inertia_C, rtol=0, atol=1e-12)
    assert np.min(np.abs(params.inertia_C[np.triu_indices(3, 1)])) > 0.1  # the check sees the signs
    np.testing.assert_allclose(model.body_ipos[1], params.com_B, rtol=0, atol=1e-15)
    assert model.body_mass[1] == params.mass
    np.testing.assert_array_equal(model.body_pos[1], np.zeros(3))
    np.testing.assert_array_equal(model.body_quat[1], [1.0, 0.0, 0.0, 0.0])


def test_free_joint_velocity_is_world_linear_at_b_and_body_angular():
    """qvel = [R v_B, ω_B] gives MuJoCo's own body-frame twist [ω_B; v_B] (mj_objectVelocity), and
    a pure spin of a sphere turns the attitude as q(t) = q0∘exp(ω_B t) (body ω), not exp(ω t)∘q0."""
    rng = np.random.default_rng(1)
    q0 = quat_from_rotation_vector(rng.normal(size=3))
    state = initial_state(q0, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    model = mujoco.MjModel.from_xml_string(mjcf_free_body(PAPER_MAIN, 1e-3))
    data = mujoco.MjData(model)
    _set_free_state(model, data, state)
    np.testing.assert_allclose(_frame_twist_B(model, data), state[7:13], rtol=0, atol=1e-14)
    np.testing.assert_allclose(_free_twist_B(data), state[7:13], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(data.xpos[1], state[4:7])

    sphere = InertialParameters.from_com_inertia(2.0, np.zeros(3), 0.4 * np.eye(3))
    omega_B = np.array([0.3, -1.2, 0.7])
    model = mujoco.MjModel.from_xml_string(mjcf_free_body(sphere, 1e-3))
    data = mujoco.MjData(model)
    _set_free_state(model, data, initial_state(q0, omega_B=omega_B))
    mujoco.mj_step(model, data, nstep=500)  # 0.5 s of torque-free spin (constant ω: RK4 is exact)
    body = quat_multiply(q0, quat_from_rotation_vector(0.5 * omega_B))
    world = quat_multiply(quat_from_rotation_vector(0.5 * omega_B), q0)
    assert rotation_angle_between(body, data.qpos[3:7]) < 1e-13
    assert rotation_angle_between(world, data.qpos[3:7]) > 0.1


def test_xfrc_applied_at_com_equals_the_body_wrench_about_b():
    """xfrc_applied = [R F_B; R(τ_B − r×F_B)] at the CoM, updated at every RK4 stage, and site
    actuators at B with ctrl = [τ_B; F_B] integrate the same motion (5 s of the main-set excitation,
    dt = 1e-3): equal to round-off.  Without the shift of the torque to the CoM they differ."""
    W = _excitation("main")[:100]
    poses_act, twists_act = run_mujoco(PAPER_MAIN, W, 50, FREE, "actuators")
    poses_xfrc, twists_xfrc = run_mujoco(PAPER_MAIN, W, 50, FREE, "xfrc")
    np.testing.assert_allclose(poses_xfrc, poses_act, rtol=0, atol=1e-13)
    np.testing.assert_allclose(twists_xfrc, twists_act, rtol=0, atol=1e-13)
    poses_wrong, _ = run_mujoco(PAPER_MAIN, W, 50, FREE, "xfrc_no_com_shift")
    assert np.max(np.abs(poses_wrong - poses_act)) > 1e-3


def test_free_tumbling_from_a_moving_start_matches_freeflyer():
    """Torque-free tumbling for 5 s from a non-trivial initial state (attitude, position, twist with
    a CoM offset: the qvel conversion of the initial state): MuJoCo converges to freeflyer at
    second order, and its Richardson extrapolation agrees to < 5e-12 (below the round-off floor of
    the 30 s runs; measured 5.6e-13 m, 3.2e-14 rad)."""
    rng = np.random.default_rng(2)
    state0 = initial_state(
        quat_from_rotation_vector(rng.normal(size=3)),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.normal(size=3),
    )
    W = np.zeros((100, 6))
    truth = simulate(state0, PAPER_MAIN, W, H)
    runs = {n: run_mujoco(PAPER_MAIN, W, n, FREE, state0=state0)[0] for n in (50, 100)}
    errors = [_differences(runs[n], truth)[0] for n in (50, 100)]
    assert 1.9 < _order(errors, (50, 100))[0] < 2.1, errors
    dp, da = _differences(_richardson2(runs[50], runs[100]), truth)
    assert dp < 5e-12 and da < 5e-12, (dp, da)


# ------------------------------------------------------------------------------------------------- T5
@pytest.mark.parametrize("name", ["main", "astrobee"])
def test_simulator_matches_mujoco_free_joint(name):
    """The paper's excitation, 30 s, MuJoCo free joint at dt = 1e-3, 5e-4, 2.5e-4 against freeflyer's
    simulate (h = 0.05).  The difference is MuJoCo's O(dt²) RK4 error on SO(3) (module docstring):
    it falls as dt² (observed order 2.00), and the Richardson extrapolation of the two finest runs
    removes it.  Bound of the extrapolation: its O(dt³) remainder, estimated from the coarser pair
    (5.4e-11 m / 8 ≈ 7e-12 m for the main set), plus the round-off floor seen at the finest steps
    (≈ 5e-12 m, 1e-12 rad): 2e-11 m and 5e-12 rad (measured 5.9e-12 m / 2.4e-13 rad main,
    4.3e-12 m / 1.2e-12 rad astrobee)."""
    truth = _freeflyer(name)
    substeps = (50, 100, 200)
    runs = {n: _mujoco(name, FREE, n)[0] for n in substeps}
    diffs = [_differences(runs[n], truth) for n in substeps]
    for errors in zip(*diffs, strict=True):
        for order in _order(list(errors), substeps):
            assert 1.9 < order < 2.1, diffs
    dp, da = _differences(_richardson2(runs[100], runs[200]), truth)
    assert dp < 2e-11 and da < 5e-12, (dp, da, diffs)


@pytest.mark.parametrize("name", ["main", "astrobee"])
def test_simulator_matches_mujoco_fourth_order_with_hinges(name):
    """Same run with the rotation as three hinges (Z, X, Y Euler angles; on these two runs the
    middle angle stays 11° (astrobee) and 14° (main) away from gimbal lock, |cos| ≥ 0.19, the
    farthest of the six Tait–Bryan orders): MuJoCo's RK4 is fourth order (observed 3.94–4.11
    between dt = 5e-3, 2.5e-3 and 1e-3).  At dt = 5e-4 its truncation error
    extrapolated from dt = 1e-3 at order 4 is 2.3e-10/16 ≈ 1.5e-11 m and 3e-12 rad (main set); the
    round-off floor of the Euler-angle model (dt = 2.5e-4: 1.1e-11 m, 2.8e-12 rad) adds as much,
    so the bound is 5e-11 m and 1e-11 rad (measured 2.0e-11 m / 2.9e-12 rad main,
    3.9e-12 m / 2.7e-12 rad astrobee)."""
    truth = _freeflyer(name)
    coarse = (10, 20, 50)
    diffs = [_differences(_mujoco(name, EULER_ZXY, n)[0], truth) for n in coarse]
    for errors in zip(*diffs, strict=True):
        for order in _order(list(errors), coarse):
            assert 3.7 < order < 4.3, diffs
    dp, da = _differences(_mujoco(name, EULER_ZXY, 100)[0], truth)
    assert dp < 5e-11 and da < 1e-11, (dp, da, diffs)


# ------------------------------------------------------------------------------ estimator on MuJoCo data
@pytest.mark.parametrize(
    ("method", "expected"),
    [
        ("dqvi4", {"inertia": 2.9e-6, "com": 5.8e-6, "mass": 1.3e-6}),
        ("fd", {"inertia": 1.8e-3, "com": 3.2e-2, "mass": 2.4e-3}),
    ],
)
def test_estimator_on_mujoco_data_matches_spec(method, expected):
    """Noise-free main set, 30 s, poses and body twists logged from MuJoCo (free joint, dt = 2.5e-4):
    the final estimates match docs/dqvi.md#checks and docs/richardson.md#checks within 10 %, as on
    freeflyer's own data."""
    run = estimate_from_log(_mujoco_log("main"), method)
    final = run.final
    assert final.status is Status.CONVERGED and final.from_data and final.physically_consistent
    errors = group_errors(final.params, PAPER_MAIN)
    for group, value in expected.items():
        assert errors[group] == pytest.approx(value, rel=0.10), (group, errors)


def test_dqvi4_on_mujoco_data_astrobee():
    """Astrobee (r = 0, CoM error in m): CoM and mass errors ≤ 1e-5 on MuJoCo data.  The inertia
    error is 3.6e-5, the same on freeflyer's own data (to 1 %): it is DQVI4's own truncation error
    for this body, not a simulator difference.  Astrobee's small inertia (tr J = 0.46 kg m², body-
    scaled torques ≤ 0.08 Nm) against fast translation (|v| ≤ 1.6 m/s) makes the discretization's
    rotation–translation coupling (docs/dqvi.md#regressor-rows) dominate the torque rows; it falls about
    quadratically with the force amplitude (× 0.3: 3.9e-6, × 0.1: 1.1e-6 on freeflyer's data)."""
    errors = group_errors(estimate_from_log(_mujoco_log("astrobee"), "dqvi4").final.params, ASTROBEE)
    own_log = log_from_states(_freeflyer("astrobee"), _excitation("astrobee"), H)
    own = group_errors(estimate_from_log(own_log, "dqvi4").final.params, ASTROBEE)
    assert errors["com"] <= 1e-5 and errors["mass"] <= 1e-5, errors
    for group in ("inertia", "com", "mass"):
        assert errors[group] == pytest.approx(own[group], rel=0.01), (group, errors, own)
