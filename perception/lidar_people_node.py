"""``ros2 run crowdnav_dsrnn lidar_people_node``: 2D scans (and the camera's people) -> tracked humans.

Subscribes ``scan`` (sensor_msgs/LaserScan, e.g. ``rplidar_ros``'s), the ``odom_topic`` parameter
(nav_msgs/Odometry, default ``/crowdnav/odom``: the localization node's robot pose in
``nav_frame``) and, with ``camera_humans_topic`` set, perception_node's humans
(visualization_msgs/MarkerArray; its ``crowdnav/humans`` remapped there). Publishes
``crowdnav/humans`` (the tracked humans the policy node reads, :mod:`perception.messages`) and
``crowdnav/lidar/status`` (std_msgs/String, one JSON object per scan: counts and timings).

A scan waits for a robot pose at or after its stamp (the localization output follows the
sensors) and is placed with the pose interpolated at its stamp and the lidar's mount
(``mount_xyz``, ``mount_yaw``: the static transform base -> laser, given as parameters);
:class:`~perception.lidar_people.LidarPeoplePipeline` detects the people and tracks them on the
ground plane. The camera's people join the same tracks (:meth:`LidarPeoplePipeline.add_camera`):
where both sensors see a person they update one track, and the camera tracker's ids (kept through
crossings by its appearance model) stay bound to it. Humans go out after each scan, or with
``publish_on_pose`` at each robot pose once the scans up to it are in (the simulator's lockstep).

Either sensor alone keeps working: with the camera silent the lidar's tracks go on (the node warns
"no messages on <camera topic>"), with the lidar silent or dead the camera's people are published
on each camera update. A scan without a single return (a dead or blocked lidar) publishes nobody
(unknown, not an empty room) and turns the lidar status in /diagnostics to ERROR. Bad messages (an
empty scan, broken limits, a pose in another frame) are skipped with a throttled warning and
counted; a clock jump restarts the tracks.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections import deque

from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.control import stamps
from crowdnav_dsrnn.health import NodeIOConfig, RateMeter, Status, lidar_status
from crowdnav_dsrnn.nodes import qos
from crowdnav_dsrnn.nodes.common import (DataclassParameters, NodeHealth, WarningThrottle, admit_sensor_stamp,
                                         guarded, run_node)
from perception import messages
from perception.lidar_people import LidarPeopleConfig, LidarPeoplePipeline, camera_coverage
from perception.time_sync import PoseBuffer

PENDING_SCANS = 20
"""Scans kept while waiting for their robot pose (2 s of a 10 Hz lidar); older ones are dropped."""


class LidarPeopleNode(Node):
    """The lidar people node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("lidar_people_node", **kwargs)
        self._throttle = WarningThrottle(self.get_logger())
        self._params = DataclassParameters(self, LidarPeopleConfig, read_only=tuple(
            f.name for f in dataclasses.fields(LidarPeopleConfig)))
        self._io = DataclassParameters(self, NodeIOConfig, read_only=("reliable_inputs",))
        config = self._params.config
        self.pipeline = LidarPeoplePipeline.from_config(config)
        self.poses = PoseBuffer()
        self._pending: deque[tuple[float, LaserScan]] = deque()
        self.skipped: dict[str, int] = {}
        self.counts = {"frames": 0, "dead_scans": 0, "camera_frames": 0, "published": 0}
        """Scans processed (``frames``), those without a return, camera messages fused, humans published."""
        self._last_scan: str | None = None
        self._scans = RateMeter(time.monotonic())
        self._camera_order = stamps.StampOrder()
        self._due_pose = None  # publish_on_pose: (header stamp, s) of the pose awaiting its scans
        self._last_stamp: float | None = None  # of the newest scan processed
        self._ended: list[int] = []  # tracks deleted since the last humans message (several scans may lie between)
        self._scan_period = 0.1  # s, from the scans' scan_time

        self._humans_pub = self.create_publisher(MarkerArray, ri.HUMANS, qos.SENSOR_QOS)
        self._status_pub = self.create_publisher(String, ri.LIDAR_STATUS, qos.SENSOR_QOS)
        guard = self._throttle
        self._health = NodeHealth(self, guard, self._diagnostics, lambda: self._io.config.silence_timeout)
        reliable = self._io.config.reliable_inputs
        subscribe = self._health.subscribe
        subscribe(LaserScan, ri.SCAN, guarded(guard, self._on_scan), qos.input_qos(qos.SENSOR_QOS, reliable))
        subscribe(Odometry, config.odom_topic, guarded(guard, self._on_odometry),
                  qos.input_qos(qos.SENSOR_QOS, reliable))
        if config.camera_humans_topic:
            subscribe(MarkerArray, config.camera_humans_topic, guarded(guard, self._on_camera),
                      qos.input_qos(qos.SENSOR_QOS, reliable))
        self._health.log_interface()

    # -- inputs -------------------------------------------------------------------------------

    def _skip(self, reason: str, message: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1
        self._last_scan = reason
        self._throttle.warn(reason, f"scan skipped: {message}")

    def _on_scan(self, msg: LaserScan) -> None:
        stamp = ri.stamp_to_seconds(msg.header.stamp)
        self._pending.append((stamp, msg))
        while len(self._pending) > PENDING_SCANS:
            self._pending.popleft()
            self._skip("no pose", f"no robot pose on {self._params.config.odom_topic} for the scans: oldest dropped")
        self._drain()

    def _on_odometry(self, msg: Odometry) -> None:
        config = self._params.config
        if msg.header.frame_id not in ("", config.nav_frame):
            self._throttle.warn("odom frame", f"robot pose in frame {msg.header.frame_id!r} ignored: "
                                              f"expected {config.nav_frame!r}")
            return
        stamp = ri.stamp_to_seconds(msg.header.stamp)
        if not self.poses.add(stamp, messages.odometry_to_pose(msg)):
            return
        if config.publish_on_pose:
            if self._due_pose is not None:  # its last scan never came: out with what there is
                self._publish(*self._due_pose)
            self._due_pose = (msg.header.stamp, stamp)
        self._drain()
        self._publish_due_pose()

    def _publish_due_pose(self) -> None:
        """``publish_on_pose``: the humans of the awaited pose, once the scans up to it are in (the
        newest processed scan is less than a scan period older than the pose; topics are not
        ordered between each other, so a pose may come before its scans)."""
        if self._due_pose is None or self._last_stamp is None:
            return
        header_stamp, stamp = self._due_pose
        if self._last_stamp + self._scan_period > stamp + 1e-6:
            self._due_pose = None
            self._publish(header_stamp, stamp)

    def _drain(self) -> None:
        """Process the pending scans the pose buffer covers, oldest first. A scan the poses have left
        more than a clock-jump window behind (the localization caught up after a stall) gets no pose
        any more: it is dropped and counted, so it does not hold the newer scans back."""
        while self._pending:
            stamp, msg = self._pending[0]
            if self.poses.covers(stamp):
                self._pending.popleft()
                self._process(stamp, msg)
            elif self.poses.newest is not None and self.poses.newest > stamp:
                self._pending.popleft()
                self._skip("no pose", f"scan at {stamp:.3f} s: the robot poses are already more than "
                                      f"{stamps.CLOCK_JUMP:g} s ahead; dropped")
            else:
                break

    def _process(self, stamp: float, msg: LaserScan) -> None:
        config = self._params.config
        if not admit_sensor_stamp(self.pipeline.admit(stamp), stamp, "scan", self._skip, self._throttle):
            return
        try:
            scan = messages.laser_scan_to_scan(msg)
        except ValueError as exc:
            return self._skip("bad scan", str(exc))
        pose = self.poses.at(stamp, config.pose_tolerance)
        if pose is None:
            return self._skip("no pose", f"no robot pose on {config.odom_topic} near stamp {stamp:.3f} s")
        result = self.pipeline.process(scan, pose)
        self._ended += self.pipeline.tracker.deleted_ids
        self._last_stamp = stamp
        if msg.scan_time > 0.0 and msg.scan_time == msg.scan_time:
            self._scan_period = float(msg.scan_time)
        self.counts["frames"] += 1
        self._scans.received(time.monotonic())
        if result.valid_beams == 0:
            self.counts["dead_scans"] += 1
            self._last_scan = "no return"
            self._throttle.warn("no return", "the scan has no return at all (a dead or blocked lidar): humans "
                                             "not published from it")
        else:
            self._last_scan = "processed"
            if not config.publish_on_pose:
                self._publish(msg.header.stamp, stamp)
        self._publish_due_pose()
        self._status_pub.publish(String(data=json.dumps({
            "stamp": stamp, "beams": result.valid_beams, "detections": len(result.detections),
            "humans": len(result.people), "seconds": {k: round(v, 5) for k, v in result.seconds.items()},
            "totals": dict(self.counts), "skipped": dict(self.skipped)}, sort_keys=True)))

    def _on_camera(self, msg: MarkerArray) -> None:
        config = self._params.config
        try:
            detections = ri.markers_to_detections(msg, config.nav_frame, self.pipeline.tracker.stamp or 0.0)
        except ValueError as exc:
            self._throttle.warn("camera humans", f"camera humans ignored: {exc}")
            return
        if self._camera_order.check(detections.stamp) in (stamps.STALE, stamps.REPEAT):
            return
        pose = self.poses.at(detections.stamp, config.pose_tolerance)
        if pose is None:
            self._throttle.warn("camera pose", f"camera humans at {detections.stamp:.3f} s ignored: no robot pose "
                                               "near their stamp")
            return
        covered = camera_coverage(pose, config.camera_fov_deg, config.camera_yaw, config.camera_range)
        positions = detections.positions
        self.pipeline.add_camera(positions, [1.0] * len(positions), detections.stamp, covered,
                                 noise=config.camera_noise, ids=list(detections.ids))
        self._ended += self.pipeline.tracker.deleted_ids
        self.counts["camera_frames"] += 1
        if not config.publish_on_pose and self._lidar_silent():
            self._publish(ri.seconds_to_stamp(self.pipeline.tracker.stamp), self.pipeline.tracker.stamp)

    def _lidar_silent(self) -> bool:
        """No usable scan within the tracks' publish age (the camera publishes on its own then)."""
        last = self._scans.last
        return self._last_scan != "processed" or last is None or time.monotonic() - last > 1.0

    # -- outputs ------------------------------------------------------------------------------

    def _publish(self, header_stamp, stamp: float) -> None:
        config = self._params.config
        if self.pipeline.tracker.stamp is None:
            return  # nothing seen yet: no message (a policy must not read "nobody")
        if self._last_scan == "no return" and not config.camera_humans_topic:
            return  # a dead lidar alone says nothing about who is there
        people = self.pipeline.tracker.people(stamp)
        ended, self._ended = self._ended, []
        self._humans_pub.publish(messages.humans_to_markers(people, ended, header_stamp,
                                                            config.nav_frame, config.human_radius))
        self.counts["published"] += len(people)

    def _diagnostics(self, now: float) -> list[Status]:
        return [lidar_status(self.get_name(), scans_per_second=self._scans.rate(now), counts=self.counts,
                             skipped=self.skipped, last_scan=self._last_scan,
                             camera=bool(self._params.config.camera_humans_topic))]


def main(args=None) -> int:
    return run_node(LidarPeopleNode, "lidar_people_node", (ValueError, FileNotFoundError), args)


if __name__ == "__main__":
    sys.exit(main())
