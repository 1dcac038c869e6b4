"""Gymnasium wrappers: :class:`RecordRobotLog` writes an episode as the log a robot would record.

Fly, log, estimate: wrap any of the package's envs, run an episode, and the file at ``path`` is a
robot log (docs/contracts.md#robot-logs) that ``freeflyer-estimate`` reads, as a synchronous CSV,
a merged asynchronous CSV, a ROS 1 bag or a ROS 2 bag, optionally with the timing defects of a real
robot.  The pose stream is what the robot's localization reports (the env's measured pose, the
observation), the command stream is the commanded wrench (the action through the env's actuator
limits, ``wrench_from_action``), stamped when it is issued, at the control boundaries.
"""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_conjugate, quat_multiply
from adaptive.logs import RobotLog, validate_log_arrays, write_async_log_csv, write_log_csv
from freeflyer_env.dynamics import RigidBodyModel
from freeflyer_env.state import POSE_FROM_STATE, twist_from_state
from freeflyer_env.timed import state_after

FloatArray = NDArray[np.float64]

__all__ = ["LOG_FORMATS", "MAX_JITTER", "RecordRobotLog"]

#: The file formats :class:`RecordRobotLog` writes.
LOG_FORMATS = ("csv", "merged-csv", "ros1", "ros2")
#: A pose sample's jitter is clipped at this fraction of the control step (samples stay ordered).
MAX_JITTER = 0.3
_BAGS = ("ros1", "ros2")
# Topics of a generic ROS 2 robot (the ROS 1 default is Astrobee's, adaptive.bags.write_bag's).
_ROS2_TOPICS = {
    "pose_topic": "/pose",
    "pose_type": "geometry_msgs/msg/PoseStamped",
    "wrench_topic": "/wrench",
    "wrench_type": "geometry_msgs/msg/WrenchStamped",
}
# Pose (7) and twist (6) in the envs' observation vector (all envs share its first 13 entries).
_OBS_POSE = slice(0, 7)
_OBS_TWIST = slice(7, 13)


