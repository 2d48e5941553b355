"""People tracked on the ground plane, from any sensor that gives positions: the 2D lidar's
detector, the camera's depth-fused boxes, or both.

The image tracker (:mod:`perception.tracker`) follows boxes in one camera's image; a lidar sees
all around and gives positions, not boxes. :class:`PeopleTracker` follows people in the
navigation frame instead, so one set of tracks covers every sensor:

- **Motion**: a constant-velocity Kalman filter per person (filterpy), state ``(x, y, vx, vy)``
  in metres and m/s, white-noise acceleration ``acceleration_noise`` (m/s^2/sqrt(Hz)); each
  detection carries its own position noise (the lidar's few centimetres, the camera's depth
  error growing with range).
- **Association** per sensor update, in stages:

  0. a detection carrying the sensor's own track id (perception_node's camera tracks) goes to the
     track that took that id before, inside the motion gate;
  1. detections with an appearance descriptor (the camera's) are matched to confirmed tracks
     with a gallery, on the cosine distance (at most ``max_appearance_distance``), pairs outside
     the 95 % motion gate excluded: the camera keeps a person's identity through a crossing;
  2. the rest are matched on distance (at most ``gate`` metres, inside the motion gate). A
     lidar-only track and a camera detection of the same person meet here, so both sensors
     update one track, and the track takes the camera's descriptors from then on.
- **Coverage**: an update only counts as a miss for tracks inside the reporting sensor's view
  (``covered``): a person behind the robot is not lost because the camera, looking forward, did
  not see them.
- **Lifecycle**: as :mod:`perception.track`: ``n_init`` matches confirm a track, a tentative
  track that is missed inside coverage is deleted, a confirmed one lives ``max_age`` seconds
  unmatched.

:meth:`PeopleTracker.people` lists the confirmed tracks matched within ``publish_age`` seconds
(what to publish): their filtered positions and velocities, and which sensors saw them. No
rclpy here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from filterpy.kalman import KalmanFilter

from perception.appearance import appearance_cost
from perception.kalman_filter import CHI2INV95
from perception.matching import GATED_COST, min_cost_matching

Coverage = Callable[[np.ndarray], np.ndarray]
"""(N, 2) navigation-frame positions -> (N,) bool: inside the sensor's view."""


