"""Simulate FreeFlyer-v0 for ~20 s with a grasp and a release mid-episode; print a summary table
and write a plot.

A simple PD pose controller (using only the *measured* pose and twist from the observation) holds
the reference while the robot catches a drifting, spinning 2 kg box at t = 6 s (offset 0.54 m from
B) and pushes it away at t = 14 s (separation velocity 0.1 m/s).  Both events make the twist jump
(momentum conservation) and the controller, which does not know the payload, has to recover.

    python examples/simulate_grasp.py --out out --seed 0
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

import freeflyer_env  # noqa: F401  (registers FreeFlyer-v0)
from adaptive.dualquat import quat_conjugate, quat_multiply, quat_to_rotation_matrix, quat_to_rotation_vector
from freeflyer_env.envs.freeflyer import FreeFlyerEnv
from freeflyer_env.payload import Payload, grasp, release


def pd_action(obs: np.ndarray, env: FreeFlyerEnv, kp: float = 0.8, kd: float = 2.0) -> np.ndarray:
    """Normalised wrench from a PD law on the measured pose error (body frame), gains scaled by the
    nominal robot's mass and inertia so that both presets behave alike."""
    p, q, omega, v = obs[0:3], obs[3:7], obs[7:10], obs[10:13]
    p_ref, q_ref = obs[13:16], obs[16:20]
    robot = env.robot
    R = quat_to_rotation_matrix(q)
    att_err_B = quat_to_rotation_vector(quat_multiply(quat_conjugate(q), q_ref))  # rotate body → ref
    J = np.diag(robot.inertia_B)
    torque = J * (kp * att_err_B - kd * omega)
    force = robot.mass * (kp * (R.T @ (p_ref - p)) - kd * v)
    return np.clip(np.concatenate([torque, force]) / env.actuators.limits, -1.0, 1.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory (created)")
    parser.add_argument("--seed", type=int, default=0, help="seed of reset() (start state, noise)")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    args = parser.parse_args(argv)
    if not args.duration > 0.0:
        parser.error("--duration must be > 0")

    payload = Payload.box(
        2.0,
        [0.3, 0.3, 0.3],
        [0.5, 0.2, 0.0],
        velocity_I=[0.15, -0.1, 0.05],
        angular_velocity_I=[0, 0, 0.3],
        name="box 2 kg",
    )
    env = FreeFlyerEnv(
        robot="paper",
        payloads=[
            grasp(0.3 * args.duration, payload),
            release(0.7 * args.duration, separation_velocity_B=[0.1, 0, 0]),
        ],
        initial_position_range=0.2,
        initial_attitude_range=0.1,
        position_noise_std=1e-3,
        attitude_noise_std=1e-3,
        angular_velocity_noise_std=1e-3,
        linear_velocity_noise_std=1e-3,
        force_noise_std=4.47e-3,
        torque_noise_std=4.47e-3,
    )
    n_steps = round(args.duration / env.control_dt)
    obs, info = env.reset(seed=args.seed)
    log = {k: [] for k in ("t", "pos_err", "att_err", "omega", "speed", "mass", "reward")}
    events = []
    started = time.perf_counter()
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(pd_action(obs, env))
        pose = info["pose_I"]
        log["t"].append(info["time"])
        log["pos_err"].append(float(np.linalg.norm(pose[:3] - env.reference[:3])))
        rel = quat_multiply(quat_conjugate(env.reference[3:]), pose[3:])
        log["att_err"].append(math.degrees(float(np.linalg.norm(quat_to_rotation_vector(rel)))))
        log["omega"].append(float(np.linalg.norm(info["twist_B"][:3])))
        log["speed"].append(float(np.linalg.norm(info["twist_B"][3:])))
        log["mass"].append(float(info["params"][9]))
        log["reward"].append(float(reward))
        if info["event"] is not None:
            events.append(dict(info["event"]))
        if terminated or truncated:
            break
    wall = time.perf_counter() - started
    data = {k: np.asarray(v) for k, v in log.items()}

    # ---------------------------------------------------------------- summary table
    t = data["t"]
    bounds = [0.0, *(e["time"] for e in events), t[-1] + 1e-9]
    names = ["before grasp", "holding payload", "after release"][: len(bounds) - 1]
    print(f"FreeFlyer-v0, robot 'paper' (5 kg), seed {args.seed}: {len(t)} steps of {env.control_dt} s")
    for e in events:
        print(f"  event: {e['kind']:7s} {e['payload']!r} ({e['mass']:.2f} kg) at t = {e['time']:.2f} s")
    print(
        f"{'phase':18s} {'t [s]':>13s} {'mass [kg]':>9s} {'pos err max [m]':>15s} {'att err max [deg]':>17s} "
        f"{'|w| max [rad/s]':>15s} {'|v| max [m/s]':>13s} {'mean reward':>11s}"
    )
    for name, lo, hi in zip(names, bounds[:-1], bounds[1:], strict=True):
        sel = (t >= lo) & (t < hi)  # post-event states belong to the next phase
        if not np.any(sel):
            continue
        print(
            f"{name:18s} {lo:6.2f}–{min(hi, t[-1]):6.2f} {data['mass'][sel][-1]:9.2f} "
            f"{data['pos_err'][sel].max():15.4f} {data['att_err'][sel].max():17.3f} "
            f"{data['omega'][sel].max():15.4f} {data['speed'][sel].max():13.4f} "
            f"{data['reward'][sel].mean():11.4f}"
        )
    print(f"final position error {data['pos_err'][-1]:.4f} m, attitude error {data['att_err'][-1]:.3f} deg")
    print(
        f"simulated {t[-1]:.1f} s in {wall:.2f} s wall time ({len(t) / wall:,.0f} steps/s incl. controller)"
    )

    # ---------------------------------------------------------------- plot
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(5, 1, figsize=(8, 10.5), sharex=True)
    series = [
        ("pos_err", "position error [m]"),
        ("att_err", "attitude error [deg]"),
        ("omega", "|ω_B| [rad/s]"),
        ("speed", "|v_B| [m/s]"),
        ("mass", "true mass [kg]"),
    ]
    for ax, (key, label) in zip(axes, series, strict=True):
        ax.plot(t, data[key], lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        for e in events:
            ax.axvline(e["time"], color="tab:orange" if e["kind"] == "grasp" else "tab:green", ls="--", lw=1)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("FreeFlyer-v0: PD hold through a catch (orange) and a push-off (green)")
    fig.tight_layout()
    path = args.out / "simulate_grasp.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
