"""The ROS interface of the node suite: topic names and message conversions (message types only,
no rclpy: the named QoS profiles are :mod:`crowdnav_dsrnn.nodes.qos`).

Everything that turns a ROS message into the numpy-level types of :mod:`crowdnav_dsrnn.control`
(and back) lives here, so nodes stay "message -> numpy -> library call -> message". Topic names
are relative (they follow a node namespace and are remapped the usual way, ``-r from:=to``).

Conventions (docs/ros.md, "Topics", has the full table):

- Navigation frame: ``odom`` by default (the localization node's re-zeroed frame); robot state,
  humans and goals are in it. There is no tf: inputs in another frame are rejected.
- Tracked humans: visualization_msgs/MarkerArray, one marker per human, ``id`` = track id,
  ``pose.position`` = position, ``scale.x`` = diameter, ``header.stamp`` = measurement time.
  A message is the complete set of humans detected at that time; an id that is absent is not
  detected now. A DELETE marker ends its id's track. DELETEALL only clears RViz (publishers
  start every message with one so that humans who left disappear from the display) and carries
  the stamp of an otherwise empty message. TEXT_VIEW_FACING markers (labels) are ignored.
- Robot state: nav_msgs/Odometry in the navigation frame whose twist is in the *navigation*
  frame too (the policy observes world-frame velocities), not in the child frame.
- Goal status and episode outcomes: std_msgs/String holding one JSON object.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from crowdnav_dsrnn.control.controller import Command, Goal, RobotState
from crowdnav_dsrnn.control.localization import CameraOdometry, PlanarState
from crowdnav_dsrnn.control.tracks import HumanDetections
from crowdnav_dsrnn.frames import quaternion_to_yaw, yaw_to_quaternion
from crowdnav_dsrnn.health import Status
from crowdnav_dsrnn.strict_json import json_safe

# -- topics ---------------------------------------------------------------------------------
CAMERA_ODOM = "camera/odom/sample"
ROBOT_STATE = "crowdnav/odom"
HUMANS = "crowdnav/humans"
GOAL = "goal_pose"
CMD_VEL = "cmd_vel"
GOAL_STATUS = "crowdnav/goal_status"
SIM_HUMANS = "crowdsim/humans"
SIM_SCENE = "crowdsim/markers"
SIM_EPISODE = "crowdsim/episode"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
REZERO_SERVICE = "~/rezero"
# The D435's streams (realsense-ros names), published by the camera driver or the sim bridge.
COLOUR_IMAGE = "camera/color/image_raw"
DEPTH_IMAGE = "camera/aligned_depth_to_color/image_raw"
CAMERA_INFO = "camera/color/camera_info"
CAMERA_FRAME = "camera_color_optical_frame"
PERCEPTION_ANNOTATED = "crowdnav/perception/annotated"
PERCEPTION_STATUS = "crowdnav/perception/status"
SCAN = "scan"
LASER_FRAME = "laser"
CAMERA_HUMANS = "crowdnav/camera_humans"
"""perception_node's humans when the lidar people node fuses them (``crowdnav/humans`` remapped)."""
LIDAR_STATUS = "crowdnav/lidar/status"

# Frames of the simulated T265 (realsense-ros names).
CAMERA_ODOM_FRAME = "camera_odom_frame"
CAMERA_POSE_FRAME = "camera_pose_frame"

# -- time -----------------------------------------------------------------------------------
def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_to_seconds(stamp: Time) -> float:
    """Seconds, correctly rounded from the integer nanoseconds (also for wall-clock stamps,
    whose nanoseconds exceed a double's 53-bit mantissa)."""
    return stamp_to_ns(stamp) / 1_000_000_000


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def seconds_to_stamp(seconds: float) -> Time:
    """The stamp of ``seconds``, rounded to the nanosecond."""
    return ns_to_stamp(int(round(seconds * 1e9)))


# -- JSON payloads ------------------------------------------------------------------------------
def json_message(payload: dict[str, Any]) -> String:
    """A String holding ``payload`` as strict JSON (NaN and inf become null)."""
    return String(data=json.dumps(json_safe(payload), sort_keys=True))


def parse_json_message(msg: String) -> dict[str, Any]:
    """The JSON object of a String; ValueError if it is not one."""
    payload = json.loads(msg.data)
    if not isinstance(payload, dict):
        raise ValueError(f"expected a JSON object, got {msg.data[:80]!r}")
    return payload


# -- policy node inputs -------------------------------------------------------------------------
def _check_frame(frame_id: str, nav_frame: str, what: str) -> None:
    if frame_id not in ("", nav_frame):
        raise ValueError(f"{what} is in frame {frame_id!r}, expected {nav_frame!r} (no tf: publish in the "
                         f"navigation frame)")


def odometry_to_robot_state(msg: Odometry, nav_frame: str) -> RobotState:
    """The robot state of the localization node's output (twist in the navigation frame)."""
    _check_frame(msg.header.frame_id, nav_frame, "robot state")
    p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
    quaternion = (q.x, q.y, q.z, q.w)
    if not all(math.isfinite(c) for c in quaternion) or sum(c * c for c in quaternion) < 1e-12:
        raise ValueError(f"robot state has an invalid orientation {quaternion}")
    return RobotState(stamp_to_seconds(msg.header.stamp), (p.x, p.y), (v.x, v.y), quaternion_to_yaw(quaternion))


