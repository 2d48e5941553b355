"""The named QoS profiles of the node suite's topics (docs/ros.md, "Topics", has the table).

The profiles are what the publishers offer. Subscriptions to what a driver publishes go through
:func:`input_qos`: BEST_EFFORT by default, so that a driver with sensor-data QoS matches, or
RELIABLE with ``reliable_inputs`` (the simulated graph, where a lost message is a lost step).
Topic names and message conversions are :mod:`crowdnav_dsrnn.ros_interface`'s.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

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
IMAGE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""Camera images (and the sim bridge's camera_info): RELIABLE (best effort lost about half of the
640x480 frames across processes, and in lockstep a lost frame is a step without an answer); the
newest 2 only, so a slow frame never builds a backlog."""
CAMERA_INFO_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
"""Camera info subscription: only the latest matters (realsense-ros publishes it with every frame)."""
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
"""/diagnostics, as diagnostic_updater publishes it."""


def input_qos(profile: QoSProfile, reliable: bool) -> QoSProfile:
    """``profile`` for a subscription to a driver's topic: BEST_EFFORT (matches best-effort and
    reliable publishers) unless ``reliable`` (matches reliable publishers only, loses nothing);
    history, depth and durability as in ``profile``."""
    return QoSProfile(history=profile.history, depth=profile.depth, durability=profile.durability,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)
