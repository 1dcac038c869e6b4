"""Frames of the free-flyer scene, rasterised with numpy only (no extra dependencies).

A fixed orthographic camera looks at the reference position from an oblique direction.  Drawn:

* a floor grid (light grey) below the reference, for depth cues;
* the reference pose: a grey wireframe of the robot's box and thin body axes;
* the recent trail of the reference point B (grey polyline);
* the robot: a shaded box (blue-grey) centred at its CoM and its body axes from B (x red, y green,
  z blue);
* each grasped payload: a shaded orange box at its CoM offset, moving rigidly with the robot.

:class:`FrameRenderer` returns ``uint8`` images of shape ``(height, width, 3)`` (what gymnasium's
``RecordVideo`` expects).  :class:`HumanViewer` shows frames in a matplotlib window (``"human"``
mode; needs matplotlib and an interactive backend, otherwise it draws off-screen).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from adaptive.dualquat import quat_to_rotation_matrix
from adaptive.inertia import InertialParameters
from freeflyer_env.payload import equivalent_box_size
from freeflyer_env.validation import finite_number

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]

__all__ = ["BoxSpec", "EnvRendering", "FrameRenderer", "HumanViewer", "check_render_mode", "render_fps"]

BACKGROUND = np.array([250, 250, 252], dtype=np.uint8)
GRID = np.array([215, 218, 225], dtype=np.uint8)
TRAIL = np.array([150, 150, 160], dtype=np.uint8)
REFERENCE = np.array([110, 110, 120], dtype=np.uint8)
ROBOT = np.array([95, 130, 185], dtype=np.float64)
PAYLOAD = np.array([235, 140, 40], dtype=np.float64)
EDGE = np.array([40, 40, 50], dtype=np.uint8)
AXES = np.array([[220, 40, 40], [40, 170, 60], [40, 70, 220]], dtype=np.uint8)

# Box corners (signs) and faces (corner indices counter-clockwise seen from outside, outward normal).
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
_FACES = (
    ((0, 1, 3, 2), (-1.0, 0.0, 0.0)),
    ((4, 6, 7, 5), (1.0, 0.0, 0.0)),
    ((0, 4, 5, 1), (0.0, -1.0, 0.0)),
    ((2, 3, 7, 6), (0.0, 1.0, 0.0)),
    ((0, 2, 6, 4), (0.0, 0.0, -1.0)),
    ((1, 5, 7, 3), (0.0, 0.0, 1.0)),
)
_EDGES = np.array(
    [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(_SIGNS[i] != _SIGNS[j]) == 1], dtype=int
)

BoxSpec = tuple[FloatArray, FloatArray]  #: ``(size (3,) [m], centre_B (3,) [m])`` of a body-fixed box


class FrameRenderer:
    """Orthographic numpy rasteriser of the scene (see the module docstring).

    Args:
        width, height: image size [pixels].
        extent_m: half-width of the visible region around the reference position [m].
        azimuth_deg, elevation_deg: camera direction (from the scene towards the camera).
    """

    def __init__(
        self,
        width: int = 400,
        height: int = 400,
        extent_m: float = 2.0,
        azimuth_deg: float = 35.0,
        elevation_deg: float = 25.0,
    ) -> None:
        if int(width) < 16 or int(height) < 16:
            raise ValueError(f"render size: expected width, height >= 16 pixels, got {width}x{height}")
        if not (math.isfinite(extent_m) and extent_m > 0.0):
            raise ValueError(f"render_extent: expected a finite extent > 0 m, got {extent_m!r}")
        self.width, self.height, self.extent_m = int(width), int(height), float(extent_m)
        az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
        d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        right = np.cross([0.0, 0.0, 1.0], d)
        right /= np.linalg.norm(right)
        up = np.cross(d, right)
        self._view = np.stack([right, up, d])  # rows: screen x, screen y, depth (towards camera)
        self._scale = 0.5 * min(self.width, self.height) / self.extent_m
        self._light = d * 0.6 + np.array([0.0, 0.0, 0.8])
        self._light /= np.linalg.norm(self._light)
        self._background_key: tuple[float, ...] | None = None
        self._background: Image | None = None
        self._max_samples = 2 * (self.width + self.height)

    # ------------------------------------------------------------------ geometry
    def project(self, points_I: ArrayLike, centre_I: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Pixel coordinates (N, 2) (x right, y down) and depth (N,) of inertial points."""
        cam = (np.asarray(points_I, dtype=float) - centre_I) @ self._view.T
        px = np.empty((cam.shape[0], 2))
        px[:, 0] = 0.5 * self.width + self._scale * cam[:, 0]
        px[:, 1] = 0.5 * self.height - self._scale * cam[:, 1]
        return px, cam[:, 2]

    # ------------------------------------------------------------------ primitives
    def draw_segments(
        self, img: Image, p0: FloatArray, p1: FloatArray, colors: ArrayLike, thickness: int = 1
    ) -> None:
        """Draw pixel segments ``p0[i] → p1[i]`` (S, 2) with colours (S, 3) or (3,)."""
        if len(p0) == 0:
            return
        colors = np.broadcast_to(np.asarray(colors, dtype=np.uint8), (len(p0), 3))
        d = p1 - p0
        n = np.ceil(np.max(np.abs(d), axis=1)).astype(np.int64) + 1
        n = np.clip(n, 2, self._max_samples)
        seg = np.repeat(np.arange(len(p0)), n)
        start = np.cumsum(n) - n
        t = (np.arange(seg.size) - start[seg]) / (n[seg] - 1)
        pts = p0[seg] + t[:, None] * d[seg]
        self._stamp(img, pts, colors[seg], thickness)

    def _stamp(self, img: Image, pts: FloatArray, colors: NDArray[np.uint8], thickness: int) -> None:
        finite = np.all(np.isfinite(pts), axis=1)
        pts, colors = pts[finite], colors[finite]
        x0 = np.rint(pts[:, 0]).astype(np.int64)
        y0 = np.rint(pts[:, 1]).astype(np.int64)
        lo = -(thickness // 2)
        for dy in range(lo, lo + thickness):
            for dx in range(lo, lo + thickness):
                x, y = x0 + dx, y0 + dy
                ok = (x >= 0) & (x < self.width) & (y >= 0) & (y < self.height)
                img[y[ok], x[ok]] = colors[ok]

    def fill_convex(self, img: Image, verts: FloatArray, color: ArrayLike) -> None:
        """Fill the convex polygon with pixel vertices ``verts`` (k, 2) (either orientation)."""
        x_lo = max(math.floor(verts[:, 0].min()), 0)
        x_hi = min(math.ceil(verts[:, 0].max()), self.width - 1)
        y_lo = max(math.floor(verts[:, 1].min()), 0)
        y_hi = min(math.ceil(verts[:, 1].max()), self.height - 1)
        if x_lo > x_hi or y_lo > y_hi:
            return
        ys, xs = np.mgrid[y_lo : y_hi + 1, x_lo : x_hi + 1]
        a, b = verts, np.roll(verts, -1, axis=0)
        cross = (b[:, 0, None, None] - a[:, 0, None, None]) * (ys - a[:, 1, None, None]) - (
            b[:, 1, None, None] - a[:, 1, None, None]
        ) * (xs - a[:, 0, None, None])
        inside = np.all(cross >= 0.0, axis=0) | np.all(cross <= 0.0, axis=0)
        img[ys[inside], xs[inside]] = np.asarray(color, dtype=np.uint8)

    def draw_disc(self, img: Image, centre_px: FloatArray, radius: float, color: ArrayLike) -> None:
        """A filled disc of ``radius`` pixels."""
        r = math.ceil(radius)
        if not np.all(np.isfinite(centre_px)):
            return
        cx, cy = round(centre_px[0]), round(centre_px[1])
        y0, y1 = max(cy - r, 0), min(cy + r + 1, self.height)
        x0, x1 = max(cx - r, 0), min(cx + r + 1, self.width)
        if y0 >= y1 or x0 >= x1:
            return
        ys, xs = np.mgrid[y0:y1, x0:x1]
        inside = (xs - cx) ** 2 + (ys - cy) ** 2 <= radius * radius
        img[ys[inside], xs[inside]] = np.asarray(color, dtype=np.uint8)

    # ------------------------------------------------------------------ scene parts
    def _box_corners_I(self, p_I: FloatArray, R_IB: FloatArray, box: BoxSpec) -> FloatArray:
        size, centre_B = box
        corners_B = centre_B + 0.5 * _SIGNS * size
        return p_I + corners_B @ R_IB.T

    def _draw_solid_box(
        self, img: Image, corners_I: FloatArray, R_IB: FloatArray, color: FloatArray, centre_I: FloatArray
    ) -> None:
        px, _ = self.project(corners_I, centre_I)
        d = self._view[2]
        for idx, normal_B in _FACES:
            n_I = R_IB @ np.asarray(normal_B)
            if n_I @ d <= 0.0:
                continue  # back face
            shade = 0.45 + 0.55 * max(0.0, float(n_I @ self._light))
            self.fill_convex(img, px[list(idx)], np.clip(color * shade, 0, 255))
        self.draw_segments(img, px[_EDGES[:, 0]], px[_EDGES[:, 1]], EDGE)

    def _draw_axes(
        self,
        img: Image,
        p_I: FloatArray,
        R_IB: FloatArray,
        length: float,
        centre_I: FloatArray,
        thickness: int,
    ) -> None:
        pts = np.vstack([p_I, p_I + length * R_IB.T])  # rows of R^T are the body axes in I
        px, _ = self.project(pts, centre_I)
        self.draw_segments(img, np.repeat(px[:1], 3, axis=0), px[1:], AXES, thickness)

    def _background_for(self, centre_I: FloatArray) -> Image:
        key = tuple(centre_I.tolist())
        if self._background is None or key != self._background_key:
            img = np.empty((self.height, self.width, 3), dtype=np.uint8)
            img[:] = BACKGROUND
            e = self.extent_m
            z = centre_I[2] - 0.75 * e
            ticks = np.linspace(-e, e, 9)
            a = np.array([[centre_I[0] + t, centre_I[1] - e, z] for t in ticks])
            b = np.array([[centre_I[0] + t, centre_I[1] + e, z] for t in ticks])
            c = np.array([[centre_I[0] - e, centre_I[1] + t, z] for t in ticks])
            f = np.array([[centre_I[0] + e, centre_I[1] + t, z] for t in ticks])
            p0, _ = self.project(np.vstack([a, c]), centre_I)
            p1, _ = self.project(np.vstack([b, f]), centre_I)
            self.draw_segments(img, p0, p1, GRID)
            self._background, self._background_key = img, key
        return self._background.copy()

    def render(
        self,
        pose_I: ArrayLike,
        robot_box: BoxSpec,
        reference_pose_I: ArrayLike,
        payload_boxes: Sequence[BoxSpec] = (),
        trail_I: ArrayLike | None = None,
    ) -> Image:
        """One frame.

        Args:
            pose_I: robot pose ``[p_I, q_IB]`` (7,).
            robot_box: ``(size, centre_B)`` of the robot's box [m].
            reference_pose_I: reference ``[p_I, q_IB]`` (7,); the camera centres on its position.
            payload_boxes: ``(size, centre_B)`` of each grasped payload.
            trail_I: recent positions of B (K, 3) [m].
        """
        pose = np.asarray(pose_I, dtype=float)
        ref = np.asarray(reference_pose_I, dtype=float)
        centre = ref[:3].copy()
        img = self._background_for(centre)
        R_ref = quat_to_rotation_matrix(ref[3:])
        R = quat_to_rotation_matrix(pose[3:])
        axis_len = 0.75 * float(np.max(robot_box[0]))
        # reference: wireframe + thin axes
        px, _ = self.project(self._box_corners_I(ref[:3], R_ref, robot_box), centre)
        self.draw_segments(img, px[_EDGES[:, 0]], px[_EDGES[:, 1]], REFERENCE)
        self._draw_axes(img, ref[:3], R_ref, axis_len, centre, 1)
        if trail_I is not None and len(trail_I) > 1:
            tp, _ = self.project(np.asarray(trail_I, dtype=float), centre)
            self.draw_segments(img, tp[:-1], tp[1:], TRAIL)
        # solid boxes, far to near (painter's algorithm on the box centres)
        boxes = [(robot_box, ROBOT), *((b, PAYLOAD) for b in payload_boxes)]
        depth = [float((pose[:3] + R @ b[1] - centre) @ self._view[2]) for b, _ in boxes]
        for k in np.argsort(depth):
            box, color = boxes[k]
            self._draw_solid_box(img, self._box_corners_I(pose[:3], R, box), R, color, centre)
        self._draw_axes(img, pose[:3], R, axis_len, centre, 2)
        bp, _ = self.project(pose[None, :3], centre)
        self.draw_disc(img, bp[0], 3.0, EDGE)
        return img


class HumanViewer:
    """A matplotlib window showing frames (``render_mode="human"``)."""

    def __init__(self, fps: float) -> None:
        try:
            import matplotlib.pyplot as plt
        except ImportError as exc:  # pragma: no cover - depends on the installation
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                'render_mode="human" needs matplotlib: pip install "freeflyer[plot]"'
            ) from exc
        self._plt = plt
        self._fps = float(fps)
        self._fig = None
        self._artist = None

    def show(self, frame: Image) -> None:
        plt = self._plt
        if self._fig is None or not plt.fignum_exists(self._fig.number):
            self._fig, ax = plt.subplots(figsize=(frame.shape[1] / 100, frame.shape[0] / 100), dpi=100)
            ax.set_axis_off()
            self._fig.subplots_adjust(0, 0, 1, 1)
            self._artist = ax.imshow(frame)
            try:
                self._fig.canvas.manager.set_window_title("FreeFlyer")
            except AttributeError:
                pass
        else:
            self._artist.set_data(frame)
        import matplotlib

        if matplotlib.get_backend().lower() in {"agg", "pdf", "ps", "svg", "cairo", "template"}:
            self._fig.canvas.draw()  # off-screen backend: nothing to show, no waiting
        else:
            plt.pause(1.0 / self._fps)

    def close(self) -> None:
        if self._fig is not None:
            self._plt.close(self._fig)
            self._fig = None


