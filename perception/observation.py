"""What the cameras deliver: per-view label and depth images, and the segmented Observation."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .camera import Camera


@dataclass
class View:
    """One camera's image: semantic labels ``[H, W]`` uint8, z-depth ``[H, W]`` float32 mm (0: no return)."""

    camera: Camera
    labels: np.ndarray
    depth: np.ndarray

    def copy(self) -> View:
        """Independent copy of the images (the camera is immutable)."""
        return View(self.camera, self.labels.copy(), self.depth.copy())


@dataclass
class Frames:
    """A synchronised side + wrist pair as rendered (exact labels)."""

    side: View
    wrist: View
    time_s: float = 0.0
    extras: dict = field(default_factory=dict)  # e.g. the gripper pose in the world (robot kinematics)


@dataclass
class Observation:
    """Segmented side + wrist frames with calibrated depth, a validity flag and the capture time.

    ``valid`` is False when the segmenter lost tracking; the label images are then all background and
    must not be used. Cameras carry the calibration (the wrist pose from the robot's kinematics).
    """

    side: View
    wrist: View
    valid: bool
    time_s: float = 0.0
    extras: dict = field(default_factory=dict)

    @property
    def side_labels(self) -> np.ndarray:
        """Side-view label image."""
        return self.side.labels

    @property
    def wrist_labels(self) -> np.ndarray:
        """Wrist-view label image."""
        return self.wrist.labels

    @property
    def side_depth(self) -> np.ndarray:
        """Side-view depth (mm)."""
        return self.side.depth

    @property
    def wrist_depth(self) -> np.ndarray:
        """Wrist-view depth (mm)."""
        return self.wrist.depth
