"""Pinhole cameras: intrinsics, extrinsics, pixel rays, projection and back-projection.

Conventions (OpenCV): camera frame x right, y down, z forward (optical axis); pixel (row i, column j)
has its centre at image coordinates (u, v) = (j + 0.5, i + 0.5); depth is metric z-depth in mm (the
distance along the optical axis, what an RGB-D camera reports). Extrinsics are stored as the camera
position in the world and the rotation ``R_wc`` whose columns are the camera axes in world coordinates,
so a camera-frame point q maps to the world as ``p = position + R_wc @ q``.

The world frame has its origin at the nominal hole position (the hole frame of a case with zero hole
offset) and is aligned with the hole frame: +y into the hole, gravity along -z; lengths in mm.

Two cameras are used (both chosen so that the rod tip, hole and holder stay in view over every initial
configuration of the committed case sets and through the insertion; ``perception-check`` verifies it):

* **side** — fixed in the world at ``SIDE_POSITION`` = (310, -330, 190) mm, looking at
  ``SIDE_TARGET`` = (0, -38, 0) mm with world +z up in the image: an oblique front-right-above view, so the
  hole opening (facing -y) is seen at about 48° from its axis (491 mm away) and is not hidden by a rod in
  front of it. Horizontal and vertical field of view ``SIDE_FOV_DEG`` = 25°, square pixels, principal
  point at the image centre: fx = fy = (W / 2) / tan(12.5°) (144.3 px at 64 × 64, 288.7 px at 128 × 128;
  about 3.4 mm per pixel at the hole at 64 px).
* **wrist** — rigidly mounted on the gripper at ``WRIST_OFFSET_MM`` = (0, 5, 28) mm in the gripper frame
  (gripper frame: origin at the grasp-band centre, body +y along the held rod toward the tip, body +z the
  side of the palm), looking at the gripper-frame point ``WRIST_TARGET_MM`` = (0, 95, 0) mm along the rod
  toward the tip and hole, body +z up in the image. Field of view ``WRIST_FOV_DEG`` = 62°:
  fx = fy = (W / 2) / tan(31°) (53.3 px at 64 × 64, 106.5 px at 128 × 128). It sees the rod, the tip and
  the holder face; the gripper itself is behind it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from rodforesight.core.errors import UserError

SIDE_POSITION = (310.0, -330.0, 190.0)
SIDE_TARGET = (0.0, -38.0, 0.0)
SIDE_FOV_DEG = 25.0
WRIST_OFFSET_MM = (0.0, 5.0, 28.0)
WRIST_TARGET_MM = (0.0, 95.0, 0.0)
WRIST_FOV_DEG = 62.0


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` × ``height`` pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < 4:
                raise UserError(f"intrinsics.{name}={v!r} must be an integer >= 4")
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise UserError(f"intrinsics.{name}={v!r} must be a positive finite number")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float) -> Intrinsics:
        """Square pixels, principal point at the image centre, horizontal field of view ``fov_deg``."""
        if not 1.0 <= fov_deg <= 170.0:
            raise UserError(f"fov_deg={fov_deg!r} must lie in [1, 170] degrees")
        f = 0.5 * width / np.tan(np.radians(0.5 * fov_deg))
        return cls(int(width), int(height), float(f), float(f), 0.5 * width, 0.5 * height)

    @property
    def matrix(self) -> np.ndarray:
        """The 3 × 3 calibration matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def look_at(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``R_wc`` of a camera at ``position`` looking at ``target`` with ``up`` pointing up in the image."""
    position, target, up = (np.asarray(v, dtype=float) for v in (position, target, up))
    z = target - position
    z /= np.linalg.norm(z)
    x = _cross(z, up)
    n = np.linalg.norm(x)
    if n < 1e-9:
        raise UserError("look_at: the up vector is parallel to the viewing direction")
    x /= n
    y = _cross(z, x)  # image down
    rot = np.empty((3, 3))
    rot[:, 0], rot[:, 1], rot[:, 2] = x, y, z
    return rot


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, same arithmetic (every wrist camera needs two: it is per frame)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


@functools.lru_cache(maxsize=32)
def _pixel_directions(k: Intrinsics) -> np.ndarray:
    """Read-only camera-frame pixel rays of ``k`` (computed once per intrinsics: every frame needs them)."""
    j, i = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
    d = np.stack([(j - k.cx) / k.fx, (i - k.cy) / k.fy, np.ones_like(j)], axis=-1)
    d.flags.writeable = False
    return d


@dataclass(frozen=True)
class Camera:
    """A calibrated pinhole camera: intrinsics plus pose (position and ``R_wc``) in the world, mm."""

    name: str
    intrinsics: Intrinsics
    position: np.ndarray
    rotation: np.ndarray  # R_wc: columns are the camera x (right), y (down), z (forward) axes

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (rows, columns)."""
        return self.intrinsics.height, self.intrinsics.width

    def pixel_directions(self) -> np.ndarray:
        """Camera-frame ray directions ``[H, W, 3]`` through each pixel centre, scaled so z = 1."""
        return _pixel_directions(self.intrinsics)

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """World ray origin ``[3]`` and directions ``[H, W, 3]`` (z-scaled: t along a ray is z-depth)."""
        return self.position, self.pixel_directions() @ self.rotation.T

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points ``[..., 3]`` in the camera frame."""
        return (np.asarray(points, dtype=float) - self.position) @ self.rotation

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates (u, v) ``[..., 2]`` and z-depth ``[...]`` of world points."""
        q = self.to_camera(points)
        k = self.intrinsics
        z = q[..., 2]
        uv = np.stack([k.fx * q[..., 0] / z + k.cx, k.fy * q[..., 1] / z + k.cy], axis=-1)
        return uv, z

    def pixel_of(self, points: np.ndarray) -> np.ndarray:
        """Integer (row, column) of the pixel containing each world point's projection."""
        uv, _ = self.project(points)
        return np.stack([np.floor(uv[..., 1]), np.floor(uv[..., 0])], axis=-1).astype(int)

    def back_project(self, rows: np.ndarray, cols: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """World points ``[N, 3]`` seen at pixel centres (rows, cols) with z-depth ``depth`` (mm)."""
        k = self.intrinsics
        u, v = np.asarray(cols) + 0.5, np.asarray(rows) + 0.5
        z = np.asarray(depth, dtype=float)
        q = np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], axis=-1)
        return self.position + q @ self.rotation.T

    def in_view(self, points: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """Whether world points project inside the image (at least ``margin_px`` from its border)."""
        uv, z = self.project(points)
        k = self.intrinsics
        return (
            (z > 0)
            & (uv[..., 0] >= margin_px)
            & (uv[..., 0] <= k.width - margin_px)
            & (uv[..., 1] >= margin_px)
            & (uv[..., 1] <= k.height - margin_px)
        )

    def as_dict(self) -> dict:
        """JSON-ready calibration."""
        k = self.intrinsics
        return {
            "name": self.name,
            "width": k.width,
            "height": k.height,
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
            "position_mm": [float(v) for v in self.position],
            "R_wc": [[float(v) for v in row] for row in self.rotation],
        }


def side_camera(resolution: int | tuple[int, int] = 64) -> Camera:
    """The fixed side camera (see the module docstring for its calibration)."""
    w, h = _wh(resolution)
    pos = np.asarray(SIDE_POSITION, dtype=float)
    rot = look_at(pos, np.asarray(SIDE_TARGET), np.array([0.0, 0.0, 1.0]))
    return Camera("side", _intrinsics(w, h, SIDE_FOV_DEG), pos, rot)


def wrist_camera(
    gripper_position: np.ndarray, gripper_rotation: np.ndarray, resolution: int | tuple[int, int] = 64
) -> Camera:
    """The wrist camera for a gripper pose given in the world (position mm, rotation body→world)."""
    w, h = _wh(resolution)
    R = np.asarray(gripper_rotation, dtype=float)
    c = np.asarray(gripper_position, dtype=float)
    pos = c + R @ np.asarray(WRIST_OFFSET_MM)
    target = c + R @ np.asarray(WRIST_TARGET_MM)
    rot = look_at(pos, target, R[:, 2])
    return Camera("wrist", _intrinsics(w, h, WRIST_FOV_DEG), pos, rot)


@functools.lru_cache(maxsize=32)
def _intrinsics(width: int, height: int, fov_deg: float) -> Intrinsics:
    """``Intrinsics.from_fov``, built once per size (immutable; the wrist camera is rebuilt every frame)."""
    return Intrinsics.from_fov(width, height, fov_deg)


def _wh(resolution: int | tuple[int, int]) -> tuple[int, int]:
    if isinstance(resolution, int | np.integer):
        return int(resolution), int(resolution)
    if len(resolution) != 2:
        raise UserError(f"resolution={resolution!r} must be an integer or (width, height)")
    return int(resolution[0]), int(resolution[1])
