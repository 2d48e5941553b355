"""A person detection in one image, and the box formats used across the tracker.

Box formats (pixels, image coordinates: x right, y down, origin at the top-left corner):

- ``tlwh``: (top-left x, top-left y, width, height), the detector's output;
- ``tlbr``: (min x, min y, max x, max y);
- ``xyah``: (centre x, centre y, aspect ratio width / height, height), the Kalman filter's
  measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Detection:
    """One person box with its confidence and appearance feature."""

    tlwh: np.ndarray
    """(4,) float box (px)."""
    confidence: float
    """Detector score in [0, 1]."""
    feature: np.ndarray | None = None
    """(D,) float32 L2-normalised appearance descriptor, or None without an appearance model."""

    def __post_init__(self) -> None:
        self.tlwh = np.asarray(self.tlwh, dtype=np.float64).reshape(4)

    def to_tlbr(self) -> np.ndarray:
        return tlwh_to_tlbr(self.tlwh)

    def to_xyah(self) -> np.ndarray:
        return tlwh_to_xyah(self.tlwh)


def tlwh_to_tlbr(tlwh: np.ndarray) -> np.ndarray:
    """(..., 4) tlwh -> (..., 4) tlbr."""
    tlwh = np.asarray(tlwh, dtype=np.float64)
    return np.concatenate([tlwh[..., :2], tlwh[..., :2] + tlwh[..., 2:]], axis=-1)


def tlwh_to_xyah(tlwh: np.ndarray) -> np.ndarray:
    """(..., 4) tlwh -> (..., 4) xyah."""
    tlwh = np.asarray(tlwh, dtype=np.float64)
    centre = tlwh[..., :2] + 0.5 * tlwh[..., 2:]
    return np.concatenate([centre, tlwh[..., 2:3] / tlwh[..., 3:4], tlwh[..., 3:4]], axis=-1)


def xyah_to_tlwh(xyah: np.ndarray) -> np.ndarray:
    """(..., 4) xyah -> (..., 4) tlwh."""
    xyah = np.asarray(xyah, dtype=np.float64)
    height = xyah[..., 3:4]
    width = xyah[..., 2:3] * height
    size = np.concatenate([width, height], axis=-1)
    return np.concatenate([xyah[..., :2] - 0.5 * size, size], axis=-1)


def iou(tlwh: np.ndarray, candidates_tlwh: np.ndarray) -> np.ndarray:
    """Intersection over union of one box (4,) with each of (M, 4) candidates -> (M,)."""
    box = tlwh_to_tlbr(tlwh)
    candidates = tlwh_to_tlbr(np.asarray(candidates_tlwh, dtype=np.float64).reshape(-1, 4))
    top_left = np.maximum(box[:2], candidates[:, :2])
    bottom_right = np.minimum(box[2:], candidates[:, 2:])
    intersection = np.prod(np.clip(bottom_right - top_left, 0.0, None), axis=1)
    area_box = np.prod(box[2:] - box[:2])
    area_candidates = np.prod(candidates[:, 2:] - candidates[:, :2], axis=1)
    union = area_box + area_candidates - intersection
    return np.where(union > 0.0, intersection / np.maximum(union, 1e-12), 0.0)