@dataclass(frozen=True)
class PeopleTrackerConfig:
    """Lifecycle, gates and noise of :class:`PeopleTracker`."""

    n_init: int = 3
    """Matched updates before a track is confirmed (0.3 s of a 10 Hz lidar)."""
    max_age: float = 1.0
    """Seconds a confirmed track survives unmatched inside coverage (a lidar sees all around, so
    only occlusions hide people, and those pass in well under a second at walking speed)."""
    gate: float = 0.8
    """Largest distance (m) between a track's predicted position and a detection it takes."""
    acceleration_noise: float = 2.0
    """White-noise acceleration density (m/s^2/sqrt(Hz)): walkers turn and stop."""
    initial_velocity_std: float = 1.0
    """Std (m/s) of a new track's velocity (a walker's speed is about 1.3 m/s)."""
    max_appearance_distance: float = 0.25
    """Largest cosine distance of an appearance match (the image tracker's)."""
    gallery_size: int = 50
    """Appearance descriptors kept per track."""
    publish_age: float = 0.15
    """A confirmed track is published while its last match is at most this old (s): at least
    one period of the fastest sensor (the lidar's 0.1 s), so that every scan's people are out
    until the next one."""

    def __post_init__(self) -> None:
        if self.n_init < 1:
            raise ValueError(f"n_init must be >= 1, got {self.n_init}")
        for name in ("max_age", "publish_age"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0 s, got {value}")
        for name in ("gate", "acceleration_noise", "initial_velocity_std"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive, got {value}")
        if not 0.0 <= self.max_appearance_distance <= 1.0:
            raise ValueError(f"max_appearance_distance must lie in [0, 1], got {self.max_appearance_distance}")
        if self.gallery_size < 1:
            raise ValueError(f"gallery_size must be >= 1, got {self.gallery_size}")


@dataclass
class PersonDetection:
    """One person from one sensor, in the navigation frame."""

    position: np.ndarray
    """(2,) m."""
    confidence: float
    source: str
    """The sensor ("lidar", "camera", ...)."""
    noise: float = 0.05
    """Std (m) of the position per axis."""
    feature: np.ndarray | None = None
    """Appearance descriptor (camera detections), unit norm."""
    source_id: int | None = None
    """The sensor's own track id, when it tracks (perception_node's camera tracks): a track that
    took this id from this sensor takes its next detections first (inside the gate), so the
    camera tracker's identities, kept by appearance, carry over."""

    def __post_init__(self) -> None:
        self.position = np.asarray(self.position, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(self.position)):
            raise ValueError(f"a detection's position must be finite, got {self.position}")
        if not (math.isfinite(self.noise) and self.noise > 0.0):
            raise ValueError(f"a detection's noise must be positive, got {self.noise}")


class PersonTrack:
    """One tracked person: its filter, lifecycle and appearance gallery."""

    def __init__(self, track_id: int, detection: PersonDetection, stamp: float, config: PeopleTrackerConfig):
        self.track_id = track_id
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = np.eye(4)
        kf.H = np.eye(2, 4)
        kf.x = np.concatenate([detection.position, np.zeros(2)]).reshape(4, 1)
        kf.P = np.diag([detection.noise ** 2] * 2 + [config.initial_velocity_std ** 2] * 2)
        self.kf = kf
        self.hits = 1
        self.confirmed = config.n_init <= 1
        self.deleted = False
        self.last_update = stamp
        self.confidence = detection.confidence
        self.sources: dict[str, float] = {detection.source: stamp}
        """The stamp each sensor last saw this person."""
        self.source_ids: dict[str, int] = {}
        """Each tracking sensor's id of this person (see :attr:`PersonDetection.source_id`)."""
        if detection.source_id is not None:
            self.source_ids[detection.source] = int(detection.source_id)
        self.gallery: deque[np.ndarray] = deque(maxlen=config.gallery_size)
        if detection.feature is not None:
            self.gallery.append(detection.feature)

    @property
    def position(self) -> np.ndarray:
        return self.kf.x[:2, 0].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.kf.x[2:, 0].copy()

    def gating_distance(self, detections: Sequence[PersonDetection]) -> np.ndarray:
        """Squared Mahalanobis distances of the detections from the predicted position."""
        z = np.array([d.position for d in detections]).reshape(-1, 2)
        out = np.empty(len(z))
        for k, (point, det) in enumerate(zip(z, detections)):
            cov = self.kf.P[:2, :2] + np.eye(2) * det.noise ** 2
            diff = point - self.kf.x[:2, 0]
            out[k] = float(diff @ np.linalg.solve(cov, diff))
        return out


class PeopleTracker:
    """Tracks people on the ground plane from position detections (see the module docstring)."""

    def __init__(self, config: PeopleTrackerConfig = PeopleTrackerConfig()):
        self.config = config
        self.tracks: list[PersonTrack] = []
        self.deleted_ids: list[int] = []
        self._next_id = 1
        self._stamp: float | None = None

    @property
    def stamp(self) -> float | None:
        """The latest update's time (s), None before the first."""
        return self._stamp

    def reset(self) -> None:
        """Drop every track (a clock jump); ids go on counting."""
        self.tracks = []
        self.deleted_ids = []
        self._stamp = None

    def predict(self, stamp: float) -> None:
        """Advance every track to ``stamp`` (s); stamps must not go back."""
        dt = 0.0 if self._stamp is None else stamp - self._stamp
        if dt < 0.0:
            raise ValueError(f"stamp {stamp:.6f} s is older than the previous one ({self._stamp:.6f} s)")
        self._stamp = stamp
        if dt == 0.0:
            return
        q = self.config.acceleration_noise ** 2
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        block = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        noise = np.kron(block, np.eye(2))
        for track in self.tracks:
            track.kf.predict(F=f, Q=noise)

    def update(self, detections: Sequence[PersonDetection], stamp: float, covered: Coverage | None = None) -> None:
        """One sensor's detections at ``stamp``: predict to it, assign, manage the lifecycle.
        ``covered`` says which tracks that sensor could have seen (None: all)."""
        self.predict(stamp)
        detections = list(detections)
        matches, unmatched_tracks, unmatched = self._match(detections)
        for k, d in matches:
            self._correct(self.tracks[k], detections[d], stamp)
        if unmatched_tracks:
            positions = np.array([self.tracks[k].position for k in unmatched_tracks])
            inside = np.ones(len(unmatched_tracks), bool) if covered is None else np.asarray(covered(positions), bool)
            for k, seen in zip(unmatched_tracks, inside):
                track = self.tracks[k]
                if seen and not track.confirmed:
                    track.deleted = True
                elif stamp - track.last_update > self.config.max_age:
                    track.deleted = True
        for d in unmatched:
            self.tracks.append(PersonTrack(self._next_id, detections[d], stamp, self.config))
            self._next_id += 1
        self.deleted_ids = [t.track_id for t in self.tracks if t.deleted and t.confirmed]
        self.tracks = [t for t in self.tracks if not t.deleted]

    def people(self, stamp: float | None = None) -> list[PersonTrack]:
        """Confirmed tracks matched within ``publish_age`` of ``stamp`` (default: the latest update)."""
        now = self._stamp if stamp is None else stamp
        if now is None:
            return []
        return [t for t in self.tracks if t.confirmed and now - t.last_update <= self.config.publish_age + 1e-9]

    # -- internals ----------------------------------------------------------------------------

    def _correct(self, track: PersonTrack, detection: PersonDetection, stamp: float) -> None:
        track.kf.update(detection.position.reshape(2, 1), R=np.eye(2) * detection.noise ** 2)
        track.hits += 1
        track.last_update = stamp
        track.confidence = detection.confidence
        track.sources[detection.source] = stamp
        if detection.source_id is not None:
            track.source_ids[detection.source] = int(detection.source_id)
        if detection.feature is not None:
            track.gallery.append(detection.feature)
        if track.hits >= self.config.n_init:
            track.confirmed = True

    def _gate(self, cost: np.ndarray, tracks, detections, track_indices, detection_indices) -> np.ndarray:
        chosen = [detections[d] for d in detection_indices]
        for row, k in enumerate(track_indices):
            cost[row, tracks[k].gating_distance(chosen) > CHI2INV95[2]] = GATED_COST
        return cost

    def _distance_cost(self, tracks, detections, track_indices, detection_indices) -> np.ndarray:
        points = np.array([detections[d].position for d in detection_indices]).reshape(-1, 2)
        cost = np.array([np.linalg.norm(points - tracks[k].kf.x[:2, 0], axis=-1) for k in track_indices]).reshape(
            len(track_indices), len(detection_indices))
        return self._gate(cost, tracks, detections, track_indices, detection_indices)

    def _appearance_cost(self, tracks, detections, track_indices, detection_indices) -> np.ndarray:
        cost = appearance_cost(tracks, detections, track_indices, detection_indices)
        return self._gate(cost, tracks, detections, track_indices, detection_indices)

    def _match(self, detections: list[PersonDetection]):
        c = self.config
        # 0. A sensor's own track ids: the track that has it takes the detection, inside the gate.
        bound = []
        owner = {(src, sid): k for k, t in enumerate(self.tracks) for src, sid in t.source_ids.items()}
        for d, det in enumerate(detections):
            k = owner.get((det.source, det.source_id)) if det.source_id is not None else None
            if k is not None and all(k != kk for kk, _ in bound):
                track = self.tracks[k]
                if (track.gating_distance([det])[0] <= CHI2INV95[2]
                        and np.linalg.norm(det.position - track.kf.x[:2, 0]) <= c.gate):
                    bound.append((k, d))
        taken = {k for k, _ in bound}
        free = sorted(set(range(len(detections))) - {d for _, d in bound})
        # 1. Appearance, for described detections and confirmed tracks with a gallery.
        with_feature = [d for d in free if detections[d].feature is not None]
        described = [k for k, t in enumerate(self.tracks) if t.confirmed and t.gallery and k not in taken]
        matches_a, _, _ = min_cost_matching(self._appearance_cost, c.max_appearance_distance, self.tracks,
                                            detections, described, with_feature)
        matches_a = bound + matches_a
        taken = {k for k, _ in matches_a}
        rest_tracks = [k for k in range(len(self.tracks)) if k not in taken]
        rest_detections = sorted(set(range(len(detections))) - {d for _, d in matches_a})
        matches_b, unmatched_tracks, unmatched = min_cost_matching(self._distance_cost, c.gate, self.tracks,
                                                                   detections, rest_tracks, rest_detections)
        return matches_a + matches_b, unmatched_tracks, unmatched


__all__ = ["Coverage", "PeopleTracker", "PeopleTrackerConfig", "PersonDetection", "PersonTrack"]
