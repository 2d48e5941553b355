"""Helpers of the in-process ROS tests: wait on outcomes, and a probe node on the nodes' topics.

A test waits for what it expects to happen (a message, a count, a state), never for a time. The
only wall-clock number here, :data:`HANG_BOUND_S`, ends a test that would otherwise hang; it is
minutes above any wait measured on two loaded cores, so reaching it means the outcome never came.
"""

from __future__ import annotations

import json
import time

import rclpy
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.nodes import qos

HANG_BOUND_S = 600.0
"""Wall seconds after which a wait gives up: the outcome is not coming (not: it is slow)."""

PATIENT_SIM_BRIDGE = {"answer_timeout": HANG_BOUND_S, "goal_ack_timeout": HANG_BOUND_S,
                      "peer_timeout": HANG_BOUND_S}
"""crowdsim_node parameters that make lockstep wait for every answer and acknowledgement, however
loaded the machine: a test then depends on outcomes only (a timeout would step with a zero action,
a slow policy would be taken for a dead one)."""


def spin_until(executor, predicate, what: str = "the nodes") -> None:
    """Spin ``executor`` until ``predicate()`` holds."""
    start = time.monotonic()
    while not predicate():
        assert time.monotonic() - start < HANG_BOUND_S, f"{what}: the awaited outcome never came"
        executor.spin_once(timeout_sec=0.05)


class Probe:
    """A test node: publishers and recording subscriptions on the nodes' topics.

    Parameters
    ----------
    make : conftest's ``ros`` node factory.
    name : the node name.
    """

    def __init__(self, make, name: str = "probe"):
        self.node = make(lambda **kw: rclpy.create_node(name, **kw))
        self.received: dict[str, list] = {}

    def publisher(self, msg_type, topic, qos=qos.SENSOR_QOS):
        return self.node.create_publisher(msg_type, topic, qos)

    def record(self, msg_type, topic, qos=qos.SENSOR_QOS, callback=None):
        """Append every message on ``topic`` to ``received[topic]`` (then call ``callback``)."""
        self.received[topic] = []

        def on_message(msg):
            self.received[topic].append(msg)
            if callback is not None:
                callback(msg)

        return self.node.create_subscription(msg_type, topic, on_message, qos)


class StandInPolicy(Probe):
    """What the simulator sees of a policy: it acknowledges goals (:meth:`acknowledges`) and
    answers states with a stop (:meth:`answers`), counting both; it records the humans and the
    episode outcomes. Subclasses say which goals and states get an answer."""

    def __init__(self, make, name: str):
        super().__init__(make, name)
        self.states = 0
        self.goals = 0
        self.cmd_pub = self.publisher(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
        self.status_pub = self.publisher(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
        self.record(Odometry, ri.CAMERA_ODOM, callback=self._on_state)
        self.record(MarkerArray, ri.SIM_HUMANS)
        self.record(String, ri.SIM_EPISODE, qos.EPISODE_QOS)
        self.node.create_subscription(PoseStamped, ri.GOAL, self._on_goal, qos.LATCHED_QOS)

    def acknowledges(self) -> bool:
        """Whether the goal just received (the ``goals``-th) is acknowledged."""
        return True

    def answers(self) -> bool:
        """Whether the state just received (the ``states``-th of the run) is answered."""
        return True

    def _on_goal(self, msg):
        self.goals += 1
        if self.acknowledges():
            stamp = ri.stamp_to_ns(msg.header.stamp)
            self.status_pub.publish(String(data=json.dumps({"status": "active", "goal_stamp_ns": stamp})))

    def _on_state(self, msg):
        self.states += 1
        if self.answers():
            self.cmd_pub.publish(Twist())