def _fraction(value: float, name: str, upper: float = math.inf, upper_open: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not (math.isfinite(x) and x >= 0.0 and (x < upper if upper_open else x <= upper)):
        bound = f"< {upper}" if upper_open else f"<= {upper}"
        raise ValueError(f"{name}: expected a finite number >= 0 and {bound}, got {value!r}")
    return x


def _outages(value: Sequence[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    out = []
    for item in value:
        try:
            a, b = (float(x) for x in item)
        except (TypeError, ValueError):
            raise ValueError(f"outages: expected (t_start, t_end) pairs [s], got {item!r}") from None
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise ValueError(f"outages: expected finite t_start < t_end [s], got {item!r}")
        out.append((a, b))
    return tuple(out)


def _measurement_error(obs: FloatArray, true_pose: FloatArray, true_twist: FloatArray) -> tuple | None:
    """The sensor's error of one observation: (position error in I, attitude error in body axes as
    a quaternion ``q_true* ∘ q_meas``, twist error), or None for an exact observation."""
    pose, twist = obs[_OBS_POSE], obs[_OBS_TWIST]
    if np.array_equal(pose, true_pose) and np.array_equal(twist, true_twist):
        return None
    dq = quat_multiply(quat_conjugate(true_pose[3:7]), pose[3:7])
    return pose[:3] - true_pose[:3], dq, twist - true_twist


def _measured(state: FloatArray, error: tuple | None) -> tuple[FloatArray, FloatArray]:
    """Pose and twist of a true state with a carried measurement error applied."""
    pose = state[POSE_FROM_STATE]
    twist = twist_from_state(state).copy()
    if error is None:
        return pose, twist
    dp, dq, dv = error
    pose[:3] += dp
    pose[3:7] = quat_multiply(pose[3:7], dq)
    return pose, twist + dv


class _Episode:
    """What one episode recorded: the boundary states and parameters, the applied and commanded
    wrenches per control step, and the observations with their measurement errors."""

    def __init__(self, obs: FloatArray, info: Mapping[str, Any], state: FloatArray, params: Any) -> None:
        self.states = [state]
        self.params = [params]
        self.applied: list[FloatArray] = []
        self.commanded: list[FloatArray] = []
        self.poses = [np.array(obs[_OBS_POSE], dtype=float)]
        self.twists = [np.array(obs[_OBS_TWIST], dtype=float)]
        self.errors = [_measurement_error(obs, info["pose_I"], info["twist_B"])]

    def add(
        self, obs: FloatArray, info: Mapping[str, Any], commanded: FloatArray, state: FloatArray, params: Any
    ) -> None:
        self.applied.append(np.array(info["wrench_B"], dtype=float))
        self.commanded.append(np.array(commanded, dtype=float))
        self.states.append(state)
        self.params.append(params)
        self.poses.append(np.array(obs[_OBS_POSE], dtype=float))
        self.twists.append(np.array(obs[_OBS_TWIST], dtype=float))
        self.errors.append(_measurement_error(obs, info["pose_I"], info["twist_B"]))

    @property
    def n_steps(self) -> int:
        return len(self.applied)


class RecordRobotLog(gym.Wrapper):
    """Record each episode of ``env`` as a robot log at ``path`` (docs/contracts.md#robot-logs).

    Streams, as a robot logs them:

    * **poses** (and with ``twist=True`` the body twist): the env's measured pose, observation
      entries 0–6 ``[p_I, q_IB]`` (7–12 ``[ω_B; v_B]``), one sample per control boundary
      ``t_k = k · control_dt`` from the reset to the last step;
    * **commands**: the commanded body wrench ``[τ_B; F_B]`` of each step (the action through the
      env's ``wrench_from_action``: clipped and scaled by its actuator limits), stamped at the
      boundary where it is issued and held until the next.  The env applies it over the whole
      step (plus actuation noise, if configured: the truth the log does not know).

    ``fmt``: ``"csv"`` (synchronous: one row per control step, the pose and the command issued
    there; the last pose, which has no command, is not written), ``"merged-csv"`` (a merged
    asynchronous CSV), ``"ros1"`` (a ``.bag`` with Astrobee's ``/gnc/ekf`` ``EkfState`` and
    ``/gnc/ctl/command`` ``FamCommand``, the torque about the configured CoM as Astrobee's force
    allocation gives it, with the env's nominal robot as the ``/mob/inertia`` configuration) or
    ``"ros2"`` (a bag directory, sqlite3, with ``/pose`` ``PoseStamped`` and ``/wrench``
    ``WrenchStamped``).  ``bag_options`` go to
    :func:`adaptive.bags.write_bag` and override those defaults (``storage="mcap"``, other topics
    or types, ``configured_com`` to log the torque about a configured CoM as Astrobee does,
    ``t0_ns`` for an absolute clock).  ``path`` may contain ``{episode}`` (0-based); without it,
    each episode replaces the previous file (a bag that exists is an error: rosbags does not
    overwrite).  The file is written when the episode terminates or is truncated, at the next
    reset, or on ``close()``; episodes with fewer than 2 pose samples are not written.

    Timing defects (pose stream only; seeded by ``seed``):

    * ``jitter``: each pose sample is taken at ``t_k + e_k · control_dt``, ``e_k ~ N(0, jitter²)``
      clipped at ±``MAX_JITTER`` (the first sample is not moved earlier than the reset, the last
      not later than the episode end) and stamped at that instant;
    * ``latency`` [s]: the pose stream lags the command stream by a constant: each sample is taken
      ``latency`` after its control boundary and stamped at the instant it measures (samples past
      the episode end are not taken).  The env switches its command on its control grid and
      cannot delay its effect, so a latency is modelled as this offset between the streams'
      instants, never as a wrong stamp: the log stays truthful (``latency = control_dt / 2`` is
      the "poses offset by half a step" case);
    * ``drop``: each pose sample except the first and last is lost with this probability; in a
      synchronous CSV the whole row is lost (a missing row: its command is unknown too);
    * ``outages``: ``(t_start, t_end)`` windows [s] in which no pose is logged.

    The first and last pose samples are always kept, so that the log spans the episode.

    A pose sampled between boundaries is the true state integrated over the sub-interval
    (:func:`freeflyer_env.timed.state_after`, with the step's applied wrench and the parameters in
    effect), so the log stays physically exact.  Its sensor noise is the measurement error of the
    observation at the nominal boundary carried over (position error added in I, attitude error
    ``q_true* ∘ q_meas`` applied in body axes as the env's sensor model does, twist error added):
    the noise statistics are the env's, and a noise-free env gives exact poses.  Jitter and
    latency need an env without process disturbance (its draw inside a step is not public, so the
    state between boundaries would not be exact): ValueError otherwise.

    After writing, :attr:`log` is the episode's :class:`~adaptive.logs.RobotLog` (on the
    recording clock, seconds since the reset) and :attr:`written` lists the files written.
    """

    def __init__(
        self,
        env: gym.Env,
        path: str | os.PathLike[str],
        *,
        fmt: str = "csv",
        twist: bool = False,
        jitter: float = 0.0,
        latency: float = 0.0,
        drop: float = 0.0,
        outages: Sequence[tuple[float, float]] = (),
        seed: int | None = None,
        bag_options: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(env)
        if fmt not in LOG_FORMATS:
            raise ValueError(f"fmt: expected one of {', '.join(LOG_FORMATS)}, got {fmt!r}")
        base = env.unwrapped
        for attr in ("control_dt", "state", "params", "wrench_from_action"):
            if not hasattr(base, attr):
                raise ValueError(
                    f"env: expected a freeflyer_env environment (with control_dt, state, params, "
                    f"wrench_from_action), got {type(base).__name__} without {attr!r}"
                )
        self.path = os.fspath(path)
        self.fmt = fmt
        self.twist = bool(twist)
        self.jitter = _fraction(jitter, "jitter")
        self.latency = _fraction(latency, "latency")
        self.drop = _fraction(drop, "drop", 1.0, upper_open=True)
        self.outages = _outages(outages)
        self.bag_options = dict(bag_options or {})
        if fmt not in _BAGS and self.bag_options:
            raise ValueError(f"bag_options: only for the bag formats ros1/ros2, got fmt {fmt!r}")
        if fmt == "csv" and (self.jitter or self.latency):
            raise ValueError(
                "fmt: a synchronous 'csv' pairs each pose with the command issued at the same instant, "
                "and the env issues commands on its uniform control grid; for jitter or latency of the "
                "pose stream use 'merged-csv', 'ros1' or 'ros2'"
            )
        if fmt in _BAGS and importlib.util.find_spec("rosbags") is None:
            raise ModuleNotFoundError(
                f"fmt {fmt!r}: writing ROS bags needs the optional extra 'ros': pip install 'freeflyer[ros]'"
            )
        if fmt in _BAGS and self.twist:
            raise ValueError(
                "twist: bags are written with poses and wrenches only; use 'csv' or 'merged-csv'"
            )
        disturbance = getattr(base, "disturbance", None)
        if (self.jitter or self.latency) and disturbance is not None and disturbance.enabled:
            raise ValueError(
                "jitter/latency: the env has a process disturbance; its draw inside a step is not public, "
                "so poses between control boundaries would not be exact (use jitter=latency=0)"
            )
        self._nominal = getattr(base, "robot", None)
        self._rng = np.random.default_rng(seed)
        self._episode: _Episode | None = None
        self._n_episodes = 0
        self.log: RobotLog | None = None
        self.written: list[str] = []

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        self._flush()
        obs, info = self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        self._episode = _Episode(np.asarray(obs, dtype=float), info, base.state, base.params)
        return obs, info

    def step(self, action: ArrayLike) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        base = self.env.unwrapped
        _, commanded = base.wrench_from_action(action)
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._episode is not None:
            self._episode.add(np.asarray(obs, dtype=float), info, commanded, base.state, base.params)
        if terminated or truncated:
            self._flush()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._flush()
        super().close()

    # ------------------------------------------------------------------ building the log
    def _flush(self) -> None:
        """Write the recorded episode (if any, with at least 2 pose samples) and forget it."""
        ep, self._episode = self._episode, None
        if ep is None or ep.n_steps == 0:
            return
        built = self._build_log(ep)
        index = self._n_episodes
        self._n_episodes += 1
        if built is None:
            return
        log, poses = built
        path = self.path.replace("{episode}", str(index))
        self._write(path, replace(log, poses=poses))  # the poses as measured (readers renormalise)
        self.log = log
        self.written.append(path)

    def _sample_times(self, n_nodes: int, dt: float) -> tuple[FloatArray, NDArray[np.intp]]:
        """Pose sample instants and the index of the boundary each sample belongs to."""
        nodes = np.arange(n_nodes)
        e = np.zeros(n_nodes)
        if self.jitter:
            e = np.clip(self._rng.normal(0.0, self.jitter, n_nodes), -MAX_JITTER, MAX_JITTER)
        t_end = (n_nodes - 1) * dt
        s = nodes * dt + self.latency + e * dt
        s[0] = max(s[0], 0.0)
        if self.latency == 0.0:
            s[-1] = min(s[-1], t_end)
        keep = s <= t_end
        return s[keep], nodes[keep]

    def _lose(self, t: FloatArray) -> NDArray[np.bool_]:
        keep = np.ones(t.shape[0], dtype=bool)
        if self.drop:
            keep = self._rng.random(t.shape[0]) >= self.drop
        for a, b in self.outages:
            keep &= ~((t > a) & (t < b))
        keep[0] = keep[-1] = True
        return keep

    def _pose_at(
        self, ep: _Episode, s: float, node: int, dt: float, models: dict
    ) -> tuple[FloatArray, FloatArray]:
        """The measured pose and twist of a sample at instant ``s`` replacing boundary ``node``."""
        j = min(math.floor(s / dt), ep.n_steps)
        while j > 0 and j * dt > s:  # the interval [j dt, (j+1) dt) holding s, despite rounding
            j -= 1
        while j < ep.n_steps and (j + 1) * dt <= s:
            j += 1
        tau = s - j * dt
        if tau == 0.0 and j == node:
            return ep.poses[node], ep.twists[node]
        if j == ep.n_steps:
            state = ep.states[j]
        else:
            params = ep.params[j]
            model = models.get(id(params))
            if model is None:
                model = models[id(params)] = RigidBodyModel.from_params(params)
            state = state_after(ep.states[j], model, ep.applied[j], tau)
        return _measured(state, ep.errors[node])

    def _build_log(self, ep: _Episode) -> tuple[RobotLog, FloatArray] | None:
        """The episode's validated log and its poses as measured (None below 2 pose samples)."""
        dt = float(self.env.unwrapped.control_dt)
        n = ep.n_steps
        command_t = np.arange(n) * dt
        commands = np.array(ep.commanded)
        if self.fmt == "csv":
            keep = self._lose(command_t)
            if keep.sum() < 2:
                return None
            idx = np.flatnonzero(keep)
            poses = np.array([ep.poses[k] for k in idx])
            twists = np.array([ep.twists[k] for k in idx]) if self.twist else None
            return validate_log_arrays(command_t[idx], poses, commands[idx], twists), poses
        s, nodes = self._sample_times(n + 1, dt)
        keep = self._lose(s) if s.shape[0] else np.zeros(0, dtype=bool)
        s, nodes = s[keep], nodes[keep]
        if s.shape[0] < 2:
            return None
        models: dict[int, RigidBodyModel] = {}
        samples = [self._pose_at(ep, float(sk), int(k), dt, models) for sk, k in zip(s, nodes, strict=True)]
        poses = np.array([p for p, _ in samples])
        twists = np.array([v for _, v in samples]) if self.twist else None
        log = validate_log_arrays(s, poses, None, twists, command_t=command_t, command_wrenches=commands)
        return log, poses

    def _write(self, path: str, log: RobotLog) -> None:
        if self.fmt == "csv":
            write_log_csv(path, log.t, log.poses, log.wrenches, log.twists)
            return
        assert log.command_t is not None and log.command_wrenches is not None
        if self.fmt == "merged-csv":
            write_async_log_csv(path, log.t, log.poses, log.command_t, log.command_wrenches, log.twists)
            return
        from adaptive.bags import write_bag  # (late: rosbags is the optional extra 'ros')

        if Path(path).exists():
            raise FileExistsError(
                f"path: {path} exists and a bag is not overwritten; put '{{episode}}' in the path"
            )
        options: dict[str, Any] = {"storage": "sqlite3", **_ROS2_TOPICS}
        if self.fmt == "ros1":  # Astrobee: the torque about the configured (nominal) CoM, on /mob/inertia
            robot = self.env.unwrapped.params if self._nominal is None else self._nominal
            options = {"configured_com": robot.com_B, "mass": robot.mass}
        options.update(self.bag_options)
        write_bag(path, log, **options)
