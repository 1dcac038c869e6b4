"""The seed paper's experiment (ESTIMATOR_SPEC §7) flown by ``FreeFlyer-v0``.

One function shared by the tests, the benchmarks and ``examples/reproduce_paper.py``: the main
robot driven from rest by the §7 multisine, with the §7 noise as the env's own actuation noise (std
1e-3/√h on every commanded wrench component: an estimator gets the commanded wrench, so this is
wrench measurement noise) and acceleration disturbance (1e-5/√h), both × ``noise_scale``, optional
white pose noise from the env's sensor model, and optional payload events (grasp / release, with the
env's momentum-conserving attachment).  The events are returned for scoring only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from adaptive.excitation import paper_excitation
from adaptive.robots import PRESETS
from freeflyer_env.dynamics import initial_state
from freeflyer_env.payload import PayloadEvent

FloatArray = NDArray[np.float64]

__all__ = [
    "PAPER_PROCESS_NOISE_DENSITY",
    "PAPER_WRENCH_NOISE_DENSITY",
    "ExperimentRun",
    "run_paper_experiment",
]

#: §7: wrench measurement noise density [N/√Hz, Nm/√Hz] (per-sample std = density/√h).
PAPER_WRENCH_NOISE_DENSITY = 1e-3
#: §7: velocity process noise density [m/s²/√Hz, rad/s²/√Hz] (held disturbance std = density/√h).
PAPER_PROCESS_NOISE_DENSITY = 1e-5


@dataclass(frozen=True)
class ExperimentRun:
    """Samples ``t`` (N+1,), measured poses ``[p_I, q_IB]`` (N+1, 7), commanded wrenches (N, 6)
    held over ``[t_k, t_{k+1})``, true ``params`` π (N+1, 10) in effect from ``t_k`` on, and the
    env's ``events`` (``info["event"]`` as dicts, for scoring only)."""

    t: FloatArray
    poses: FloatArray
    wrenches: FloatArray
    params: FloatArray
    events: tuple[dict[str, Any], ...]


def run_paper_experiment(
    seed: int,
    duration_s: float,
    *,
    events: Sequence[PayloadEvent] = (),
    noise_scale: float = 1.0,
    position_noise_std: float = 0.0,
    attitude_noise_std: float = 0.0,
    h: float = 0.05,
    robot: str = "paper",
) -> ExperimentRun:
    """Fly the §7 experiment for ``duration_s`` [s] at control step ``h`` [s] (see the module doc).

    The excitation is body-scaled for ``robot`` (a preset name); raises RuntimeError if it exceeds
    the env's actuator limits.
    """
    n = round(duration_s / h)
    wrench_std = noise_scale * PAPER_WRENCH_NOISE_DENSITY / math.sqrt(h)
    accel_std = noise_scale * PAPER_PROCESS_NOISE_DENSITY / math.sqrt(h)
    env = gym.make(
        "FreeFlyer-v0",
        robot=robot,
        payloads=list(events),
        control_dt=h,
        max_episode_steps=n + 1,  # (None would keep the registered 400-step limit)
        torque_noise_std=wrench_std,
        force_noise_std=wrench_std,
        angular_accel_disturbance_std=accel_std,
        linear_accel_disturbance_std=accel_std,
        position_noise_std=position_noise_std,
        attitude_noise_std=attitude_noise_std,
        max_position_error=math.inf,
        max_angular_velocity=math.inf,
    )
    limits = env.unwrapped.actuators.limits
    excitation = paper_excitation(n, h, PRESETS[robot])
    if np.any(np.abs(excitation) > limits):
        raise RuntimeError("the §7 excitation exceeds FreeFlyer-v0's actuator limits")
    obs, info = env.reset(seed=seed, options={"state": initial_state()})
    t, poses, wrenches = [0.0], [obs[:7].copy()], []
    params = [np.asarray(info["params"], dtype=float)]
    seen = []
    for k in range(n):
        obs, _, _, _, info = env.step(excitation[k] / limits)
        wrenches.append(np.asarray(info["wrench_commanded_B"], dtype=float))
        poses.append(obs[:7].copy())
        t.append(float(info["time"]))
        params.append(np.asarray(info["params"], dtype=float))  # π in effect from t_{k+1} on
        if info["event"] is not None:
            seen.append(dict(info["event"]))
    env.close()
    return ExperimentRun(np.array(t), np.array(poses), np.array(wrenches), np.array(params), tuple(seen))