def check_render_mode(render_mode: str | None, modes: Sequence[str]) -> str | None:
    """``render_mode`` if it is None or one of ``modes``; else ``ValueError``."""
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode: expected None or one of {list(modes)}, got {render_mode!r}")
    return render_mode


def render_fps(control_dt: float) -> float:
    """Frames per second of a video with one frame per control step (an integer when it is one)."""
    fps = 1.0 / control_dt
    return round(fps) if abs(fps - round(fps)) < 1e-9 else fps


class EnvRendering:
    """What an env needs to render: the lazily built :class:`FrameRenderer` and
    :class:`HumanViewer`, the trail of B's positions and the robot's box (``"rgb_array"`` /
    ``"human"`` modes of the envs)."""

    def __init__(
        self,
        robot_box: BoxSpec,
        width: int,
        height: int,
        extent: float,
        fps: float,
        trail_length: int = 200,
    ) -> None:
        self.robot_box = robot_box
        self.size = (width, height, extent)
        self.fps = fps
        self.trail: deque[FloatArray] = deque(maxlen=trail_length)
        self._renderer: FrameRenderer | None = None
        self._viewer: HumanViewer | None = None

    @classmethod
    def for_robot(
        cls, robot: InertialParameters, width: Any, height: Any, extent: Any, fps: float
    ) -> EnvRendering:
        """Validated settings for ``robot`` (drawn as its equivalent uniform box): ``width`` and
        ``height`` integers >= 16 [px], ``extent`` the half-width of the view [m] (None: 1 m more
        than 1.25 × the box's largest edge)."""
        box = (equivalent_box_size(robot.inertia_C, robot.mass), robot.com_B.copy())
        if extent is None:
            extent = 1.0 + 1.25 * float(np.max(box[0]))
        for name, value in (("render_width", width), ("render_height", height)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 16:
                raise ValueError(f"{name} (render size): expected an integer >= 16 pixels, got {value!r}")
        extent = finite_number(extent, "render_extent", positive=True)
        return cls(box, int(width), int(height), extent, fps)

    def frame(self, pose_I: FloatArray, reference_I: FloatArray, held: Sequence[BoxSpec]) -> Image:
        """The scene with the robot at ``pose_I``, the reference pose and the held payload boxes."""
        if self._renderer is None:
            self._renderer = FrameRenderer(*self.size)
        trail = np.array(self.trail) if len(self.trail) > 1 else None
        return self._renderer.render(pose_I, self.robot_box, reference_I, held, trail)

    def show(self, frame: Image) -> None:
        """Show ``frame`` in the (lazily opened) matplotlib window."""
        if self._viewer is None:
            self._viewer = HumanViewer(self.fps)
        self._viewer.show(frame)

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def __getstate__(self) -> dict[str, object]:
        state = self.__dict__.copy()
        state["_viewer"] = None  # a matplotlib window is not picklable
        return state
