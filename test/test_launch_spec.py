"""crowdnav_dsrnn.launch_spec's topics are the ones the nodes publish, and the RViz config shows
only those.

Each node is built in-process and the graph asked what it publishes; that must be exactly its
spec's list (names and types). The RViz config (``config/crowdnav.rviz``) names
topics that a graph of the launch files publishes, with a display that takes the topic's type
and a QoS that matches its publisher.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from crowdnav_dsrnn import launch_spec
from crowdnav_dsrnn import ros_interface as ri

REPO = Path(__file__).resolve().parent.parent
RVIZ = REPO / "config" / "crowdnav.rviz"
INFRASTRUCTURE = {"/rosout", "/parameter_events"}
"""What every rclpy node publishes."""
DISPLAY_TYPES = {
    "rviz_default_plugins/Odometry": {"nav_msgs/msg/Odometry"},
    "rviz_default_plugins/MarkerArray": {"visualization_msgs/msg/MarkerArray"},
    "rviz_default_plugins/Image": {"sensor_msgs/msg/Image"},
    "rviz_default_plugins/Pose": {"geometry_msgs/msg/PoseStamped"},
    "rviz_default_plugins/TwistStamped": {"geometry_msgs/msg/TwistStamped"},
}
"""The message types each RViz display the config uses takes (rviz_default_plugins, Jazzy)."""
STAMPED_CMD_VEL = {("/" + ri.CMD_VEL, "geometry_msgs/msg/TwistStamped")}
"""policy_node publishes cmd_vel as TwistStamped with ``stamped_cmd_vel: true``."""


def _graph_topics() -> dict[str, launch_spec.Topic]:
    topics = {}
    for graph in (launch_spec.sim_graph(False), launch_spec.sim_graph(True), launch_spec.turtlebot_graph()):
        topics.update(launch_spec.published_topics(graph))
    return topics


def _displays(config: dict) -> list[dict]:
    return config["Visualization Manager"]["Displays"]


def test_rviz_config_shows_only_what_the_graph_publishes():
    pytest.importorskip("rclpy")
    from rclpy.qos import DurabilityPolicy

    from crowdnav_dsrnn.control.controller import PolicyNodeConfig
    from crowdnav_dsrnn.nodes import qos

    config = yaml.safe_load(RVIZ.read_text(encoding="utf-8"))
    topics = _graph_topics()
    shown = set()
    for display in _displays(config):
        if "Topic" not in display:
            continue
        name, kind = display["Topic"]["Value"], display["Class"]
        assert name in topics, f"{display['Name']}: {name} is not published by the graph"
        typed = topics[name].type in DISPLAY_TYPES[kind] or (name, next(iter(DISPLAY_TYPES[kind]))) in STAMPED_CMD_VEL
        assert typed, f"{display['Name']}: {kind} does not show {topics[name].type}"
        assert display["Topic"]["Reliability Policy"] == "Reliable"  # every graph publisher is reliable
        latched = getattr(qos, topics[name].qos).durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert display["Topic"]["Durability Policy"] in (("Volatile", "Transient Local") if latched else ("Volatile",))
        shown.add(name)
    # What the issue asks it to show: robot pose, humans, goal, cmd_vel, camera and annotated image.
    for topic in (ri.ROBOT_STATE, ri.HUMANS, ri.SIM_HUMANS, ri.GOAL, ri.CMD_VEL, ri.COLOUR_IMAGE,
                  ri.PERCEPTION_ANNOTATED, ri.SIM_SCENE):
        assert "/" + topic in shown, topic
    assert "stamped_cmd_vel" in {f for f in PolicyNodeConfig.__dataclass_fields__}
    options = config["Visualization Manager"]["Global Options"]
    assert options["Fixed Frame"] == PolicyNodeConfig().nav_frame  # everything is in it, no tf needed
    goal_tools = [t for t in config["Visualization Manager"]["Tools"] if t["Class"] == "rviz_default_plugins/SetGoal"]
    assert [t["Topic"]["Value"] for t in goal_tools] == ["/" + ri.GOAL]  # "2D Goal Pose" drives the policy


@pytest.mark.ros
def test_spec_lists_what_each_node_publishes(ros, yolo_files):
    """localization_node, policy_node (orca), crowdsim_node with its camera and perception_node
    (the real yolov3-tiny), built in-process: their publishers are their spec's topics."""
    import rclpy
    from rclpy.parameter import Parameter

    from crowdnav_dsrnn.nodes.localization_node import LocalizationNode
    from crowdnav_dsrnn.nodes.policy_node import PolicyNode
    from perception.perception_node import PerceptionNode
    from ros_helpers import spin_until
    from sim_bridge.crowdsim_node import CrowdSimNode

    make, executor = ros
    make(LocalizationNode)
    make(PolicyNode, parameter_overrides=[Parameter("model", value="orca")])
    make(PerceptionNode)
    make(CrowdSimNode, parameter_overrides=[Parameter("camera", value=True)])
    census = make(lambda **kw: rclpy.create_node("topic_census", **kw))

    def published(node_name: str) -> set[tuple[str, str]]:
        return {(topic, kind) for topic, kinds in census.get_publisher_names_and_types_by_node(node_name, "/")
                for kind in kinds if topic not in INFRASTRUCTURE}

    want = {spec.name: {(name, topic.type) for name, topic in launch_spec.published_topics([spec]).items()}
            for spec in launch_spec.sim_graph(perception=True)}
    spin_until(executor, lambda: all(published(name) >= topics for name, topics in want.items()),
               "the nodes' publishers in the graph")
    assert {name: published(name) for name in want} == want
