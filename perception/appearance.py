"""Appearance descriptors of person boxes and the nearest-neighbour cosine metric of Deep SORT.

Two descriptors, both L2-normalised, chosen by name with :func:`make_embedder`:

- ``"hsv"`` (:class:`HsvHistogramEmbedder`): colour histograms of three horizontal stripes of
  the box (head and shoulders, torso, legs): hue x saturation bins for coloured pixels plus
  brightness bins for grey ones, square-rooted (Hellinger) so that one dominant colour does not
  swamp the rest. Needs no model.
- ``"cnn"`` (:class:`CnnFeatureEmbedder`): the detector's own convolutional features (real
  YOLO weights, no extra network), averaged over the box's cells of one feature map.

A track's distance to a detection is the smallest cosine distance between the detection's
descriptor and the track's gallery of recent descriptors.
"""

from __future__ import annotations

from typing import Protocol, Sequence

import cv2
import numpy as np

from perception.detection import Detection
from perception.track import Track

APPEARANCE_MODELS = ("hsv", "cnn", "none")


class Embedder(Protocol):
    def __call__(self, image_rgb: np.ndarray, boxes_tlwh: np.ndarray,
                 feature_map: np.ndarray | None = None) -> np.ndarray:
        """(N, D) float32 L2-normalised descriptors of (N, 4) boxes in an (H, W, 3) RGB image."""


def _normalise(features: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(features, axis=1, keepdims=True)
    return (features / np.maximum(norms, 1e-12)).astype(np.float32)


def _box_slices(tlwh: np.ndarray, width: int, height: int, shrink_x: float) -> tuple[slice, slice] | None:
    x, y, w, h = (float(v) for v in tlwh)
    x0, x1 = int(round(x + shrink_x * w)), int(round(x + (1.0 - shrink_x) * w))
    y0, y1 = int(round(y)), int(round(y + h))
    x0, x1, y0, y1 = max(0, x0), min(width, x1), max(0, y0), min(height, y1)
    if x1 - x0 < 2 or y1 - y0 < 3:
        return None
    return slice(y0, y1), slice(x0, x1)


class HsvHistogramEmbedder:
    """Stripe-wise HSV colour histograms (see the module docstring).

    Parameters
    ----------
    hue_bins, saturation_bins : bins of the hue x saturation histogram of coloured pixels.
    value_bins : brightness bins of the pixels with saturation below ``min_saturation``
        (or brightness below ``min_value``), whose hue means nothing.
    stripes : horizontal stripes of the box, each with its own histogram.
    shrink_x : fraction of the box width cut off each side (background beside the body).
    """

    def __init__(self, hue_bins: int = 8, saturation_bins: int = 3, value_bins: int = 4, stripes: int = 3,
                 shrink_x: float = 0.15, min_saturation: int = 40, min_value: int = 40):
        self.hue_bins, self.saturation_bins, self.value_bins = hue_bins, saturation_bins, value_bins
        self.stripes, self.shrink_x = stripes, shrink_x
        self.min_saturation, self.min_value = min_saturation, min_value
        self._bins = hue_bins * saturation_bins + value_bins
        self.dim = stripes * self._bins

    def __call__(self, image_rgb: np.ndarray, boxes_tlwh: np.ndarray,
                 feature_map: np.ndarray | None = None) -> np.ndarray:
        boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
        height, width = image_rgb.shape[:2]
        features = np.zeros((len(boxes), self.dim), np.float32)
        for i, box in enumerate(boxes):
            region = _box_slices(box, width, height, self.shrink_x)
            if region is None:
                continue
            # A fixed small size: the cost does not grow with the box, and sampling noise is alike.
            patch = cv2.resize(image_rgb[region], (16, 12 * self.stripes), interpolation=cv2.INTER_AREA)
            hsv = cv2.cvtColor(patch, cv2.COLOR_RGB2HSV).reshape(self.stripes, -1, 3).astype(np.int32)
            h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
            coloured = (s >= self.min_saturation) & (v >= self.min_value)
            colour_bin = (h * self.hue_bins // 180) * self.saturation_bins + (s * self.saturation_bins // 256)
            grey_bin = self.hue_bins * self.saturation_bins + v * self.value_bins // 256
            bins = np.where(coloured, colour_bin, grey_bin) + self._bins * np.arange(self.stripes)[:, None]
            counts = np.bincount(bins.reshape(-1), minlength=self.dim).astype(np.float32)
            features[i] = np.sqrt(counts / h.shape[1])
        return _normalise(features)


class CnnFeatureEmbedder:
    """Mean of one detector feature map over each box (see the module docstring).

    The map covers the whole image (the detector resizes without letterboxing); the central
    ``central_fraction`` of the box, at least one cell, is averaged.
    """

    def __init__(self, central_fraction: float = 0.6):
        self.central_fraction = central_fraction

    def __call__(self, image_rgb: np.ndarray, boxes_tlwh: np.ndarray,
                 feature_map: np.ndarray | None = None) -> np.ndarray:
        if feature_map is None:
            raise ValueError("the cnn appearance model needs the detector's feature map (set feature_layer)")
        boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
        height, width = image_rgb.shape[:2]
        channels, rows, cols = feature_map.shape
        features = np.zeros((len(boxes), channels), np.float32)
        margin = 0.5 * (1.0 - self.central_fraction)
        for i, (x, y, w, h) in enumerate(boxes):
            c0 = int(np.floor((x + margin * w) / width * cols))
            c1 = max(c0 + 1, int(np.ceil((x + (1.0 - margin) * w) / width * cols)))
            r0 = int(np.floor((y + margin * h) / height * rows))
            r1 = max(r0 + 1, int(np.ceil((y + (1.0 - margin) * h) / height * rows)))
            c0, r0 = min(max(c0, 0), cols - 1), min(max(r0, 0), rows - 1)
            features[i] = feature_map[:, r0:min(r1, rows), c0:min(c1, cols)].mean(axis=(1, 2))
        return _normalise(features)


def make_embedder(name: str) -> Embedder | None:
    """The appearance model called ``name`` (one of :data:`APPEARANCE_MODELS`); None for ``"none"``."""
    if name == "hsv":
        return HsvHistogramEmbedder()
    if name == "cnn":
        return CnnFeatureEmbedder()
    if name == "none":
        return None
    raise ValueError(f"unknown appearance model {name!r}; expected one of {APPEARANCE_MODELS}")


def nearest_neighbor_distance(gallery: Sequence[np.ndarray], features: np.ndarray) -> np.ndarray:
    """Smallest cosine distance (M,) from any gallery descriptor to each of (M, D) descriptors.

    An empty gallery is at distance 1 from everything (orthogonal).
    """
    features = np.asarray(features, dtype=np.float32).reshape(len(features), -1)
    if len(gallery) == 0:
        return np.ones(len(features))
    similarity = np.asarray(gallery, dtype=np.float32) @ features.T
    return np.clip(1.0 - similarity.max(axis=0), 0.0, 2.0).astype(np.float64)


def appearance_cost(tracks: Sequence[Track], detections: Sequence[Detection], track_indices: list[int],
                    detection_indices: list[int]) -> np.ndarray:
    """Nearest-neighbour cosine distance of each track's gallery to each detection (a cost function)."""
    features = np.array([detections[d].feature for d in detection_indices], dtype=np.float32)
    return np.array([nearest_neighbor_distance(tracks[k].gallery, features) for k in track_indices]).reshape(
        len(track_indices), len(detection_indices))
