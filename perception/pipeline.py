"""One RGB-D frame -> tracked humans in the navigation frame: detect, describe, track, fuse depth.

:class:`PerceptionPipeline` chains :class:`PersonDetector`, an appearance model, the
:class:`Tracker` and :class:`DepthFusion`. The humans of a frame are the *confirmed* tracks
matched in it; each gets the position of its matched box. A matched track whose box has no
valid depth stays tracked but has no position, so it is not published, and is counted in
:attr:`PipelineStats.without_depth`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from crowdnav_dsrnn.control import stamps
from crowdnav_dsrnn.frames import wrap_angle
from perception.appearance import Embedder, make_embedder
from perception.camera import CameraIntrinsics, PlanarPose
from perception.config import PerceptionConfig
from perception.depth_fusion import DepthFusion
from perception.detection import Detection
from perception.detector import Detections, PersonDetector
from perception.tracker import Tracker


@dataclass
class TrackedHuman:
    """A confirmed track matched in the current frame."""

    track_id: int
    tlwh: np.ndarray
    """(4,) the matched detection's box (px)."""
    confidence: float
    depth: float
    """Measured depth (m) along the optical axis; NaN when the box had no valid depth."""
    position: np.ndarray | None
    """(2,) navigation-frame position (m); None without depth."""


@dataclass
class FrameResult:
    """What one frame produced."""

    stamp: float
    detections: Detections
    humans: list[TrackedHuman]
    """Confirmed tracks matched in this frame, with or without a position."""
    deleted_ids: list[int]
    """Confirmed tracks that ended in this frame."""
    depth_pixels: int = -1
    """Pixels of the depth image with a measurement (finite and positive); 0 = a dead depth stream."""
    seconds: dict[str, float] = field(default_factory=dict)
    """Wall time of each stage: detect, embed, track, fuse."""

    @property
    def has_depth(self) -> bool:
        """The depth image has at least one measurement. Without any, no human can be located, so
        the frame says nothing about who is there (it must not be published as "nobody")."""
        return self.depth_pixels != 0

    @property
    def located(self) -> list[TrackedHuman]:
        """The humans with a position (the ones to publish)."""
        return [h for h in self.humans if h.position is not None]


@dataclass
class PipelineStats:
    """Counts since the pipeline was built."""

    frames: int = 0
    detections: int = 0
    published: int = 0
    """Human positions produced (one per located human per frame)."""
    without_depth: int = 0
    """Matched confirmed tracks not published because their box had no valid depth."""
    without_depth_frames: int = 0
    """Frames whose depth image had no measurement at all (all zero, NaN, inf or negative)."""
    clock_jumps: int = 0
    """Frames whose stamp jumped back (:meth:`PerceptionPipeline.admit`): the tracker restarted."""