def markers_to_detections(msg: MarkerArray, nav_frame: str, received: float) -> HumanDetections:
    """Tracked humans of a MarkerArray (see the module docstring); ``received`` (s) stamps an
    array without markers."""
    ids, positions, radii, ended, stamps = [], [], [], [], []
    for marker in msg.markers:
        stamps.append(stamp_to_seconds(marker.header.stamp))
        if marker.action == Marker.DELETEALL:
            continue
        _check_frame(marker.header.frame_id, nav_frame, "human marker")
        if marker.action == Marker.DELETE:
            ended.append(marker.id)
        elif marker.type != Marker.TEXT_VIEW_FACING:
            ids.append(marker.id)
            positions.append((marker.pose.position.x, marker.pose.position.y))
            radii.append(0.5 * marker.scale.x)
    return HumanDetections(max(stamps) if stamps else received, ids, np.reshape(positions, (-1, 2)), radii, ended)


def pose_to_goal(msg: PoseStamped, nav_frame: str) -> Goal:
    _check_frame(msg.header.frame_id, nav_frame, "goal")
    return Goal(stamp_to_seconds(msg.header.stamp), (msg.pose.position.x, msg.pose.position.y))


def command_to_twist(command: Command) -> Twist:
    twist = Twist()
    twist.linear.x = command.linear_x
    twist.linear.y = command.linear_y
    twist.angular.z = command.angular_z
    return twist


def command_to_twist_stamped(command: Command, stamp: Time, frame_id: str) -> TwistStamped:
    """The command as ros2_control's diff_drive_controller takes it (``stamped_cmd_vel``)."""
    msg = TwistStamped(twist=command_to_twist(command))
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    return msg


def twist_is_finite(msg: Twist) -> bool:
    return all(math.isfinite(v) for v in (msg.linear.x, msg.linear.y, msg.linear.z,
                                          msg.angular.x, msg.angular.y, msg.angular.z))


# -- diagnostics ------------------------------------------------------------------------------------
def statuses_to_diagnostics(statuses: list[Status], stamp: Time) -> DiagnosticArray:
    """One DiagnosticArray for /diagnostics (levels and names: :mod:`crowdnav_dsrnn.health`)."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [DiagnosticStatus(level=bytes([status.level]), name=status.name, message=status.message,
                                   values=[KeyValue(key=k, value=v) for k, v in status.values.items()])
                  for status in statuses]
    return msg


# -- tracked humans -------------------------------------------------------------------------------
HUMANS_NS = "humans"
HUMAN_COLOUR = ColorRGBA(r=0.12, g=0.47, b=0.71, a=0.9)


def tracked_humans_to_markers(stamp: Time, frame_id: str, ids, positions, diameters, colours=None,
                              ended_ids=()) -> MarkerArray:
    """The tracked humans message (see the module docstring): DELETEALL, one CYLINDER per human,
    then a DELETE per track that ended.

    Parameters
    ----------
    ids : (K,) track ids.
    positions : (K, 2) m, in ``frame_id``.
    diameters : (K,) m.
    colours : (K,) ColorRGBA, or None: all :data:`HUMAN_COLOUR`.
    ended_ids : ids of tracks that ended.
    """
    def marker(action: int, track_id: int = 0) -> Marker:
        m = Marker(ns=HUMANS_NS, id=int(track_id), action=action)
        m.header.stamp, m.header.frame_id = stamp, frame_id
        return m

    markers = [marker(Marker.DELETEALL)]
    for k, (track_id, position, diameter) in enumerate(zip(ids, positions, diameters)):
        m = marker(Marker.ADD, track_id)
        m.type = Marker.CYLINDER
        m.pose.position.x, m.pose.position.y = float(position[0]), float(position[1])
        m.pose.position.z = 0.85
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = float(diameter)
        m.scale.z = 1.7
        m.color = HUMAN_COLOUR if colours is None else colours[k]
        markers.append(m)
    markers += [marker(Marker.DELETE, track_id) for track_id in ended_ids]
    return MarkerArray(markers=markers)


# -- localization node ------------------------------------------------------------------------------
def odometry_to_camera(msg: Odometry) -> CameraOdometry:
    """A T265 odometry message; the position variance is max(var x, var y) of the pose covariance
    (NaN if either is)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    covariance = msg.pose.covariance
    return CameraOdometry(
        stamp=stamp_to_seconds(msg.header.stamp),
        position=np.array([p.x, p.y, p.z]), orientation=np.array([q.x, q.y, q.z, q.w]),
        linear=np.array([v.x, v.y, v.z]), angular=np.array([w.x, w.y, w.z]),
        position_variance=float(np.max([covariance[0], covariance[7]])))


def planar_state_to_odometry(state: PlanarState, stamp: Time, nav_frame: str, base_frame: str,
                             pose_covariance) -> Odometry:
    """The robot state message: pose and twist in ``nav_frame``."""
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = nav_frame
    msg.child_frame_id = base_frame
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(state.position[0]), float(state.position[1])
    set_yaw(msg.pose.pose.orientation, state.theta)
    msg.pose.covariance = pose_covariance
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(state.velocity[0]), float(state.velocity[1])
    msg.twist.twist.angular.z = float(state.yaw_rate)
    return msg


def set_yaw(orientation, yaw: float) -> None:
    """Set a geometry_msgs/Quaternion to a rotation by ``yaw`` about +z."""
    orientation.x, orientation.y, orientation.z, orientation.w = yaw_to_quaternion(yaw)
