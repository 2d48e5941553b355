"""The ROS interface of the node suite: topic names, named QoS profiles and message conversions.

Everything that turns a ROS message into the numpy-level types of :mod:`crowdnav_dsrnn.control`
(and back) lives here, so nodes stay "message -> numpy -> library call -> message". Topic names
are relative (they follow a node namespace and are remapped the usual way, ``-r from:=to``).

Conventions (README, "ROS interface", has the full table):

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
from geometry_msgs.msg import Point, PoseStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from crowdnav_dsrnn.control.controller import Command, Goal, RobotState
from crowdnav_dsrnn.control.episodes import SimFrame
from crowdnav_dsrnn.control.frames import quaternion_to_yaw, world_to_base, yaw_to_quaternion
from crowdnav_dsrnn.control.localization import CameraOdometry, PlanarState
from crowdnav_dsrnn.control.tracks import HumanDetections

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
REZERO_SERVICE = "~/rezero"

# Frames of the simulated T265 (realsense-ros names).
CAMERA_ODOM_FRAME = "camera_odom_frame"
CAMERA_POSE_FRAME = "camera_pose_frame"
# Pose variance the simulated T265 reports: realsense-ros gives 0.01 x 10^(3 - confidence), high = 3.
SIM_POSE_VARIANCE = 0.01

# -- QoS ------------------------------------------------------------------------------------
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""Odometry, robot state, humans, scene markers, clock: a stream where every message counts in
lockstep (RELIABLE); the newest 10 are kept."""
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""cmd_vel, and the goal subscription: VOLATILE so RViz's and teleop's default publishers match."""
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Goal status and the simulator's goal: the latest value, delivered to late joiners."""
EPISODE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Episode outcomes: every outcome of a run, also for a monitor that subscribes late."""


# -- time -----------------------------------------------------------------------------------
def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_to_seconds(stamp: Time) -> float:
    """Seconds; exact for stamps on a dt grid such as 0.25 s."""
    return stamp_to_ns(stamp) / 1e9


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


# -- JSON payloads ------------------------------------------------------------------------------
def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def json_message(payload: dict[str, Any]) -> String:
    """A String holding ``payload`` as strict JSON (NaN and inf become null)."""
    return String(data=json.dumps(_json_safe(payload), sort_keys=True))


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


def twist_is_finite(msg: Twist) -> bool:
    return all(math.isfinite(v) for v in (msg.linear.x, msg.linear.y, msg.linear.z,
                                          msg.angular.x, msg.angular.y, msg.angular.z))


# -- localization node ------------------------------------------------------------------------------
def odometry_to_camera(msg: Odometry) -> CameraOdometry:
    """A T265 odometry message; the position variance is max(var x, var y) of the pose covariance."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    covariance = msg.pose.covariance
    return CameraOdometry(
        stamp=stamp_to_seconds(msg.header.stamp),
        position=np.array([p.x, p.y, p.z]), orientation=np.array([q.x, q.y, q.z, q.w]),
        linear=np.array([v.x, v.y, v.z]), angular=np.array([w.x, w.y, w.z]),
        position_variance=float(max(covariance[0], covariance[7])))


def planar_state_to_odometry(state: PlanarState, stamp: Time, nav_frame: str, base_frame: str,
                             pose_covariance) -> Odometry:
    """The robot state message: pose and twist in ``nav_frame``."""
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = nav_frame
    msg.child_frame_id = base_frame
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(state.position[0]), float(state.position[1])
    _set_yaw(msg.pose.pose.orientation, state.theta)
    msg.pose.covariance = pose_covariance
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(state.velocity[0]), float(state.velocity[1])
    msg.twist.twist.angular.z = float(state.yaw_rate)
    return msg


def _set_yaw(orientation, yaw: float) -> None:
    orientation.x, orientation.y, orientation.z, orientation.w = yaw_to_quaternion(yaw)


