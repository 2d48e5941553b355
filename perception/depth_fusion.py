"""Depth fusion: person boxes + the aligned depth image -> positions in the navigation frame.

For each box, the depth is a robust statistic (the median by default) of the valid depth pixels
in the box's central region (``central_fraction`` of its width and height: the edges of a box
hold background). Zeros (no return) and NaN are invalid, as are depths outside
``[min_depth, max_depth]``. With fewer than ``min_valid_fraction`` of the region valid, the box
has no depth: its track is kept, but it has no position.

The box centre is back-projected at that depth (:meth:`CameraIntrinsics.back_project`), moved
into the base frame with the :class:`CameraMount`, pushed ``depth_offset`` further along the
horizontal viewing ray (the depth camera sees the front of the body; the policy wants its
centre), then placed in the navigation frame with the robot's :class:`PlanarPose`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.camera import CameraIntrinsics, CameraMount, PlanarPose

DEPTH_ENCODINGS = ("16UC1", "32FC1")


def depth_to_metres(depth: np.ndarray, encoding: str) -> np.ndarray:
    """A depth image as float32 metres with NaN where there is no measurement.

    Parameters
    ----------
    depth : (H, W) uint16 millimetres for ``16UC1`` (also ``mono16``), float32 metres for ``32FC1``.
    encoding : sensor_msgs/Image encoding.
    """
    if encoding in ("16UC1", "mono16"):
        metres = np.asarray(depth, dtype=np.float32) * np.float32(0.001)
    elif encoding == "32FC1":
        metres = np.array(depth, dtype=np.float32, copy=True)
    else:
        raise ValueError(f"unsupported depth encoding {encoding!r} (expected one of {DEPTH_ENCODINGS})")
    metres[~(metres > 0.0)] = np.nan  # zeros and NaN: no return
    return metres


@dataclass(frozen=True)
class DepthFusionConfig:
    """How a box's depth is measured and turned into a position."""

    central_fraction: float = 0.5
    """Side of the central region of a box used for depth, as a fraction of the box's width and height."""
    min_valid_fraction: float = 0.05
    """Fewer valid depth pixels than this fraction of the region: the box has no depth."""
    percentile: float = 50.0
    """Percentile of the valid depths taken as the box's depth (50 = median; lower favours the nearest surface)."""
    min_depth: float = 0.2
    """Depths below this (m) are invalid (the D435 minimum range is about 0.2 m)."""
    max_depth: float = 10.0
    """Depths above this (m) are invalid."""
    depth_offset: float = 0.15
    """Added along the horizontal viewing ray (m): from the body's visible front to its centre."""

    def __post_init__(self) -> None:
        if not 0.0 < self.central_fraction <= 1.0:
            raise ValueError(f"central_fraction must lie in (0, 1], got {self.central_fraction}")
        if not 0.0 <= self.min_valid_fraction <= 1.0:
            raise ValueError(f"min_valid_fraction must lie in [0, 1], got {self.min_valid_fraction}")
        if not 0.0 <= self.percentile <= 100.0:
            raise ValueError(f"percentile must lie in [0, 100], got {self.percentile}")
        if not 0.0 <= self.min_depth < self.max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {self.min_depth}, {self.max_depth}")
        if not math.isfinite(self.depth_offset):
            raise ValueError(f"depth_offset must be finite, got {self.depth_offset}")


def box_depth(depth_m: np.ndarray, tlwh: np.ndarray, config: DepthFusionConfig) -> float:
    """Depth (m) of one (4,) tlwh box in an (H, W) metres image, NaN when too few pixels are valid."""
    height, width = depth_m.shape
    x, y, w, h = (float(v) for v in tlwh)
    margin_x, margin_y = 0.5 * (1.0 - config.central_fraction) * w, 0.5 * (1.0 - config.central_fraction) * h
    # Pixel j covers [j, j + 1): take the pixels whose centres lie inside the central region.
    x0, x1 = max(0, int(math.ceil(x + margin_x - 0.5))), min(width, int(math.floor(x + w - margin_x - 0.5)) + 1)
    y0, y1 = max(0, int(math.ceil(y + margin_y - 0.5))), min(height, int(math.floor(y + h - margin_y - 0.5)) + 1)
    if x1 <= x0 or y1 <= y0:
        return math.nan
    region = depth_m[y0:y1, x0:x1]
    valid = region[(region >= config.min_depth) & (region <= config.max_depth)]
    if valid.size == 0 or valid.size < config.min_valid_fraction * region.size:
        return math.nan
    return float(np.percentile(valid, config.percentile))


class DepthFusion:
    """Boxes + depth + robot pose -> navigation-frame positions (see the module docstring)."""

    def __init__(self, config: DepthFusionConfig, mount: CameraMount):
        self.config = config
        self.mount = mount

    def locate(self, boxes_tlwh: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
               robot_pose: PlanarPose) -> tuple[np.ndarray, np.ndarray]:
        """Positions of the boxes' people.

        Parameters
        ----------
        boxes_tlwh : (N, 4) boxes (px).
        depth_m : (H, W) depth (m, NaN = none) aligned with the colour image.
        intrinsics : of the colour (and aligned depth) image.
        robot_pose : the base's pose at the image's time stamp.

        Returns
        -------
        positions : (N, 2) navigation-frame positions (m); NaN rows for boxes without depth.
        depths : (N,) measured depths (m) along the optical axis; NaN without depth.
        """
        boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
        if depth_m.shape != (intrinsics.height, intrinsics.width):
            raise ValueError(f"depth image is {depth_m.shape[1]}x{depth_m.shape[0]}, camera_info says "
                             f"{intrinsics.width}x{intrinsics.height}")
        depths = np.array([box_depth(depth_m, box, self.config) for box in boxes], dtype=np.float64)
        positions = np.full((len(boxes), 2), np.nan)
        valid = np.isfinite(depths)
        if np.any(valid):
            centres = boxes[valid, :2] + 0.5 * boxes[valid, 2:]
            base = self.mount.optical_to_base(intrinsics.back_project(centres, depths[valid]))
            ray = base[:, :2] - np.asarray(self.mount.xyz[:2])
            ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
            positions[valid] = robot_pose.base_to_world(base[:, :2] + self.config.depth_offset * ray)
        return positions, depths
