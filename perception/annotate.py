"""The debugging image: detections and tracked humans drawn on the colour image."""

from __future__ import annotations

import cv2
import numpy as np

from perception.pipeline import FrameResult

_DETECTION = (160, 160, 160)


def track_colour(track_id: int) -> tuple[int, int, int]:
    """A bright RGB colour fixed per id (golden-ratio hues: neighbouring ids differ)."""
    hue = int((track_id * 0.618033988749895 % 1.0) * 180)
    hsv = np.array([[[hue, 220, 255]]], np.uint8)
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def annotate(image_rgb: np.ndarray, result: FrameResult) -> np.ndarray:
    """A copy of the (H, W, 3) RGB image with every detection (grey) and every tracked human
    (its id's colour, labelled with the id and the depth, or "no depth")."""
    out = np.ascontiguousarray(image_rgb).copy()
    for x, y, w, h in result.detections.tlwh.astype(int):
        cv2.rectangle(out, (x, y), (x + w, y + h), _DETECTION, 1)
    for human in result.humans:
        x, y, w, h = human.tlwh.astype(int)
        colour = track_colour(human.track_id)
        cv2.rectangle(out, (x, y), (x + w, y + h), colour, 2)
        label = f"{human.track_id}: " + (f"{human.depth:.2f} m" if human.position is not None else "no depth")
        cv2.putText(out, label, (x + 2, max(12, y - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    return out
