"""The sim bridge's messages: what the robot's drivers would publish, made from a :class:`SimFrame`.

Shared names, QoS profiles and conversions are :mod:`crowdnav_dsrnn.ros_interface`'s.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.frames import world_to_base
from sim_bridge.episodes import SimFrame

SIM_POSE_VARIANCE = 0.01
"""Pose variance the simulated T265 reports: realsense-ros gives 0.01 x 10^(3 - confidence), high = 3."""


def sim_frame_to_camera_odometry(frame: SimFrame) -> Odometry:
    """What a T265 mounted at the base origin would publish: pose in the world frame, twist in
    the body frame."""
    msg = Odometry()
    msg.header.stamp = ri.ns_to_stamp(frame.stamp_ns)
    msg.header.frame_id = ri.CAMERA_ODOM_FRAME
    msg.child_frame_id = ri.CAMERA_POSE_FRAME
    msg.pose.pose.position.x = float(frame.robot_position[0])
    msg.pose.pose.position.y = float(frame.robot_position[1])
    ri.set_yaw(msg.pose.pose.orientation, frame.robot_theta)
    covariance = np.zeros(36)
    covariance[[0, 7, 14, 21, 28, 35]] = SIM_POSE_VARIANCE
    msg.pose.covariance = covariance
    body = world_to_base(frame.robot_velocity, frame.robot_theta)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = float(body[0]), float(body[1])
    msg.twist.twist.angular.z = float(frame.yaw_rate)
    return msg


def goal_to_pose(goal: np.ndarray, stamp_ns: int, frame_id: str) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = ri.ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y = float(goal[0]), float(goal[1])
    msg.pose.orientation.w = 1.0
    return msg


_VISIBLE = ri.HUMAN_COLOUR
_HIDDEN = ColorRGBA(r=0.84, g=0.15, b=0.16, a=0.9)


def humans_to_markers(frame: SimFrame, frame_id: str, only_visible: bool) -> MarkerArray:
    """The humans of a sim frame as tracked humans (id = slot), coloured by visibility; with
    ``only_visible``, the humans inside the robot's FoV only."""
    keep = frame.human_visible if only_visible else np.ones(len(frame.human_ids), bool)
    colours = [_VISIBLE if visible else _HIDDEN for visible in frame.human_visible[keep]]
    return ri.tracked_humans_to_markers(ri.ns_to_stamp(frame.stamp_ns), frame_id, frame.human_ids[keep],
                                        frame.human_positions[keep], 2.0 * frame.human_radii[keep], colours)


def scene_markers(frame: SimFrame, frame_id: str) -> MarkerArray:
    """RViz markers of the robot (body, heading), the goal and the FoV borders."""
    stamp = ri.ns_to_stamp(frame.stamp_ns)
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
    ri.set_yaw(heading.pose.orientation, frame.robot_theta)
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