class PerceptionPipeline:
    """Detect + describe + track + fuse (see the module docstring)."""

    def __init__(self, detector: PersonDetector, embedder: Embedder | None, tracker: Tracker, fusion: DepthFusion,
                 compensate_rotation: bool = False):
        self.detector = detector
        self.compensate_rotation = compensate_rotation
        """Move the tracks' boxes by the robot's yaw change between frames
        (:meth:`Tracker.compensate_rotation`; the poses come with the frames)."""
        self._yaw: float | None = None
        self.embedder = embedder
        self.tracker = tracker
        self.fusion = fusion
        self.stats = PipelineStats()
        self._order = stamps.StampOrder()

    @classmethod
    def from_config(cls, config: PerceptionConfig) -> PerceptionPipeline:
        """A pipeline with every piece configured from ``config`` (loads the network)."""
        if config.num_threads > 0:
            cv2.setNumThreads(config.num_threads)
        embedder = make_embedder(config.appearance)
        return cls(PersonDetector(config.detector_config()), embedder,
                   Tracker(config.tracker_config(), use_appearance=embedder is not None),
                   DepthFusion(config.fusion_config(), config.mount()), config.compensate_rotation)

    def configure(self, config: PerceptionConfig) -> None:
        """Apply the settings that need no rebuild (thresholds, lifecycle, fusion, mount)."""
        self.detector.set_thresholds(config.confidence_threshold, config.nms_threshold, config.containment_threshold)
        self.tracker.set_config(config.tracker_config())
        self.fusion = DepthFusion(config.fusion_config(), config.mount())
        self.compensate_rotation = config.compensate_rotation

    def admit(self, stamp: float) -> str:
        """The verdict of :mod:`crowdnav_dsrnn.control.stamps` on the stamp (s) of the next frame:
        "stale" or "repeat" (a frame not newer than the previous one: skip it), "new", or "jump" (a
        clock jump back: the tracker restarts, so the frame can be processed)."""
        verdict = self._order.check(stamp)
        if verdict == stamps.JUMP:
            self.tracker.reset()
            self._yaw = None
            self.stats.clock_jumps += 1
        return verdict

    def process(self, image_rgb: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics, stamp: float,
                robot_pose: PlanarPose) -> FrameResult:
        """Run one frame.

        Parameters
        ----------
        image_rgb : (H, W, 3) uint8 RGB.
        depth_m : (H, W) float32 depth (m, NaN = none) aligned with the colour image.
        intrinsics : of both images.
        stamp : the frame's time (s); frames must come in stamp order (see :meth:`admit`).
        robot_pose : the robot base's pose at ``stamp``.
        """
        if image_rgb.shape[:2] != depth_m.shape or depth_m.shape != (intrinsics.height, intrinsics.width):
            raise ValueError(f"colour {image_rgb.shape[1]}x{image_rgb.shape[0]}, depth {depth_m.shape[1]}x"
                             f"{depth_m.shape[0]} and camera_info {intrinsics.width}x{intrinsics.height} differ")
        seconds = {}
        t0 = time.perf_counter()
        detections = self.detector.detect(image_rgb)
        t1 = time.perf_counter()
        features = (self.embedder(image_rgb, detections.tlwh, detections.feature_map)
                    if self.embedder is not None and len(detections) else [None] * len(detections))
        boxes = [Detection(box, float(score), feature)
                 for box, score, feature in zip(detections.tlwh, detections.confidence, features)]
        t2 = time.perf_counter()
        if self.compensate_rotation and self._yaw is not None:
            self.tracker.compensate_rotation(float(wrap_angle(robot_pose.yaw - self._yaw)), intrinsics.fx,
                                             intrinsics.cx, intrinsics.cy)
        self._yaw = robot_pose.yaw
        self.tracker.predict(stamp)
        self.tracker.update(boxes)
        t3 = time.perf_counter()
        tracks = [t for t in self.tracker.tracks if t.is_confirmed and t.misses == 0]
        positions, depths = self.fusion.locate(np.array([t.detection_tlwh for t in tracks]).reshape(-1, 4),
                                               depth_m, intrinsics, robot_pose)
        humans = []
        for track, position, depth in zip(tracks, positions, depths):
            located = bool(np.all(np.isfinite(position)))
            track.position = position if located else None
            humans.append(TrackedHuman(track.track_id, track.detection_tlwh.copy(), track.confidence, float(depth),
                                       position.copy() if located else None))
        t4 = time.perf_counter()
        seconds.update(detect=t1 - t0, embed=t2 - t1, track=t3 - t2, fuse=t4 - t3)
        result = FrameResult(stamp, detections, humans, list(self.tracker.deleted_ids),
                             int(np.count_nonzero(np.isfinite(depth_m) & (depth_m > 0.0))), seconds)
        self.stats.frames += 1
        self.stats.without_depth_frames += not result.has_depth
        self.stats.detections += len(detections)
        self.stats.published += len(result.located)
        self.stats.without_depth += len(humans) - len(result.located)
        return result
