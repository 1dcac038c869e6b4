"""rgb_array frames: shape, dtype, they change with the robot's pose, show the payload and the
reference; human mode off-screen; RecordVideo compatibility."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import freeflyer_env  # noqa: F401
from adaptive.dualquat import quat_from_rotation_vector
from freeflyer_env import FREEFLYER_ID
from freeflyer_env.envs.freeflyer import FreeFlyerEnv
from freeflyer_env.payload import Payload, grasp
from freeflyer_env.render import PAYLOAD, REFERENCE, FrameRenderer


def state(p_I=(0.0, 0.0, 0.0), rotvec=(0.0, 0.0, 0.0)):
    return np.concatenate([quat_from_rotation_vector(rotvec), p_I, np.zeros(6)])


def count_color(img: np.ndarray, color: np.ndarray, tol: int = 60) -> int:
    """Pixels within ``tol`` (sum of abs channel differences) of ``color``."""
    return int((np.abs(img.astype(int) - np.asarray(color, dtype=int)).sum(axis=2) <= tol).sum())


def frame(env: FreeFlyerEnv, **options) -> np.ndarray:
    env.reset(seed=0, options=options)
    return env.render()


def test_rgb_array_shape_dtype_and_metadata():
    env = FreeFlyerEnv(render_mode="rgb_array", render_width=160, render_height=120)
    img = frame(env, state=state())
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert env.metadata["render_fps"] == 20  # 1 / control_dt
    assert FreeFlyerEnv(render_mode="rgb_array", control_dt=0.1).metadata["render_fps"] == 10


def test_frame_changes_when_the_robot_moves_or_turns():
    env = FreeFlyerEnv(render_mode="rgb_array")
    a = frame(env, state=state())
    b = frame(env, state=state(p_I=(0.5, 0.0, 0.0)))
    c = frame(env, state=state(rotvec=(0.0, 0.0, 0.6)))
    assert np.mean(np.any(a != b, axis=2)) > 0.01
    assert np.mean(np.any(a != c, axis=2)) > 0.01
    assert np.array_equal(a, frame(env, state=state()))  # deterministic
    # stepping moves the robot, hence the picture
    env.reset(seed=0, options={"state": state()})
    first = env.render()
    for _ in range(10):
        env.step(np.array([0, 0, 1.0, 1.0, 0, 0]))
    assert not np.array_equal(first, env.render())


def test_payload_drawn_only_when_grasped():
    payload = Payload.box(2.0, [0.5, 0.5, 0.5], [1.3, 0.0, 0.0])
    env = FreeFlyerEnv(render_mode="rgb_array", payloads=[grasp(0.1, payload)])
    env.reset(seed=0, options={"state": state()})
    before = env.render()
    env.step(np.zeros(6))
    env.step(np.zeros(6))  # grasp at t = 0.1
    assert env.held_payloads == (payload,)
    after = env.render()
    assert count_color(before, PAYLOAD) == 0
    assert count_color(after, PAYLOAD) > 100


def test_reference_drawn():
    env = FreeFlyerEnv(render_mode="rgb_array", robot="astrobee")
    ref = np.concatenate([[0.0, 0.0, 0.0], quat_from_rotation_vector([0.0, 0.0, 0.8])])
    far = frame(env, state=state(p_I=(0.6, 0.6, 0.0)), reference_pose_I=ref)
    assert count_color(far, REFERENCE, tol=20) > 50
    turned = frame(env, state=state(p_I=(0.6, 0.6, 0.0)), reference_pose_I=[0, 0, 0, 1, 0, 0, 0])
    assert not np.array_equal(far, turned)


def test_render_without_mode_returns_none():
    env = FreeFlyerEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_far_away_robot_does_not_break_the_renderer():
    r = FrameRenderer(64, 64, extent_m=1.0)
    img = r.render(
        [1e6, -1e6, 3e5, 1, 0, 0, 0],
        (np.ones(3), np.zeros(3)),
        [0, 0, 0, 1, 0, 0, 0],
        trail_I=[[0, 0, 0], [1e6, 0, 0]],
    )
    assert img.shape == (64, 64, 3)


def test_human_mode_off_screen(monkeypatch):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    env = gym.make(FREEFLYER_ID, render_mode="human", render_width=80, render_height=80)
    env.reset(seed=0)
    env.step(np.zeros(6))  # human mode renders on every step
    assert env.render() is None
    env.close()


def test_record_video(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.wrappers.RecordVideo(
        gym.make(FREEFLYER_ID, render_mode="rgb_array", render_width=64, render_height=64),
        str(tmp_path),
        episode_trigger=lambda _: True,
    )
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(6))
    env.close()
    assert list(tmp_path.glob("*.mp4"))


def test_render_collection_wrapper():
    """gymnasium's frame-collecting wrapper (what RecordVideo builds on) accepts our frames."""
    env = gym.wrappers.RenderCollection(
        gym.make(FREEFLYER_ID, render_mode="rgb_array", render_width=48, render_height=32)
    )
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(6))
    frames = env.render()
    assert len(frames) == 4 and all(f.shape == (32, 48, 3) and f.dtype == np.uint8 for f in frames)
