"""One 2D scan -> tracked people in the navigation frame: detect (:mod:`perception.lidar_detector`),
place by the robot's pose and the lidar's mount, track (:mod:`perception.people_tracker`).

:class:`LidarPeoplePipeline` is what ``lidar_people_node`` runs per ``LaserScan`` and what
``crowdnav perception-fit --sensor <lidar>`` measures. A camera's located people can join the
same tracker (:meth:`LidarPeoplePipeline.add_camera`), so one set of tracks covers 360 degrees
and the camera's appearance descriptors keep identities where it sees. No rclpy here.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crowdnav_dsrnn.control import stamps
from perception.camera import PlanarPose
from perception.lidar import LidarMount, Scan
from perception.lidar_detector import LegClassifier, LidarDetector
from perception.people_tracker import Coverage, PeopleTracker, PeopleTrackerConfig, PersonDetection, PersonTrack

@dataclass(frozen=True)
class LidarPeopleConfig:
    """Parameters of ``lidar_people_node`` (one ROS parameter per field)."""

    profile: str = "rplidar_a2"
    """The lidar (:data:`perception.lidar.LIDAR_PROFILES`): picks the shipped leg classifier."""
    classifier: str = ""
    """A leg classifier file (``crowdnav lidar-detector``); "" = the shipped one of ``profile``."""
    mount_xyz: tuple[float, float, float] = (0.0, 0.0, 0.25)
    """The laser frame's position (m) in the robot base frame (the static transform base -> laser;
    z is the beam plane's height)."""
    mount_yaw: float = 0.0
    """The laser frame's yaw (rad) in the base frame (an RPLIDAR mounted cable-backwards: pi)."""
    nav_frame: str = "odom"
    """Frame of the published humans and of the robot pose input."""
    odom_topic: str = "/crowdnav/odom"
    """nav_msgs/Odometry with the robot pose in nav_frame (the localization node's output)."""
    pose_tolerance: float = 0.3
    """A scan needs a robot pose within this time (s) of its stamp."""
    human_radius: float = 0.3
    """Radius (m) given to each published human (marker scale.x = diameter)."""
    n_init: int = 3
    """Matched updates before a track is published (:class:`PeopleTrackerConfig`)."""
    max_age: float = 1.0
    """Seconds a confirmed track lives unmatched."""
    gate: float = 0.8
    """Largest distance (m) from a track's prediction to a detection it takes."""
    publish_age: float = 0.15
    """A track is published while its last match is at most this old (s)."""
    position_noise: float = 0.1
    """Std (m) of a lidar person's position (:data:`LIDAR_POSITION_NOISE`)."""
    camera_humans_topic: str = ""
    """Fuse perception_node's humans from this topic (its ``crowdnav/humans`` remapped, e.g.
    ``crowdnav/camera_humans``) into the same tracks; "" = the lidar alone."""
    camera_fov_deg: float = 69.4
    """The camera's horizontal view (deg): tracks outside it are not missed by its updates."""
    camera_yaw: float = 0.0
    """The camera's yaw (rad) in the base frame."""
    camera_range: float = 8.0
    """m beyond which the camera does not miss a track."""
    camera_noise: float = 0.15
    """Std (m) of a camera person's position (depth fusion)."""
    publish_on_pose: bool = False
    """Publish the humans at each robot pose, stamped with it, once every scan up to it is in (the
    simulator's lockstep pairs humans and robot state by stamp); False: after each scan, stamped
    with the scan."""

    def __post_init__(self) -> None:
        from perception.lidar import lidar_profile

        lidar_profile(self.profile)
        LidarMount((float(self.mount_xyz[0]), float(self.mount_xyz[1])), float(self.mount_yaw),
                   float(self.mount_xyz[2]))
        self.tracker_config()
        for name in ("pose_tolerance", "human_radius", "position_noise", "camera_fov_deg", "camera_range",
                     "camera_noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not math.isfinite(self.camera_yaw):
            raise ValueError(f"camera_yaw must be finite, got {self.camera_yaw}")
        if not self.nav_frame or not self.odom_topic:
            raise ValueError("nav_frame and odom_topic must not be empty")

    def mount(self) -> LidarMount:
        return LidarMount((float(self.mount_xyz[0]), float(self.mount_xyz[1])), float(self.mount_yaw),
                          float(self.mount_xyz[2]))

    def tracker_config(self) -> PeopleTrackerConfig:
        return PeopleTrackerConfig(n_init=self.n_init, max_age=self.max_age, gate=self.gate,
                                   publish_age=self.publish_age)


def camera_coverage(pose: PlanarPose, fov_deg: float, yaw: float, max_range: float) -> Coverage:
    """Which navigation-frame positions a forward camera at ``pose`` can see (bearing within half
    the view of its axis, nearer than ``max_range``)."""
    half = math.radians(fov_deg) / 2.0
    axis = pose.yaw + yaw

    def covered(points: np.ndarray) -> np.ndarray:
        rel = np.asarray(points, dtype=np.float64).reshape(-1, 2) - [pose.x, pose.y]
        bearing = np.arctan2(rel[:, 1], rel[:, 0]) - axis
        bearing = np.arctan2(np.sin(bearing), np.cos(bearing))
        return (np.abs(bearing) <= half) & (np.hypot(rel[:, 0], rel[:, 1]) <= max_range)

    return covered


LIDAR_POSITION_NOISE = 0.1
"""Std (m) per axis of a person placed from the scan: the legs' mean moves with the gait (a
stride swings each leg by up to ~0.2 m about the hip), more than the range noise."""
WALKING_SPEED = 1.5
"""m/s: how far a person may have moved per second of a detection's lag (a brisk walk)."""


def classifier_file(profile: str) -> Path:
    """The shipped leg classifier of lidar ``profile`` (``models/lidar_people_<profile>.json``)."""
    from crowdnav_dsrnn.paths import models_dir

    return models_dir() / f"lidar_people_{profile}.json"


@dataclass
class ScanResult:
    """What one scan produced."""

    stamp: float
    detections: np.ndarray
    """(P, 3) the detector's people: x, y (navigation frame, m), confidence."""
    people: list[PersonTrack]
    """The published tracks (:meth:`PeopleTracker.people`) after this scan."""
    valid_beams: int
    """Beams with a return; 0 = a dead lidar (the scan says nothing about who is there)."""
    seconds: dict[str, float] = field(default_factory=dict)
    """Wall time of detect and track."""


class LidarPeoplePipeline:
    """Detector + tracker for one lidar (see the module docstring)."""

    def __init__(self, detector: LidarDetector, mount: LidarMount = LidarMount(),
                 tracker: PeopleTracker | None = None, position_noise: float = LIDAR_POSITION_NOISE):
        self.detector = detector
        self.mount = mount
        self.tracker = tracker or PeopleTracker()
        self.position_noise = float(position_noise)
        self._order = stamps.StampOrder()
        self.scans = 0

    @classmethod
    def from_config(cls, config: LidarPeopleConfig) -> "LidarPeoplePipeline":
        """The pipeline of ``lidar_people_node``'s parameters (loads the classifier)."""
        clf = LegClassifier.load(config.classifier or classifier_file(config.profile))
        return cls(LidarDetector(clf), config.mount(), PeopleTracker(config.tracker_config()), config.position_noise)

    @classmethod
    def from_profile(cls, profile: str, mount: LidarMount = LidarMount(),
                     tracker_config: PeopleTrackerConfig = PeopleTrackerConfig(),
                     classifier: str | Path | None = None) -> "LidarPeoplePipeline":
        """The pipeline with the shipped classifier of ``profile`` (or the file ``classifier``)."""
        clf = LegClassifier.load(classifier or classifier_file(profile))
        return cls(LidarDetector(clf), mount, PeopleTracker(tracker_config))

    def admit(self, stamp: float) -> str:
        """:mod:`crowdnav_dsrnn.control.stamps`' verdict on the next scan's stamp; a clock jump
        back restarts the tracker."""
        verdict = self._order.check(stamp)
        if verdict == stamps.JUMP:
            self.tracker.reset()
        return verdict

    def laser_pose(self, robot_pose: PlanarPose) -> tuple[np.ndarray, float]:
        """The laser frame's origin (2,) and yaw in the navigation frame."""
        c, s = math.cos(robot_pose.yaw), math.sin(robot_pose.yaw)
        mx, my = self.mount.xy
        return np.array([robot_pose.x + c * mx - s * my, robot_pose.y + s * mx + c * my]), robot_pose.yaw + self.mount.yaw

    def process(self, scan: Scan, robot_pose: PlanarPose) -> ScanResult:
        """Detect and track the people of ``scan``; ``robot_pose`` is the base's pose at its stamp."""
        t0 = time.perf_counter()
        valid = int(np.count_nonzero(scan.valid()))
        found = self.detector.detect(scan) if valid else np.zeros((0, 3))
        origin, yaw = self.laser_pose(robot_pose)
        c, s = math.cos(yaw), math.sin(yaw)
        world = np.zeros_like(found)
        if len(found):
            world[:, 0] = origin[0] + c * found[:, 0] - s * found[:, 1]
            world[:, 1] = origin[1] + s * found[:, 0] + c * found[:, 1]
            world[:, 2] = found[:, 2]
        t1 = time.perf_counter()
        detections = [PersonDetection(row[:2], float(row[2]), "lidar", self.position_noise) for row in world]
        # A dead scan (no beam returned) saw nobody: it must not count as a miss for anyone.
        self.tracker.update(detections, scan.stamp, covered=None if valid else (lambda p: np.zeros(len(p), bool)))
        t2 = time.perf_counter()
        self.scans += 1
        return ScanResult(scan.stamp, world, self.tracker.people(scan.stamp), valid,
                          {"detect": t1 - t0, "track": t2 - t1})

    def add_camera(self, positions: np.ndarray, confidences: np.ndarray, stamp: float,
                   covered: Coverage, features: list[np.ndarray | None] | None = None,
                   noise: np.ndarray | float = 0.15, ids: list[int] | None = None) -> list[PersonTrack]:
        """The camera's located people (navigation frame) at ``stamp`` into the same tracker;
        ``covered`` is the camera's view (tracks outside it are not missed); ``ids`` the camera
        tracker's ids (:attr:`PersonDetection.source_id`)."""
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        noise = np.broadcast_to(np.asarray(noise, dtype=np.float64), (len(positions),)).copy()
        features = features or [None] * len(positions)
        ids = [None] * len(positions) if ids is None else list(ids)
        confidences = list(confidences)
        keep = [k for k in range(len(positions)) if np.all(np.isfinite(positions[k]))]  # a broken row: dropped
        positions, noise = positions[keep], noise[keep]
        features, ids, confidences = [features[k] for k in keep], [ids[k] for k in keep], [confidences[k] for k in keep]
        # A frame older than the newest scan (the camera's processing takes longer than a scan
        # period) updates at the tracker's time, its noise grown by a walker's motion meanwhile.
        now = self.tracker.stamp
        lag = 0.0 if now is None else max(0.0, now - stamp)
        noise = np.hypot(noise, WALKING_SPEED * lag)
        detections = [PersonDetection(p, float(conf), "camera", float(n), f, None if i is None else int(i))
                      for p, conf, n, f, i in zip(positions, confidences, noise, features, ids)]
        at = stamp if now is None else max(stamp, now)
        self.tracker.update(detections, at, covered=covered)
        return self.tracker.people(at)


__all__ = ["LIDAR_POSITION_NOISE", "LidarPeopleConfig", "LidarPeoplePipeline", "ScanResult", "camera_coverage",
           "classifier_file"]
