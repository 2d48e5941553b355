"""One tracked person: its Kalman filter, appearance gallery and lifecycle.

Lifecycle (an explicit state machine):

- a new track is **tentative**; ``n_init`` consecutive matched frames make it **confirmed**;
  a tentative track that misses a frame is **deleted** (most false detections do not repeat);
- a confirmed track that has not been matched for more than ``max_age`` seconds is
  **deleted**; until then it is predicted forward and can be matched again (an occluded person).
"""

from __future__ import annotations

from collections import deque
from enum import Enum

import numpy as np
from filterpy.kalman import KalmanFilter

from perception.detection import Detection, xyah_to_tlwh
from perception.kalman_filter import BoxMotionModel


class TrackState(Enum):
    TENTATIVE = 1
    CONFIRMED = 2
    DELETED = 3


class Track:
    """A person track (see the module docstring).

    Parameters
    ----------
    track_id : unique id, never reused.
    detection : the detection that starts it.
    kf : its filter, from :meth:`BoxMotionModel.initiate`.
    stamp : time (s) of that detection.
    n_init : matched frames in a row needed to confirm it.
    max_age : seconds without a match after which a confirmed track is deleted.
    gallery_size : appearance features kept (the newest).

    Attributes
    ----------
    hits : matched frames in total.
    misses : frames since the last match (0 = matched in the latest frame).
    last_update : stamp (s) of the last match.
    detection_tlwh : (4,) the last matched detection's box (px).
    gallery : the newest appearance features, oldest first.
    position : (2,) navigation-frame position (m) at the last match, or None when that match had
        no valid depth.
    """

    def __init__(self, track_id: int, detection: Detection, kf: KalmanFilter, stamp: float, n_init: int,
                 max_age: float, gallery_size: int):
        self.track_id = track_id
        self.kf = kf
        self.n_init = n_init
        self.max_age = max_age
        self.hits = 1
        self.misses = 0
        self.last_update = stamp
        self.detection_tlwh = detection.tlwh.copy()
        self.confidence = detection.confidence
        self.gallery: deque[np.ndarray] = deque(maxlen=gallery_size)
        if detection.feature is not None:
            self.gallery.append(detection.feature)
        self.position: np.ndarray | None = None
        self.state = TrackState.CONFIRMED if n_init <= 1 else TrackState.TENTATIVE

    @property
    def is_tentative(self) -> bool:
        return self.state is TrackState.TENTATIVE

    @property
    def is_confirmed(self) -> bool:
        return self.state is TrackState.CONFIRMED

    @property
    def is_deleted(self) -> bool:
        return self.state is TrackState.DELETED

    def to_xyah(self) -> np.ndarray:
        """(4,) the filter's current box."""
        return self.kf.x[:4, 0].copy()

    def to_tlwh(self) -> np.ndarray:
        """(4,) the filter's current box."""
        return xyah_to_tlwh(self.to_xyah())

    def predict(self, model: BoxMotionModel, dt: float) -> None:
        """Advance the filter by ``dt`` seconds; counts a frame (a match resets the count)."""
        model.predict(self.kf, dt)
        self.misses += 1

    def update(self, model: BoxMotionModel, detection: Detection, stamp: float) -> None:
        """Correct with a matched detection."""
        model.update(self.kf, detection.to_xyah())
        self.detection_tlwh = detection.tlwh.copy()
        self.confidence = detection.confidence
        if detection.feature is not None:
            self.gallery.append(detection.feature)
        self.hits += 1
        self.misses = 0
        self.last_update = stamp
        if self.is_tentative and self.hits >= self.n_init:
            self.state = TrackState.CONFIRMED

    def mark_missed(self, stamp: float) -> None:
        """No detection matched at ``stamp``."""
        if self.is_tentative or stamp - self.last_update > self.max_age:
            self.state = TrackState.DELETED