# -- sim bridge outputs -----------------------------------------------------------------------------
def sim_frame_to_camera_odometry(frame: SimFrame) -> Odometry:
    """What a T265 mounted at the base origin would publish: pose in the world frame, twist in
    the body frame."""
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(frame.stamp_ns)
    msg.header.frame_id = CAMERA_ODOM_FRAME
    msg.child_frame_id = CAMERA_POSE_FRAME
    msg.pose.pose.position.x = float(frame.robot_position[0])
    msg.pose.pose.position.y = float(frame.robot_position[1])
    _set_yaw(msg.pose.pose.orientation, frame.robot_theta)
    covariance = np.zeros(36)
    covariance[[0, 7, 14, 21, 28, 35]] = SIM_POSE_VARIANCE
    msg.pose.covariance = covariance
    body = world_to_base(frame.robot_velocity, frame.robot_theta)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(body[0]), float(body[1])
    msg.twist.twist.angular.z = float(frame.yaw_rate)
    return msg


def goal_to_pose(goal: np.ndarray, stamp_ns: int, frame_id: str) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y = float(goal[0]), float(goal[1])
    msg.pose.orientation.w = 1.0
    return msg


_VISIBLE = ColorRGBA(r=0.12, g=0.47, b=0.71, a=0.9)
_HIDDEN = ColorRGBA(r=0.84, g=0.15, b=0.16, a=0.9)


def humans_to_markers(frame: SimFrame, frame_id: str, only_visible: bool) -> MarkerArray:
    """The humans of a sim frame as tracked humans: DELETEALL, then one cylinder per human."""
    stamp = ns_to_stamp(frame.stamp_ns)
    clear = Marker(action=Marker.DELETEALL, ns="humans")
    clear.header.stamp, clear.header.frame_id = stamp, frame_id
    markers = [clear]
    for track, position, radius, visible in zip(frame.human_ids, frame.human_positions, frame.human_radii,
                                                frame.human_visible):
        if only_visible and not visible:
            continue
        marker = Marker(ns="humans", id=int(track), type=Marker.CYLINDER, action=Marker.ADD)
        marker.header.stamp, marker.header.frame_id = stamp, frame_id
        marker.pose.position.x, marker.pose.position.y = float(position[0]), float(position[1])
        marker.pose.position.z = 0.85
        marker.pose.orientation.w = 1.0
        marker.scale.x = marker.scale.y = float(2.0 * radius)
        marker.scale.z = 1.7
        marker.color = _VISIBLE if visible else _HIDDEN
        markers.append(marker)
    return MarkerArray(markers=markers)


def scene_markers(frame: SimFrame, frame_id: str) -> MarkerArray:
    """RViz markers of the robot (body, heading), the goal and the FoV borders."""
    stamp = ns_to_stamp(frame.stamp_ns)
    x, y = float(frame.robot_position[0]), float(frame.robot_position[1])

    def marker(id_: int, type_: int, color: ColorRGBA) -> Marker:
        m = Marker(ns="crowdsim", id=id_, type=type_, action=Marker.ADD, color=color)
        m.header.stamp, m.header.frame_id = stamp, frame_id
        m.pose.orientation.w = 1.0
        return m

    body = marker(0, Marker.CYLINDER, ColorRGBA(r=1.0, g=0.84, b=0.0, a=1.0))
    body.pose.position.x, body.pose.position.y, body.pose.position.z = x, y, 0.25
    body.scale.x = body.scale.y = 2.0 * frame.robot_radius
    body.scale.z = 0.5
    heading = marker(1, Marker.ARROW, ColorRGBA(r=0.8, g=0.0, b=0.0, a=1.0))
    heading.pose.position.x, heading.pose.position.y, heading.pose.position.z = x, y, 0.55
    _set_yaw(heading.pose.orientation, frame.robot_theta)
    heading.scale.x, heading.scale.y, heading.scale.z = 2.0 * frame.robot_radius, 0.06, 0.06
    goal = marker(2, Marker.SPHERE, ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0))
    goal.pose.position.x, goal.pose.position.y = float(frame.goal[0]), float(frame.goal[1])
    goal.scale.x = goal.scale.y = goal.scale.z = 0.3
    markers = [body, heading, goal]
    if frame.fov < 2.0 * math.pi - 1e-9:
        fov = marker(3, Marker.LINE_LIST, ColorRGBA(r=0.3, g=0.3, b=0.3, a=1.0))
        fov.scale.x = 0.03
        for side in (-0.5, 0.5):
            angle = frame.robot_theta + side * frame.fov
            fov.points.extend([Point(x=x, y=y), Point(x=x + 3.0 * math.cos(angle), y=y + 3.0 * math.sin(angle))])
        markers.append(fov)
    return MarkerArray(markers=markers)
