"""``crowdnav graph``'s own node on the graph: what the run needs to see of the nodes' topics.

:func:`monitor` runs a node in a context of its own on the run's ROS domain; its callbacks fill a
:class:`MonitorRecord`: the episode outcomes from ``crowdsim/episode`` and the policy's status,
and with perception in the loop the ground-truth and the perceived humans, the robot pose (each
by stamp, ns) and perception_node's status messages, which
:func:`crowdnav_dsrnn.eval.perception_metric.perception_summary` compares.
"""

from __future__ import annotations

import json
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class MonitorRecord:
    """What the monitor has received so far, in arrival order; the perception fields stay empty
    without perception in the loop."""

    outcomes: list[dict[str, Any]] = field(default_factory=list)
    """One record per finished episode (``crowdsim/episode``)."""
    status: list[dict[str, Any]] = field(default_factory=list)
    """The policy's goal status messages (the first one says it is up)."""
    ground_truth: dict[int, np.ndarray] = field(default_factory=dict)
    """Stamp (ns) -> (K, 2) positions (m) of the simulator's humans (``crowdsim/humans``)."""
    perceived: dict[int, np.ndarray] = field(default_factory=dict)
    """Stamp (ns) -> (K, 2) positions (m) of perception's humans (``crowdnav/humans``)."""
    poses: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    """Stamp (ns) -> the robot's (x m, y m, yaw rad) from the localization node."""
    perception_status: list[dict[str, Any]] = field(default_factory=list)
    """perception_node's status messages."""

    def perception_frames(self) -> int:
        """Frames the perception node has reported processing (its latest status)."""
        statuses = self.perception_status
        return statuses[-1].get("totals", {}).get("frames", 0) if statuses else 0

    def perception_complete(self, states: int) -> bool:
        """The monitor has every state's ground truth, pose, perceived humans and perception status."""
        return (min(len(self.ground_truth), len(self.poses), len(self.perceived)) >= states
                and self.perception_frames() >= states)


def _marker_positions(msg) -> tuple[int, np.ndarray]:
    """(stamp ns, (K, 2) positions) of a humans MarkerArray (its DELETEALL carries the stamp)."""
    from visualization_msgs.msg import Marker

    from crowdnav_dsrnn import ros_interface as ri

    stamp = ri.stamp_to_ns(msg.markers[0].header.stamp) if msg.markers else -1
    xy = [(m.pose.position.x, m.pose.position.y) for m in msg.markers
          if m.action == Marker.ADD and m.type != Marker.TEXT_VIEW_FACING]
    return stamp, np.reshape(np.asarray(xy, dtype=np.float64), (-1, 2))


@contextmanager
def monitor(domain_id: int, perception: bool = False, status_topic: str | None = None):
    """The monitor node on ``domain_id``, discovering only this host.

    Yields
    ------
    (node, executor, record) : the node, the executor that spins it (its callbacks run only
        then) and the :class:`MonitorRecord` they fill; with ``perception`` it also records the
        humans, poses and the status of the node that publishes them (``status_topic``; default
        perception_node's).
    """
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from crowdnav_dsrnn import ros_interface as ri
    from crowdnav_dsrnn.nodes import qos
    from crowdnav_dsrnn.frames import quaternion_to_yaw

    context = rclpy.Context()
    saved = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        rclpy.init(context=context, domain_id=domain_id)
    finally:
        if saved is None:
            os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved
    node = rclpy.create_node("graph_monitor", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    record = MonitorRecord()
    node.create_subscription(String, ri.SIM_EPISODE, lambda m: record.outcomes.append(json.loads(m.data)),
                             qos.EPISODE_QOS)
    node.create_subscription(String, ri.GOAL_STATUS, lambda m: record.status.append(json.loads(m.data)),
                             qos.LATCHED_QOS)
    if perception:
        def store(by_stamp: dict[int, np.ndarray]):
            def callback(msg):
                stamp, positions = _marker_positions(msg)
                by_stamp[stamp] = positions
            return callback

        def pose(msg):
            q = msg.pose.pose.orientation
            record.poses[ri.stamp_to_ns(msg.header.stamp)] = (
                msg.pose.pose.position.x, msg.pose.pose.position.y, quaternion_to_yaw((q.x, q.y, q.z, q.w)))

        node.create_subscription(MarkerArray, ri.SIM_HUMANS, store(record.ground_truth), qos.SENSOR_QOS)
        node.create_subscription(MarkerArray, ri.HUMANS, store(record.perceived), qos.SENSOR_QOS)
        # The robot pose from the localization node: a subscription to the simulator's odometry
        # would let crowdsim_node start before the localization node is connected.
        node.create_subscription(Odometry, ri.ROBOT_STATE, pose, qos.SENSOR_QOS)
        node.create_subscription(String, status_topic or ri.PERCEPTION_STATUS,
                                 lambda m: record.perception_status.append(json.loads(m.data)), qos.SENSOR_QOS)
    try:
        yield node, executor, record
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
