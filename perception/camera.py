"""Pinhole camera model, the camera's mounting on the robot, and planar robot poses.

Frames:

- **optical** (REP 103 ``*_optical_frame``): x right, y down, z forward along the optical axis;
- **camera** (``camera_link``): x forward, y left, z up; its pose in the base frame is the
  :class:`CameraMount` (``xyz``, ``rpy``, as a URDF joint gives it);
- **base** (``base_link``): the robot, x forward, z up;
- **navigation** (``odom``): the robot's planar pose (x, y, yaw) in it comes from localization.

Image coordinates are continuous: pixel (i, j) covers [i, i + 1) x [j, j + 1), and a box
spanning the whole image is (0, 0, width, height), as the detector reports boxes. Lens
distortion is not modelled (the D435 colour stream is close to distortion-free; a rectified
``image_rect`` topic can be used otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

D435_HFOV_DEG = 69.4
"""Horizontal field of view of the RealSense D435 colour camera (deg)."""

# Rotation taking optical-frame vectors to camera_link vectors (columns: optical x, y, z in camera_link).
_LINK_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0],
                               [-1.0, 0.0, 0.0],
                               [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraIntrinsics:
    """The fields of sensor_msgs/CameraInfo that a pinhole projection needs."""

    width: int
    """Image width (px)."""
    height: int
    """Image height (px)."""
    fx: float
    """Focal length along x (px)."""
    fy: float
    """Focal length along y (px)."""
    cx: float
    """Principal point x (px)."""
    cy: float
    """Principal point y (px)."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        values = (self.fx, self.fy, self.cx, self.cy)
        if not all(math.isfinite(v) for v in values) or self.fx <= 0.0 or self.fy <= 0.0:
            raise ValueError(f"invalid intrinsics fx={self.fx} fy={self.fy} cx={self.cx} cy={self.cy} "
                             "(an uncalibrated camera reports K = 0)")

    @classmethod
    def from_k(cls, width: int, height: int, k) -> CameraIntrinsics:
        """From CameraInfo's row-major 3x3 ``k`` (9 numbers)."""
        k = np.asarray(k, dtype=np.float64).reshape(-1)
        if k.size != 9:
            raise ValueError(f"K must have 9 entries, got {k.size}")
        return cls(int(width), int(height), float(k[0]), float(k[4]), float(k[2]), float(k[5]))

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> CameraIntrinsics:
        """Square pixels, centred principal point, horizontal field of view ``hfov_deg``."""
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must lie in (0, 180), got {hfov_deg}")
        f = 0.5 * width / math.tan(math.radians(0.5 * hfov_deg))
        return cls(int(width), int(height), f, f, 0.5 * width, 0.5 * height)

    @property
    def k(self) -> tuple[float, ...]:
        """Row-major 3x3 camera matrix, as CameraInfo's ``k``."""
        return (self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)

    @property
    def hfov(self) -> float:
        """Horizontal field of view (rad)."""
        return 2.0 * math.atan(0.5 * self.width / self.fx)

    def project(self, points_optical: np.ndarray) -> np.ndarray:
        """(N, 3) optical-frame points (z > 0) -> (N, 2) image coordinates (u, v)."""
        p = np.asarray(points_optical, dtype=np.float64).reshape(-1, 3)
        return np.stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1)

    def back_project(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        """(N, 2) image coordinates at depths (N,) z (m, along the optical axis) -> (N, 3) optical points."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        return np.stack([(uv[:, 0] - self.cx) * z / self.fx, (uv[:, 1] - self.cy) * z / self.fy, z], axis=1)


def d435_intrinsics(width: int = 640, height: int = 480, hfov_deg: float = D435_HFOV_DEG) -> CameraIntrinsics:
    """Ideal D435 colour intrinsics (the issue's 69.4 deg horizontal FoV at ``width`` x ``height``)."""
    return CameraIntrinsics.from_fov(width, height, hfov_deg)


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) rotation Rz(yaw) Ry(pitch) Rx(roll), the URDF convention."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@dataclass(frozen=True)
class CameraMount:
    """Pose of ``camera_link`` (x forward, y left, z up) in the robot's base frame."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Position (m)."""
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Orientation (roll, pitch, yaw; rad); a positive pitch tilts the camera down."""

    def __post_init__(self) -> None:
        if len(self.xyz) != 3 or len(self.rpy) != 3 or not all(math.isfinite(v) for v in (*self.xyz, *self.rpy)):
            raise ValueError(f"camera mount needs 3 finite xyz and rpy values, got {self.xyz}, {self.rpy}")

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation taking optical-frame vectors to base-frame vectors."""
        return rpy_matrix(*self.rpy) @ _LINK_FROM_OPTICAL

    def optical_to_base(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) optical-frame points -> (N, 3) base-frame points."""
        return np.asarray(points, dtype=np.float64).reshape(-1, 3) @ self.rotation.T + np.asarray(self.xyz)

    def base_to_optical(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) base-frame points -> (N, 3) optical-frame points."""
        return (np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(self.xyz)) @ self.rotation


@dataclass(frozen=True)
class PlanarPose:
    """The robot base's pose in the navigation frame."""

    x: float
    """m."""
    y: float
    """m."""
    yaw: float
    """Heading (rad) of the base's x axis."""

    def base_to_world(self, points: np.ndarray) -> np.ndarray:
        """(N, 2 or 3) base-frame points -> (N, 2) navigation-frame positions (z is dropped)."""
        p = np.asarray(points, dtype=np.float64)
        p = p.reshape(-1, p.shape[-1])[:, :2]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.stack([c * p[:, 0] - s * p[:, 1] + self.x, s * p[:, 0] + c * p[:, 1] + self.y], axis=1)

    def world_to_base(self, positions: np.ndarray) -> np.ndarray:
        """(N, 2) navigation-frame positions -> (N, 2) base-frame positions."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 2) - (self.x, self.y)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.stack([c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1]], axis=1)
