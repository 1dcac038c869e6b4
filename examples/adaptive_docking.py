"""Adaptive docking: pick up an unknown payload on the way and dock with the changed body.

One FreeFlyerDocking-v0 episode: the robot (the seed paper's 5 kg free-flyer) flies from 1–3 m
out to a floating payload of unknown mass and CoM (drawn from the seed), captures it, performs a
small identification manoeuvre, and docks (≤ 1 cm, ≤ 1°, ≤ 2 cm/s).  Every control step the
online estimator (DQVI4 by default) gets the measured pose and the commanded wrench, and the
SE(3) tracking controller uses the latest good estimate.  Prints a summary table (and the same
episode flown by the non-adaptive nominal controller for contrast) and writes a figure: the 3-D
path, the tracking errors, and the estimated vs true mass and CoM with the grasp marked.

    python examples/adaptive_docking.py --seed 0 --out out
    python examples/adaptive_docking.py --controller nominal   # the problem, without adaptation
    python examples/adaptive_docking.py --video                # also out/adaptive_docking.mp4 (or PNG frames)
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from freeflyer_env.docking_runs import DOCKING_CONTROLLERS, DockingEpisode, run_docking_episode
from freeflyer_env.envs.docking import FreeFlyerDockingEnv


def summary(ep: DockingEpisode, env: FreeFlyerDockingEnv) -> list[tuple[str, str]]:
    pg_pos, pg_att = ep.rms_after(ep.t_grasp)
    tr_pos, _ = ep.rms_after(ep.plan.t_excitation[1], ep.plan.t_standoff)
    payload = env.episode_payload
    rows = [
        ("controller", f"{ep.controller} ({ep.adaptation})" if ep.adaptation != "none" else ep.controller),
        (
            "payload (unknown to the controller)",
            f"{payload.mass:.3f} kg at |CoM - B| = {np.linalg.norm(payload.com_B):.3f} m",
        ),
        ("outcome", f"{ep.outcome} ({'success' if ep.success else 'FAILED'})"),
        (
            "time: grasp / end",
            f"{ep.t_grasp:.2f} s / {ep.t_end:.2f} s" if ep.t_grasp else f"no grasp / {ep.t_end:.2f} s",
        ),
        ("final position error", f"{1e3 * ep.final_position_error:.2f} mm (<= 10)"),
        ("final attitude error", f"{math.degrees(ep.final_attitude_error):.3f} deg (<= 1)"),
        ("final approach speed", f"{1e3 * ep.final_speed:.1f} mm/s (<= 20)"),
        ("RMS tracking error after the grasp", f"{1e3 * pg_pos:.2f} mm, {math.degrees(pg_att):.3f} deg"),
        ("RMS position error, transfer phase", f"{1e3 * tr_pos:.2f} mm"),
        ("mass: model / true at the end", f"{ep.model_mass[-1]:.3f} / {ep.true_mass[-1]:.3f} kg"),
        (
            "CoM: model / true at the end",
            f"{np.array2string(ep.model_com_B[-1], precision=4)} / "
            f"{np.array2string(ep.true_com_B[-1], precision=4)} m",
        ),
        ("delta-v", f"{ep.delta_v:.3f} m/s"),
        (
            "closed-loop speed",
            f"{ep.steps_per_cpu_second:.0f} steps per CPU-second ({ep.steps_per_second:.0f} per wall-clock "
            f"second, {ep.steps} steps)",
        ),
    ]
    return rows


def print_table(rows: list[tuple[str, str]]) -> None:
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")


def plot(ep: DockingEpisode, env: FreeFlyerDockingEnv, path: Path, contrast: DockingEpisode | None) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no figure (pip install 'freeflyer[plot]')")
        return False
    fig = plt.figure(figsize=(13, 9))
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    p = ep.p_I
    ax3.plot(p[:, 0], p[:, 1], p[:, 2], color="C0", label="path of B")
    if contrast is not None:
        q = contrast.p_I
        ax3.plot(q[:, 0], q[:, 1], q[:, 2], color="C3", lw=0.8, alpha=0.7, label=f"{contrast.controller}")
    port, pick = env.port_pose_I[:3], env.pickup_point_I
    ax3.scatter(*p[0], color="k", marker="o", label="start")
    ax3.scatter(*pick, color="C1", marker="s", s=40, label="pick-up point")
    ax3.scatter(*port, color="C2", marker="*", s=120, label="port")
    if ep.t_grasp is not None:
        k = int(np.searchsorted(ep.t, ep.t_grasp))
        ax3.scatter(*p[min(k, len(p) - 1)], color="C3", marker="x", s=60, label="grasp")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title("3-D path")
    ax3.legend(fontsize=7, loc="upper left")

    def mark(ax):
        if ep.t_grasp is not None:
            ax.axvline(ep.t_grasp, color="C3", ls="--", lw=1, label="grasp")
        ax.axvspan(*ep.plan.t_excitation, color="0.9", label="identification")

    ax = fig.add_subplot(2, 2, 2)
    ax.semilogy(
        ep.t, np.maximum(1e3 * ep.position_error, 1e-4), color="C0", label=f"position ({ep.controller})"
    )
    ax.semilogy(
        ep.t,
        np.maximum(np.degrees(ep.attitude_error) * 10, 1e-4),
        color="C4",
        lw=0.8,
        label="attitude x10 [deg]",
    )
    if contrast is not None:
        ax.semilogy(
            contrast.t,
            np.maximum(1e3 * contrast.position_error, 1e-4),
            color="C3",
            lw=0.8,
            label=f"position ({contrast.controller})",
        )
    mark(ax)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [mm]")
    ax.set_title("tracking error w.r.t. the reference")
    ax.legend(fontsize=7)

    ax = fig.add_subplot(2, 2, 3)
    ax.plot(ep.t, ep.true_mass, color="k", lw=2, alpha=0.4, label="true")
    ax.plot(ep.t, ep.model_mass, color="C0", label="controller's model (estimate)")
    mark(ax)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("mass [kg]")
    ax.set_title("mass: estimated vs true")
    ax.legend(fontsize=7)

    ax = fig.add_subplot(2, 2, 4)
    for i, name in enumerate("xyz"):
        ax.plot(ep.t, ep.true_com_B[:, i], color=f"C{i}", lw=2, alpha=0.35)
        ax.plot(ep.t, ep.model_com_B[:, i], color=f"C{i}", label=f"r_{name} (thin: estimate, thick: true)")
    mark(ax)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("CoM offset r = C - B [m]")
    ax.set_title("centre of mass (body frame): estimated vs true")
    ax.legend(fontsize=7)
    fig.suptitle(
        f"FreeFlyerDocking-v0, seed {ep.seed}: {ep.controller} -> {ep.outcome}"
        f" (payload {env.episode_payload.mass:.2f} kg)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def write_video(frames: list[np.ndarray], out: Path, fps: float) -> str:
    """mp4 via imageio or matplotlib's ffmpeg writer if available, else PNG frames."""
    target = out / "adaptive_docking.mp4"
    try:
        import imageio.v2 as imageio  # type: ignore[import-not-found]

        imageio.mimsave(target, frames, fps=fps)
        return str(target)
    except Exception:  # any missing plugin / backend: try the next writer
        pass
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib import animation

        if animation.FFMpegWriter.isAvailable():
            fig = plt.figure(figsize=(frames[0].shape[1] / 100, frames[0].shape[0] / 100), dpi=100)
            im = fig.figimage(frames[0])
            writer = animation.FFMpegWriter(fps=fps)
            with writer.saving(fig, str(target), dpi=100):
                for f in frames:
                    im.set_data(f)
                    writer.grab_frame()
            plt.close(fig)
            return str(target)
        folder = out / "frames"
        folder.mkdir(parents=True, exist_ok=True)
        for i, f in enumerate(frames):
            plt.imsave(folder / f"frame_{i:04d}.png", f)
        return f"{folder}/frame_*.png ({len(frames)} PNG frames; no mp4 writer available)"
    except ImportError:
        return "no writer available (install matplotlib or imageio): video skipped"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="episode seed (start, pick-up point, payload)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory (created)")
    parser.add_argument(
        "--controller", default="adaptive-dqvi4", choices=DOCKING_CONTROLLERS, help="controller to fly"
    )
    parser.add_argument("--video", action="store_true", help="also write a video from rgb_array frames")
    parser.add_argument(
        "--no-contrast", action="store_true", help="skip the nominal-controller comparison run"
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    frames: list[np.ndarray] = []
    env = FreeFlyerDockingEnv(render_mode="rgb_array" if args.video else None)

    def grab(env_: FreeFlyerDockingEnv, agent: object, obs: np.ndarray, info: dict) -> None:
        if len(frames) < 2000 and round(info["time"] / env_.control_dt) % 2 == 0:
            frames.append(env_.render())

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # estimator step warnings are in its records
        ep = run_docking_episode(env, args.controller, seed=args.seed, on_step=grab if args.video else None)
        contrast = None
        if not args.no_contrast and args.controller != "nominal":
            contrast = run_docking_episode(FreeFlyerDockingEnv(), "nominal", seed=args.seed, plan=ep.plan)

    print(f"Adaptive docking, FreeFlyerDocking-v0 seed {args.seed}\n")
    print_table(summary(ep, env))
    if contrast is not None:
        pg = contrast.rms_after(contrast.t_grasp)[0]
        tr = contrast.rms_after(contrast.plan.t_excitation[1], contrast.plan.t_standoff)[0]
        print(
            f"\n  same episode, nominal controller (pre-grasp model, no adaptation): {contrast.outcome}, "
            f"RMS position error after the grasp {1e3 * pg:.2f} mm, transfer {1e3 * tr:.2f} mm"
        )
    fig_path = args.out / "adaptive_docking.png"
    if plot(ep, env, fig_path, contrast):
        print(f"\nfigure: {fig_path}")
    if args.video:
        print(f"video: {write_video(frames, args.out, env.metadata['render_fps'] / 2)}")
    print(f"done in {time.perf_counter() - started:.1f} s")
    return 0 if ep.success else 1


if __name__ == "__main__":
    sys.exit(main())
