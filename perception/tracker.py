"""Multi-person tracker: SORT's Kalman tracks with Deep SORT's appearance cascade.

Per frame, :meth:`Tracker.predict` advances every track to the frame's stamp, then
:meth:`Tracker.update` assigns the detections:

1. with an appearance model, confirmed tracks are matched in a cascade (most recently seen
   first) on the cosine distance of appearance descriptors (at most ``max_appearance_distance``),
   pairs outside the 95 % motion gate excluded;
2. the remaining tentative tracks, and confirmed tracks matched in the previous frame, are
   matched on box overlap (1 - IoU at most ``max_iou_distance``), motion-gated as well.
   Without an appearance model this is the only step and covers all tracks (SORT).

Unmatched tracks are marked missed (see :mod:`perception.track` for the lifecycle), and every
unmatched detection starts a tentative track with the next id of this tracker's counter.

A camera on a turning robot moves every person across the image, by about ``fx * dyaw`` pixels
for a yaw change ``dyaw`` between frames (52 px at yaw rate 0.45 rad/s and 4 frames/s on the
D435), which breaks the overlap and the motion gate of a tracker that predicts in the image.
:meth:`Tracker.compensate_rotation` moves every track's predicted box by the rotation, known from
the robot's odometry (camera motion compensation; BoT-SORT estimates it by image registration,
Deep SORT and the reference's pipeline have none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from perception.appearance import appearance_cost
from perception.detection import Detection
from perception.kalman_filter import BoxMotionModel, MotionModelConfig
from perception.matching import gate_cost_matrix, iou_cost, matching_cascade, min_cost_matching
from perception.track import Track


@dataclass(frozen=True)
class TrackerConfig:
    """Track lifecycle and matching thresholds."""

    n_init: int = 3
    """Matched frames in a row before a track is confirmed."""
    max_age: float = 2.0
    """Seconds a confirmed track survives without a match."""
    max_iou_distance: float = 0.7
    """Largest 1 - IoU of an overlap match."""
    max_appearance_distance: float = 0.25
    """Largest cosine distance of an appearance match."""
    gallery_size: int = 50
    """Appearance descriptors kept per track."""
    motion: MotionModelConfig = field(default_factory=MotionModelConfig)
    """Kalman filter noise levels."""

    def __post_init__(self) -> None:
        if self.n_init < 1:
            raise ValueError(f"n_init must be >= 1, got {self.n_init}")
        if not (math.isfinite(self.max_age) and self.max_age >= 0.0):
            raise ValueError(f"max_age must be >= 0 s, got {self.max_age}")
        for name in ("max_iou_distance", "max_appearance_distance"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.gallery_size < 1:
            raise ValueError(f"gallery_size must be >= 1, got {self.gallery_size}")


class Tracker:
    """Tracks people across frames (see the module docstring).

    Parameters
    ----------
    config : thresholds and lifecycle.
    use_appearance : match on appearance descriptors (detections must carry ``feature``).

    Attributes
    ----------
    tracks : live tracks (tentative and confirmed), oldest first.
    deleted_ids : ids of the confirmed tracks deleted by the latest update.
    """

    def __init__(self, config: TrackerConfig = TrackerConfig(), use_appearance: bool = True):
        self.config = config
        self.use_appearance = use_appearance
        self.model = BoxMotionModel(config.motion)
        self.tracks: list[Track] = []
        self.deleted_ids: list[int] = []
        self._next_id = 1
        self._stamp: float | None = None

    def set_config(self, config: TrackerConfig) -> None:
        """New thresholds; live tracks keep their state and take the new lifecycle limits."""
        self.config = config
        self.model = BoxMotionModel(config.motion)
        for track in self.tracks:
            track.n_init, track.max_age = config.n_init, config.max_age

    def reset(self) -> None:
        """Drop every track (after a clock jump: no motion can be predicted across it). Ids go on
        counting, so a new track never reuses the id of one before the reset."""
        self.tracks = []
        self.deleted_ids = []
        self._stamp = None

    def predict(self, stamp: float) -> None:
        """Advance every track to ``stamp`` (s).

        Raises
        ------
        ValueError
            When ``stamp`` is older than the previous frame's.
        """
        dt = 0.0 if self._stamp is None else stamp - self._stamp
        if dt < 0.0:
            raise ValueError(f"frame stamp {stamp:.6f} s is older than the previous one ({self._stamp:.6f} s)")
        self._stamp = stamp
        for track in self.tracks:
            track.predict(self.model, dt)

    def compensate_rotation(self, dyaw: float, fx: float, cx: float, cy: float) -> None:
        """Move every track's box for a camera yaw change of ``dyaw`` (rad, counter-clockwise seen
        from above, i.e. the robot turning left) since the previous frame.

        A pinhole camera turned about its vertical axis sees a point at horizontal angle ``a``
        from the optical axis (``u = cx + fx tan a``, right positive) at ``a + dyaw``, and at a
        depth along the axis scaled by ``cos(a + dyaw) / cos(a)``: the box's centre moves there, and
        its size and vertical offset from ``cy`` scale with ``cos(a) / cos(a + dyaw)`` (the aspect
        ratio stays; a body of fixed angular width would widen by another ``cos`` factor, under
        15 % inside the D435's view, well within the overlap gate). Velocities and covariances stay (the rotation is known, not
        measured). A camera pitched by a few degrees turns about an axis slightly off its own
        vertical; ignoring that is second order in the pitch. Boxes turned past 85 deg off the axis
        stay there, beside the image, unmatched until they expire.
        """
        if dyaw == 0.0 or not self.tracks:
            return
        limit = math.radians(85.0)
        for track in self.tracks:
            x = track.kf.x
            angle = math.atan((float(x[0, 0]) - cx) / fx)
            turned = min(max(angle + dyaw, -limit), limit)
            scale = min(max(math.cos(angle) / math.cos(turned), 0.5), 2.0)
            x[0, 0] = cx + fx * math.tan(turned)
            x[1, 0] = cy + (float(x[1, 0]) - cy) * scale
            x[3, 0] *= scale

    def update(self, detections: list[Detection]) -> None:
        """Assign ``detections`` of the frame given to the last :meth:`predict`; manage the lifecycle."""
        if self._stamp is None:
            raise RuntimeError("call predict(stamp) before update()")
        stamp = self._stamp
        matches, unmatched_tracks, unmatched_detections = self._match(detections)
        for k, d in matches:
            self.tracks[k].update(self.model, detections[d], stamp)
        for k in unmatched_tracks:
            self.tracks[k].mark_missed(stamp)
        for d in unmatched_detections:
            self._initiate(detections[d], stamp)
        self.deleted_ids = [t.track_id for t in self.tracks if t.is_deleted and t.hits >= t.n_init]
        self.tracks = [t for t in self.tracks if not t.is_deleted]

    def _initiate(self, detection: Detection, stamp: float) -> None:
        c = self.config
        kf = self.model.initiate(detection.to_xyah())
        self.tracks.append(Track(self._next_id, detection, kf, stamp, c.n_init, c.max_age, c.gallery_size))
        self._next_id += 1

    def _gated_iou(self, tracks, detections, track_indices, detection_indices):
        cost = iou_cost(tracks, detections, track_indices, detection_indices)
        return gate_cost_matrix(self.model, cost, tracks, detections, track_indices, detection_indices)

    def _gated_appearance(self, tracks, detections, track_indices, detection_indices):
        cost = appearance_cost(tracks, detections, track_indices, detection_indices)
        return gate_cost_matrix(self.model, cost, tracks, detections, track_indices, detection_indices)

    def _match(self, detections: list[Detection]):
        c = self.config
        if not self.use_appearance:
            return min_cost_matching(self._gated_iou, c.max_iou_distance, self.tracks, detections)
        confirmed = [k for k, t in enumerate(self.tracks) if t.is_confirmed]
        unconfirmed = [k for k, t in enumerate(self.tracks) if not t.is_confirmed]
        depth = max((self.tracks[k].misses for k in confirmed), default=0)
        matches_a, unmatched_a, unmatched_detections = matching_cascade(
            self._gated_appearance, c.max_appearance_distance, depth, self.tracks, detections, confirmed)
        # Overlap is only trusted for tracks whose prediction is one frame old.
        iou_tracks = unconfirmed + [k for k in unmatched_a if self.tracks[k].misses == 1]
        matches_b, unmatched_b, unmatched_detections = min_cost_matching(
            self._gated_iou, c.max_iou_distance, self.tracks, detections, iou_tracks, unmatched_detections)
        unmatched_tracks = sorted(set(unmatched_a) - {k for k, _ in matches_b} | set(unmatched_b))
        return matches_a + matches_b, unmatched_tracks, unmatched_detections
