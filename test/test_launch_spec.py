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
    for graph in (launch_spec.sim_graph(False), launch_spec.sim_graph(True), launch_spec.sim_graph(True, lidar=True),
                  launch_spec.turtlebot_graph(), launch_spec.turtlebot_graph(lidar=True)):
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


# -- the launch files, run on stand-ins for launch / launch_ros (not on PyPI) -------------------------------
class _Action:
    """A stand-in for a launch or launch_ros action: keeps what it was given."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Node(_Action):
    pass


class _LifecycleNode(_Action):
    def __init__(self, *, name, namespace, **kwargs):  # Jazzy's launch_ros: both required
        super().__init__(name=name, namespace=namespace, **kwargs)


class _LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


def _run_launch_file(monkeypatch, name: str, **arguments: str) -> tuple[list[_Action], list]:
    """Its declared arguments, and the node actions it makes given ``arguments`` (else the defaults)."""
    import runpy
    import sys
    import types

    import ament_index_python.packages

    modules = {
        "launch": {"LaunchDescription": _Action},
        "launch.actions": {"DeclareLaunchArgument": _Action, "OpaqueFunction": _Action},
        "launch.substitutions": {"LaunchConfiguration": _LaunchConfiguration},
        "launch_ros": {},
        "launch_ros.actions": {"Node": _Node, "LifecycleNode": _LifecycleNode},
    }
    for module_name, attributes in modules.items():
        module = types.ModuleType(module_name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, module_name, module)
    monkeypatch.setattr(ament_index_python.packages, "get_package_share_directory", lambda package: f"/share/{package}")
    description = runpy.run_path(str(REPO / "launch" / name))["generate_launch_description"]()
    actions = description.args[0]
    declared = [a for a in actions if "default_value" in a.kwargs]
    (opaque,) = [a for a in actions if "function" in a.kwargs]
    context = {a.args[0]: a.kwargs["default_value"] for a in declared} | arguments
    return declared, opaque.kwargs["function"](context)


def _as_specs(actions) -> list[tuple]:
    return [(type(a), a.kwargs["package"], a.kwargs["executable"], a.kwargs["name"], a.kwargs["parameters"],
             a.kwargs["remappings"]) for a in actions]


def _expected(specs) -> list[tuple]:
    return [(_LifecycleNode if s.managed else _Node, s.package, s.executable, s.name,
             [f"/share/crowdnav_dsrnn/{s.params_file}", dict(s.parameters)], list(s.remaps)) for s in specs]


def test_turtlebot_launch_file_starts_the_spec_s_nodes_and_the_managed_policy_on_request(monkeypatch):
    declared, default = _run_launch_file(monkeypatch, "turtlebot.launch.py")
    assert [(a.args[0], a.kwargs["default_value"], a.kwargs["description"]) for a in declared] == \
        [(a.name, a.default, a.description) for a in launch_spec.TURTLEBOT_ARGUMENTS]
    assert _as_specs(default) == _expected(launch_spec.turtlebot_graph())
    _, managed = _run_launch_file(monkeypatch, "turtlebot.launch.py", lifecycle="true", odometry="/odometry/filtered")
    assert _as_specs(managed) == _expected(launch_spec.turtlebot_graph("/odometry/filtered", lifecycle=True))
    policy = managed[-1]
    assert isinstance(policy, _LifecycleNode) and policy.kwargs["namespace"] == ""
    assert (policy.kwargs["executable"], policy.kwargs["name"]) == ("policy_lifecycle_node", "policy_node")
    with pytest.raises(ValueError, match=r"lifecycle:='maybe': must be true or false"):
        _run_launch_file(monkeypatch, "turtlebot.launch.py", lifecycle="maybe")
    # The lidar: rplidar_ros's scan into lidar_people_node, the camera's people remapped to it, the lidar model.
    _, lidar = _run_launch_file(monkeypatch, "turtlebot.launch.py", lidar="true", scan="/rplidar/scan")
    assert _as_specs(lidar) == _expected(launch_spec.turtlebot_graph(lidar=True, scan="/rplidar/scan"))
    names = [a.kwargs["name"] for a in lidar]
    assert names == ["localization_node", "perception_node", "lidar_people_node", "policy_node"]
    people = lidar[2].kwargs
    assert (ri.SCAN, "/rplidar/scan") in people["remappings"]
    assert people["parameters"][1]["camera_humans_topic"] == ri.CAMERA_HUMANS
    assert (ri.HUMANS, ri.CAMERA_HUMANS) in lidar[1].kwargs["remappings"]
    assert lidar[3].kwargs["parameters"][1]["model"] == "dsrnn_turtlebot_lidar.pt"
    _, alone = _run_launch_file(monkeypatch, "turtlebot.launch.py", lidar="true", camera="false")
    assert [a.kwargs["name"] for a in alone] == ["localization_node", "lidar_people_node", "policy_node"]
    assert "camera_humans_topic" not in alone[1].kwargs["parameters"][1]


def test_sim_launch_file_starts_the_simulated_graph(monkeypatch):
    declared, plain = _run_launch_file(monkeypatch, "sim.launch.py")
    assert [a.args[0] for a in declared] == [a.name for a in launch_spec.SIM_ARGUMENTS]
    assert [a[:4] for a in _as_specs(plain)] == [e[:4] for e in _expected(launch_spec.sim_graph(False))]
    _, perceiving = _run_launch_file(monkeypatch, "sim.launch.py", perception="True")
    assert [a.kwargs["name"] for a in perceiving] == [s.name for s in launch_spec.sim_graph(True)]
    crowdsim = next(a for a in perceiving if a.kwargs["name"] == "crowdsim_node")
    assert crowdsim.kwargs["parameters"][-1] == {"camera": True}
    _, both = _run_launch_file(monkeypatch, "sim.launch.py", perception="true", lidar="true")
    assert [a.kwargs["name"] for a in both] == [s.name for s in launch_spec.sim_graph(True, lidar=True)]
    crowdsim = next(a for a in both if a.kwargs["name"] == "crowdsim_node")
    assert crowdsim.kwargs["parameters"][-1] == {"camera": True, "lidar": launch_spec.SIM_LIDAR}


def test_the_managed_policy_is_the_policy_node_but_its_executable():
    """policy_lifecycle_node differs from policy_node in its executable and module only, both are
    setup.py executables, and only the managed one is an rclpy LifecycleNode."""
    import dataclasses
    import importlib

    from test_packaging import EXECUTABLES

    plain, managed = launch_spec.turtlebot_graph()[-1], launch_spec.turtlebot_graph(lifecycle=True)[-1]
    assert dataclasses.replace(managed, executable=plain.executable, module=plain.module, managed=False) == plain
    for spec in (plain, managed):
        assert (spec.package, spec.executable, f"{spec.module}:main") in EXECUTABLES
    pytest.importorskip("rclpy")
    from rclpy.lifecycle import LifecycleNode

    def is_lifecycle(module: str) -> bool:
        return any(isinstance(value, type) and issubclass(value, LifecycleNode) and value.__module__ == module
                   for value in vars(importlib.import_module(module)).values())

    assert is_lifecycle(managed.module) and not is_lifecycle(plain.module)
    assert launch_spec.launch_flag("x", " TRUE ") and not launch_spec.launch_flag("x", "0")


def test_the_robot_graph_keeps_off_the_base_drivers_odom_frame():
    """On the TurtleBot the Kobuki driver owns ``odom``; every node of the robot graph, and the
    robot's policy parameters, use the graph's own navigation frame."""
    frame = dict(launch_spec.ROBOT_NAV_FRAME)["nav_frame"]
    assert frame != "odom"
    for lifecycle in (False, True):
        for spec in launch_spec.turtlebot_graph(lifecycle=lifecycle):
            assert dict(spec.parameters)["nav_frame"] == frame, spec.name
    robot = yaml.safe_load((REPO / "config" / "turtlebot.yaml").read_text())
    assert robot["policy_node"]["ros__parameters"]["nav_frame"] == frame
