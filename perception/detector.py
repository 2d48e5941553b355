"""Person detector: a YOLO network run with OpenCV DNN.

Two loaders:

- **Darknet** ``.cfg`` + ``.weights`` (YOLOv3, yolov3-tiny, any cfg of supported layers). The
  weights file size is checked against the cfg first (:func:`perception.darknet.check_weights`):
  OpenCV would silently accept a truncated file. OpenCV 5 removed this importer.
- **ONNX** ``.onnx`` (loads on OpenCV 4 and 5). The single output holds one row per candidate
  box, ``(cx, cy, w, h, [objectness,] class scores...)`` in network-input pixels, as YOLOv5
  (with objectness) and YOLOv8 (without; transposed: the longer output axis is taken as the
  candidates) export.

The image is resized to the network input without letterboxing, so boxes scale back to image
pixels by the two axis ratios. Only the person class is kept: its score (objectness x class
probability) must reach ``confidence_threshold``; overlapping boxes are then suppressed (NMS),
and so are boxes nested inside a larger one (see ``containment_threshold``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import cv2
import numpy as np

from perception import darknet


@dataclass(frozen=True)
class DetectorConfig:
    """What network to load and how to filter its boxes."""

    model: str
    """Path of a Darknet ``.cfg`` or an ``.onnx`` file."""
    weights: str = ""
    """Path of the Darknet ``.weights`` file (unused for ONNX)."""
    person_class: int = 0
    """Index of the person class (0 in COCO)."""
    confidence_threshold: float = 0.25
    """Minimum person score (objectness x class probability)."""
    nms_threshold: float = 0.45
    """Boxes overlapping a higher-scoring one by more than this IoU are dropped."""
    containment_threshold: float = 0.8
    """A box with more than this fraction of its area inside a larger box is dropped unless it
    scores more than twice that box (YOLO's nested duplicates of one person, which NMS keeps);
    1 disables it."""
    input_width: int = 416
    """Network input width (px); a multiple of 32 for YOLO."""
    input_height: int = 416
    """Network input height (px); a multiple of 32 for YOLO."""
    onnx_objectness: bool = True
    """ONNX rows carry an objectness column before the class scores (YOLOv5); False: YOLOv8."""
    feature_layer: str = ""
    """Name of an OpenCV layer whose output map is also returned (for the CNN appearance model);
    empty: none."""

    def __post_init__(self) -> None:
        if not self.model:
            raise ValueError("model must name a .cfg or .onnx file")
        thresholds = (self.confidence_threshold, self.nms_threshold, self.containment_threshold)
        if not all(0.0 <= t <= 1.0 for t in thresholds):
            raise ValueError(f"thresholds must lie in [0, 1], got confidence, nms, containment {thresholds}")
        if self.input_width < 32 or self.input_height < 32 or self.input_width % 32 or self.input_height % 32:
            raise ValueError(f"input size must be a multiple of 32 (>= 32), got {self.input_width}x{self.input_height}")
        if self.person_class < 0:
            raise ValueError(f"person_class must be >= 0, got {self.person_class}")


@dataclass
class Detections:
    """The person boxes found in one image."""

    tlwh: np.ndarray
    """(N, 4) float boxes in image pixels, clipped to the image."""
    confidence: np.ndarray
    """(N,) person scores, descending."""
    feature_map: np.ndarray | None = None
    """(C, Hf, Wf) float32 output of ``feature_layer`` (covering the whole image), or None."""

    def __len__(self) -> int:
        return len(self.confidence)


def _load(config: DetectorConfig) -> cv2.dnn.Net:
    model = config.model
    if not os.path.isfile(model):
        raise FileNotFoundError(f"detector model not found: {model}")
    extension = os.path.splitext(model)[1].lower()
    try:
        if extension == ".onnx":
            return cv2.dnn.readNetFromONNX(model)
        if extension == ".cfg":
            darknet.check_weights(model, config.weights)
            return cv2.dnn.readNetFromDarknet(model, config.weights)
    except cv2.error as exc:
        raise ValueError(f"OpenCV could not load {model}: {exc.msg if hasattr(exc, 'msg') else exc}") from exc
    raise ValueError(f"unknown model format {model!r}: expected a Darknet .cfg (+ .weights) or an .onnx file")


class PersonDetector:
    """A YOLO person detector (see the module docstring).

    Raises (on construction)
    ------------------------
    FileNotFoundError
        When the model or weights file is missing.
    ValueError
        When a file is corrupt: an invalid cfg, a weights file of the wrong size, a file OpenCV
        cannot parse, or an unknown ``feature_layer``.
    """

    def __init__(self, config: DetectorConfig):
        self.config = config
        self._darknet = config.model.lower().endswith(".cfg")
        self._net = _load(config)
        self._net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
        self._net.setPreferableTarget(cv2.dnn.DNN_TARGET_CPU)
        self._outputs = list(self._net.getUnconnectedOutLayersNames())
        if config.feature_layer:
            if config.feature_layer not in self._net.getLayerNames():
                raise ValueError(f"feature_layer {config.feature_layer!r} is not a layer of {config.model}")
            self._outputs.append(config.feature_layer)

    def set_thresholds(self, confidence_threshold: float, nms_threshold: float, containment_threshold: float) -> None:
        """Change the filtering thresholds (the network stays loaded)."""
        self.config = replace(self.config, confidence_threshold=confidence_threshold, nms_threshold=nms_threshold,
                              containment_threshold=containment_threshold)

    def detect(self, image_rgb: np.ndarray) -> Detections:
        """Person boxes in an (H, W, 3) uint8 RGB image."""
        if image_rgb.ndim != 3 or image_rgb.shape[2] != 3:
            raise ValueError(f"expected an (H, W, 3) RGB image, got shape {image_rgb.shape}")
        config = self.config
        height, width = image_rgb.shape[:2]
        blob = cv2.dnn.blobFromImage(image_rgb, 1.0 / 255.0, (config.input_width, config.input_height),
                                     swapRB=False, crop=False)
        self._net.setInput(blob)
        outputs = self._net.forward(self._outputs)
        feature_map = None
        if config.feature_layer:
            feature_map = np.asarray(outputs[-1][0], dtype=np.float32)
            outputs = outputs[:-1]
        boxes, scores = self._person_rows(outputs, width, height)
        # Non-finite or empty boxes come from broken weights; they must not reach the tracker.
        keep = ((scores >= config.confidence_threshold) & np.all(np.isfinite(boxes), axis=1)
                & np.all(boxes[:, 2:] > 0.0, axis=1))
        boxes, scores = boxes[keep], scores[keep]
        if len(scores):
            kept = cv2.dnn.NMSBoxes(boxes.tolist(), scores.tolist(), config.confidence_threshold,
                                    config.nms_threshold)
            kept = np.asarray(kept, dtype=np.int64).reshape(-1)
            kept = kept[np.argsort(-scores[kept], kind="stable")]
            boxes, scores = boxes[kept], scores[kept]
            keep = _not_contained(boxes, scores, config.containment_threshold)
            boxes, scores = boxes[keep], scores[keep]
        return Detections(_clip(boxes, width, height), scores.astype(np.float64), feature_map)

    def _person_rows(self, outputs, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """(M, 4) tlwh boxes in image pixels and (M,) person scores of every candidate."""
        config = self.config
        if self._darknet:
            # OpenCV's YOLO layer gives (cx, cy, w, h) as fractions of the input, then
            # objectness, then objectness x class probability.
            rows = np.concatenate([o.reshape(-1, o.shape[-1]) for o in outputs], axis=0)
            first_class, scale = 5, np.array([width, height, width, height], dtype=np.float64)
        else:
            rows = np.asarray(outputs[0])
            rows = rows.reshape(rows.shape[-2], rows.shape[-1]) if rows.ndim > 2 else rows
            if rows.shape[0] < rows.shape[1]:
                rows = rows.T
            first_class = 5 if config.onnx_objectness else 4
            scale = np.array([width / config.input_width, height / config.input_height] * 2, dtype=np.float64)
        if rows.shape[1] <= first_class + config.person_class:
            raise ValueError(f"network output rows have {rows.shape[1]} columns: no class {config.person_class}")
        scores = rows[:, first_class + config.person_class].astype(np.float64)
        if not self._darknet and config.onnx_objectness:
            scores = scores * rows[:, 4]
        cxcywh = rows[:, :4].astype(np.float64) * scale
        tlwh = np.concatenate([cxcywh[:, :2] - 0.5 * cxcywh[:, 2:], cxcywh[:, 2:]], axis=1)
        return tlwh, scores


def _not_contained(tlwh: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """(N,) bool: False for the inner box of each nested pair.

    A box more than ``threshold`` of whose area lies inside another box is the inner one, and
    is dropped unless it scores more than twice the outer box (a confident person standing in
    front of a doubtful large box).
    """
    keep = np.ones(len(tlwh), bool)
    if threshold >= 1.0 or len(tlwh) < 2:
        return keep
    tlbr = np.concatenate([tlwh[:, :2], tlwh[:, :2] + tlwh[:, 2:]], axis=1)
    area = np.maximum(tlwh[:, 2] * tlwh[:, 3], 1e-9)
    size = np.clip(np.minimum(tlbr[:, None, 2:], tlbr[None, :, 2:]) - np.maximum(tlbr[:, None, :2], tlbr[None, :, :2]),
                   0.0, None)
    inside = size[..., 0] * size[..., 1] / area[:, None] > threshold  # [i, j]: box i lies inside box j
    np.fill_diagonal(inside, False)
    inside &= area[:, None] < area[None, :]
    inside &= scores[:, None] <= 2.0 * scores[None, :]
    return ~inside.any(axis=1)


def _clip(tlwh: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 4) boxes clipped to the image [0, width] x [0, height]."""
    tlbr = np.concatenate([tlwh[:, :2], tlwh[:, :2] + tlwh[:, 2:]], axis=1)
    tlbr[:, [0, 2]] = np.clip(tlbr[:, [0, 2]], 0.0, width)
    tlbr[:, [1, 3]] = np.clip(tlbr[:, [1, 3]], 0.0, height)
    return np.concatenate([tlbr[:, :2], tlbr[:, 2:] - tlbr[:, :2]], axis=1).reshape(-1, 4)
